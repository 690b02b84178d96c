// Builders shared by the CriticDrive tests: straight and shaped plans, speed profiles, actors.
#pragma once
#include <array>
#include <cmath>
#include <vector>

#include "engine/criticdrive/critic.h"

namespace cvla::criticdrive::testing {

// Speed waypoints along +x from per-interval speeds v_1..v_10.
inline std::array<Vec2, kSpeedPoints> speeds_along_x(const std::array<double, kSpeedPoints>& v) {
  std::array<Vec2, kSpeedPoints> w;
  double x = 0;
  for (int k = 0; k < kSpeedPoints; ++k) {
    x += v[k] * kSpeedDt;
    w[k] = Vec2(x, 0);
  }
  return w;
}

inline std::array<double, kSpeedPoints> constant_speeds(double v) {
  std::array<double, kSpeedPoints> a;
  a.fill(v);
  return a;
}

// v_k = v0 + g t_k.
inline std::array<double, kSpeedPoints> linear_speeds(double v0, double g) {
  std::array<double, kSpeedPoints> a;
  for (int k = 0; k < kSpeedPoints; ++k) a[k] = v0 + g * kSpeedDt * (k + 1);
  return a;
}

inline std::array<Vec2, kRoutePoints> straight_route() {
  std::array<Vec2, kRoutePoints> r;
  for (int i = 0; i < kRoutePoints; ++i) r[i] = Vec2(i + 1.0, 0.0);
  return r;
}

inline Plan straight_plan(double v) {
  Plan p;
  p.route = straight_route();
  p.speed = speeds_along_x(constant_speeds(v));
  return p;
}

// Rotates every point about the origin.
inline std::array<Vec2, kRoutePoints> rotated(const std::array<Vec2, kRoutePoints>& r, double deg) {
  double c = std::cos(deg2rad(deg)), s = std::sin(deg2rad(deg));
  std::array<Vec2, kRoutePoints> o;
  for (int i = 0; i < kRoutePoints; ++i) o[i] = Vec2(c * r[i].x() - s * r[i].y(), s * r[i].x() + c * r[i].y());
  return o;
}

// A base scene: rough = expert = straight at v, ego at v, no actors, dry daylight.
inline CriticInput base_input(double v = 8.0) {
  CriticInput in;
  in.rough = straight_plan(v);
  in.expert = straight_plan(v);
  in.ego_speed = v;
  in.speed_limit = 13.89;
  in.ego_half_length = 2.45;
  in.ego_half_width = 0.93;
  in.wheelbase = 2.9;
  in.weather.precipitation = 0;
  in.weather.fog_density = 0;
  in.weather.wetness = 0;
  in.weather.sun_altitude = 90;
  return in;
}

// An actor standing at (x, y) with yaw, for all instants.
inline CriticActor standing_actor(const std::string& id, ActorClass cls, double x, double y, double yaw = 0.0,
                                  double half_length = 2.25, double half_width = 0.95) {
  CriticActor a;
  a.id = id;
  a.cls = cls;
  a.dynamic = cls != ActorClass::Static;
  a.half_length = half_length;
  a.half_width = half_width;
  a.now.p = Vec2(x, y);
  a.now.yaw = yaw;
  for (auto& f : a.future) f = a.now;
  return a;
}

}  // namespace cvla::criticdrive::testing
