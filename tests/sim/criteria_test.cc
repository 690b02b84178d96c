// Bench2Drive route criteria on hand-built maps: each rule and threshold on both sides of its
// boundary (spec /work/shared/spec/bench2drive_scoring.md sections 1-3, 9).
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "core/lane_map.h"
#include "core/route.h"
#include "sim/criteria.h"

using namespace cvla;

namespace {

Lane make_lane(const std::string& id, std::vector<Vec2> pts, LaneKind kind = LaneKind::Driving,
               bool junction = false, double width = 3.2) {
  Lane l;
  l.id = id;
  l.edge_id = id.substr(0, id.find('_'));
  l.kind = kind;
  l.in_junction = junction;
  l.width = width;
  l.shape = Polyline(std::move(pts));
  return l;
}

// A straight two-way road along +x: eastbound lane at y = 0, westbound lane at y = 3.2,
// optionally a parking lane on the right.
LaneMap two_way_map(bool parking = false, double parking_y = -3.0, double parking_width = 2.5) {
  LaneMap m;
  m.add(make_lane("E0_0", {{-50, 0}, {300, 0}}));
  m.add(make_lane("-E0_0", {{300, 3.2}, {-50, 3.2}}));
  if (parking) m.add(make_lane("P0_0", {{-50, parking_y}, {300, parking_y}}, LaneKind::Parking, false, parking_width));
  m.build();
  return m;
}

// The same road with a junction between x = 100 and x = 120 (internal lanes in_junction).
LaneMap junction_map() {
  LaneMap m;
  m.add(make_lane("E0_0", {{-50, 0}, {100, 0}}));
  m.add(make_lane(":J0_0", {{100, 0}, {120, 0}}, LaneKind::Driving, true));
  m.add(make_lane("E1_0", {{120, 0}, {300, 0}}));
  m.add(make_lane("-E1_0", {{300, 3.2}, {120, 3.2}}));
  m.add(make_lane(":J0_1", {{120, 3.2}, {100, 3.2}}, LaneKind::Driving, true));
  m.add(make_lane("-E0_0", {{100, 3.2}, {-50, 3.2}}));
  m.build();
  return m;
}

// Dense route along +x from x0 to x1 at y, points every `step` metres.
DenseRoute straight_route(double x0, double x1, double step = 1.0, double y = 0.0) {
  std::vector<DensePoint> pts;
  int n = static_cast<int>(std::lround((x1 - x0) / step));
  for (int i = 0; i <= n; ++i) {
    DensePoint d;
    d.p = Vec2(x0 + i * step, y);
    d.forward = Vec2(1, 0);
    d.lane_id = "E0_0";
    pts.push_back(d);
  }
  return DenseRoute(std::move(pts));
}

CriteriaTick tick_at(int n, double t, Vec2 p, double speed, double yaw = 0.0) {
  CriteriaTick k;
  k.tick = n;
  k.game_time = t;
  k.ego.position = p;
  k.ego.yaw = yaw;
  k.ego.velocity = heading_vec(yaw) * speed;
  k.ego.speed = speed;
  return k;
}

int count(const std::vector<InfractionEvent>& ev, InfractionKind k) {
  int n = 0;
  for (const auto& e : ev) n += e.kind == k;
  return n;
}

std::string token(const std::string& s, int i) {
  std::istringstream is(s);
  std::string w;
  for (int k = 0; k <= i; ++k) is >> w;
  return w;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Names

TEST(CriteriaNames, JsonKeysInSpecOrder) {
  const char* want[] = {"collisions_layout", "collisions_pedestrian", "collisions_vehicle",
                        "red_light", "stop_infraction", "outside_route_lanes",
                        "min_speed_infractions", "yield_emergency_vehicle_infractions",
                        "scenario_timeouts", "route_dev", "vehicle_blocked", "route_timeout"};
  ASSERT_EQ(all_infraction_kinds().size(), 12u);
  for (int i = 0; i < 12; ++i) {
    EXPECT_STREQ(json_key(all_infraction_kinds()[i]), want[i]);
    EXPECT_EQ(infraction_kind_from_key(want[i]), all_infraction_kinds()[i]);
  }
  EXPECT_FALSE(infraction_kind_from_key("collisions"));
  for (RouteEnd e : {RouteEnd::Running, RouteEnd::Completed, RouteEnd::TickCap, RouteEnd::AgentSetupFailed})
    EXPECT_EQ(route_end_from_string(to_string(e)), e);
}

// ---------------------------------------------------------------------------------------------
// Collision (spec 3.1)

TEST(Collision, ClassificationFromTypeId) {
  EXPECT_EQ(classify_collision("static.prop.mesh"), InfractionKind::CollisionLayout);
  EXPECT_EQ(classify_collision("traffic.stop"), InfractionKind::CollisionLayout);
  EXPECT_EQ(classify_collision("traffic.traffic_light"), InfractionKind::CollisionLayout);
  EXPECT_EQ(classify_collision("vehicle.car"), InfractionKind::CollisionVehicle);
  EXPECT_EQ(classify_collision("vehicle.bicycle"), InfractionKind::CollisionVehicle);
  EXPECT_EQ(classify_collision("walker.pedestrian.0001"), InfractionKind::CollisionPedestrian);
  // "sidewalk" vetoes the layout class; with no vehicle/walker either, no event at all.
  EXPECT_EQ(classify_collision("static.sidewalk"), std::nullopt);
  EXPECT_EQ(classify_collision("sensor.other.collision"), std::nullopt);
}

TEST(Collision, EgoSpeedBelowPointOneIsIgnoredAndLeavesMemoryUnchanged) {
  CollisionTest c;
  std::vector<InfractionEvent> out;
  auto t = tick_at(1, 1.0, {0, 0}, 0.09);
  t.contacts = {{"7", "vehicle.car"}};
  c.tick(t, 0, out);
  EXPECT_TRUE(out.empty());
  // Had the slow contact been remembered, this one (same actor, same place) would be filtered.
  t = tick_at(2, 1.05, {0, 0}, 0.11);
  t.contacts = {{"7", "vehicle.car"}};
  c.tick(t, 0, out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].kind, InfractionKind::CollisionVehicle);
  EXPECT_EQ(out[0].other_id, "7");
}

TEST(Collision, SameActorCountsAgainOnlyAfterFiveSeconds) {
  CollisionTest c;
  std::vector<InfractionEvent> out;
  auto t = tick_at(1, 1.0, {0, 0}, 5.0);
  t.contacts = {{"7", "vehicle.car"}};
  c.tick(t, 0, out);
  ASSERT_EQ(out.size(), 1u);
  // Ego now 10 m away (location memory gone), 4.9 s later: the id is still remembered.
  t = tick_at(2, 5.9, {10, 0}, 5.0);
  t.contacts = {{"7", "vehicle.car"}};
  c.tick(t, 0, out);
  EXPECT_EQ(out.size(), 1u);
  // 5.1 s after the counted hit: counts again.
  t = tick_at(3, 6.1, {10, 0}, 5.0);
  t.contacts = {{"7", "vehicle.car"}};
  c.tick(t, 0, out);
  EXPECT_EQ(out.size(), 2u);
}

TEST(Collision, AnyActorWithinFiveMetresOfTheLastHitIsIgnored) {
  CollisionTest c;
  std::vector<InfractionEvent> out;
  auto t = tick_at(1, 1.0, {0, 0}, 5.0);
  t.contacts = {{"7", "vehicle.car"}};
  c.tick(t, 0, out);
  t = tick_at(2, 1.5, {4.9, 0}, 5.0);
  t.contacts = {{"8", "walker.pedestrian.0001"}};
  c.tick(t, 0, out);
  EXPECT_EQ(out.size(), 1u);  // another actor, but within 5 m of the last counted hit
  t = tick_at(3, 1.6, {5.1, 0}, 5.0);
  t.contacts = {{"8", "walker.pedestrian.0001"}};
  c.tick(t, 0, out);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[1].kind, InfractionKind::CollisionPedestrian);
}

TEST(Collision, UnknownTypeUpdatesMemoryButRecordsNothing) {
  CollisionTest c;
  std::vector<InfractionEvent> out;
  auto t = tick_at(1, 1.0, {0, 0}, 5.0);
  t.contacts = {{"9", "sensor.other.thing"}};
  c.tick(t, 0, out);
  EXPECT_TRUE(out.empty());
  // The unknown hit was "counted": a vehicle 2 m further on is now filtered by location.
  t = tick_at(2, 1.1, {2, 0}, 5.0);
  t.contacts = {{"10", "vehicle.car"}};
  c.tick(t, 0, out);
  EXPECT_TRUE(out.empty());
  // And the unknown actor's id is remembered too.
  t = tick_at(3, 2.0, {20, 0}, 5.0);
  t.contacts = {{"9", "sensor.other.thing"}, {"10", "vehicle.car"}};
  c.tick(t, 0, out);
  EXPECT_EQ(out.size(), 1u);
}

TEST(Collision, SidewalkStaticIsNotLayout) {
  CollisionTest c;
  std::vector<InfractionEvent> out;
  auto t = tick_at(1, 1.0, {0, 0}, 5.0);
  t.contacts = {{"0", "static.sidewalk"}};
  c.tick(t, 0, out);
  EXPECT_EQ(count(out, InfractionKind::CollisionLayout), 0);
  EXPECT_TRUE(out.empty());
}

TEST(Collision, EnvironmentIdZeroIsNeverRememberedSoAWallCountsAgainBeyondFiveMetres) {
  CollisionTest c;
  std::vector<InfractionEvent> out;
  auto t = tick_at(1, 1.0, {0, 0}, 5.0);
  t.contacts = {{"0", "static.building"}};
  c.tick(t, 0, out);
  t = tick_at(2, 1.05, {4.0, 0}, 5.0);
  t.contacts = {{"0", "static.building"}};
  c.tick(t, 0, out);
  EXPECT_EQ(out.size(), 1u);
  t = tick_at(3, 1.1, {5.2, 0}, 5.0);  // within 5 s, but id 0 is not remembered
  t.contacts = {{"0", "static.building"}};
  c.tick(t, 0, out);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[1].kind, InfractionKind::CollisionLayout);
}

TEST(Collision, MessageFormat) {
  CollisionTest c;
  std::vector<InfractionEvent> out;
  auto t = tick_at(1, 1.0, {12.3456, -7.0}, 5.0);
  t.contacts = {{"17", "vehicle.car"}};
  c.tick(t, 0, out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].message,
            "Agent collided against object with type=vehicle.car and id=17 at (x=12.346, y=-7.0, "
            "z=0.0)");
  EXPECT_DOUBLE_EQ(out[0].time, 1.0);
}

TEST(Collision, ExtraTesterCountsTheSameHitTwice) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria rc(route, map);
  rc.start_extra_collision_test();
  auto t = tick_at(1, 0.05, {1.5, 0}, 5.0);
  t.contacts = {{"7", "walker.pedestrian.0001"}};
  rc.tick(t);
  ASSERT_EQ(count(rc.events(), InfractionKind::CollisionPedestrian), 2);
  EXPECT_EQ(rc.events()[0].source, 0);
  EXPECT_EQ(rc.events()[1].source, 1);
  rc.stop_extra_collision_test();
  t = tick_at(2, 7.0, {30.5, 0}, 5.0);
  t.contacts = {{"8", "vehicle.car"}};
  rc.tick(t);  // 23.5 m from the in-route window: still on the route
  EXPECT_EQ(count(rc.events(), InfractionKind::CollisionVehicle), 1);
}

// ---------------------------------------------------------------------------------------------
// Route completion (spec 2.2)

TEST(RouteCompletion, AdvancesAtMostTwoPointsPerTick) {
  DenseRoute route = straight_route(0, 100);
  RouteCompletionTest rc(route);
  rc.tick(route, {50.5, 0});  // every point up to 50 is passed, but the window is 0..2
  EXPECT_EQ(rc.index(), 2);
  EXPECT_DOUBLE_EQ(rc.value(), 2.0);
  rc.tick(route, {50.5, 0});
  EXPECT_EQ(rc.index(), 4);
  EXPECT_DOUBLE_EQ(rc.value(), 4.0);
}

TEST(RouteCompletion, ValueIsRoundedToTwoDecimals) {
  DenseRoute route = straight_route(0, 3);
  RouteCompletionTest rc(route);
  rc.tick(route, {1.5, 0});
  EXPECT_EQ(rc.index(), 1);
  EXPECT_DOUBLE_EQ(rc.value(), 33.33);
}

TEST(RouteCompletion, SuccessNeedsMoreThan99AndLessThan10MetresToTheEnd) {
  DenseRoute route = straight_route(0, 1200);
  RouteCompletionTest rc(route);
  for (int k = 1; k <= 1188; ++k) rc.tick(route, {k + 0.5, 0});
  ASSERT_EQ(rc.index(), 1188);
  rc.tick(route, {1189.9, 0});  // RC 99.08 > 99 but 10.1 m from the last point
  EXPECT_EQ(rc.index(), 1189);
  EXPECT_DOUBLE_EQ(rc.value(), 99.08);
  EXPECT_FALSE(rc.succeeded());
  rc.tick(route, {1190.1, 0});  // 9.9 m
  EXPECT_TRUE(rc.succeeded());
  EXPECT_DOUBLE_EQ(rc.value(), 100.0);
}

TEST(RouteCompletion, Exactly99NearTheEndIsNotSuccess) {
  DenseRoute route = straight_route(0, 100);
  RouteCompletionTest rc(route);
  for (int k = 1; k <= 99; ++k) rc.tick(route, {k + 0.5, 0});
  EXPECT_DOUBLE_EQ(rc.value(), 99.0);
  EXPECT_FALSE(rc.succeeded());  // 0.5 m from the end, but 99 is not > 99
  rc.tick(route, {100.5, 0});
  EXPECT_TRUE(rc.succeeded());
}

TEST(RouteCompletion, RouteEndsCompletedOnTheTickAfterSuccess) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 20);
  RouteCriteria c(route, map);
  int k = 1;
  for (; k <= 20; ++k) c.tick(tick_at(k, k * 0.05, {k + 0.5, 0}, 10.0));
  EXPECT_TRUE(c.completion_reached());
  EXPECT_DOUBLE_EQ(c.route_completion(), 100.0);
  EXPECT_EQ(c.end(), RouteEnd::Running);  // B2D's node reports SUCCESS one tick later
  c.tick(tick_at(k, k * 0.05, {k + 0.5, 0}, 10.0));
  EXPECT_EQ(c.end(), RouteEnd::Completed);
  EXPECT_EQ(c.route_index(), 20);
  // Ticks after the end change nothing.
  auto t = tick_at(k + 1, (k + 1) * 0.05, {k + 1.5, 0}, 10.0);
  t.contacts = {{"7", "vehicle.car"}};
  c.tick(t);
  EXPECT_EQ(count(c.events(), InfractionKind::CollisionVehicle), 0);
}

// ---------------------------------------------------------------------------------------------
// Outside route lanes (spec 3.2)

TEST(OutsideLanes, OffLaneBeyondHalfWidthPlusHalfMetre) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  OutsideRouteLanesTest o(route, map);
  std::vector<InfractionEvent> out;
  for (int k = 1; k <= 10; ++k) {
    o.tick(route, map, tick_at(k, k * 0.05, {k + 0.5, -2.11}, 10), out);  // 1.6 + 0.5 + 0.01
    EXPECT_TRUE(o.outside_lane());
  }
  for (int k = 11; k <= 20; ++k) {
    o.tick(route, map, tick_at(k, k * 0.05, {k + 0.5, -2.09}, 10), out);  // 1.6 + 0.5 - 0.01
    EXPECT_FALSE(o.outside_lane());
  }
  EXPECT_DOUBLE_EQ(o.wrong_distance(), 10.0);
  EXPECT_DOUBLE_EQ(o.total_distance(), 20.0);
  ASSERT_EQ(out.size(), 1u);  // a single event, kept updated
  EXPECT_EQ(out[0].kind, InfractionKind::OutsideRouteLanes);
  EXPECT_DOUBLE_EQ(out[0].value, 50.0);
  EXPECT_EQ(out[0].message,
            "Agent went outside its route lanes for about 10.0 meters (50.0% of the completed route)");
  EXPECT_EQ(token(out[0].message, 8), "10.0");  // the global statistics parse word 8
}

TEST(OutsideLanes, InsideTheMarginNoEvent) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  OutsideRouteLanesTest o(route, map);
  std::vector<InfractionEvent> out;
  for (int k = 1; k <= 20; ++k) o.tick(route, map, tick_at(k, k * 0.05, {k + 0.5, -2.09}, 10), out);
  EXPECT_TRUE(out.empty());
  EXPECT_DOUBLE_EQ(o.percentage(), 0.0);
}

TEST(OutsideLanes, ParkingLaneCountsAsInside) {
  LaneMap map = two_way_map(true, -3.0, 2.5);  // parking margin 1.25 + 0.5
  DenseRoute route = straight_route(0, 100);
  OutsideRouteLanesTest o(route, map);
  std::vector<InfractionEvent> out;
  o.tick(route, map, tick_at(1, 0.05, {1.5, -3.0}, 5), out);  // 3 m from driving, on parking
  EXPECT_FALSE(o.outside_lane());
  o.tick(route, map, tick_at(2, 0.10, {2.5, -4.74}, 5), out);
  EXPECT_FALSE(o.outside_lane());
  o.tick(route, map, tick_at(3, 0.15, {3.5, -4.76}, 5), out);
  EXPECT_TRUE(o.outside_lane());
}

TEST(OutsideLanes, TieBetweenDrivingAndParkingGoesToParking) {
  LaneMap map = two_way_map(true, -3.0, 1.0);  // parking margin 1.0, driving margin 2.1
  DenseRoute route = straight_route(0, 100);
  OutsideRouteLanesTest o(route, map);
  std::vector<InfractionEvent> out;
  o.tick(route, map, tick_at(1, 0.05, {1.5, -1.5}, 5), out);  // 1.5 m from both centres
  EXPECT_TRUE(o.outside_lane());  // judged against the parking lane
  o.tick(route, map, tick_at(2, 0.10, {2.5, -1.49}, 5), out);  // driving lane closer
  EXPECT_FALSE(o.outside_lane());
}

TEST(OutsideLanes, WrongLaneTogglesIntoTheOppositeLaneAndBack) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  OutsideRouteLanesTest o(route, map);
  std::vector<InfractionEvent> out;
  for (int k = 1; k <= 5; ++k) o.tick(route, map, tick_at(k, k * 0.05, {k + 0.5, 0}, 10), out);
  EXPECT_FALSE(o.wrong_lane());
  for (int k = 6; k <= 10; ++k) {
    o.tick(route, map, tick_at(k, k * 0.05, {k + 0.5, 3.2}, 10), out);  // lane heading flips 180
    EXPECT_TRUE(o.wrong_lane());
    EXPECT_FALSE(o.outside_lane());
  }
  for (int k = 11; k <= 15; ++k) o.tick(route, map, tick_at(k, k * 0.05, {k + 0.5, 0}, 10), out);
  EXPECT_FALSE(o.wrong_lane());
  EXPECT_DOUBLE_EQ(o.wrong_distance(), 5.0);
  EXPECT_DOUBLE_EQ(o.total_distance(), 15.0);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_NEAR(out[0].value, 100.0 / 3.0, 1e-12);
  EXPECT_EQ(out[0].message,
            "Agent went outside its route lanes for about 5.0 meters (33.33% of the completed route)");
}

TEST(OutsideLanes, WrongLaneSwitchOffAndBackOn) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  OutsideRouteLanesTest o(route, map);
  std::vector<InfractionEvent> out;
  for (int k = 1; k <= 5; ++k) o.tick(route, map, tick_at(k, k * 0.05, {k + 0.5, 0}, 10), out);
  o.set_wrong_lane_check(false);
  for (int k = 6; k <= 7; ++k) o.tick(route, map, tick_at(k, k * 0.05, {k + 0.5, 3.2}, 10), out);
  EXPECT_TRUE(o.wrong_lane());  // still tracked ...
  EXPECT_DOUBLE_EQ(o.wrong_distance(), 0.0);  // ... but not penalised
  EXPECT_TRUE(out.empty());
  o.set_wrong_lane_check(true);
  for (int k = 8; k <= 10; ++k) o.tick(route, map, tick_at(k, k * 0.05, {k + 0.5, 3.2}, 10), out);
  EXPECT_DOUBLE_EQ(o.wrong_distance(), 3.0);
}

TEST(OutsideLanes, RouteCriteriaSwitchPassesThrough) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.set_wrong_lane_check(false);
  for (int k = 1; k <= 10; ++k) c.tick(tick_at(k, k * 0.05, {k + 0.5, k > 5 ? 3.2 : 0.0}, 10));
  EXPECT_FALSE(c.outside_lanes().wrong_lane_check());
  EXPECT_DOUBLE_EQ(c.outside_lanes_percentage(), 0.0);
  EXPECT_EQ(count(c.events(), InfractionKind::OutsideRouteLanes), 0);
}

namespace {
// Lane A eastbound on y = 0; lane B (far away) with heading `deg`; the ego goes from A to B.
bool toggles_after_heading_jump(double deg) {
  LaneMap m;
  m.add(make_lane("A_0", {{-50, 0}, {300, 0}}));
  Vec2 b0(0, 60);
  m.add(make_lane("B_0", {b0, b0 + heading_vec(deg2rad(deg)) * 10.0}));
  m.build();
  DenseRoute route = straight_route(0, 100);
  OutsideRouteLanesTest o(route, m);
  std::vector<InfractionEvent> out;
  o.tick(route, m, tick_at(1, 0.05, {0.5, 0}, 5), out);
  o.tick(route, m, tick_at(2, 0.10, b0 + heading_vec(deg2rad(deg)) * 1.0, 5, deg2rad(deg)), out);
  return o.wrong_lane();
}
}  // namespace

TEST(OutsideLanes, LaneHeadingJumpMustExceed150Degrees) {
  EXPECT_TRUE(toggles_after_heading_jump(151));
  EXPECT_FALSE(toggles_after_heading_jump(149));
  EXPECT_TRUE(toggles_after_heading_jump(-151));
  EXPECT_FALSE(toggles_after_heading_jump(-149));
}

namespace {
bool wrong_after_junction_exit(double ego_yaw_deg) {
  LaneMap map = junction_map();
  DenseRoute route = straight_route(0, 200);
  OutsideRouteLanesTest o(route, map);
  std::vector<InfractionEvent> out;
  o.tick(route, map, tick_at(1, 0.05, {110, 0}, 5), out);  // inside the junction
  EXPECT_FALSE(o.wrong_lane());
  o.tick(route, map, tick_at(2, 0.10, {121, 0}, 5, deg2rad(ego_yaw_deg)), out);  // exit lane E1_0
  return o.wrong_lane();
}
}  // namespace

TEST(OutsideLanes, AfterAJunctionTheEgoHeadingDecidesWithin120Degrees) {
  EXPECT_FALSE(wrong_after_junction_exit(0));
  EXPECT_FALSE(wrong_after_junction_exit(-119));  // (0 - 241) mod 360 = 119
  EXPECT_TRUE(wrong_after_junction_exit(-121));   // 121
  EXPECT_TRUE(wrong_after_junction_exit(180));
  EXPECT_TRUE(wrong_after_junction_exit(121));    // 239
  EXPECT_FALSE(wrong_after_junction_exit(119));   // 241
}

TEST(OutsideLanes, InsideAJunctionNeverWrongLane) {
  LaneMap map = junction_map();
  DenseRoute route = straight_route(0, 200);
  OutsideRouteLanesTest o(route, map);
  std::vector<InfractionEvent> out;
  o.tick(route, map, tick_at(1, 0.05, {90.5, 0}, 5), out);
  o.tick(route, map, tick_at(2, 0.10, {91.5, 3.2}, 5), out);  // opposite lane
  EXPECT_TRUE(o.wrong_lane());
  o.tick(route, map, tick_at(3, 0.15, {105, 3.2}, 5), out);  // opposite junction lane
  EXPECT_FALSE(o.wrong_lane());
}

// ---------------------------------------------------------------------------------------------
// Red light (spec 3.3)

namespace {
TrafficLightState light(SignalColor color, Vec2 where = {95, -5}, std::string lane = "E0_0") {
  TrafficLightState l;
  l.id = "TL1";
  l.location = where;
  l.color = color;
  StopLine s;
  s.lane_id = std::move(lane);
  s.point = Vec2(99.5, 0);
  s.forward = Vec2(1, 0);
  s.lane_width = 3.2;
  l.stop_lines = {s};
  return l;
}

int red_light_events(const TrafficLightState& l, std::vector<double> xs, double yaw = 0.0) {
  LaneMap map = junction_map();
  RunningRedLightTest r;
  std::vector<InfractionEvent> out;
  int n = 0;
  for (double x : xs) {
    ++n;
    auto t = tick_at(n, n * 0.05, {x, 0}, 5.0, yaw);
    t.lights = {l};
    r.tick(map, t, out);
  }
  return static_cast<int>(out.size());
}
}  // namespace

TEST(RedLight, FiresWhenTheRearCrossesTheStopLineOnRed) {
  // Tail segment [x - 3.45, x - 1.96]: at x = 101 it ends before the line at 99.5.
  EXPECT_EQ(red_light_events(light(SignalColor::Red), {101.0}), 0);
  EXPECT_EQ(red_light_events(light(SignalColor::Red), {101.0, 102.0}), 1);
  LaneMap map = junction_map();
  RunningRedLightTest r;
  std::vector<InfractionEvent> out;
  auto t = tick_at(1, 3.0, {102.0, 0}, 5.0);
  t.lights = {light(SignalColor::Red)};
  r.tick(map, t, out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].kind, InfractionKind::RedLight);
  EXPECT_EQ(out[0].message, "Agent ran a red light TL1 at (x=95.0, y=-5.0, z=0.0)");
  EXPECT_EQ(out[0].other_id, "TL1");
}

TEST(RedLight, NotOnYellowOrGreen) {
  EXPECT_EQ(red_light_events(light(SignalColor::Yellow), {101.0, 102.0}), 0);
  EXPECT_EQ(red_light_events(light(SignalColor::Green), {101.0, 102.0}), 0);
}

TEST(RedLight, OnlyWithin15MetresOfTheTriggerCentre) {
  EXPECT_EQ(red_light_events(light(SignalColor::Red, {102.0, -14.9}), {102.0}), 1);
  EXPECT_EQ(red_light_events(light(SignalColor::Red, {102.0, -15.1}), {102.0}), 0);
}

TEST(RedLight, NotTwiceForTheSameLight) {
  EXPECT_EQ(red_light_events(light(SignalColor::Red), {102.0, 102.5, 102.9}), 1);
}

TEST(RedLight, OtherLaneOrOppositeHeadingDoesNotCount) {
  EXPECT_EQ(red_light_events(light(SignalColor::Red, {95, -5}, "E9_0"), {102.0}), 0);
  // Facing west: the tail points lie ahead of the line and the dot product is negative.
  EXPECT_EQ(red_light_events(light(SignalColor::Red), {97.0, 96.0}, kPi), 0);
}

// ---------------------------------------------------------------------------------------------
// Stop sign (spec 3.4)

namespace {
StopSign sign(const std::string& id = "SS1") {
  StopSign s;
  s.id = id;
  s.location = Vec2(95, -3);
  s.trigger_center = Vec2(96, 0);
  s.trigger_extent = Vec2(1.25, 1.25);  // x1.2: box x in (94.5, 97.5), y in (-1.5, 1.5)
  s.lane_id = "E0_0";
  return s;
}

struct StopRun {
  LaneMap map = junction_map();
  RunningStopTest s;
  std::vector<InfractionEvent> out;
  int n = 0;
  void at(double x, double speed, const StopSign& sg = sign(), double yaw = 0.0,
          Vec2 vel = Vec2(NAN, NAN)) {
    ++n;
    auto t = tick_at(n, n * 0.05, {x, 0}, speed, yaw);
    if (!std::isnan(vel.x())) t.ego.velocity = vel;
    t.stop_signs = {sg};
    s.tick(map, t, out);
  }
};
}  // namespace

TEST(StopSign, LanePointsFollowTheLaneAndStopAtItsEnd) {
  LaneMap map = junction_map();
  Vec2 f;
  auto pts = RunningStopTest::lane_points(map, {90, 0.7}, &f);
  ASSERT_EQ(pts.size(), 9u);
  EXPECT_NEAR(pts[0].x(), 90, 1e-12);
  EXPECT_NEAR(pts[0].y(), 0, 1e-12);
  EXPECT_NEAR(pts[8].x(), 94, 1e-12);
  EXPECT_NEAR(f.x(), 1, 1e-12);
  pts = RunningStopTest::lane_points(map, {98.8, 0}, &f);  // E0_0 ends at 100
  EXPECT_EQ(pts.size(), 3u);  // 98.8, 99.3, 99.8
}

TEST(StopSign, AffectedNeedsProximityAndAPointStrictlyInsideTheBox) {
  StopSign s = sign();
  EXPECT_TRUE(RunningStopTest::affected({{92.5, 0}, {94.6, 0}}, s));
  EXPECT_FALSE(RunningStopTest::affected({{91.9, 0}, {94.6, 0}}, s));  // first point 4.1 m away
  EXPECT_TRUE(RunningStopTest::affected({{92.0, 0}, {94.6, 0}}, s));   // exactly 4 m: close enough
  EXPECT_FALSE(RunningStopTest::affected({{92.5, 0}, {94.5, 0}}, s));  // on the edge: not inside
  EXPECT_TRUE(RunningStopTest::affected({{96, 0}}, s));
  EXPECT_TRUE(RunningStopTest::affected({{96, 1.49}}, s));
  EXPECT_FALSE(RunningStopTest::affected({{96, 1.5}}, s));  // y edge
  EXPECT_FALSE(RunningStopTest::affected({}, s));
}

TEST(StopSign, PassingWithoutStoppingIsAnInfraction) {
  StopRun r;
  r.at(90, 5);
  EXPECT_FALSE(r.s.target());
  r.at(92.5, 5);
  ASSERT_TRUE(r.s.target());
  r.at(95, 5);
  r.at(97, 5);
  EXPECT_TRUE(r.out.empty());
  r.at(99, 5);  // lane points 99..100 are all past the box
  ASSERT_EQ(r.out.size(), 1u);
  EXPECT_EQ(r.out[0].kind, InfractionKind::StopSign);
  EXPECT_EQ(r.out[0].message, "Agent ran a stop with id=SS1 at (x=95.0, y=-3.0, z=0.0)");
  EXPECT_FALSE(r.s.target());
}

TEST(StopSign, ServedBelowPointOneMetresPerSecond) {
  StopRun r;
  r.at(92.5, 5);
  r.at(95, 0.09);
  EXPECT_TRUE(r.s.stop_completed());
  r.at(97, 5);
  r.at(99, 5);
  EXPECT_TRUE(r.out.empty());
  StopRun q;
  q.at(92.5, 5);
  q.at(95, 0.1);  // not < 0.1
  EXPECT_FALSE(q.s.stop_completed());
  q.at(99, 5);
  EXPECT_EQ(q.out.size(), 1u);
}

TEST(StopSign, AStopOnTheDetectionTickDoesNotCount) {
  StopRun r;
  r.at(92.5, 0.0);  // the sign becomes the target; nothing else is checked this tick
  r.at(95, 5);
  r.at(99, 5);
  EXPECT_EQ(r.out.size(), 1u);
}

TEST(StopSign, NotTwiceForTheLastFailedSign) {
  StopRun r;
  r.at(92.5, 5);
  r.at(99, 5);
  ASSERT_EQ(r.out.size(), 1u);
  r.at(92.5, 5);  // the same sign again
  ASSERT_TRUE(r.s.target());
  r.at(99, 5);
  EXPECT_EQ(r.out.size(), 1u);
  r.at(92.5, 5, sign("SS2"));  // a different sign
  r.at(99, 5, sign("SS2"));
  EXPECT_EQ(r.out.size(), 2u);
}

TEST(StopSign, ReversingOrDrivingAgainstTheLaneIsIgnored) {
  StopRun r;
  r.at(95, 1.0, sign(), 0.0, Vec2(-1.0, 0));  // facing east, moving west: reversing
  EXPECT_FALSE(r.s.target());
  r.at(95, 1.0, sign(), 0.0, Vec2(-0.16, 0));  // dot -0.16 >= -0.17: scanned
  EXPECT_TRUE(r.s.target());
  StopRun q;
  q.at(95, 1.0, sign(), kPi);  // against the eastbound lane
  EXPECT_FALSE(q.s.target());
}

// ---------------------------------------------------------------------------------------------
// Minimum speed (spec 3.7)

namespace {
CriteriaTick speed_tick(int k, double x, double ego_speed, int bg_count, double bg_speed) {
  auto t = tick_at(k, k * 0.05, {x, 0}, ego_speed);
  t.background_count = bg_count;
  t.background_mean_speed = bg_speed;
  return t;
}
}  // namespace

TEST(MinSpeed, CheckpointsCloseWhenProgressExceedsATwentiethOfTheRoute) {
  // L = 100 m, L/20 = 5 m: with 1 m points a checkpoint closes on every 6th point (strict >).
  DenseRoute route = straight_route(0, 100);
  MinimumSpeedRouteTest m(route);
  std::vector<InfractionEvent> out;
  std::vector<int> closed_at;
  for (int k = 1; k <= 99; ++k) {
    size_t before = out.size();
    m.tick(route, speed_tick(k, k + 0.5, 5.0, 3, 10.0), out);
    if (out.size() != before) closed_at.push_back(m.index());
  }
  std::vector<int> want;
  for (int i = 6; i <= 96; i += 6) want.push_back(i);
  EXPECT_EQ(closed_at, want);
  m.terminate(route, speed_tick(100, 99.5, 5.0, 3, 10.0), out);  // 99 % > 95 %: final checkpoint
  ASSERT_EQ(out.size(), want.size() + 1);
  for (const auto& e : out) {
    EXPECT_EQ(e.kind, InfractionKind::MinSpeed);
    EXPECT_DOUBLE_EQ(e.value, 50.0);
    EXPECT_EQ(e.message, "Average speed is 50.0% of the surrounding traffic's one");
  }
}

TEST(MinSpeed, TwentyEqualCheckpointsOnAFineRoute) {
  // 0.125 m points: a checkpoint closes each time progress passes another 5.125 m (> L/20),
  // 19 times in 100 m, and the final one at the end makes 20.
  DenseRoute route = straight_route(0, 100, 0.125);
  MinimumSpeedRouteTest m(route);
  std::vector<InfractionEvent> out;
  for (int k = 1; k < 800; ++k) m.tick(route, speed_tick(k, k * 0.125 + 0.0625, 5.0, 1, 5.0), out);
  EXPECT_EQ(out.size(), 19u);
  EXPECT_EQ(m.index(), 799);
  m.terminate(route, speed_tick(800, 99.9375, 5.0, 1, 5.0), out);
  EXPECT_EQ(out.size(), 20u);
  EXPECT_EQ(m.values().size(), 20u);
  EXPECT_EQ(out[0].message, "Average speed is 100.0% of the surrounding traffic's one");
}

TEST(MinSpeed, FinalCheckpointOnlyAbove95Percent) {
  DenseRoute route = straight_route(0, 100);
  {
    MinimumSpeedRouteTest m(route);
    std::vector<InfractionEvent> out;
    for (int k = 1; k <= 95; ++k) m.tick(route, speed_tick(k, k + 0.5, 5.0, 1, 10.0), out);
    size_t n = out.size();
    m.terminate(route, speed_tick(96, 95.5, 5.0, 1, 10.0), out);  // exactly 95 %
    EXPECT_EQ(out.size(), n);
  }
  {
    MinimumSpeedRouteTest m(route);
    std::vector<InfractionEvent> out;
    for (int k = 1; k <= 97; ++k) m.tick(route, speed_tick(k, k + 0.5, 5.0, 1, 10.0), out);
    size_t n = out.size();
    m.terminate(route, speed_tick(98, 97.5, 5.0, 1, 10.0), out);  // 97 %
    EXPECT_EQ(out.size(), n + 1);
  }
}

TEST(MinSpeed, NoBackgroundMeansExactly100) {
  DenseRoute route = straight_route(0, 100);
  MinimumSpeedRouteTest m(route);
  std::vector<InfractionEvent> out;
  for (int k = 1; k <= 6; ++k) m.tick(route, speed_tick(k, k + 0.5, 5.0, 0, 0.0), out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_DOUBLE_EQ(out[0].value, 100.0);
  EXPECT_EQ(out[0].message, "Average speed is 100% of the surrounding traffic's one");
  // Background present but all standing: also 100.
  for (int k = 7; k <= 12; ++k) m.tick(route, speed_tick(k, k + 0.5, 5.0, 4, 0.0), out);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[1].message, "Average speed is 100% of the surrounding traffic's one");
}

TEST(MinSpeed, ValueRoundedAndAboveHundredKept) {
  DenseRoute route = straight_route(0, 100);
  MinimumSpeedRouteTest m(route);
  std::vector<InfractionEvent> out;
  for (int k = 1; k <= 6; ++k) m.tick(route, speed_tick(k, k + 0.5, 1.0, 2, 3.0), out);
  for (int k = 7; k <= 12; ++k) m.tick(route, speed_tick(k, k + 0.5, 15.0, 2, 10.0), out);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_DOUBLE_EQ(out[0].value, 33.33);
  EXPECT_EQ(out[0].message, "Average speed is 33.33% of the surrounding traffic's one");
  // Checkpoint 2 holds tick 6 (1 vs 3) and ticks 7..11 (15 vs 10): (1 + 75) / 6 vs (3 + 50) / 6.
  EXPECT_DOUBLE_EQ(out[1].value, 143.4);
}

TEST(MinSpeed, TheClosingTickBelongsToTheNextCheckpoint) {
  DenseRoute route = straight_route(0, 100);
  MinimumSpeedRouteTest m(route);
  std::vector<InfractionEvent> out;
  for (int k = 1; k <= 5; ++k) m.tick(route, speed_tick(k, k + 0.5, 5.0, 1, 10.0), out);
  m.tick(route, speed_tick(6, 6.5, 10.0, 1, 10.0), out);  // closes #1, then adds its speeds
  ASSERT_EQ(out.size(), 1u);
  EXPECT_DOUBLE_EQ(out[0].value, 50.0);
}

TEST(MinSpeed, RouteCriteriaFinishAddsTheFinalCheckpoint) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 40);
  RouteCriteria c(route, map);
  for (int k = 1; k <= 39; ++k) {
    auto t = tick_at(k, k * 0.05, {k + 0.5, 0}, 8.0);
    t.background_count = 2;
    t.background_mean_speed = 10.0;
    c.tick(t);
  }
  size_t n = c.min_speed_values().size();
  c.finish(RouteEnd::TickCap, 1.0);
  EXPECT_EQ(c.min_speed_values().size(), n + 1);
  EXPECT_DOUBLE_EQ(c.min_speed_values().back(), 80.0);
  EXPECT_EQ(c.end(), RouteEnd::TickCap);
}

// ---------------------------------------------------------------------------------------------
// In route (spec 3.5)

TEST(InRoute, DeviatedBeyondThirtyMetres) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  {
    RouteCriteria c(route, map);
    c.tick(tick_at(1, 0.05, {0.5, 29.9}, 1.0));
    EXPECT_EQ(c.end(), RouteEnd::Running);
    EXPECT_EQ(count(c.events(), InfractionKind::RouteDeviation), 0);
  }
  {
    RouteCriteria c(route, map);
    c.tick(tick_at(1, 0.05, {0.5, 30.1}, 1.0));
    EXPECT_EQ(c.end(), RouteEnd::Deviated);
    ASSERT_EQ(count(c.events(), InfractionKind::RouteDeviation), 1);
    EXPECT_EQ(c.events().back().message,
              "Agent deviated from the route at (x=0.5, y=30.1, z=0.0)");
  }
}

TEST(InRoute, ThirtyPercentOfTheRouteUnsafeEndsTheRoute) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  for (int k = 1; k <= 30; ++k) c.tick(tick_at(k, k * 0.05, {double(k), 20.0}, 20.0));  // 20 m off
  EXPECT_EQ(c.end(), RouteEnd::Running);  // 30 m of 100 unsafe: not > 30 %
  c.tick(tick_at(31, 31 * 0.05, {31.0, 20.0}, 20.0));
  EXPECT_EQ(c.end(), RouteEnd::Deviated);
}

TEST(InRoute, WithinFifteenMetresIsSafe) {
  DenseRoute route = straight_route(0, 100);
  InRouteTest r;
  std::vector<InfractionEvent> out;
  for (int k = 1; k <= 50; ++k) r.tick(route, tick_at(k, k * 0.05, {double(k), 14.9}, 20.0), out);
  EXPECT_DOUBLE_EQ(r.out_route_distance(), 0.0);
  for (int k = 51; k <= 60; ++k) r.tick(route, tick_at(k, k * 0.05, {double(k), 15.1}, 20.0), out);
  EXPECT_DOUBLE_EQ(r.out_route_distance(), 10.0);
  EXPECT_TRUE(out.empty());
}

TEST(InRoute, TiesGoToTheLaterPointAndTheWindowIsSixPoints) {
  DenseRoute route = straight_route(0, 100);
  InRouteTest r;
  std::vector<InfractionEvent> out;
  r.tick(route, tick_at(1, 0.05, {0.5, 20.0}, 5.0), out);  // equidistant from points 0 and 1
  EXPECT_EQ(r.index(), 1);
  EXPECT_DOUBLE_EQ(r.out_route_distance(), 1.0);  // 20 m off: not safe
  r.tick(route, tick_at(2, 0.10, {50.0, 0.0}, 5.0), out);  // only points 1..6 are searched
  EXPECT_EQ(r.index(), 6);
  EXPECT_TRUE(r.failed());  // 44 m from point 6
}

// ---------------------------------------------------------------------------------------------
// Agent blocked (spec 3.6)

TEST(Blocked, SixtySecondsBelowPointOne) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.tick(tick_at(1, 1.0, {0.5, 0}, 1.0));  // t_ok = 1.0
  c.tick(tick_at(2, 60.95, {0.5, 0}, 0.0));  // 59.95 s
  EXPECT_EQ(c.end(), RouteEnd::Running);
  c.tick(tick_at(3, 61.0, {0.5, 0}, 0.09));  // 60.0 s: not > 60
  EXPECT_EQ(c.end(), RouteEnd::Running);
  c.tick(tick_at(4, 61.05, {0.5, 0}, 0.0));  // 60.05 s
  EXPECT_EQ(c.end(), RouteEnd::Blocked);
  ASSERT_EQ(count(c.events(), InfractionKind::VehicleBlocked), 1);
  EXPECT_EQ(c.events().back().message, "Agent got blocked at (x=0.5, y=0.0, z=0.0)");
}

TEST(Blocked, SpeedAtPointOneResetsTheClock) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.tick(tick_at(1, 1.0, {0.5, 0}, 1.0));
  c.tick(tick_at(2, 30.0, {0.5, 0}, 0.1));  // >= 0.1 counts as moving
  c.tick(tick_at(3, 61.05, {0.5, 0}, 0.0));
  EXPECT_EQ(c.end(), RouteEnd::Running);
  c.tick(tick_at(4, 90.05, {0.5, 0}, 0.0));
  EXPECT_EQ(c.end(), RouteEnd::Blocked);
}

TEST(Blocked, SwitchedOffDuringAScenarioTimeout) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.tick(tick_at(1, 1.0, {0.5, 0}, 1.0));
  c.start_scenario_timeout(1.0);
  c.tick(tick_at(2, 100.0, {0.5, 0}, 0.0));
  EXPECT_EQ(c.end(), RouteEnd::Running);
  c.stop_scenario_timeout(100.0);  // back on, t_ok = 100
  c.tick(tick_at(3, 160.0, {0.5, 0}, 0.0));
  EXPECT_EQ(c.end(), RouteEnd::Running);
  c.tick(tick_at(4, 160.05, {0.5, 0}, 0.0));
  EXPECT_EQ(c.end(), RouteEnd::Blocked);
  EXPECT_EQ(count(c.events(), InfractionKind::ScenarioTimeout), 0);
}

TEST(Blocked, ReEnablingResetsTheClock) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.tick(tick_at(1, 1.0, {0.5, 0}, 1.0));
  c.set_blocked_check(false, 1.0);
  c.tick(tick_at(2, 70.0, {0.5, 0}, 0.0));
  c.set_blocked_check(true, 70.0);
  c.tick(tick_at(3, 130.0, {0.5, 0}, 0.0));
  EXPECT_EQ(c.end(), RouteEnd::Running);
  c.tick(tick_at(4, 130.05, {0.5, 0}, 0.0));
  EXPECT_EQ(c.end(), RouteEnd::Blocked);
}

// ---------------------------------------------------------------------------------------------
// Scenario-level criteria (spec 3.8, 3.9)

TEST(EmergencyVehicle, FailureRecordedOnceAtStopWhenTheLastStatusWasEgoAhead) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.ev_status(true);  // no test running: ignored
  c.start_ev_test();
  c.ev_status(true);
  c.ev_status(false);
  c.ev_status(true);
  c.stop_ev_test(12.0, {3, 4});
  c.stop_ev_test(13.0, {3, 4});  // terminated once only
  ASSERT_EQ(count(c.events(), InfractionKind::YieldEmergency), 1);
  EXPECT_EQ(c.events()[0].message, "Agent failed to yield to an emergency vehicle");
  EXPECT_DOUBLE_EQ(c.events()[0].time, 12.0);
  EXPECT_EQ(c.events()[0].source, 1);
}

TEST(EmergencyVehicle, YieldedMeansNoEvent) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.start_ev_test();
  c.ev_status(true);
  c.ev_status(false);
  c.stop_ev_test(12.0, {3, 4});
  EXPECT_EQ(count(c.events(), InfractionKind::YieldEmergency), 0);
  // Never updated: INIT, no event either.
  c.start_ev_test();
  c.stop_ev_test(13.0, {3, 4});
  EXPECT_EQ(count(c.events(), InfractionKind::YieldEmergency), 0);
}

TEST(EmergencyVehicle, RouteEndTerminatesAnOpenTest) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.start_ev_test();
  c.ev_status(true);
  c.finish(RouteEnd::TickCap, 200.0);
  EXPECT_EQ(count(c.events(), InfractionKind::YieldEmergency), 1);
}

TEST(ScenarioTimeout, FiresAfterMoreThan240Seconds) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.tick(tick_at(1, 1.0, {0.5, 0}, 0.0));
  c.start_scenario_timeout(1.0);
  c.tick(tick_at(2, 241.0, {0.5, 0}, 0.0));  // 240 s: not more
  EXPECT_FALSE(c.scenario_timeout_fired());
  c.tick(tick_at(3, 241.05, {0.5, 0}, 0.0));
  EXPECT_TRUE(c.scenario_timeout_fired());
  EXPECT_EQ(count(c.events(), InfractionKind::ScenarioTimeout), 0);  // recorded at the end
  c.stop_scenario_timeout(241.05);
  ASSERT_EQ(count(c.events(), InfractionKind::ScenarioTimeout), 1);
  EXPECT_EQ(c.events().back().message, "Agent timed out a scenario");
  EXPECT_FALSE(c.scenario_timeout_running());
  EXPECT_EQ(c.end(), RouteEnd::Running);  // a scenario never ends the route
}

TEST(ScenarioTimeout, EndedInTimeNoEvent) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.tick(tick_at(1, 1.0, {0.5, 0}, 0.0));
  c.start_scenario_timeout(1.0);
  c.tick(tick_at(2, 200.0, {0.5, 0}, 0.0));
  c.stop_scenario_timeout(200.0);
  EXPECT_EQ(count(c.events(), InfractionKind::ScenarioTimeout), 0);
  // A fired timer still open at the route's end is recorded by finish().
  c.start_scenario_timeout(200.0, 10.0);
  c.tick(tick_at(3, 210.5, {0.5, 0}, 1.0));
  c.finish(RouteEnd::TickCap, 210.5);
  EXPECT_EQ(count(c.events(), InfractionKind::ScenarioTimeout), 1);
}

// ---------------------------------------------------------------------------------------------
// Route timeout (spec 1)

TEST(RouteTimeout, ThreeHundredSecondsPlusEachMetreAtTenPercentOfTheLimit) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.set_blocked_check(false, 0.0);
  auto t = tick_at(1, 1.0, {0.5, 0}, 0.0);
  t.speed_limit = 10.0;  // 1 m/s at 10 %
  c.tick(t);
  EXPECT_DOUBLE_EQ(c.route_timeout_budget(), 300.0);
  for (int k = 2; k <= 6; ++k) {  // passes points 1..10, two per tick
    t = tick_at(k, 1.0 + k * 0.05, {2.0 * (k - 1) + 0.5, 0}, 0.0);
    t.speed_limit = 10.0;
    c.tick(t);
  }
  EXPECT_DOUBLE_EQ(c.route_timeout_budget(), 310.0);
  t = tick_at(7, 311.0, {10.5, 0}, 0.0);  // 310 s after the start: not more
  c.tick(t);
  EXPECT_EQ(c.end(), RouteEnd::Running);
  t = tick_at(8, 311.05, {10.5, 0}, 0.0);
  c.tick(t);
  EXPECT_EQ(c.end(), RouteEnd::RouteTimeout);
  ASSERT_EQ(count(c.events(), InfractionKind::RouteTimeout), 1);
  EXPECT_EQ(c.events().back().message, "Route timeout.");
}

TEST(RouteCriteria, FinishOnlyOnceAndTickAfterFinishIsIgnored) {
  LaneMap map = two_way_map();
  DenseRoute route = straight_route(0, 100);
  RouteCriteria c(route, map);
  c.tick(tick_at(1, 0.05, {1.5, 0}, 5.0));
  c.finish(RouteEnd::AgentCrashed, 0.05);
  c.finish(RouteEnd::TickCap, 0.10);
  EXPECT_EQ(c.end(), RouteEnd::AgentCrashed);
  auto t = tick_at(2, 0.1, {2.5, 0}, 5.0);
  t.contacts = {{"7", "vehicle.car"}};
  c.tick(t);
  EXPECT_TRUE(c.events().empty());
  EXPECT_EQ(c.ticks(), 1);
  EXPECT_EQ(c.route_index(), 1);
}
