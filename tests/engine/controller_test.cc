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

// ------------------------------------------------------------------ PCHIP route (the paper's)

namespace {

// A route of 20 points through `pts` (ego frame), in order.
Plan route_plan(const std::vector<Vec2>& pts) {
  Plan p = arc_plan(0, 5.0);
  for (int i = 0; i < kRoutePoints; ++i) p.route[i] = pts[static_cast<size_t>(i)];
  return p;
}

}  // namespace

TEST(ControllerPchip, TheCurvePassesThroughTheRoutePoints) {
  Plan p = arc_plan(0.08, 6.0);
  p.route[7] += Vec2(0.0, 0.6);  // a kink
  std::vector<Vec2> c = pchip_route(p);
  ASSERT_GT(c.size(), static_cast<size_t>(kRoutePoints) * 5);  // sampled finely
  EXPECT_NEAR(c.front().norm(), 0.0, 1e-12);                   // from the origin
  size_t at = 0;
  for (int i = 0; i < kRoutePoints; ++i) {
    bool hit = false;
    for (; at < c.size() && !hit; ++at) hit = (c[at] - p.route[i]).norm() < 1e-9;
    EXPECT_TRUE(hit) << "route point " << i << " is not on the curve (in order)";
  }
  EXPECT_NEAR((c.back() - p.route.back()).norm(), 0.0, 1e-12);
  // Every 0.1 m of chord length: about 0.1 m of curve (a little more where it bends).
  for (size_t k = 1; k < c.size(); ++k) EXPECT_LE((c[k] - c[k - 1]).norm(), 0.15) << k;
}

TEST(ControllerPchip, MonotoneRouteDataGiveAMonotonePath) {
  // A lane change: x grows, y rises 0 -> 3.5 m between points 4 and 8 and stays. A cubic spline
  // would overshoot past 3.5 m and dip below 0; PCHIP keeps both coordinates monotone.
  std::vector<Vec2> pts;
  for (int i = 0; i < kRoutePoints; ++i) {
    const double x = i + 1.0;
    const double y = i < 4 ? 0.0 : i >= 8 ? 3.5 : 3.5 * (i - 3) / 5.0;
    pts.emplace_back(x, y);
  }
  std::vector<Vec2> c = pchip_route(route_plan(pts));
  for (size_t k = 1; k < c.size(); ++k) {
    EXPECT_GE(c[k].x(), c[k - 1].x() - 1e-12) << k;
    EXPECT_GE(c[k].y(), c[k - 1].y() - 1e-12) << k;
    EXPECT_LE(c[k].y(), 3.5 + 1e-12) << k;
    EXPECT_GE(c[k].y(), -1e-12) << k;
  }
}

TEST(ControllerPchip, AStraightPlanGivesAStraightPath) {
  const Vec2 dir = Vec2(3.0, 1.0).normalized();
  std::vector<Vec2> pts;
  for (int i = 0; i < kRoutePoints; ++i) pts.push_back(dir * (i + 1.0));
  Plan p = route_plan(pts);
  for (const Vec2& q : pchip_route(p)) EXPECT_NEAR(cross2(dir, q), 0.0, 1e-9);
  for (double d : {0.5, 2.4, 5.0, 10.5, 19.0}) {
    Vec2 a = point_along_pchip_route(p, d);
    EXPECT_NEAR((a - dir * d).norm(), 0.0, 1e-9) << d;
    EXPECT_NEAR((a - point_along_route(p, d)).norm(), 0.0, 1e-9) << d;  // the same as the polyline
  }
  EXPECT_NEAR((point_along_pchip_route(p, 99.0) - pts.back()).norm(), 0.0, 1e-9);  // past the end
  PlanController c;
  Plan ahead = arc_plan(0, 8.0);
  for (int i = 0; i < 10; ++i) EXPECT_NEAR(c.step(ahead, 6.0).steer, 0.0, 1e-12);
}

TEST(ControllerPchip, TheAimPointFollowsTheCurveNotTheChords) {
  // Route points on a circle (curvature 0.15 / m): the polyline cuts inside between points; the
  // PCHIP curve stays closer to the circle, so its aim point is nearer the circle's own point.
  const double k = 0.15;
  Plan p = arc_plan(k, 5.0);
  auto on_circle = [&](double s) { return Vec2(std::sin(k * s) / k, (1 - std::cos(k * s)) / k); };
  for (double d : {2.4, 3.5, 6.5, 10.5}) {
    Vec2 curve = point_along_pchip_route(p, d), chord = point_along_route(p, d);
    EXPECT_GT((curve - chord).norm(), 1e-4) << d;
    EXPECT_LT((curve - on_circle(d)).norm(), (chord - on_circle(d)).norm()) << d;
  }
  ControllerConfig lin;
  lin.route_interp = RouteInterp::Linear;
  PlanController a, b(lin);
  const double sa = a.step(p, 6.0).steer, sb = b.step(p, 6.0).steer;
  EXPECT_GT(sa, 0.0);
  EXPECT_GT(sb, 0.0);
  EXPECT_NE(sa, sb);
  EXPECT_NEAR((a.debug().aim - point_along_pchip_route(p, a.debug().aim_distance)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((b.debug().aim - point_along_route(p, b.debug().aim_distance)).norm(), 0.0, 1e-12);
  // Repeated points are dropped, not a division by zero.
  Plan dup = p;
  dup.route[3] = dup.route[2];
  EXPECT_TRUE(std::isfinite(point_along_pchip_route(dup, 4.0).norm()));
}
