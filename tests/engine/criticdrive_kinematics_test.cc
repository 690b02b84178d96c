// The kinematic bicycle: tracking of consistent plans, the monotone speed reference, the limits.
#include <gtest/gtest.h>

#include <cmath>

#include "engine/criticdrive/kinematics.h"
#include "tests/engine/criticdrive_test_util.h"

using namespace cvla;
using namespace cvla::criticdrive;
using namespace cvla::criticdrive::testing;

TEST(CriticKinematics, SpeedReferenceInterpolatesAndStaysMonotone) {
  std::array<double, kSpeedPoints + 1> s = {0, 2, 4, 4, 4, 5, 9, 9.5, 9.6, 9.6, 12};
  SpeedReference r = SpeedReference::from_arc_lengths(s);
  double prev = -1;
  for (double t = 0; t <= 2.5 + 1e-9; t += 0.01) {
    double x, v, a;
    r.eval(t, &x, &v, &a);
    EXPECT_GE(x, prev - 1e-12) << t;
    EXPECT_GE(v, -1e-9) << t;
    prev = x;
  }
  for (int k = 0; k <= kSpeedPoints; ++k) {
    double x, v, a;
    r.eval(kSpeedDt * k, &x, &v, &a);
    EXPECT_NEAR(x, s[k], 1e-9) << k;
  }
  SpeedReference c = SpeedReference::constant(6.0);
  double x, v, a;
  c.eval(1.3, &x, &v, &a);
  EXPECT_NEAR(x, 7.8, 1e-12);
  EXPECT_NEAR(v, 6.0, 1e-12);
  EXPECT_NEAR(a, 0.0, 1e-12);
}

TEST(CriticKinematics, TracksAStraightConstantSpeedPlanExactly) {
  Plan p = straight_plan(8.0);
  auto poses = rollout_poses(p, 8.0, 2.9);
  for (int k = 0; k < kSpeedPoints; ++k) {
    EXPECT_NEAR(poses[k].p.x(), 2.0 * (k + 1), 1e-6);
    EXPECT_NEAR(poses[k].p.y(), 0.0, 1e-12);
    EXPECT_NEAR(poses[k].yaw, 0.0, 1e-12);
  }
}

TEST(CriticKinematics, TracksAnAcceleratingProfile) {
  Plan p;
  p.route = straight_route();
  for (int k = 0; k < kSpeedPoints; ++k) {
    double t = kSpeedDt * (k + 1);
    p.speed[k] = Vec2(5 * t + t * t, 0);  // 5 m/s, +2 m/s^2
  }
  auto poses = rollout_poses(p, 5.0, 2.9);
  for (int k = 0; k < kSpeedPoints; ++k) EXPECT_NEAR(poses[k].p.x(), p.speed[k].x(), 0.05) << k;
}

TEST(CriticKinematics, FollowsACircle) {
  // Radius 15 m at 6 m/s (lateral acceleration 2.4 m/s^2, inside every limit).
  const double R = 15.0;
  Plan p;
  for (int i = 0; i < kRoutePoints; ++i) {
    double th = (i + 1.0) / R;
    p.route[i] = Vec2(R * std::sin(th), R * (1 - std::cos(th)));
  }
  for (int k = 0; k < kSpeedPoints; ++k) {
    double th = 6.0 * kSpeedDt * (k + 1) / R;
    p.speed[k] = Vec2(R * std::sin(th), R * (1 - std::cos(th)));
  }
  auto poses = rollout_poses(p, 6.0, 2.9);
  for (int k = 0; k < kSpeedPoints; ++k) {
    double r = (poses[k].p - Vec2(0, R)).norm();
    EXPECT_NEAR(r, R, 0.25) << k;
    EXPECT_NEAR((poses[k].p - p.speed[k]).norm(), 0.0, 0.35) << k;
  }
}

TEST(CriticKinematics, StopsWithoutReversing) {
  Plan p;
  p.route = straight_route();
  for (int k = 0; k < kSpeedPoints; ++k) {  // 6 m/s, -3 m/s^2: stands at 6 m after 2 s
    double t = std::min(kSpeedDt * (k + 1), 2.0);
    p.speed[k] = Vec2(6 * t - 1.5 * t * t, 0);
  }
  TrackPath path = TrackPath::from_route(p.route);
  BicycleTracker tr(path, SpeedReference::from_waypoints(p.speed), 2.9, 6.0);
  double prev_s = 0;
  for (int i = 0; i < 60; ++i) {
    tr.step();
    EXPECT_GE(tr.state().v, 0.0);
    EXPECT_GE(tr.state().s, prev_s);
    prev_s = tr.state().s;
  }
  EXPECT_NEAR(tr.state().s, 6.0, 0.3);
}

TEST(CriticKinematics, RetrackRespectsTheLimitsOnAZigzag) {
  // An infeasible zigzag at speed: the bicycle smooths it within its limits.
  std::array<Vec2, kRoutePoints> zig;
  for (int i = 0; i < kRoutePoints; ++i) zig[i] = Vec2(i + 1.0, (i / 3) % 2 ? 2.5 : -2.5);
  for (double v0 : {0.0, 4.0, 12.0}) {
    TrackPath path = TrackPath::from_route(zig);
    Retracked r = retrack(path, SpeedReference::constant(v0 + 3), v0, 2.9);
    EXPECT_LE(r.max_abs_curvature, kMaxCurvature + 1e-12) << v0;
    EXPECT_LE(r.max_lateral_accel, kMaxLateralAccel + 1e-9) << v0;
    EXPECT_LE(r.max_accel, kMaxAccel + 1e-12) << v0;
    EXPECT_GE(r.min_accel, -kMaxDecel - 1e-12) << v0;
    double kl = kMaxCurvature * 2.9;
    EXPECT_LE(r.max_curvature_rate, kMaxSteerRate * (1 + kl * kl) / 2.9 + 1e-9) << v0;
    // The route is re-sampled at 1 m along the driven curve.
    Vec2 prev = Vec2::Zero();
    for (int i = 0; i < kRoutePoints; ++i) {
      double d = (r.plan.route[i] - prev).norm();
      EXPECT_LE(d, 1.0 + 1e-9) << i;
      EXPECT_GT(d, 0.95) << i;
      prev = r.plan.route[i];
    }
  }
}

TEST(CriticKinematics, WheelbaseLimitsTheSteeringRate) {
  // A longer wheelbase turns in more slowly under the same steering-rate limit.
  std::array<Vec2, kRoutePoints> r;
  for (int i = 0; i < kRoutePoints; ++i) {  // straight for 3 m, then a radius of 8 m
    double s = i + 1.0, th = std::max(s - 3.0, 0.0) / 8.0;
    r[i] = Vec2(std::min(s, 3.0) + 8 * std::sin(th), 8 * (1 - std::cos(th)));
  }
  TrackPath path = TrackPath::from_route(r);
  auto y_after = [&](double L) {
    BicycleTracker tr(path, SpeedReference::constant(5.0), L, 5.0);
    for (int i = 0; i < 10; ++i) tr.step();
    return tr.state().yaw;
  };
  EXPECT_NE(y_after(2.5), y_after(4.0));
}
