// The privileged expert on synthetic snapshots (no simulator): a straight road along +x, the
// ego lane at y = 0, optionally a same-direction lane or an oncoming lane at y = 3.5. Closed-loop
// tests drive a toy point-mass car with the expert's control.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>

#include "core/lane_map.h"
#include "engine/agents.h"
#include "engine/controller.h"
#include "engine/expert/expert_agent.h"
#include "engine/expert/expert_config.h"
#include "engine/expert/forecast.h"
#include "engine/expert/idm.h"
#include "engine/expert/local_path.h"
#include "engine/expert/speed_planner.h"

using namespace cvla;

namespace {

constexpr double kLaneWidth = 3.5;
constexpr double kLimit = 13.89;

Lane lane(const std::string& id, Vec2 a, Vec2 b, int index = 0) {
  Lane l;
  l.id = id;
  l.edge_id = id.substr(0, id.find('_'));
  l.index = index;
  l.width = kLaneWidth;
  l.speed_limit = kLimit;
  l.shape = Polyline({a, b});
  return l;
}

struct Road {
  DenseRoute route;
  LaneMap lanes;
};

// Route from x = 0 to x = `length` on lane fwd_0; `left`: none, "same" or "oncoming".
Road straight_road(const std::string& left = "none", double length = 200.0) {
  Road r;
  std::vector<DensePoint> pts;
  for (int i = 0; i <= static_cast<int>(length); ++i) {
    DensePoint d;
    d.p = Vec2(i, 0.0);
    d.forward = Vec2(1, 0);
    d.lane_id = "fwd_0";
    d.speed_limit = kLimit;
    pts.push_back(d);
  }
  r.route = DenseRoute(std::move(pts));
  r.lanes.add(lane("fwd_0", {-20, 0}, {length + 50, 0}));
  if (left == "same") r.lanes.add(lane("fwd_1", {-20, kLaneWidth}, {length + 50, kLaneWidth}, 1));
  if (left == "oncoming") r.lanes.add(lane("back_0", {length + 50, kLaneWidth}, {-20, kLaneWidth}));
  r.lanes.build();
  return r;
}

EgoState ego_at(double x, double v, double y = 0.0) {
  EgoState e;
  e.position = Vec2(x, y);
  e.yaw = 0.0;
  e.speed = v;
  e.velocity = Vec2(v, 0);
  return e;
}

PrivilegedSnapshot snap(const Road& r, const EgoState& e, double t = 0.0) {
  PrivilegedSnapshot s;
  s.time = t;
  s.ego = e;
  s.lanes = &r.lanes;
  s.speed_limit = kLimit;
  return s;
}

// An actor with constant-velocity ground-truth futures.
ActorState actor(const std::string& id, ActorKind kind, Vec2 c, double yaw, double speed, double hl, double hw,
                 ActorRole role = ActorRole::Background) {
  ActorState a;
  a.id = id;
  a.kind = kind;
  a.role = role;
  a.type_id = kind == ActorKind::Pedestrian ? "walker.pedestrian"
              : kind == ActorKind::Static ? "static.prop.constructioncone"
              : kind == ActorKind::Bicycle ? "vehicle.bicycle" : "vehicle.car";
  a.box = {c, yaw, hl, hw};
  a.speed = speed;
  a.velocity = heading_vec(yaw) * speed;
  for (int k = 1; k <= kFutureSteps; ++k) {
    OrientedBox b = a.box;
    b.center += a.velocity * (k * kFutureDt);
    a.future.push_back(b);
  }
  return a;
}

std::unique_ptr<ExpertAgent> make_expert(const Road& r, std::map<std::string, std::string> settings = {}) {
  auto a = std::make_unique<ExpertAgent>();
  AgentContext ctx;
  ctx.route = &r.route;
  ctx.settings = std::move(settings);
  Status st = a->setup(ctx);
  EXPECT_TRUE(st.is_ok()) << st.message();
  return a;
}

AgentOutput step(ExpertAgent& a, const PrivilegedSnapshot& s) {
  SensorFrame f;
  f.time = s.time;
  f.speed = s.ego.speed;
  f.gnss = s.ego.position;
  f.compass = s.ego.yaw;
  auto r = a.step(f, &s);
  EXPECT_TRUE(r.is_ok()) << r.message();
  EXPECT_TRUE(r->plan.has_value());
  return *r;
}

// Speeds v_1..v_10 of a plan's speed points (W_0 = origin).
std::vector<double> plan_speeds(const Plan& p) {
  std::vector<double> v;
  Vec2 prev = Vec2::Zero();
  for (const Vec2& w : p.speed) {
    v.push_back((w - prev).norm() / kFutureDt);
    prev = w;
  }
  return v;
}

// A toy car: throttle 3.5 m/s^2, brake 8 m/s^2, resistance, kinematic-bicycle steering.
void advance(EgoState& e, const Control& c, double dt) {
  double a = c.throttle * 3.5 - c.brake * 8.0 - 0.12;
  double v = std::max(0.0, e.speed + a * dt);
  double delta = c.steer * 0.61;
  double ds = 0.5 * (e.speed + v) * dt;
  e.yaw = wrap_angle(e.yaw + ds * std::tan(delta) / e.wheelbase);
  e.position += heading_vec(e.yaw) * ds;
  e.speed = v;
  e.velocity = heading_vec(e.yaw) * v;
}

struct LoopResult {
  double min_gap = 1e9;  // smallest distance ego box <-> watched box (0 = overlap)
  bool overlap = false;
  double min_speed_near = 1e9;
  EgoState ego;
};

}  // namespace

// ------------------------------------------------------------------------------------------

TEST(ExpertRegistry, IsRegisteredAndPrivileged) {
  auto a = make_agent("expert");
  ASSERT_TRUE(a.is_ok()) << a.message();
  EXPECT_EQ((*a)->name(), "expert");
  EXPECT_TRUE((*a)->wants_privileged());
  bool listed = false;
  for (const auto& n : agent_names()) listed |= n == "expert";
  EXPECT_TRUE(listed);
}

TEST(ExpertSettings, UnknownOrBadSettingFailsSetup) {
  Road r = straight_road();
  ExpertAgent a;
  AgentContext ctx;
  ctx.route = &r.route;
  ctx.settings = {{"offset", "1"}};
  Status st = a.setup(ctx);
  EXPECT_FALSE(st.is_ok());
  EXPECT_NE(st.message().find("agent.offset"), std::string::npos);
  ctx.settings = {{"speed", "fast"}};
  EXPECT_FALSE(a.setup(ctx).is_ok());
  ctx.settings = {{"lane_shift", "maybe"}};
  EXPECT_FALSE(a.setup(ctx).is_ok());
  ctx.settings = {{"target_ratio", "3"}};
  EXPECT_FALSE(a.setup(ctx).is_ok());
  ctx.settings = {{"speed", "6"}, {"lane_shift", "off"}, {"forecast", "on"}, {"junction_check", "off"}};
  EXPECT_TRUE(a.setup(ctx).is_ok());
  EXPECT_DOUBLE_EQ(a.settings().speed_cap, 6.0);
  EXPECT_FALSE(a.settings().lane_shift);
  EXPECT_FALSE(a.settings().junction_check);
  AgentContext none;
  EXPECT_FALSE(a.setup(none).is_ok());
  // Without the snapshot it cannot drive.
  ctx.settings.clear();
  ASSERT_TRUE(a.setup(ctx).is_ok());
  EXPECT_FALSE(a.step(SensorFrame{}, nullptr).is_ok());
}

TEST(ExpertPlan, TwentyRoutePointsOneMetreApartAndSpeedPointsMatchTheSpeed) {
  Road r = straight_road();
  auto a = make_expert(r);
  // Cruising at the target (0.72 x limit) on a free road.
  const double target = expert::kTargetSpeedRatio * kLimit;
  AgentOutput out = step(*a, snap(r, ego_at(30, target, 0.0)));
  const Plan& p = *out.plan;
  EXPECT_NEAR(p.route[0].norm(), 1.0, 1e-6);
  for (int i = 1; i < kRoutePoints; ++i) {
    EXPECT_NEAR((p.route[i] - p.route[i - 1]).norm(), 1.0, 1e-6);
    EXPECT_NEAR(p.route[i].y(), 0.0, 1e-6);
  }
  for (double v : plan_speeds(p)) EXPECT_NEAR(v, target, 0.3);
  EXPECT_NEAR(a->debug().target_speed, target, 1e-9);
  // From standstill the speed points accelerate; the first one is near the origin.
  auto b = make_expert(r);
  AgentOutput o2 = step(*b, snap(r, ego_at(30, 0.0)));
  auto vs = plan_speeds(*o2.plan);
  EXPECT_LT(vs.front(), 1.0);
  EXPECT_GT(vs.back(), vs.front() + 3.0);
  for (int i = 1; i < kSpeedPoints; ++i) EXPECT_GE(vs[i] + 1e-6, vs[i - 1]);
  EXPECT_GT(o2.control.throttle, 0.3);
  // Laterally off the route: the route points lie on the route, the speed points converge to it.
  auto c = make_expert(r);
  AgentOutput o3 = step(*c, snap(r, ego_at(30, 5.0, 0.8)));
  EXPECT_NEAR(o3.plan->route[5].y(), -0.8, 1e-6);
  EXPECT_LT(o3.plan->speed[9].y(), -0.3);
  EXPECT_LT(o3.control.steer, 0.0);
}

TEST(ExpertPlan, SpeedSettingCapsTheTarget) {
  Road r = straight_road();
  auto a = make_expert(r, {{"speed", "5"}});
  AgentOutput out = step(*a, snap(r, ego_at(30, 5.0)));
  for (double v : plan_speeds(*out.plan)) EXPECT_NEAR(v, 5.0, 0.2);
}

TEST(ExpertIdm, RolloutSettlesAtTheMinimumGap) {
  using namespace expert;
  // The IDM in equilibrium: standing at s0 behind a standing obstacle.
  EXPECT_NEAR(idm_accel(0.0, 10.0, kLeaderS0, 0.0, {kLeaderS0, kLeaderT}), 0.0, 1e-9);
  EXPECT_LT(idm_accel(5.0, 10.0, 5.0, 0.0, {kLeaderS0, kLeaderT}), 0.0);
  EXPECT_GT(idm_accel(5.0, 10.0, 200.0, 5.0, {kLeaderS0, kLeaderT}), 0.0);
  EXPECT_DOUBLE_EQ(idm_comfortable_decel(3.0), kIdmDecelLowSpeed);
  EXPECT_DOUBLE_EQ(idm_comfortable_decel(10.0), kIdmDecelHighSpeed);
  Road r = straight_road();
  LocalPath path;
  path.build(r.route, 0, r.route.size() - 1, {}, 10.0);
  SpeedCap cap;
  std::vector<double> cruise(path.size(), 10.0);
  cap.build(path, cruise, 3.0, 2.0);
  SpeedPlanInput in;
  in.s0 = 0.0;
  in.v0 = 10.0;
  in.cap = &cap;
  in.horizon = 30.0;
  SpeedConstraint c;
  c.s = 60.0;  // a standing car's rear
  c.idm = {kLeaderS0, kLeaderT};
  SpeedProfile p = plan_speed(in, {c});
  const double gap = c.s - (p.s.back() + in.half_length);
  EXPECT_NEAR(p.v.back(), 0.0, 0.05);
  EXPECT_NEAR(gap, kLeaderS0, 0.5);
  for (size_t i = 1; i < p.s.size(); ++i) EXPECT_GE(p.s[i] + 1e-9, p.s[i - 1]);
}

TEST(ExpertIdm, StopsBehindAStoppedCarAtTheMinimumGap) {
  Road r = straight_road();
  auto a = make_expert(r);
  EgoState e = ego_at(0, 8.0);
  ActorState car = actor("car", ActorKind::Vehicle, {80, 0}, 0.0, 0.0, 2.3, 0.93);
  for (int k = 0; k < 600; ++k) {
    PrivilegedSnapshot s = snap(r, e, k * 0.05);
    s.actors = {car};
    AgentOutput o = step(*a, s);
    advance(e, o.control, 0.05);
  }
  const double gap = (80 - 2.3) - (e.position.x() + e.half_length);
  EXPECT_LT(e.speed, 0.05);
  EXPECT_GT(gap, expert::kLeaderS0 - 1.5);
  EXPECT_LT(gap, expert::kLeaderS0 + 1.0);
  EXPECT_EQ(a->debug().limiting.rfind("leader:car", 0), 0u) << a->debug().limiting;
}

TEST(ExpertIdm, FollowsAMovingLeaderWithoutClosingIn) {
  Road r = straight_road("none", 400);
  auto a = make_expert(r);
  EgoState e = ego_at(0, 8.0);
  double lead_x = 40;
  double min_gap = 1e9;
  for (int k = 0; k < 600; ++k) {
    ActorState car = actor("lead", ActorKind::Vehicle, {lead_x, 0}, 0.0, 5.0, 2.3, 0.93);
    PrivilegedSnapshot s = snap(r, e, k * 0.05);
    s.actors = {car};
    AgentOutput o = step(*a, s);
    advance(e, o.control, 0.05);
    lead_x += 5.0 * 0.05;
    min_gap = std::min(min_gap, (lead_x - 2.3) - (e.position.x() + e.half_length));
  }
  EXPECT_GT(min_gap, expert::kLeaderS0 * 0.8);
  EXPECT_NEAR(e.speed, 5.0, 0.6);
}

namespace {
TrafficLightState light_at(double line_x, SignalColor c) {
  TrafficLightState l;
  l.id = "tl";
  l.color = c;
  l.location = Vec2(line_x + 1, -3);
  StopLine sl;
  sl.lane_id = "fwd_0";
  sl.point = Vec2(line_x, 0);
  sl.forward = Vec2(1, 0);
  sl.lane_width = kLaneWidth;
  l.stop_lines = {sl};
  return l;
}
}  // namespace

TEST(ExpertSignals, RedLightStopsBeforeTheLine) {
  Road r = straight_road();
  auto a = make_expert(r);
  EgoState e = ego_at(10, 10.0);
  const double line = 60.0;
  // One step: the speed plan decelerates toward the line.
  {
    PrivilegedSnapshot s = snap(r, e);
    s.lights = {light_at(line, SignalColor::Red)};
    AgentOutput o = step(*a, s);
    auto v = plan_speeds(*o.plan);
    EXPECT_LT(v.back(), v.front());
    EXPECT_EQ(a->debug().limiting, "red_light:tl");
  }
  // Closed loop: the speed plan goes to 0 and the car stands with its front before the line.
  for (int k = 0; k < 400; ++k) {
    PrivilegedSnapshot s = snap(r, e, k * 0.05);
    s.lights = {light_at(line, SignalColor::Red)};
    AgentOutput o = step(*a, s);
    for (const Vec2& w : o.plan->speed) EXPECT_LT(e.pose().to_world(w).x() + e.half_length, line);
    advance(e, o.control, 0.05);
    ASSERT_LT(e.position.x() + e.half_length, line);
  }
  EXPECT_LT(e.speed, 0.01);
  PrivilegedSnapshot s = snap(r, e, 20.0);
  s.lights = {light_at(line, SignalColor::Red)};
  AgentOutput o = step(*a, s);
  for (double v : plan_speeds(*o.plan)) EXPECT_LT(v, 0.05);
  EXPECT_EQ(o.control.brake, 1.0);
  // Green: it goes.
  s.lights = {light_at(line, SignalColor::Green)};
  o = step(*a, s);
  EXPECT_GT(plan_speeds(*o.plan).back(), 2.0);
  EXPECT_GT(o.control.throttle, 0.0);
}

TEST(ExpertSignals, GreenLightKeepsSpeed) {
  Road r = straight_road();
  auto a = make_expert(r);
  const double target = expert::kTargetSpeedRatio * kLimit;
  PrivilegedSnapshot s = snap(r, ego_at(40, target));
  s.lights = {light_at(60, SignalColor::Green)};
  AgentOutput o = step(*a, s);
  for (double v : plan_speeds(*o.plan)) EXPECT_NEAR(v, target, 0.3);
  EXPECT_EQ(o.control.brake, 0.0);
  EXPECT_EQ(a->debug().limiting, "");
}

TEST(ExpertSignals, YellowStopsOnlyWhenItCan) {
  Road r = straight_road();
  {
    auto a = make_expert(r);  // far away: it can stop
    PrivilegedSnapshot s = snap(r, ego_at(10, 10.0));
    s.lights = {light_at(60, SignalColor::Yellow)};
    step(*a, s);
    EXPECT_EQ(a->debug().limiting, "red_light:tl");
  }
  {
    auto a = make_expert(r);  // 5 m before the line at 10 m/s: go on
    PrivilegedSnapshot s = snap(r, ego_at(60 - 2.45 - 5, 10.0));
    s.lights = {light_at(60, SignalColor::Yellow)};
    AgentOutput o = step(*a, s);
    EXPECT_EQ(a->debug().limiting, "");
    EXPECT_GT(plan_speeds(*o.plan).back(), 8.0);
  }
}

TEST(ExpertSignals, StopSignStopsThenContinuesAndNeverStopsTwice) {
  Road r = straight_road();
  auto a = make_expert(r);
  StopSign sg;
  sg.id = "stop@fwd_0";
  sg.lane_id = "fwd_0";
  sg.trigger_center = Vec2(57.5, 0);
  sg.location = Vec2(60, -3);
  EgoState e = ego_at(10, 8.0);
  double stood_near = 0.0, stood_after = 0.0;
  bool passed = false;
  for (int k = 0; k < 600; ++k) {
    PrivilegedSnapshot s = snap(r, e, k * 0.05);
    s.stop_signs = {sg};
    AgentOutput o = step(*a, s);
    advance(e, o.control, 0.05);
    const double d = std::abs(sg.trigger_center.x() - e.position.x());
    if (e.speed < 0.1 && d < 4.0) stood_near += 0.05;
    if (passed && e.speed < 0.1) stood_after += 0.05;
    if (e.position.x() > sg.trigger_center.x() + 6.0) passed = true;
  }
  EXPECT_GE(stood_near, expert::kStopSignHold - 0.06);  // the Bench2Drive test: < 0.1 m/s within 4 m
  EXPECT_TRUE(passed);
  EXPECT_EQ(stood_after, 0.0);
  EXPECT_GT(e.position.x(), 90.0);
}

TEST(ExpertVru, PedestrianCrossingAheadBrakes) {
  Road r = straight_road();
  auto a = make_expert(r);
  EgoState e = ego_at(20, 8.0);
  // Walking from the right kerb across the lane at 1.5 m/s, 25 m ahead.
  ActorState ped = actor("ped", ActorKind::Pedestrian, {45, -4.0}, kPi / 2, 1.5, 0.25, 0.3);
  PrivilegedSnapshot s = snap(r, e);
  s.actors = {ped};
  AgentOutput o = step(*a, s);
  EXPECT_LT(plan_speeds(*o.plan).back(), 6.0);
  EXPECT_EQ(a->debug().limiting.rfind("pedestrian:ped", 0), 0u) << a->debug().limiting;
  // Closed loop: it never touches the pedestrian, waits for it, then drives on.
  Vec2 pp(45, -4.0);
  bool overlap = false;
  for (int k = 0; k < 500; ++k) {
    double y = std::min(pp.y() + 1.5 * 0.05 * k, 5.0);
    bool walking = y < 5.0;
    ActorState p = actor("ped", ActorKind::Pedestrian, {45, y}, kPi / 2, walking ? 1.5 : 0.0, 0.25, 0.3);
    for (auto& f : p.future) f.center.y() = std::min(f.center.y(), 5.0);
    s = snap(r, e, k * 0.05);
    s.actors = {p};
    o = step(*a, s);
    advance(e, o.control, 0.05);
    overlap |= boxes_overlap(e.box(), p.box);
  }
  EXPECT_FALSE(overlap);
  EXPECT_GT(e.position.x(), 60.0);
}

TEST(ExpertForecast, CrossingCarAheadMakesItYield) {
  Road r = straight_road();
  auto a = make_expert(r);
  EgoState e = ego_at(20, 8.0);
  // A car crossing from the right at 8 m/s, on a collision course in 1.5 s.
  ActorState car = actor("x", ActorKind::Vehicle, {35.5, -12}, kPi / 2, 8.0, 2.3, 0.93);
  PrivilegedSnapshot s = snap(r, e);
  s.actors = {car};
  AgentOutput o = step(*a, s);
  EXPECT_EQ(a->debug().forecast_hit, "x");
  EXPECT_EQ(o.control.brake, 1.0);
  // The forecast itself: the unmodified plan collides, the chosen plan does not.
  expert::LocalPath path;
  path.build(r.route, 0, r.route.size() - 1, {}, 10.0);
  auto samples_plan = [&](const Plan& p) {
    // Rebuild the ego positions from the plan's speed points.
    std::vector<expert::EgoSample> v;
    v.push_back({0.0, e.pose(), e.speed, 0.0});
    for (int k = 0; k < kSpeedPoints; ++k) v.push_back({(k + 1) * kFutureDt, {e.pose().to_world(p.speed[k]), 0.0}, 0, 0});
    return v;
  };
  auto hit = expert::first_collision(samples_plan(*o.plan), e, s.actors, 0.0, 0.0, [](size_t) { return true; });
  EXPECT_FALSE(hit.has_value());
}

TEST(ExpertForecast, CarFromBehindDoesNotMakeItBrake) {
  Road r = straight_road();
  auto a = make_expert(r);
  const double target = expert::kTargetSpeedRatio * kLimit;
  EgoState e = ego_at(40, target);
  ActorState car = actor("rear", ActorKind::Vehicle, {31, 0}, 0.0, target + 6.0, 2.3, 0.93);
  PrivilegedSnapshot s = snap(r, e);
  s.actors = {car};
  AgentOutput o = step(*a, s);
  EXPECT_EQ(o.control.brake, 0.0);
  EXPECT_EQ(a->debug().forecast_hit, "");
}

TEST(ExpertLaneShift, ObstacleWithFreeAdjacentLaneShiftsTheRoute) {
  Road r = straight_road("same");
  auto a = make_expert(r);
  ActorState cone = actor("cone", ActorKind::Static, {45, 0}, 0.0, 0.0, 0.3, 0.3, ActorRole::Prop);
  cone.future.clear();
  EgoState e = ego_at(25, 6.0);
  PrivilegedSnapshot s = snap(r, e);
  s.actors = {cone};
  AgentOutput o = step(*a, s);
  EXPECT_EQ(a->debug().shift_state, "shift_same");
  // The route points move into the left lane before the cone.
  EXPECT_NEAR(o.plan->route[19].y(), kLaneWidth, 0.05);
  EXPECT_GT(o.plan->route[15].y(), 2.5);
  EXPECT_NEAR(o.plan->route[0].y(), 0.0, 0.3);
  // Closed loop: it passes the cone without touching it and comes back to its lane.
  bool overlap = false;
  double max_y = 0;
  for (int k = 0; k < 400; ++k) {
    s = snap(r, e, k * 0.05);
    s.actors = {cone};
    o = step(*a, s);
    advance(e, o.control, 0.05);
    overlap |= boxes_overlap(e.box(), cone.box);
    max_y = std::max(max_y, e.position.y());
  }
  EXPECT_FALSE(overlap);
  EXPECT_GT(max_y, 2.5);
  EXPECT_GT(e.position.x(), 90.0);
  EXPECT_NEAR(e.position.y(), 0.0, 0.3);
}

TEST(ExpertLaneShift, OncomingLaneOnlyWhenTheOvertakeSpanIsClear) {
  Road r = straight_road("oncoming");
  ActorState car = actor("parked", ActorKind::Vehicle, {45, 0}, 0.0, 0.0, 2.3, 0.93, ActorRole::Scenario);
  car.future.clear();
  // Clear: it swings into the oncoming lane (standing at the waiting point).
  {
    auto a = make_expert(r);
    PrivilegedSnapshot s = snap(r, ego_at(28, 0.0));
    s.actors = {car};
    AgentOutput o = step(*a, s);
    EXPECT_EQ(a->debug().shift_state, "shift_oncoming");
    EXPECT_GT(o.plan->route[15].y(), 2.5);
  }
  // An oncoming car in the span: it stays in its lane and waits well behind the obstacle.
  {
    auto a = make_expert(r);
    EgoState e = ego_at(25, 0.0);
    ActorState onc = actor("onc", ActorKind::Vehicle, {110, kLaneWidth}, kPi, 10.0, 2.3, 0.93);
    PrivilegedSnapshot s = snap(r, e);
    s.actors = {car, onc};
    AgentOutput o = step(*a, s);
    EXPECT_EQ(a->debug().shift_state, "blocked");
    for (const Vec2& p : o.plan->route) EXPECT_NEAR(p.y(), 0.0, 1e-6);
    // Closed loop while the oncoming car comes: no shift until it has passed, then the overtake.
    bool shifted_early = false, shifted = false, overlap = false;
    for (int k = 0; k < 600; ++k) {
      double ox = 110 - 10.0 * 0.05 * k;
      ActorState oc = actor("onc", ActorKind::Vehicle, {ox, kLaneWidth}, kPi, 10.0, 2.3, 0.93);
      s = snap(r, e, k * 0.05);
      s.actors = {car, oc};
      o = step(*a, s);
      advance(e, o.control, 0.05);
      bool in_oncoming = e.position.y() > 1.0;
      if (in_oncoming && ox > e.position.x() - 5.0) shifted_early = true;
      shifted |= in_oncoming;
      overlap |= boxes_overlap(e.box(), car.box) || boxes_overlap(e.box(), oc.box);
    }
    EXPECT_FALSE(shifted_early);
    EXPECT_TRUE(shifted);
    EXPECT_FALSE(overlap);
    EXPECT_GT(e.position.x(), 60.0);
  }
}

// Out in the oncoming lane beside a parked car, an oncoming car appears and stops for us (as the
// B-oncoming streams do: it brakes hard once we are in its lane within 10 m + 1.6 s x speed). The
// expert heads back as soon as it is past the parked car, on a short ramp, instead of meeting it
// nose to nose in its lane with no room left to turn in; nobody touches.
TEST(ExpertLaneShift, HeadsBackEarlyWhenAnOncomingCarStopsForIt) {
  Road r = straight_road("oncoming");
  ActorState car = actor("parked", ActorKind::Vehicle, {45, 0}, 0.0, 0.0, 2.3, 0.93, ActorRole::Scenario);
  car.future.clear();
  auto a = make_expert(r);
  EgoState e = ego_at(25, 0.0);
  bool appeared = false, hurried = false, overlap = false;
  double ox = 0.0, ov = 12.0, min_gap_in_lane = 1e9;
  for (int k = 0; k < 600; ++k) {
    const double t = k * 0.05;
    PrivilegedSnapshot s = snap(r, e, t);
    s.actors = {car};
    if (!appeared && e.position.y() > 3.0) appeared = true, ox = e.position.x() + 45.0;
    if (appeared) {
      // It brakes for an ego in its lane ahead within its detection range, else drives on.
      const double gap = (ox - 2.3) - (e.position.x() + e.half_length);
      const bool ego_in_lane = e.position.y() + e.half_width > kLaneWidth - 0.93;
      ov = (ego_in_lane && gap < 10.0 + 1.6 * ov) ? std::max(0.0, ov - 8.0 * 0.05) : std::min(12.0, ov + 2.6 * 0.05);
      ox -= ov * 0.05;
      ActorState oc = actor("onc", ActorKind::Vehicle, {ox, kLaneWidth}, kPi, ov, 2.3, 0.93);
      s.actors.push_back(oc);
      overlap |= boxes_overlap(e.box(), oc.box);
      if (ego_in_lane && gap > -5.0) min_gap_in_lane = std::min(min_gap_in_lane, gap);
    }
    AgentOutput o = step(*a, s);
    hurried |= a->debug().shift_reason.find("hurry_back") != std::string::npos;
    advance(e, o.control, 0.05);
    overlap |= boxes_overlap(e.box(), car.box);
    if (e.position.x() > 120.0) break;
  }
  EXPECT_TRUE(appeared);
  EXPECT_TRUE(hurried);
  EXPECT_FALSE(overlap);
  EXPECT_GT(min_gap_in_lane, 2.0);
  EXPECT_LT(std::abs(e.position.y()), 0.3) << "back in its lane";
  EXPECT_GT(e.position.x(), ox + 5.0) << "past the oncoming car";
}

// An open car door sticks half a metre into our lane; passing it leans a few centimetres over the
// centre line. A stream of oncoming cars (one every 40 m) keeps to its lane: the expert nudges
// past the door between them instead of waiting for the oncoming lane to clear (it never does).
TEST(ExpertLaneShift, NudgesPastADoorWhileOncomingCarsKeepToTheirLane) {
  Road r = straight_road("oncoming");
  ActorState door = actor("door", ActorKind::Static, {60, -1.1}, 0.0, 0.0, 0.6, 0.6, ActorRole::Scenario);
  door.future.clear();
  auto a = make_expert(r);
  EgoState e = ego_at(20, 6.0);
  bool overlap = false, nudged = false;
  double min_side_gap = 1e9;  // m between the ego's left side and an oncoming car's right side
  for (int k = 0; k < 400; ++k) {
    const double t = k * 0.05;
    PrivilegedSnapshot s = snap(r, e, t);
    s.actors = {door};
    for (int j = 0; j < 8; ++j) {
      const double x = 90.0 + 40.0 * j - 12.0 * t;
      if (x < -20.0 || x > 190.0) continue;
      ActorState oc = actor(fmt::format("onc_{}", j), ActorKind::Vehicle, {x, kLaneWidth}, kPi, 12.0, 2.3, 0.93);
      s.actors.push_back(oc);
      overlap |= boxes_overlap(e.box(), oc.box);
      if (std::abs(x - e.position.x()) < 5.0)
        min_side_gap = std::min(min_side_gap, (kLaneWidth - 0.93) - (e.position.y() + e.half_width));
    }
    AgentOutput o = step(*a, s);
    nudged |= a->debug().shift_state == "nudge";
    advance(e, o.control, 0.05);
    overlap |= boxes_overlap(e.box(), door.box);
    if (e.position.x() > 90.0) break;
  }
  EXPECT_TRUE(nudged);
  EXPECT_FALSE(overlap);
  EXPECT_GT(e.position.x(), 90.0) << "past the door";
  EXPECT_GT(min_side_gap, 0.5);
}

// Coming up to a parked car on a two-way road with the oncoming lane free, the expert starts the
// pass only from the waiting point close behind it (PDM-Lite starts within 8 m), not on its way
// there (a scenario lifts its wrong-lane check a few seconds after we arrive).
TEST(ExpertLaneShift, OncomingOvertakeStartsFromTheWaitingPoint) {
  Road r = straight_road("oncoming");
  ActorState car = actor("parked", ActorKind::Vehicle, {80, 0}, 0.0, 0.0, 2.3, 0.93, ActorRole::Scenario);
  car.future.clear();
  auto a = make_expert(r);
  EgoState e = ego_at(0, 9.0);
  double gap_at_start = -1.0;
  bool overlap = false;
  for (int k = 0; k < 600 && e.position.x() < 120.0; ++k) {
    PrivilegedSnapshot s = snap(r, e, k * 0.05);
    s.actors = {car};
    AgentOutput o = step(*a, s);
    if (gap_at_start < 0 && a->debug().shift_state == "shift_oncoming")
      gap_at_start = (80 - 2.3) - (e.position.x() + e.half_length);
    advance(e, o.control, 0.05);
    overlap |= boxes_overlap(e.box(), car.box);
  }
  ASSERT_GT(gap_at_start, 0.0) << "it overtakes";
  EXPECT_LE(gap_at_start, expert::kOncomingCommitDistance + 0.01);
  EXPECT_FALSE(overlap);
  EXPECT_GT(e.position.x(), 110.0);
}

TEST(ExpertLaneShift, NoLaneToShiftIntoWaitsBehindWithoutTouching) {
  Road r = straight_road("none");
  auto a = make_expert(r);
  ActorState cone = actor("cone", ActorKind::Static, {60, 0}, 0.0, 0.0, 0.3, 0.3, ActorRole::Prop);
  cone.future.clear();
  EgoState e = ego_at(0, 8.0);
  for (int k = 0; k < 500; ++k) {
    PrivilegedSnapshot s = snap(r, e, k * 0.05);
    s.actors = {cone};
    AgentOutput o = step(*a, s);
    advance(e, o.control, 0.05);
    ASSERT_FALSE(boxes_overlap(e.box(), cone.box));
  }
  EXPECT_LT(e.speed, 0.05);
  EXPECT_EQ(a->debug().shift_state, "blocked");
  EXPECT_GT((60 - 0.3) - (e.position.x() + e.half_length), expert::kObstacleS0);
}

TEST(ExpertLaneShift, LateralShiftProfileIsSmooth) {
  expert::LateralShift sh;
  sh.offset = 3.5;
  sh.start = 10;
  sh.ramp_in = 10;
  sh.hold_end = 40;
  sh.ramp_out = 20;
  EXPECT_DOUBLE_EQ(sh.at(5), 0.0);
  EXPECT_NEAR(sh.at(15), 1.75, 1e-9);
  EXPECT_DOUBLE_EQ(sh.at(25), 3.5);
  EXPECT_NEAR(sh.at(50), 1.75, 1e-9);
  EXPECT_DOUBLE_EQ(sh.at(61), 0.0);
}

TEST(ExpertForecast, ActorBoxFollowsFuturesThenExtrapolates) {
  ActorState a = actor("a", ActorKind::Vehicle, {0, 0}, 0.0, 4.0, 2.3, 0.93);
  EXPECT_NEAR(expert::actor_box_at(a, 0.1).center.x(), 0.4, 1e-9);
  EXPECT_NEAR(expert::actor_box_at(a, 2.5).center.x(), 10.0, 1e-9);
  EXPECT_NEAR(expert::actor_box_at(a, 3.0).center.x(), 12.0, 1e-9);
  a.future.clear();
  EXPECT_NEAR(expert::actor_box_at(a, 1.0).center.x(), 4.0, 1e-9);
}

TEST(ExpertSpeedCap, SlowsForBends) {
  // A quarter circle of radius 10 m after 40 m straight.
  std::vector<DensePoint> pts;
  for (int i = 0; i <= 40; ++i) pts.push_back({Vec2(i, 0), Vec2(1, 0), false, kLimit, "a"});
  for (int i = 1; i <= 16; ++i) {
    double th = i / 10.0;
    pts.push_back({Vec2(40 + 10 * std::sin(th), 10 - 10 * std::cos(th)), heading_vec(th), true, kLimit, "j"});
  }
  DenseRoute route(pts);
  expert::LocalPath path;
  path.build(route, 0, route.size() - 1, {}, 10.0);
  std::vector<double> cruise(path.size(), 10.0);
  expert::SpeedCap cap;
  cap.build(path, cruise, 3.0, 2.0);
  EXPECT_NEAR(cap.at(48), std::sqrt(3.0 * 10.0), 0.6);
  EXPECT_NEAR(cap.at(5), 10.0, 1e-9);
  EXPECT_LT(cap.at(35), 10.0);
}

TEST(ExpertLaneShift, KeepsRightForAnOncomingCarCuttingIntoTheLane) {
  Road r = straight_road("oncoming");
  auto a = make_expert(r);
  // An oncoming car whose right side reaches 0.9 m into our lane (InvadingTurn).
  ActorState inv = actor("inv", ActorKind::Vehicle, {70, kLaneWidth / 2 - 0.9 + 0.93}, kPi, 10.0, 2.3, 0.93,
                         ActorRole::Scenario);
  PrivilegedSnapshot s = snap(r, ego_at(30, 8.0));
  s.actors = {inv};
  AgentOutput o = step(*a, s);
  EXPECT_EQ(a->debug().shift_state, "keep_right");
  EXPECT_LT(o.plan->route[19].y(), -0.3);
  EXPECT_GT(o.plan->route[19].y(), -(kLaneWidth / 2 - expert::kNudgeCentreMargin) - 1e-6);  // still in our lane
}

TEST(ExpertLaneShift, MakesWayForAnEmergencyVehicleFromBehind) {
  Road r = straight_road("same");
  auto a = make_expert(r);
  ActorState ev = actor("ev", ActorKind::Vehicle, {20, 0}, 0.0, 16.0, 2.8, 1.05, ActorRole::Emergency);
  PrivilegedSnapshot s = snap(r, ego_at(45, 8.0));
  s.actors = {ev};
  AgentOutput o = step(*a, s);
  EXPECT_EQ(a->debug().shift_state, "ev_yield");
  EXPECT_NEAR(o.plan->route[19].y(), kLaneWidth, 0.3);
}

namespace {
// A straight route through a junction area at x in [60, 72] (its points marked in_junction).
Road junction_road() {
  Road r = straight_road("none", 200);
  std::vector<DensePoint> pts = r.route.points();
  for (auto& p : pts)
    if (p.p.x() >= 60 && p.p.x() <= 72) p.in_junction = true;
  r.route = DenseRoute(pts);
  return r;
}
}  // namespace

TEST(ExpertJunction, HoldsBeforeTheJunctionWhileCrossingTrafficComes) {
  Road r = junction_road();
  // A car from the right that reaches the crossing (x = 66) when we would.
  auto a = make_expert(r);
  EgoState e = ego_at(40, 6.0);
  ActorState car = actor("cross", ActorKind::Vehicle, {66, -40}, kPi / 2, 10.0, 2.3, 0.93);
  PrivilegedSnapshot s = snap(r, e);
  s.actors = {car};
  AgentOutput o = step(*a, s);
  EXPECT_EQ(a->debug().junction_conflict, "cross");
  EXPECT_EQ(a->debug().limiting, "junction:cross");
  // It may pull into the junction, up to just short of the car's course (x = 66 - 0.93).
  for (const Vec2& w : o.plan->speed) EXPECT_LT(e.pose().to_world(w).x() + e.half_length, 66.0 - 0.93 - 0.5);
  // Closed loop: it waits, lets the car through, then crosses without touching it.
  bool overlap = false;
  double car_y = -40;
  for (int k = 0; k < 400; ++k) {
    ActorState c = actor("cross", ActorKind::Vehicle, {66, car_y}, kPi / 2, 10.0, 2.3, 0.93);
    s = snap(r, e, k * 0.05);
    s.actors = {c};
    o = step(*a, s);
    advance(e, o.control, 0.05);
    car_y += 10.0 * 0.05;
    overlap |= boxes_overlap(e.box(), c.box);
  }
  EXPECT_FALSE(overlap);
  EXPECT_GT(e.position.x(), 80.0);
  // Without crossing traffic it drives straight in.
  auto b = make_expert(r);
  step(*b, snap(r, ego_at(40, 6.0)));
  EXPECT_EQ(b->debug().junction_conflict, "");
}

namespace {
// A stream crossing the junction road from the right at x = 68 (8 m past the entry), northbound
// at `v`: car k starts at y = -20 - gaps[0..k-1] summed.
struct CrossStream {
  std::vector<double> y;
  double v;
  std::vector<ActorState> at(double hl = 2.3) const {
    std::vector<ActorState> out;
    for (size_t k = 0; k < y.size(); ++k)
      if (y[k] > -85 && y[k] < 30)
        out.push_back(actor("s" + std::to_string(k), ActorKind::Vehicle, {68, y[k]}, kPi / 2, v, hl, 0.93,
                            ActorRole::Scenario));
    return out;
  }
  void advance(double dt) {
    for (double& c : y) c += v * dt;
  }
};
}  // namespace

TEST(ExpertJunction, CreepsToTheFirstConflictZoneThenTakesAGap) {
  // Dense at first (gaps of 16 m at 10 m/s: too short to cross from the entry), then one gap of
  // 45 m. The expert pulls past the entry up to the stream's course, waits there, and crosses in
  // the gap without touching anyone.
  Road r = junction_road();
  auto a = make_expert(r);
  CrossStream st{{}, 10.0};
  double y = -20;
  for (int k = 0; k < 12; ++k) st.y.push_back(y), y -= 16.0;
  y -= 29.0;
  for (int k = 0; k < 8; ++k) st.y.push_back(y), y -= 16.0;
  EgoState e = ego_at(40, 6.0);
  bool overlap = false, waited_in = false;
  double max_front_waiting = 0.0;
  for (int k = 0; k < 800; ++k) {
    PrivilegedSnapshot s = snap(r, e, k * 0.05);
    s.actors = st.at();
    AgentOutput o = step(*a, s);
    const double front = e.position.x() + e.half_length;
    if (!a->debug().junction_conflict.empty() && e.speed < 0.1) {
      max_front_waiting = std::max(max_front_waiting, front);
      waited_in |= front > 61.0;
    }
    advance(e, o.control, 0.05);
    st.advance(0.05);
    for (const ActorState& c : st.at()) overlap |= boxes_overlap(e.box(), c.box);
  }
  EXPECT_TRUE(waited_in) << "waited at " << max_front_waiting;
  EXPECT_LT(max_front_waiting, 68.0 - 0.93 - 0.3);  // short of the stream's course
  EXPECT_FALSE(overlap);
  EXPECT_GT(e.position.x(), 90.0);
}

TEST(ExpertJunction, DoesNotCreepIntoAZoneACarIsCrossing) {
  // A long, slow vehicle is crossing the zone now: the expert may pull up to the zone but keeps
  // its front clear of it while the vehicle is there, and goes once it has left.
  Road r = junction_road();
  auto a = make_expert(r);
  CrossStream st{{-12.0}, 1.5};
  EgoState e = ego_at(50, 0.0);
  double min_gap = 1e9;
  bool overlap = false;
  for (int k = 0; k < 700; ++k) {
    PrivilegedSnapshot s = snap(r, e, k * 0.05);
    s.actors = st.at(6.0);
    AgentOutput o = step(*a, s);
    advance(e, o.control, 0.05);
    st.advance(0.05);
    for (const ActorState& c : st.at(6.0)) {
      overlap |= boxes_overlap(e.box(), c.box);
      if (std::abs(c.box.center.y()) < c.box.half_length + e.half_width)  // it is in our way
        min_gap = std::min(min_gap, (68.0 - 0.93) - (e.position.x() + e.half_length));
    }
  }
  EXPECT_FALSE(overlap);
  EXPECT_GT(min_gap, 0.3);
  EXPECT_GT(e.position.x(), 90.0);
}

TEST(ExpertForecast, StandingActorStaysWhereItIsWhateverItsFutures) {
  // The simulator forecasts SUMO cars along their lane centre: a car parked off-centre would
  // otherwise jump onto the centreline.
  ActorState a = actor("p", ActorKind::Vehicle, {10, -1.3}, 0.0, 0.0, 2.3, 0.93);
  for (auto& f : a.future) f.center.y() = 0.0;
  EXPECT_NEAR(expert::actor_box_at(a, 1.0).center.y(), -1.3, 1e-9);
  // A moving car whose futures are offset from its box is re-anchored on the box.
  ActorState m = actor("m", ActorKind::Vehicle, {10, -1.3}, 0.0, 5.0, 2.3, 0.93);
  for (auto& f : m.future) f.center.y() = 0.0;
  EXPECT_NEAR(expert::actor_box_at(m, 1.0).center.y(), -1.3, 1e-9);
  EXPECT_NEAR(expert::actor_box_at(m, 1.0).center.x(), 15.0, 1e-9);
}

TEST(ExpertForecast, LaneChangingCarIsAlsoPredictedAlongItsHeading) {
  // Futures along its lane, but it is heading into ours.
  ActorState a = actor("c", ActorKind::Vehicle, {10, 3.5}, -0.2, 10.0, 2.3, 0.93);
  for (size_t k = 0; k < a.future.size(); ++k) a.future[k].center = Vec2(10 + 10.0 * 0.25 * (k + 1), 3.5);
  EXPECT_TRUE(expert::leaves_its_lane(a));
  EXPECT_LT(expert::actor_box_cv(a, 1.0).center.y(), 2.0);
  ActorState b = actor("d", ActorKind::Vehicle, {10, 3.5}, 0.0, 10.0, 2.3, 0.93);
  EXPECT_FALSE(expert::leaves_its_lane(b));
}
