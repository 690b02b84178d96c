#include "engine/criticdrive/synthetic.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/hash.h"
#include "engine/criticdrive/perturb.h"

namespace cvla::criticdrive {

Plan plan_along(double (*kappa)(double s, const void* ctx), const void* ctx, double v0, double a) {
  // Integrate the path finely, 80 m, then sample it.
  constexpr double ds = 0.05;
  constexpr double kLen = 80.0;
  std::vector<Vec2> pts{Vec2::Zero()};
  Vec2 p = Vec2::Zero();
  double yaw = 0;
  for (double s = 0; s < kLen; s += ds) {
    double k = kappa(s + 0.5 * ds, ctx);
    p += Vec2(std::cos(yaw + 0.5 * k * ds), std::sin(yaw + 0.5 * k * ds)) * ds;
    yaw += k * ds;
    pts.push_back(p);
  }
  Polyline line(std::move(pts));
  Plan plan;
  for (int i = 0; i < kRoutePoints; ++i) plan.route[i] = line.at(i + 1.0);
  for (int k = 0; k < kSpeedPoints; ++k) {
    double t = kSpeedDt * (k + 1);
    double s = (a < 0 && v0 + a * t < 0) ? v0 * v0 / (-2 * a) : v0 * t + 0.5 * a * t * t;
    plan.speed[k] = line.at(std::max(s, 0.0));
  }
  return plan;
}

namespace {

struct PathShape {
  int type = 0;        // 0 straight, 1 curve, 2 lane change
  double k = 0.0;      // curve curvature
  double start = 0.0;  // where the manoeuvre starts
  double len = 8.0;    // lane-change half length
};

double shape_kappa(double s, const void* ctx) {
  const auto& sh = *static_cast<const PathShape*>(ctx);
  if (sh.type == 1) return s >= sh.start ? sh.k : 0.0;
  if (sh.type == 2) {
    if (s < sh.start) return 0.0;
    if (s < sh.start + sh.len) return sh.k;
    if (s < sh.start + 2 * sh.len) return -sh.k;
    return 0.0;
  }
  return 0.0;
}

}  // namespace

CriticInput synthetic_frame(uint64_t seed, int n_actors) {
  SeedStream rng(derive_seed(seed, "synthetic-frame"));
  CriticInput in;
  in.ego_speed = rng.uniform(0.0, 14.0);
  in.speed_limit = rng.uniform() < 0.5 ? 13.89 : 8.33;
  in.ego_half_length = 2.45;
  in.ego_half_width = 0.93;
  in.wheelbase = 2.9;
  PathShape sh;
  double u = rng.uniform();
  sh.type = u < 0.5 ? 0 : (u < 0.8 ? 1 : 2);
  sh.k = rng.uniform(-0.12, 0.12);
  sh.start = rng.uniform(0.0, 10.0);
  sh.len = rng.uniform(5.0, 10.0);
  if (sh.type == 2) sh.k = std::copysign(rng.uniform(0.02, 0.06), sh.k);
  double a = rng.uniform(-3.0, 2.0);
  in.expert = plan_along(shape_kappa, &sh, in.ego_speed, a);
  // The rough plan: rotated, shifted and re-timed.
  PathShape rsh = sh;
  if (rng.uniform() < 0.3) rsh.type = rng.uniform_int(0, 2), rsh.k = rng.uniform(-0.1, 0.1);
  double scale = rng.uniform(0.6, 1.4);
  Plan rough = plan_along(shape_kappa, &rsh, in.ego_speed * scale, a * scale);
  double rot = deg2rad(rng.uniform(-8.0, 8.0)), shift = rng.uniform(-1.5, 1.5);
  double c = std::cos(rot), s = std::sin(rot);
  auto xf = [&](const Vec2& p) { return Vec2(c * p.x() - s * p.y(), s * p.x() + c * p.y() + shift * p.x() / 20.0); };
  for (auto& p : rough.route) p = xf(p);
  for (auto& p : rough.speed) p = xf(p);
  in.rough = rough;
  // Participants: mostly vehicles near the path, a few pedestrians and bicycles, one static.
  in.actors.reserve(n_actors);
  for (int i = 0; i < n_actors; ++i) {
    CriticActor ac;
    ac.id = std::to_string(100 + i);
    double r = rng.uniform();
    ac.cls = r < 0.65 ? ActorClass::Vehicle : (r < 0.8 ? ActorClass::Pedestrian : (r < 0.92 ? ActorClass::Bicycle : ActorClass::Static));
    ac.dynamic = ac.cls != ActorClass::Static;
    switch (ac.cls) {
      case ActorClass::Vehicle: ac.half_length = 2.3, ac.half_width = 0.95; break;
      case ActorClass::Pedestrian: ac.half_length = 0.3, ac.half_width = 0.3; break;
      case ActorClass::Bicycle: ac.half_length = 0.9, ac.half_width = 0.4; break;
      case ActorClass::Static: ac.half_length = 1.0, ac.half_width = 1.0; break;
    }
    Vec2 p0(rng.uniform(-15.0, 40.0), rng.uniform(-12.0, 12.0));
    double yaw = rng.uniform() < 0.7 ? (rng.uniform() < 0.7 ? 0.0 : kPi) + rng.uniform(-0.2, 0.2) : rng.uniform(-kPi, kPi);
    double v = ac.cls == ActorClass::Static ? 0.0
               : ac.cls == ActorClass::Pedestrian ? rng.uniform(0.0, 1.8)
                                                   : rng.uniform(0.0, 12.0);
    Vec2 vel = heading_vec(yaw) * v;
    ac.now.p = p0;
    ac.now.yaw = yaw;
    for (int k = 0; k < kSpeedPoints; ++k) {
      ac.future[k].p = p0 + vel * (kSpeedDt * (k + 1));
      ac.future[k].yaw = yaw;
    }
    in.actors.push_back(std::move(ac));
  }
  double wr = rng.uniform();
  in.traffic_light = wr < 0.1 ? LightColor::Red : (wr < 0.2 ? LightColor::Green : LightColor::None);
  in.stop_sign = rng.uniform() < 0.05;
  in.weather.precipitation = rng.uniform() < 0.2 ? 60 : 0;
  in.weather.wetness = rng.uniform(0.0, 80.0);
  return in;
}

}  // namespace cvla::criticdrive
