// The route record: B2D status strings, penalty product, score rounding, JSON layout and key
// order (spec 4, 5.1, 6.2), and the JSON round trip with field validation.
#include <gtest/gtest.h>

#include "core/lane_map.h"
#include "core/route.h"
#include "sim/criteria.h"
#include "sim/route_record.h"

using namespace cvla;

namespace {

InfractionEvent ev(InfractionKind k, std::string msg = "", double value = 0, int source = 0,
                   double time = 1.0) {
  InfractionEvent e;
  e.kind = k;
  e.time = time;
  e.where = Vec2(1.25, -3.5);
  e.message = msg.empty() ? std::string(json_key(k)) + " message" : msg;
  e.value = value;
  e.source = source;
  return e;
}

RouteRecord base_record() {
  RouteRecord r;
  r.suite = "bench2drive220";
  r.route_index = 3;
  r.scenario_type = "Accident";
  r.scenario_name = "Accident_1";
  r.weather_id = "";
  r.seed = 42;
  r.agent = "expert";
  r.config_hash = "abc123";
  r.wall_time = "2024-08-19T13:45:07";
  r.route_length = 123.45678;
  r.duration_game = 61.2349;
  r.duration_system = 12.0;
  r.ticks = 1225;
  return r;
}

std::vector<std::string> keys(const nlohmann::ordered_json& j) {
  std::vector<std::string> k;
  for (auto it = j.begin(); it != j.end(); ++it) k.push_back(it.key());
  return k;
}

}  // namespace

TEST(RouteRecord, StatusStrings) {
  RouteRecord r = base_record();
  r.route_completion = 45.67;
  const std::pair<RouteEnd, const char*> cases[] = {
      {RouteEnd::Deviated, "Failed - Agent deviated from the route"},
      {RouteEnd::Blocked, "Failed - Agent got blocked"},
      {RouteEnd::RouteTimeout, "Failed - Agent timed out"},
      {RouteEnd::TickCap, "Failed - TickRuntime"},
      {RouteEnd::AgentCrashed, "Failed - Agent crashed"},
      {RouteEnd::SimulationCrashed, "Failed - Simulation crashed"},
      {RouteEnd::AgentSetupFailed, "Failed - Agent couldn't be set up"},
      {RouteEnd::Running, "Failed"},
      {RouteEnd::Completed, "Failed"},  // RC < 100: not completed, whatever the end says
  };
  for (const auto& [end, want] : cases) {
    r.end = end;
    EXPECT_EQ(r.status(), want) << to_string(end);
    EXPECT_FALSE(r.success());
  }
}

TEST(RouteRecord, CompletedOrPerfectIgnoresTheFailureMessage) {
  RouteRecord r = base_record();
  r.route_completion = 100;
  r.end = RouteEnd::TickCap;
  EXPECT_EQ(r.status(), "Perfect");
  EXPECT_TRUE(r.success());
  r.events = {ev(InfractionKind::MinSpeed, "Average speed is 87.5% of the surrounding traffic's one", 87.5)};
  EXPECT_EQ(r.status(), "Completed");  // min-speed messages count as infractions
  EXPECT_TRUE(r.success());            // ... but not against success
  r.events.push_back(ev(InfractionKind::CollisionLayout));
  EXPECT_EQ(r.status(), "Completed");
  EXPECT_FALSE(r.success());
}

TEST(RouteRecord, EventsOverrideTheEndMessage) {
  RouteRecord r = base_record();
  r.route_completion = 20;
  r.end = RouteEnd::TickCap;
  r.events = {ev(InfractionKind::RouteTimeout, "Route timeout.")};
  EXPECT_EQ(r.status(), "Failed - Agent timed out");
  r.events.push_back(ev(InfractionKind::RouteDeviation));
  EXPECT_EQ(r.status(), "Failed - Agent deviated from the route");
  r.events.push_back(ev(InfractionKind::VehicleBlocked));
  EXPECT_EQ(r.status(), "Failed - Agent got blocked");
}

TEST(RouteRecord, PenaltyProductOfMixedEvents) {
  RouteRecord r = base_record();
  r.route_completion = 100;
  r.events = {ev(InfractionKind::CollisionPedestrian), ev(InfractionKind::CollisionVehicle),
              ev(InfractionKind::CollisionLayout),     ev(InfractionKind::RedLight),
              ev(InfractionKind::StopSign),            ev(InfractionKind::ScenarioTimeout, "", 0, 1),
              ev(InfractionKind::YieldEmergency, "", 0, 1),
              ev(InfractionKind::OutsideRouteLanes, "", 20.0),
              ev(InfractionKind::MinSpeed, "", 35.0),  ev(InfractionKind::RouteDeviation),
              ev(InfractionKind::VehicleBlocked),      ev(InfractionKind::RouteTimeout)};
  const double want = 0.5 * 0.6 * 0.65 * 0.7 * 0.8 * 0.7 * 0.7 * 0.8;
  EXPECT_NEAR(r.penalty(), want, 1e-15);
  EXPECT_EQ(r.num_infractions(), 12);
  // Each factor alone.
  const std::pair<InfractionKind, double> factors[] = {
      {InfractionKind::CollisionPedestrian, 0.5}, {InfractionKind::CollisionVehicle, 0.6},
      {InfractionKind::CollisionLayout, 0.65},    {InfractionKind::RedLight, 0.7},
      {InfractionKind::StopSign, 0.8},            {InfractionKind::ScenarioTimeout, 0.7},
      {InfractionKind::YieldEmergency, 0.7},      {InfractionKind::MinSpeed, 1.0},
      {InfractionKind::RouteDeviation, 1.0},      {InfractionKind::VehicleBlocked, 1.0},
      {InfractionKind::RouteTimeout, 1.0}};
  for (const auto& [k, f] : factors) {
    r.events = {ev(k, "", 50.0)};
    EXPECT_DOUBLE_EQ(r.penalty(), f) << json_key(k);
  }
  r.events = {ev(InfractionKind::OutsideRouteLanes, "", 12.5)};
  EXPECT_DOUBLE_EQ(r.penalty(), 0.875);
}

TEST(RouteRecord, ScoreIsRcTimesPenaltyRoundedToSixDigits) {
  RouteRecord r = base_record();
  r.route_completion = 50.0;
  r.events = {ev(InfractionKind::OutsideRouteLanes, "", 100.0 / 3.0)};
  EXPECT_EQ(r.score(), 33.333333);  // 33.33333333333334 before rounding
  r.route_completion = 87.65;
  r.events = {ev(InfractionKind::RedLight), ev(InfractionKind::CollisionLayout)};
  EXPECT_EQ(r.score(), 39.88075);
  r.events = {ev(InfractionKind::OutsideRouteLanes, "", 150.0)};  // more than the covered route
  EXPECT_EQ(r.score(), 0.0);  // max(RC * P, 0)
}

TEST(RouteRecord, EfficiencyDropsValuesAbove1000) {
  EXPECT_DOUBLE_EQ(route_efficiency({50, 1500, 100}), 75.0);
  EXPECT_DOUBLE_EQ(route_efficiency({1000, 0}), 500.0);
  EXPECT_DOUBLE_EQ(route_efficiency({}), -1.0);
  EXPECT_DOUBLE_EQ(route_efficiency({1000.01}), -1.0);
}

TEST(RouteRecord, SaveNameAndRouteId) {
  RouteRecord r = base_record();
  EXPECT_EQ(r.route_id(), "RouteScenario_3_rep0");
  EXPECT_EQ(r.save_name(), "RouteScenario_3_rep0_Procedural_Accident_1_None_08_19_13_45_07");
  r.weather_id = "7";
  r.wall_time = "";
  EXPECT_EQ(r.save_name(), "RouteScenario_3_rep0_Procedural_Accident_1_7_00_00_00_00_00");
  EXPECT_EQ(wall_time_now().size(), 19u);
}

TEST(RouteRecordJson, B2dLayoutAndKeyOrder) {
  RouteRecord r = base_record();
  r.route_completion = 45.67;
  r.end = RouteEnd::TickCap;
  r.events = {ev(InfractionKind::CollisionVehicle, "hit"),
              ev(InfractionKind::MinSpeed, "Average speed is 50.0% of the surrounding traffic's one", 50)};
  auto j = to_b2d_json(r, 5);
  EXPECT_EQ(keys(j), (std::vector<std::string>{"index", "route_id", "scenario_name", "weather_id",
                                               "save_name", "status", "num_infractions",
                                               "infractions", "scores", "meta", "town_name"}));
  EXPECT_EQ(j["index"], 5);
  EXPECT_EQ(j["route_id"], "RouteScenario_3_rep0");
  EXPECT_EQ(j["scenario_name"], "Accident_1");
  EXPECT_TRUE(j["weather_id"].is_null());
  EXPECT_EQ(j["status"], "Failed - TickRuntime");
  EXPECT_EQ(j["num_infractions"], 2);
  EXPECT_EQ(keys(j["infractions"]),
            (std::vector<std::string>{"collisions_layout", "collisions_pedestrian",
                                      "collisions_vehicle", "red_light", "stop_infraction",
                                      "outside_route_lanes", "min_speed_infractions",
                                      "yield_emergency_vehicle_infractions", "scenario_timeouts",
                                      "route_dev", "vehicle_blocked", "route_timeout"}));
  EXPECT_EQ(j["infractions"]["collisions_vehicle"], nlohmann::ordered_json::array({"hit"}));
  EXPECT_TRUE(j["infractions"]["red_light"].is_array());
  EXPECT_TRUE(j["infractions"]["red_light"].empty());
  EXPECT_EQ(keys(j["scores"]),
            (std::vector<std::string>{"score_route", "score_penalty", "score_composed"}));
  EXPECT_TRUE(j["scores"]["score_route"].is_number_float());
  EXPECT_EQ(j["scores"]["score_route"].dump(), "45.67");
  EXPECT_EQ(j["scores"]["score_penalty"].dump(), "0.6");
  EXPECT_EQ(j["scores"]["score_composed"].dump(), "27.402");
  EXPECT_EQ(keys(j["meta"]),
            (std::vector<std::string>{"route_length", "duration_game", "duration_system"}));
  EXPECT_EQ(j["meta"]["route_length"].dump(), "123.457");
  EXPECT_EQ(j["meta"]["duration_game"].dump(), "61.235");
  EXPECT_EQ(j["meta"]["duration_system"].dump(), "12.0");
  EXPECT_EQ(j["town_name"], "Procedural");
}

TEST(RouteRecordJson, ScoreRouteIsTheInteger100OnSuccess) {
  RouteRecord r = base_record();
  r.route_completion = 100;
  r.end = RouteEnd::Completed;
  auto j = to_b2d_json(r, 0);
  EXPECT_TRUE(j["scores"]["score_route"].is_number_integer());
  EXPECT_EQ(j["scores"]["score_route"].dump(), "100");
  EXPECT_EQ(j["scores"]["score_penalty"].dump(), "1.0");
  EXPECT_EQ(j["scores"]["score_composed"].dump(), "100.0");
  EXPECT_EQ(j["status"], "Perfect");
  r.route_completion = 99.99;
  j = to_b2d_json(r, 0);
  EXPECT_TRUE(j["scores"]["score_route"].is_number_float());
}

TEST(RouteRecordJson, RouteCriteriaBeforeScenarioCriteriaInTheLists) {
  RouteRecord r = base_record();
  r.route_completion = 30;
  r.events = {ev(InfractionKind::CollisionVehicle, "A", 0, 0, 1.0),
              ev(InfractionKind::CollisionVehicle, "A", 0, 1, 1.0),
              ev(InfractionKind::CollisionVehicle, "B", 0, 0, 9.0)};
  auto j = to_b2d_json(r, 0);
  EXPECT_EQ(j["infractions"]["collisions_vehicle"],
            nlohmann::ordered_json::array({"A", "B", "A"}));
  EXPECT_DOUBLE_EQ(r.penalty(), 0.6 * 0.6 * 0.6);
}

TEST(RouteRecordJson, OurBlockAndRoundTrip) {
  RouteRecord r = base_record();
  r.route_completion = 45.67;
  r.end = RouteEnd::Blocked;
  r.efficiency = 81.25;
  r.comfort = 0.5;
  r.attempt = 2;
  r.seed = 18446744073709551615ull;
  r.agent_stats = {{"steps", 1225}, {"mean_ms", 3.5}};
  r.events = {ev(InfractionKind::OutsideRouteLanes, "Agent went outside its route lanes for about 3.0 meters (7.5% of the completed route)", 7.5),
              ev(InfractionKind::VehicleBlocked, "Agent got blocked at (x=1.25, y=-3.5, z=0.0)"),
              ev(InfractionKind::YieldEmergency, "Agent failed to yield to an emergency vehicle", 0, 1)};
  r.events[0].other_id = "";
  r.events[1].other_id = "x";
  auto j = to_json(r);
  EXPECT_EQ(keys(j).back(), "criticvla");
  EXPECT_EQ(keys(j["criticvla"]),
            (std::vector<std::string>{"suite", "route_index", "scenario_type", "seed", "agent",
                                      "config_hash", "end", "efficiency", "comfort", "ticks",
                                      "attempt", "route_points", "first_junction_point", "code_version", "events",
                                      "agent_stats", "wall_time"}));
  EXPECT_EQ(keys(j["criticvla"]["events"][0]),
            (std::vector<std::string>{"kind", "time", "x", "y", "other_id", "value", "source",
                                      "message"}));
  EXPECT_EQ(j["status"], "Failed - Agent got blocked");

  // Through text, both JSON flavours.
  std::string text = j.dump(4);
  auto back = record_from_json(nlohmann::json::parse(text));
  ASSERT_TRUE(back.is_ok()) << back.message();
  EXPECT_EQ(to_json(*back).dump(4), text);
  auto back2 = record_from_json(nlohmann::ordered_json::parse(text));
  ASSERT_TRUE(back2.is_ok()) << back2.message();
  EXPECT_EQ(back2->seed, r.seed);
  EXPECT_EQ(back2->end, RouteEnd::Blocked);
  EXPECT_EQ(back2->events.size(), 3u);
  EXPECT_EQ(back2->events[2].source, 1);
  EXPECT_DOUBLE_EQ(back2->events[0].value, 7.5);
  EXPECT_DOUBLE_EQ(back2->route_completion, 45.67);
  EXPECT_EQ(back2->agent_stats["steps"], 1225);
  EXPECT_EQ(back2->attempt, 2);
  EXPECT_EQ(back2->wall_time, r.wall_time);
}

TEST(RouteRecordJson, RoundTripOfASuccessfulRoute) {
  RouteRecord r = base_record();
  r.route_completion = 100;
  r.end = RouteEnd::Completed;
  r.weather_id = "3";
  r.events = {ev(InfractionKind::MinSpeed, "Average speed is 100% of the surrounding traffic's one", 100)};
  std::string text = to_json(r).dump();
  auto back = record_from_json(nlohmann::json::parse(text));
  ASSERT_TRUE(back.is_ok()) << back.message();
  EXPECT_EQ(back->weather_id, "3");
  EXPECT_EQ(back->status(), "Completed");
  EXPECT_TRUE(back->success());
  EXPECT_EQ(to_json(*back).dump(), text);
}

TEST(RouteRecordJson, ValidationNamesTheField) {
  RouteRecord r = base_record();
  r.route_completion = 12.5;
  r.end = RouteEnd::TickCap;
  r.events = {ev(InfractionKind::CollisionLayout, "wall")};
  const nlohmann::json good = nlohmann::json::parse(to_json(r).dump());
  auto expect_error = [&](nlohmann::json j, const std::string& field) {
    auto res = record_from_json(j);
    ASSERT_FALSE(res.is_ok()) << field;
    EXPECT_NE(res.message().find(field), std::string::npos) << res.message();
    EXPECT_EQ(res.message().find('\n'), std::string::npos);
  };
  ASSERT_TRUE(record_from_json(good).is_ok());
  {
    auto j = good;
    j["criticvla"].erase("seed");
    expect_error(j, "criticvla.seed");
  }
  {
    auto j = good;
    j["criticvla"]["seed"] = -1;
    expect_error(j, "criticvla.seed");
  }
  {
    auto j = good;
    j["status"] = 3;
    expect_error(j, "'status'");
  }
  {
    auto j = good;
    j["status"] = "Perfect";
    expect_error(j, "'status'");
  }
  {
    auto j = good;
    j["num_infractions"] = 4;
    expect_error(j, "num_infractions");
  }
  {
    auto j = good;
    j["infractions"].erase("red_light");
    expect_error(j, "infractions.red_light");
  }
  {
    auto j = good;
    j["infractions"]["collisions_layout"] = {"other text"};
    expect_error(j, "infractions.collisions_layout");
  }
  {
    auto j = good;
    j["scores"]["score_composed"] = 99.0;
    expect_error(j, "scores.score_composed");
  }
  {
    auto j = good;
    j["criticvla"]["events"][0]["kind"] = "collisions";
    expect_error(j, "criticvla.events[0].kind");
  }
  {
    auto j = good;
    j["criticvla"]["events"][0].erase("time");
    expect_error(j, "criticvla.events[0].time");
  }
  {
    auto j = good;
    j["criticvla"]["end"] = "finished";
    expect_error(j, "criticvla.end");
  }
  {
    auto j = good;
    j["route_id"] = "RouteScenario_4_rep0";
    expect_error(j, "route_id");
  }
  {
    auto j = good;
    j.erase("criticvla");
    expect_error(j, "criticvla");
  }
  {
    auto j = good;
    j["weather_id"] = 5;
    expect_error(j, "weather_id");
  }
  EXPECT_FALSE(record_from_json(nlohmann::json::array()).is_ok());
}

TEST(RouteRecord, MakeRecordFromCriteria) {
  LaneMap map;
  Lane l;
  l.id = "E0_0";
  l.shape = Polyline({{-50, 0}, {300, 0}});
  map.add(l);
  map.build();
  std::vector<DensePoint> pts;
  for (int i = 0; i <= 100; ++i) {
    DensePoint d;
    d.p = Vec2(i, 0);
    pts.push_back(d);
  }
  DenseRoute route(pts);
  RouteCriteria c(route, map);
  for (int k = 1; k <= 40; ++k) {
    CriteriaTick t;
    t.tick = k;
    t.game_time = k * 0.05;
    t.ego.position = Vec2(k + 0.5, 0);
    t.ego.speed = 5.0;
    t.ego.velocity = Vec2(5.0, 0);
    t.background_count = 1;
    t.background_mean_speed = 10.0;
    if (k == 10) t.contacts = {{"12", "vehicle.car"}};
    c.tick(t);
  }
  c.finish(RouteEnd::TickCap, 2.0);
  RouteRecord base = base_record();
  base.duration_system = 3.25;
  RouteRecord r = make_record(c, base);
  EXPECT_EQ(r.end, RouteEnd::TickCap);
  EXPECT_DOUBLE_EQ(r.route_completion, 40.0);
  EXPECT_DOUBLE_EQ(r.route_length, 100.0);
  EXPECT_EQ(r.ticks, 40);
  EXPECT_DOUBLE_EQ(r.duration_game, 2.0);
  EXPECT_DOUBLE_EQ(r.duration_system, 3.25);
  EXPECT_EQ(r.scenario_name, "Accident_1");
  EXPECT_DOUBLE_EQ(r.efficiency, 50.0);  // 6 checkpoints of 50 %, no final one at 40 %
  EXPECT_EQ(r.messages(InfractionKind::MinSpeed).size(), 6u);
  EXPECT_EQ(r.messages(InfractionKind::CollisionVehicle).size(), 1u);
  EXPECT_EQ(r.status(), "Failed - TickRuntime");
  EXPECT_DOUBLE_EQ(r.penalty(), 0.6);
  EXPECT_EQ(r.score(), 24.0);
  EXPECT_EQ(r.num_infractions(), 7);
  EXPECT_FALSE(r.success());
}
