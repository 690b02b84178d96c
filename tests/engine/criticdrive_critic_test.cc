// The critic reasoning creator: every rule on both sides of its threshold, the suggestions, the
// canonical critique text byte for byte, Q(A), and the snapshot conversion.
#include <gtest/gtest.h>

#include "core/lane_map.h"
#include "engine/criticdrive/critic.h"
#include "tests/engine/criticdrive_test_util.h"

using namespace cvla;
using namespace cvla::criticdrive;
using namespace cvla::criticdrive::testing;

namespace {

Critique run(const CriticInput& in) { return annotate(in); }

// A route straight for 18 points that bends by `deg` over its last two segments.
std::array<Vec2, kRoutePoints> late_bend(double deg) {
  auto r = straight_route();
  double h1 = deg2rad(deg / 2), h2 = deg2rad(deg);
  r[18] = r[17] + Vec2(std::cos(h1), std::sin(h1));
  r[19] = r[18] + Vec2(std::cos(h2), std::sin(h2));
  return r;
}

// A smooth lateral shift of `h` metres between x = 5 and x = 15 (heading back to 0 at the end).
std::array<Vec2, kRoutePoints> s_shift(double h) {
  std::array<Vec2, kRoutePoints> r;
  for (int i = 0; i < kRoutePoints; ++i) {
    double x = i + 1.0;
    double u = std::clamp((x - 5.0) / 10.0, 0.0, 1.0);
    r[i] = Vec2(x, h * u * u * (3 - 2 * u));
  }
  return r;
}

// A circular arc from the origin, heading +x, turning `deg` over 20 m.
std::array<Vec2, kRoutePoints> arc(double deg) {
  double k = deg2rad(deg) / 20.0;
  std::array<Vec2, kRoutePoints> r;
  for (int i = 0; i < kRoutePoints; ++i) {
    double s = i + 1.0;
    r[i] = std::abs(k) < 1e-12 ? Vec2(s, 0) : Vec2(std::sin(k * s) / k, (1 - std::cos(k * s)) / k);
  }
  return r;
}

}  // namespace

// ---------------------------------------------------------------- step 1

TEST(CriticLateral, AngularDeviationAt7_5Degrees) {
  for (double deg : {7.4, -7.4, 7.6, -7.6}) {
    CriticInput in = base_input();
    in.rough.route = rotated(in.expert.route, deg);
    Critique c = run(in);
    EXPECT_NEAR(c.lat.angle_deg, std::abs(deg), 1e-9);
    EXPECT_EQ(c.lat.angle_risk, std::abs(deg) > 7.5) << deg;
  }
}

TEST(CriticLateral, RouteOffsetAt2Metres) {
  for (double h : {1.9, 2.1, -1.9, -2.1}) {
    CriticInput in = base_input();
    for (int i = 8; i <= 11; ++i) in.rough.route[i].y() = h;  // a bump in the middle
    Critique c = run(in);
    EXPECT_NEAR(c.lat.max_cte, std::abs(h), 1e-9);
    EXPECT_EQ(c.lat.offset_risk, std::abs(h) > 2.0) << h;
    EXPECT_FALSE(c.lat.angle_risk);
    EXPECT_FALSE(c.lat.topology_risk) << to_string(c.lat.topology_rough);
    EXPECT_EQ(c.risks[kDirection], std::abs(h) > 2.0) << h;
  }
}

TEST(CriticLateral, TopologyClassesOnBothSidesOfTheirThresholds) {
  double turn, lat;
  EXPECT_EQ(classify_topology(straight_route()), Topology::Straight);
  EXPECT_EQ(classify_topology(late_bend(29), &turn, &lat), Topology::Straight);
  EXPECT_NEAR(turn, 29, 1e-9);
  EXPECT_LT(lat, 2.0);
  EXPECT_EQ(classify_topology(late_bend(31)), Topology::LeftTurn);
  EXPECT_EQ(classify_topology(late_bend(-29)), Topology::Straight);
  EXPECT_EQ(classify_topology(late_bend(-31)), Topology::RightTurn);
  EXPECT_EQ(classify_topology(arc(90)), Topology::LeftTurn);
  EXPECT_EQ(classify_topology(arc(-90)), Topology::RightTurn);
  EXPECT_EQ(classify_topology(s_shift(1.9), &turn, &lat), Topology::Straight);
  EXPECT_NEAR(turn, 0, 1e-9);
  EXPECT_NEAR(lat, 1.9, 1e-9);
  EXPECT_EQ(classify_topology(s_shift(2.1)), Topology::LaneChangeLeft);
  EXPECT_EQ(classify_topology(s_shift(-1.9)), Topology::Straight);
  EXPECT_EQ(classify_topology(s_shift(-2.1)), Topology::LaneChangeRight);
  // A 29-degree arc moves 5 m sideways: a lane change by the (ours) rule, a turn at 31.
  EXPECT_EQ(classify_topology(arc(29)), Topology::LaneChangeLeft);
  EXPECT_EQ(classify_topology(arc(31)), Topology::LeftTurn);
}

TEST(CriticLateral, TopologyMismatchIsADirectionRisk) {
  struct Case {
    std::array<Vec2, kRoutePoints> expert, rough;
    bool risk;
  };
  std::vector<Case> cases = {
      {straight_route(), s_shift(2.1), true},   {s_shift(2.1), s_shift(2.3), false},
      {s_shift(2.1), s_shift(-2.1), true},      {arc(90), arc(85), false},
      {arc(90), arc(-90), true},                {late_bend(31), late_bend(29), true},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    CriticInput in = base_input();
    in.expert.route = cases[i].expert;
    in.rough.route = cases[i].rough;
    EXPECT_EQ(run(in).lat.topology_risk, cases[i].risk) << i;
  }
}

TEST(CriticLateral, OffsetSideAndTheOppositeSuggestion) {
  CriticInput in = base_input();
  for (auto& p : in.rough.route) p.y() += 2.5;  // left of the expert
  Critique c = run(in);
  EXPECT_TRUE(c.risks[kDirection]);
  EXPECT_EQ(c.lat.offset_side, Side::Left);
  EXPECT_NEAR(c.lat.offset_mean, 2.5, 1e-9);
  EXPECT_EQ(c.lateral, "adjust direction to the right");
  for (auto& p : in.rough.route) p.y() -= 5.0;  // right of it
  c = run(in);
  EXPECT_EQ(c.lat.offset_side, Side::Right);
  EXPECT_EQ(c.lateral, "adjust direction to the left");
}

// ---------------------------------------------------------------- step 2

TEST(CriticLongitudinal, SpeedLimitAt0_9) {
  for (double f : {0.89, 0.91}) {
    CriticInput in = base_input();
    in.speed_limit = 10.0;
    in.ego_speed = f * 10.0;
    in.rough = in.expert = straight_plan(in.ego_speed);
    Critique c = run(in);
    EXPECT_EQ(c.lon.limit_risk, f > 0.9) << f;
    EXPECT_EQ(c.risks[kSpeed], f > 0.9) << f;
  }
}

TEST(CriticLongitudinal, SpeedDeviationNeedsRelativeAndAbsolute) {
  struct Case {
    double expert, rough;
    bool risk;
  };
  // 19 % vs 21 % (absolute difference well above 0.5); 0.4 vs 0.6 m/s (relative well above 20 %).
  for (Case k : {Case{10.0, 11.9, false}, Case{10.0, 12.1, true}, Case{10.0, 8.1, false}, Case{10.0, 7.9, true},
                 Case{1.0, 1.4, false}, Case{1.0, 1.6, true}, Case{1.5, 1.1, false}, Case{1.5, 0.9, true}}) {
    CriticInput in = base_input(k.expert);
    in.rough = straight_plan(k.rough);
    Critique c = run(in);
    EXPECT_EQ(c.lon.avg_risk, k.risk) << k.expert << " " << k.rough;
    EXPECT_EQ(c.lon.future_risk, k.risk) << k.expert << " " << k.rough;
    EXPECT_FALSE(c.lon.intent_risk);
    EXPECT_EQ(c.risks[kSpeed], k.risk);
  }
  // The future speed alone: the same first three intervals, a different tenth.
  for (auto [v10, risk] : {std::pair{11.9, false}, std::pair{12.1, true}}) {
    CriticInput in = base_input(10.0);
    auto v = constant_speeds(10.0);
    v[9] = v10;
    in.rough.speed = speeds_along_x(v);
    Critique c = run(in);
    EXPECT_FALSE(c.lon.avg_risk);
    EXPECT_EQ(c.lon.future_risk, risk) << v10;
  }
}

TEST(CriticLongitudinal, IntentClassesAtTheirThresholds) {
  double slope;
  EXPECT_EQ(classify_intent(linear_speeds(5, 0.4), 5, &slope), Intent::Maintaining);
  EXPECT_NEAR(slope, 0.4, 1e-9);
  EXPECT_EQ(classify_intent(linear_speeds(5, 0.6), 5), Intent::Accelerating);
  EXPECT_EQ(classify_intent(linear_speeds(5, -0.4), 5), Intent::Maintaining);
  EXPECT_EQ(classify_intent(linear_speeds(5, -0.6), 5, &slope), Intent::Decelerating);
  EXPECT_NEAR(slope, -0.6, 1e-9);
  // Braking to stop: v_10 below 0.5 m/s while the ego moves at 1 m/s or more.
  auto stop = linear_speeds(4.4, -1.6);  // v_10 = 0.4
  EXPECT_NEAR(stop[9], 0.4, 1e-12);
  EXPECT_EQ(classify_intent(stop, 1.0), Intent::BrakingToStop);
  EXPECT_EQ(classify_intent(stop, 0.9), Intent::Decelerating);
  auto nearly = linear_speeds(4.6, -1.6);  // v_10 = 0.6
  EXPECT_EQ(classify_intent(nearly, 5.0), Intent::Decelerating);
  // The time weighting: late samples count more.
  std::array<double, kSpeedPoints> late{};
  for (int k = 0; k < kSpeedPoints; ++k) late[k] = k < 5 ? 5.0 : 5.0 + 0.8 * (k - 4);
  EXPECT_EQ(classify_intent(late, 5.0), Intent::Accelerating);
}

TEST(CriticLongitudinal, IntentMismatchIsASpeedRisk) {
  CriticInput in = base_input(5.0);
  in.expert.speed = speeds_along_x(linear_speeds(4.4, -1.6));  // braking to stop
  in.rough.speed = speeds_along_x(linear_speeds(4.6, -0.4));   // maintaining
  Critique c = run(in);
  EXPECT_EQ(c.lon.intent_expert, Intent::BrakingToStop);
  EXPECT_EQ(c.lon.intent_rough, Intent::Maintaining);
  EXPECT_TRUE(c.lon.intent_risk);
  EXPECT_TRUE(c.risks[kSpeed]);
}

// ---------------------------------------------------------------- step 3

TEST(CriticCollision, OverlapWithAStandingVehicleOnBothSides) {
  // The ego drives 20 m in 2.5 s; a car stands with its centre at x = 20, y beside the path.
  // The boxes touch at |y| = 0.93 + 0.95 = 1.88.
  for (double y : {1.8, 1.95, -1.8, -1.95}) {
    CriticInput in = base_input(8.0);
    in.actors.push_back(standing_actor("car7", ActorClass::Vehicle, 20.0, y));
    Critique c = run(in);
    bool hit = std::abs(y) < 1.88;
    EXPECT_EQ(c.risks[kCollision], hit) << y;
    if (hit) {
      EXPECT_EQ(c.col.actor, 0);
      EXPECT_GT(c.col.time, 1.5);
      EXPECT_NEAR(c.col.distance_now, std::hypot(20.0, y), 1e-9);
      EXPECT_EQ(c.lateral, "collision risk with vehicle, proceed with caution and yield");
    }
  }
}

TEST(CriticCollision, FirstHitByTimeThenOrder) {
  CriticInput in = base_input(8.0);
  in.actors.push_back(standing_actor("far", ActorClass::Static, 18.0, 0.0, 0.0, 1.0, 1.0));
  in.actors.push_back(standing_actor("near", ActorClass::Pedestrian, 9.0, 0.5, 0.0, 0.3, 0.3));
  Critique c = run(in);
  ASSERT_TRUE(c.col.hit);
  EXPECT_EQ(in.actors[c.col.actor].id, "near");
  EXPECT_EQ(c.lateral, "collision risk with pedestrian, proceed with caution and yield");
  // A moving actor: a crossing bicycle that reaches the path when the ego does.
  CriticInput x = base_input(8.0);
  CriticActor b = standing_actor("bike", ActorClass::Bicycle, 12.0, -6.0, kPi / 2, 0.9, 0.4);
  for (int k = 0; k < kSpeedPoints; ++k) b.future[k].p = Vec2(12.0, -6.0 + 4.0 * kSpeedDt * (k + 1));
  x.actors.push_back(b);
  c = run(x);
  ASSERT_TRUE(c.col.hit);
  EXPECT_NEAR(c.col.time, 1.5, 0.26);
  // The same bicycle 1 s later misses.
  for (int k = 0; k < kSpeedPoints; ++k) x.actors[0].future[k].p.y() -= 4.0;
  EXPECT_FALSE(run(x).col.hit);
}

TEST(CriticCollision, RolloutFollowsTheRoughPlan) {
  CriticInput in = base_input(8.0);
  CollisionDetail d;
  check_collisions(in, in.rough, &d);
  for (int k = 0; k < kSpeedPoints; ++k) {
    EXPECT_NEAR(d.ego[k].p.x(), in.rough.speed[k].x(), 0.02) << k;
    EXPECT_NEAR(d.ego[k].p.y(), 0.0, 1e-9);
  }
}

// ---------------------------------------------------------------- step 4

TEST(CriticEnvironment, PedestrianWithin10Metres) {
  for (double d : {9.9, 10.1}) {
    CriticInput in = base_input();
    CriticActor p = standing_actor("walker", ActorClass::Pedestrian, -d * 0.6, d * 0.8, 0.0, 0.3, 0.3);
    in.actors.push_back(p);
    Critique c = run(in);
    EXPECT_NEAR(c.env.nearest_pedestrian, d, 1e-9);
    EXPECT_EQ(c.risks[kPedestrian], d < 10.0) << d;
    EXPECT_FALSE(c.risks[kCollision]);
  }
  // A vehicle that close is no pedestrian risk.
  CriticInput in = base_input();
  in.actors.push_back(standing_actor("car", ActorClass::Vehicle, -5, 5));
  EXPECT_FALSE(run(in).risks[kPedestrian]);
}

TEST(CriticEnvironment, ComplexSceneAboveSixDynamicParticipants) {
  // Participants are counted, so "5.9 vs 6.1" reads 6 (not complex) vs 7 (complex).
  for (int n : {6, 7}) {
    CriticInput in = base_input();
    for (int i = 0; i < n; ++i) in.actors.push_back(standing_actor("v" + std::to_string(i), ActorClass::Vehicle, -30.0 - 6 * i, 8));
    // Static objects and parked cars are not dynamic participants.
    in.actors.push_back(standing_actor("cone", ActorClass::Static, -20, -8, 0, 0.3, 0.3));
    CriticActor parked = standing_actor("parked", ActorClass::Vehicle, -25, -8);
    parked.dynamic = false;
    in.actors.push_back(parked);
    Critique c = run(in);
    EXPECT_EQ(c.env.dynamic_participants, n);
    EXPECT_EQ(c.complex, n > 6) << n;
  }
}

TEST(CriticEnvironment, AdverseConditions) {
  auto adverse = [](double rain, double fog, double sun, double wet) {
    CriticInput in = base_input();
    in.weather.precipitation = rain;
    in.weather.fog_density = fog;
    in.weather.sun_altitude = sun;
    in.weather.wetness = wet;
    return run(in).adverse;
  };
  EXPECT_FALSE(adverse(0, 0, 45, 39));
  EXPECT_TRUE(adverse(0, 0, 45, 41));
  EXPECT_FALSE(adverse(19, 0, 45, 0));
  EXPECT_TRUE(adverse(21, 0, 45, 0));
  EXPECT_FALSE(adverse(0, 39, 45, 0));
  EXPECT_TRUE(adverse(0, 41, 45, 0));
  EXPECT_TRUE(adverse(0, 0, -5, 0));
}

TEST(CriticEnvironment, StopSignAndRedLight) {
  CriticInput in = base_input();
  EXPECT_FALSE(run(in).risks[kStopSign]);
  in.stop_sign = true;
  EXPECT_TRUE(run(in).risks[kStopSign]);
  for (LightColor c : {LightColor::None, LightColor::Green, LightColor::Yellow, LightColor::Red}) {
    CriticInput x = base_input();
    x.traffic_light = c;
    EXPECT_EQ(run(x).risks[kTrafficLight], c == LightColor::Red) << to_string(c);
  }
}

namespace {
// Ego lane along +x at y = 0 (3.5 m), a same-direction lane on the left (y = 3.5), an opposite
// lane beyond it (y = 7), a parking lane on the right (y = -3, 2.5 m) and a sidewalk (y = -5.25, 2 m).
LaneMap test_road() {
  LaneMap m;
  auto add = [&](const char* id, LaneKind k, double y, double w, bool reverse) {
    Lane l;
    l.id = id;
    l.edge_id = id;
    l.kind = k;
    l.width = w;
    std::vector<Vec2> pts = {Vec2(-50, y), Vec2(100, y)};
    if (reverse) std::swap(pts[0], pts[1]);
    l.shape = Polyline(pts);
    m.add(l);
  };
  add("ego", LaneKind::Driving, 0.0, 3.5, false);
  add("left", LaneKind::Driving, 3.5, 3.5, false);
  add("opposite", LaneKind::Driving, 7.0, 3.5, true);
  add("parking", LaneKind::Parking, -3.0, 2.5, false);
  add("sidewalk", LaneKind::Sidewalk, -5.25, 2.0, false);
  m.build();
  return m;
}
}  // namespace

TEST(CriticEnvironment, RuleViolationWhenTheRoughPathEntersAForbiddenZone) {
  LaneMap road = test_road();
  struct Case {
    double y;
    bool violation;
    ZoneKind zone;
  };
  for (Case k : {Case{0.0, false, ZoneKind::SameDirectionLane}, Case{3.5, false, ZoneKind::SameDirectionLane},
                 Case{7.0, true, ZoneKind::OppositeLane}, Case{-3.0, true, ZoneKind::ParkingLane},
                 Case{-5.25, true, ZoneKind::Sidewalk}}) {
    CriticInput in = base_input();
    in.lanes = &road;
    in.lane_pose = Pose2{Vec2(0, 0), 0.0};
    for (int i = 0; i < kRoutePoints; ++i) in.rough.route[i] = Vec2(i + 1.0, k.y);
    Critique c = run(in);
    EXPECT_TRUE(c.env.lanes_checked);
    EXPECT_EQ(c.rule_violation, k.violation) << k.y;
    if (k.violation) {
      EXPECT_EQ(c.env.violation_zone, k.zone) << k.y;
    }
  }
  // Not checked without a lane map.
  CriticInput in = base_input();
  in.rough.route = s_shift(7.0);
  Critique c = run(in);
  EXPECT_FALSE(c.env.lanes_checked);
  EXPECT_FALSE(c.rule_violation);
}

// ---------------------------------------------------------------- suggestions, text, Q

TEST(CriticText, AllClearByteExact) {
  Critique c = run(base_input(8.0));
  EXPECT_EQ(c.text,
            "risk: collision=False speed=False direction=False pedestrian=False stop_sign=False traffic_light=False\n"
            "action: maintain speed at 8.0 m/s; maintain direction");
  EXPECT_DOUBLE_EQ(c.q, 1.0);
}

TEST(CriticText, CollisionAndSpeedByteExact) {
  // The contract's example: a rough plan at 7.4 m/s into a car, the expert at 3.5 m/s.
  CriticInput in = base_input(3.5);
  in.ego_speed = 5.0;
  in.rough = straight_plan(7.4);
  in.actors.push_back(standing_actor("12", ActorClass::Vehicle, 16.0, 0.4));
  Critique c = run(in);
  EXPECT_EQ(c.text,
            "risk: collision=True speed=True direction=False pedestrian=False stop_sign=False traffic_light=False\n"
            "action: reduce speed from 7.4 m/s to 3.5 m/s; collision risk with vehicle, proceed with caution and yield");
  EXPECT_DOUBLE_EQ(c.q, 4.0 / 6.0);
  EXPECT_EQ(c.longitudinal, "reduce speed from 7.4 m/s to 3.5 m/s");
}

TEST(CriticText, IncreaseSpeedAndDirectionByteExact) {
  CriticInput in = base_input(6.0);
  in.rough = straight_plan(2.25);  // prints 2.2 (the binary value rounds down, as Python's)
  in.rough.route = rotated(in.expert.route, -10.0);
  in.traffic_light = LightColor::Red;
  in.actors.push_back(standing_actor("p", ActorClass::Pedestrian, -4, 6, 0, 0.3, 0.3));
  Critique c = run(in);
  EXPECT_EQ(c.text,
            "risk: collision=False speed=True direction=True pedestrian=True stop_sign=False traffic_light=True\n"
            "action: increase speed from 2.2 m/s to 6.0 m/s; adjust direction to the left");
  EXPECT_DOUBLE_EQ(c.q, 2.0 / 6.0);
}

TEST(CriticText, SpeedRiskWithEqualPrintedSpeedsMaintains) {
  // Over the limit but the same average speed: "maintain speed at".
  CriticInput in = base_input(13.0);
  in.speed_limit = 13.89;
  Critique c = run(in);
  EXPECT_TRUE(c.risks[kSpeed]);
  EXPECT_EQ(c.longitudinal, "maintain speed at 13.0 m/s");
}

TEST(CriticText, DetailBlockNamesTheNumbers) {
  CriticInput in = base_input(3.5);
  in.rough = straight_plan(7.4);
  in.actors.push_back(standing_actor("12", ActorClass::Vehicle, 16.0, 0.4));
  Critique c = run(in);
  std::string d = detail_text(in, c);
  EXPECT_NE(d.find("angle 0.00 deg"), std::string::npos) << d;
  EXPECT_NE(d.find("average speed rough 7.40, expert 3.50"), std::string::npos) << d;
  EXPECT_NE(d.find("overlaps vehicle '12'"), std::string::npos) << d;
  EXPECT_NE(d.find("height adds nothing"), std::string::npos) << d;
  EXPECT_NE(d.find("rule violation not checked"), std::string::npos) << d;
}

TEST(CriticAnnotate, ReusedOutputGivesTheSameAnswer) {
  Critique c;
  CriticInput a = base_input(3.5);
  a.rough = straight_plan(7.4);
  a.actors.push_back(standing_actor("12", ActorClass::Vehicle, 16.0, 0.4));
  annotate(a, &c);
  std::string first = c.text;
  annotate(base_input(), &c);
  EXPECT_EQ(c.text, run(base_input()).text);
  annotate(a, &c);
  EXPECT_EQ(c.text, first);
}

// ---------------------------------------------------------------- snapshot conversion

TEST(CriticSnapshot, ActorsLightsAndStopSignsInTheEgoFrame) {
  LaneMap road = test_road();
  PrivilegedSnapshot s;
  s.ego.position = Vec2(100, 50);
  s.ego.yaw = kPi / 2;  // heading north
  s.ego.speed = 8;
  s.speed_limit = 13.89;
  s.lanes = &road;
  ActorState car;
  car.id = "veh1";
  car.kind = ActorKind::Vehicle;
  car.box = {Vec2(100, 60), kPi / 2, 2.3, 1.0};  // 10 m ahead
  for (int k = 1; k <= kFutureSteps; ++k) car.future.push_back({Vec2(100, 60 + k), kPi / 2, 2.3, 1.0});
  s.actors.push_back(car);
  ActorState far = car;
  far.id = "far";
  far.box.center = Vec2(100, 200);
  s.actors.push_back(far);
  TrafficLightState tl;
  tl.color = SignalColor::Red;
  tl.stop_lines.push_back({"l", Vec2(100, 65), Vec2(0, 1), 3.5});
  s.lights.push_back(tl);
  StopSign sign;
  sign.id = "stop1";
  sign.trigger_center = Vec2(100, 58);
  s.stop_signs.push_back(sign);
  Plan expert = straight_plan(8);
  CriticInput in = input_from_snapshot(s, expert, expert);
  ASSERT_EQ(in.actors.size(), 1u);
  EXPECT_NEAR(in.actors[0].now.p.x(), 10.0, 1e-9);
  EXPECT_NEAR(in.actors[0].now.p.y(), 0.0, 1e-9);
  EXPECT_NEAR(in.actors[0].future[2].p.x(), 13.0, 1e-9);
  EXPECT_NEAR(in.actors[0].now.yaw, 0.0, 1e-9);
  EXPECT_EQ(in.traffic_light, LightColor::Red);
  EXPECT_TRUE(in.stop_sign);
  // Served stop sign, a light whose stop line runs the other way, a light behind.
  SnapshotContext ctx;
  ctx.served_stop_signs = {"stop1"};
  s.lights[0].stop_lines[0].forward = Vec2(0, -1);
  in = input_from_snapshot(s, expert, expert, ctx);
  EXPECT_FALSE(in.stop_sign);
  EXPECT_EQ(in.traffic_light, LightColor::None);
  s.lights[0].stop_lines[0] = {"l", Vec2(100, 45), Vec2(0, 1), 3.5};
  EXPECT_EQ(input_from_snapshot(s, expert, expert).traffic_light, LightColor::None);
  // Green then red: the first stop line on the route governs.
  s.lights[0].stop_lines[0] = {"l", Vec2(100, 65), Vec2(0, 1), 3.5};
  s.lights[0].color = SignalColor::Green;
  TrafficLightState red = tl;
  red.stop_lines[0].point = Vec2(100, 75);
  s.lights.push_back(red);
  EXPECT_EQ(input_from_snapshot(s, expert, expert).traffic_light, LightColor::Green);
}
