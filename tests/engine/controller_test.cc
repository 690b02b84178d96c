// The plan -> control controller on hand-made plans.
#include <gtest/gtest.h>

#include <cmath>

#include "engine/controller.h"

using namespace cvla;

namespace {

// A plan along a circle of signed curvature k (left positive) at constant speed v.
Plan arc_plan(double k, double v) {
  Plan p;
  auto at = [&](double s) {
    if (std::abs(k) < 1e-9) return Vec2(s, 0.0);
    return Vec2(std::sin(k * s) / k, (1 - std::cos(k * s)) / k);
  };
  for (int i = 0; i < kRoutePoints; ++i) p.route[i] = at(i + 1.0);
  for (int i = 0; i < kSpeedPoints; ++i) p.speed[i] = at(v * 0.25 * (i + 1));
  return p;
}

}  // namespace

TEST(Controller, DesiredSpeedIsTheHalfSecondToOneSecondSegment) {
  EXPECT_NEAR(plan_desired_speed(arc_plan(0, 8.0)), 8.0, 1e-9);
  EXPECT_NEAR(plan_desired_speed(arc_plan(0, 0.0)), 0.0, 1e-9);
  Plan p = arc_plan(0, 4.0);
  p.speed[ctrl::kDesiredTo] = p.speed[ctrl::kDesiredFrom] + Vec2(1.0, 0.0);
  EXPECT_NEAR(plan_desired_speed(p), 2.0, 1e-9);
}

TEST(Controller, AimDistanceGrowsWithSpeedWithinItsClip) {
  EXPECT_NEAR(aim_distance_for_speed(0.0), 2.4, 1e-9);
  EXPECT_NEAR(aim_distance_for_speed(100.0), 10.5, 1e-9);
  double mid = aim_distance_for_speed(5.0);  // 0.9755 * 18 + 1.915 = 19.47 dm -> clipped to 24
  EXPECT_NEAR(mid, 2.4, 1e-9);
  EXPECT_NEAR(aim_distance_for_speed(10.0), (0.9755 * 36 + 1.915) / 10, 1e-9);
  EXPECT_GT(aim_distance_for_speed(20.0), aim_distance_for_speed(10.0));
}

TEST(Controller, PointAlongRouteInterpolates) {
  Plan p = arc_plan(0, 5.0);
  EXPECT_NEAR(point_along_route(p, 2.5).x(), 2.5, 1e-9);
  EXPECT_NEAR(point_along_route(p, 0.5).x(), 0.5, 1e-9);
  EXPECT_NEAR(point_along_route(p, 99.0).x(), 20.0, 1e-9);
}

TEST(Controller, StraightPlanSteersStraightAndDrives) {
  PlanController c;
  Control u;
  for (int i = 0; i < 20; ++i) u = c.step(arc_plan(0, 8.0), 6.0);
  EXPECT_NEAR(u.steer, 0.0, 1e-9);
  EXPECT_GT(u.throttle, 0.5);
  EXPECT_EQ(u.brake, 0.0);
  EXPECT_NEAR(c.debug().desired_speed, 8.0, 1e-9);
}

TEST(Controller, LeftPlanSteersLeftRightPlanSteersRight) {
  PlanController l, r;
  Control ul = l.step(arc_plan(0.1, 5.0), 5.0);
  Control ur = r.step(arc_plan(-0.1, 5.0), 5.0);
  EXPECT_GT(ul.steer, 0.05);
  EXPECT_LT(ur.steer, -0.05);
  EXPECT_NEAR(ul.steer, -ur.steer, 1e-9);
  // A lateral offset to the left (a lane change) also steers left.
  Plan p = arc_plan(0, 8.0);
  for (int i = 0; i < kRoutePoints; ++i) p.route[i].y() = 2.0;
  PlanController c;
  EXPECT_GT(c.step(p, 8.0).steer, 0.1);
}

TEST(Controller, SteeringIsRescaledToOurCar) {
  // The same heading error gives the reference-car command times 70 deg / 0.61 rad.
  ControllerConfig ref;
  ref.ego_max_steer = ref.reference_max_steer;  // a car like the reference one
  PlanController a(ref), b;
  Plan p = arc_plan(0.05, 5.0);
  double sa = a.step(p, 5.0).steer, sb = b.step(p, 5.0).steer;
  ASSERT_GT(sa, 0.0);
  EXPECT_NEAR(sb / sa, ctrl::kReferenceMaxSteerRad / ctrl::kEgoMaxSteerRad, 1e-6);
}

TEST(Controller, StopPlanBrakes) {
  PlanController c;
  Control u = c.step(arc_plan(0, 0.0), 5.0);
  EXPECT_EQ(u.brake, 1.0);
  EXPECT_EQ(u.throttle, 0.0);
  EXPECT_TRUE(c.debug().brake);
  // Standing with a stop plan keeps the brake on.
  u = c.step(arc_plan(0, 0.0), 0.0);
  EXPECT_EQ(u.brake, 1.0);
}

TEST(Controller, BrakesWhenMuchFasterThanDesired) {
  PlanController c;
  EXPECT_EQ(c.step(arc_plan(0, 5.0), 5.4).brake, 0.0);  // ratio 1.08
  EXPECT_EQ(c.step(arc_plan(0, 5.0), 5.6).brake, 1.0);  // ratio 1.12
}

TEST(Controller, CreepsWhenStuckOnlyWhenEnabled) {
  ControllerConfig cfg;
  cfg.stuck_threshold = 10;
  PlanController on(cfg);
  cfg.creep = false;
  PlanController off(cfg);
  bool crept = false, crept_off = false;
  for (int i = 0; i < 30; ++i) {
    Control a = on.step(arc_plan(0, 0.0), 0.0);
    Control b = off.step(arc_plan(0, 0.0), 0.0);
    if (a.throttle >= ctrl::kCreepThrottle && a.brake == 0.0) crept = true;
    if (b.throttle > 0.0) crept_off = true;
  }
  EXPECT_TRUE(crept);
  EXPECT_FALSE(crept_off);
}

TEST(Controller, WindowPidMatchesItsDefinition) {
  WindowPid pid(2.0, 1.0, 0.5, 3);
  EXPECT_DOUBLE_EQ(pid.step(1.0), 2.0);                       // one sample: P only
  EXPECT_DOUBLE_EQ(pid.step(3.0), 6.0 + 2.0 + 0.5 * 2.0);     // mean 2, diff 2
  EXPECT_DOUBLE_EQ(pid.step(2.0), 4.0 + 2.0 + 0.5 * -1.0);    // mean 2, diff -1
  EXPECT_DOUBLE_EQ(pid.step(4.0), 8.0 + 3.0 + 0.5 * 2.0);     // window drops the first
}
