// The kinematic bicycle that CriticDrive rolls plans out with: pure-pursuit steering along a
// route, a speed controller that follows the arc length the speed waypoints describe, integrated
// at 0.05 s under curvature, steering-rate, lateral- and longitudinal-acceleration limits
// (constants.h). Used by the critic's collision step and to re-track every perturbation so it is
// physically feasible. Everything is in the ego frame (x forward, y left); the reference point is
// the centre of the ego's box, which starts at the origin heading +x.
//
// The model: p' = v (cos psi, sin psi), psi' = v kappa, kappa = tan(delta) / L (the rear-axle form
// of the kinematic bicycle with the box centre as reference point; the centre-versus-axle slip is
// below 0.1 m in a 10 m-radius turn and is neglected). Each step is integrated exactly as a
// circular arc of constant curvature and constant acceleration, so re-sampled points lie on the
// driven curve. Steering is pure pursuit (lookahead clamp(0.7 s x v, 4 m, 12 m)) from the pose the
// ego reaches while it unwinds its current curvature at the steering-rate limit (a steering-lag
// compensation: plain pure pursuit under a rate limit overshoots an abrupt swerve by metres).
// No allocation in the hot path (fixed-capacity path, no std::vector).
#pragma once
#include <array>
#include <vector>

#include "core/geometry.h"
#include "core/scene.h"
#include "engine/criticdrive/constants.h"

namespace cvla::criticdrive {

// A polyline with cached arc lengths and a fixed capacity: the origin, the route, a straight
// extension. Points closer than 1e-6 m to their predecessor are dropped.
class TrackPath {
 public:
  static constexpr int kCapacity = 48;
  TrackPath() { clear(); }
  void clear();
  void push(const Vec2& p);
  // Appends a point `length` metres past the last one along the last segment's direction
  // (+x when the path has a single point).
  void extend_straight(double length);
  // The origin, the 20 route points, kPathExtension of straight line.
  static TrackPath from_route(const std::array<Vec2, kRoutePoints>& route, double extension = kPathExtension);
  int size() const { return n_; }
  const Vec2& point(int i) const { return pts_[i]; }
  double cum(int i) const { return cum_[i]; }
  double length() const { return cum_[n_ - 1]; }
  // Unit direction and length of segment i (from point i to point i + 1).
  const Vec2& dir(int i) const { return dir_[i]; }
  double seg_length(int i) const { return cum_[i + 1] - cum_[i]; }
  // Point at arc length s (clamped to the path); `hint` is a segment index searched forward from.
  Vec2 at(double s, int* hint = nullptr) const;

 private:
  std::array<Vec2, kCapacity> pts_;
  std::array<Vec2, kCapacity> dir_;
  std::array<double, kCapacity> cum_;
  int n_ = 0;
};

// The longitudinal reference: arc length s(t) through (0.25 k, s_k), k = 0..10, where s_k is the
// cumulative distance between consecutive speed waypoints (W_0 = origin), interpolated with a
// monotone cubic (PCHIP, Fritsch-Carlson: core/pchip.h) so speed and acceleration references are continuous.
// After 2.5 s the reference continues at the final slope.
class SpeedReference {
 public:
  SpeedReference() = default;
  static SpeedReference from_waypoints(const std::array<Vec2, kSpeedPoints>& w);
  // s_k for k = 0..10 (s_0 = 0); must be non-decreasing.
  static SpeedReference from_arc_lengths(const std::array<double, kSpeedPoints + 1>& s);
  // Constant speed v from t = 0.
  static SpeedReference constant(double v);
  // s, ds/dt and d2s/dt2 at time t.
  void eval(double t, double* s, double* v, double* a) const;
  const std::array<double, kSpeedPoints + 1>& knots() const { return s_; }

 private:
  void finish();  // the per-interval cubic coefficients from s_ and d_
  std::array<double, kSpeedPoints + 1> s_{};
  std::array<double, kSpeedPoints + 1> d_{};  // PCHIP slopes
  // On interval k, with x = (t - 0.25 k) / 0.25: s = s_k + m_k x + c2_k x^2 + c3_k x^3.
  std::array<double, kSpeedPoints> m_{}, c2_{}, c3_{};
};

struct BicycleState {
  Vec2 p = Vec2::Zero();
  double yaw = 0.0;
  double v = 0.0;          // m/s
  double s = 0.0;          // m driven
  double t = 0.0;          // s
  double curvature = 0.0;  // 1/m applied over the last step
  double accel = 0.0;      // m/s^2 applied over the last step
  double steer = 0.0;      // rad, front-wheel angle
};

// The limits one rollout ran under (constants.h unless a test changes them).
struct BicycleLimits {
  double max_curvature = kMaxCurvature;
  double max_steer_rate = kMaxSteerRate;
  double max_lateral_accel = kMaxLateralAccel;
  double max_accel = kMaxAccel;
  double max_decel = kMaxDecel;
  // The largest curvature allowed at speed v.
  double curvature_limit(double v) const;
};

// Tracks `path` at `ref` from the origin, heading +x, at speed v0.
class BicycleTracker {
 public:
  BicycleTracker(const TrackPath& path, const SpeedReference& ref, double wheelbase, double v0,
                 const BicycleLimits& limits = BicycleLimits());
  // One 0.05 s step. In geometry mode the speed is held at max(v, kGeometrySpeed) without the
  // acceleration limit (used past 2.5 s only, to finish the route's 20 m).
  void step(bool geometry_mode = false);
  const BicycleState& state() const { return st_; }
  OrientedBox box(double half_length, double half_width) const {
    return {st_.p, st_.yaw, half_length, half_width};
  }

 private:
  double pursuit_curvature();
  // Arc length of the projection of p on the path over segments [from, to]; *seg gets the segment.
  double project(const Vec2& p, int from, int to, int* seg) const;
  const TrackPath& path_;
  SpeedReference ref_;
  double wheelbase_;
  BicycleLimits lim_;
  BicycleState st_;
  Vec2 h_ = Vec2(1, 0);  // (cos yaw, sin yaw), kept by rotation
  int seg_ = 0;          // projection segment, moves forward only
  int pseg_ = 0;         // projection segment of the lag-compensated pose
  int tseg_ = 0;         // segment of the pursuit target
};

// The ego's poses at the 10 speed-waypoint instants when it tracks `plan`'s route at `plan`'s
// speed profile: the collision step's rollout.
struct PoseAt {
  Vec2 p = Vec2::Zero();
  double yaw = 0.0;
};
std::array<PoseAt, kSpeedPoints> rollout_poses(const Plan& plan, double v0, double wheelbase);

// A re-tracked plan: the route is the driven curve re-sampled at 1 m (1..20 m), the speed
// waypoints are the positions at 0.25 s .. 2.5 s. The statistics are over the steps inside the
// 2.5 s horizon (acceleration) and over all steps (curvature).
struct Retracked {
  Plan plan;
  double max_abs_curvature = 0.0;
  double max_curvature_rate = 0.0;  // |d kappa / dt|, 1/(m s)
  double max_lateral_accel = 0.0;
  double max_accel = 0.0;            // largest applied acceleration
  double min_accel = 0.0;            // most negative applied acceleration
  double driven_at_horizon = 0.0;    // m driven at 2.5 s
};
Retracked retrack(const TrackPath& path, const SpeedReference& ref, double v0, double wheelbase,
                  const BicycleLimits& limits = BicycleLimits());

// Speeds from speed waypoints: v_k = |W_k - W_(k-1)| / 0.25, W_0 = origin (index 0 is v_1).
std::array<double, kSpeedPoints> speed_profile(const std::array<Vec2, kSpeedPoints>& w);

}  // namespace cvla::criticdrive
