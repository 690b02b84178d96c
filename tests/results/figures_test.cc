// Per-route rules read from a record: the penalty product of mixed events, the outside-lanes
// proportion, success (only min-speed entries allowed), Completed vs Perfect, efficiency's drop
// of values over 1000, and the one-line validation errors — each on both sides of its boundary.
#include "results/figures.h"

#include <gtest/gtest.h>

#include <cmath>

#include "records.h"

using namespace cvla;
using cvla::testing::Rec;
using cvla::testing::record;

namespace {
std::array<int, kB2dInfractionKinds> counts(std::map<int, int> m) {
  std::array<int, kB2dInfractionKinds> c{};
  for (auto [k, v] : m) c[k] = v;
  return c;
}
RouteFigures figs(const nlohmann::json& j) {
  auto f = route_figures(j);
  EXPECT_TRUE(f.is_ok()) << f.message();
  return f.is_ok() ? *f : RouteFigures();
}
std::string error_of(const nlohmann::json& j) {
  auto f = route_figures(j);
  EXPECT_FALSE(f.is_ok());
  std::string m = f.message();
  EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  return m;
}
}  // namespace

TEST(Penalty, ProductOfMixedEvents) {
  // One of each factor, two vehicle hits, 10 % outside lanes.
  auto c = counts({{kCollisionsPedestrian, 1},
                   {kCollisionsVehicle, 2},
                   {kCollisionsLayout, 1},
                   {kRedLight, 1},
                   {kStopInfraction, 1},
                   {kScenarioTimeouts, 1},
                   {kYieldEmergency, 1},
                   {kOutsideRouteLanes, 1},
                   {kMinSpeedInfractions, 20},
                   {kRouteDev, 1},
                   {kVehicleBlocked, 1},
                   {kRouteTimeout, 1}});
  double want = 0.5 * 0.6 * 0.6 * 0.65 * 0.7 * 0.8 * 0.7 * 0.7 * 0.9;
  EXPECT_NEAR(penalty_product(c, 10.0), want, 1e-15);
  // Min speed, deviation, blocked and route timeout carry no factor.
  EXPECT_EQ(
      penalty_product(
          counts({{kMinSpeedInfractions, 21}, {kRouteDev, 1}, {kVehicleBlocked, 1}, {kRouteTimeout, 2}}),
          0.0),
      1.0);
  // Each factor alone, and its square for a repeated event (e.g. the double counted collision).
  EXPECT_DOUBLE_EQ(penalty_product(counts({{kCollisionsPedestrian, 1}}), 0), 0.5);
  EXPECT_DOUBLE_EQ(penalty_product(counts({{kCollisionsVehicle, 2}}), 0), 0.36);
  EXPECT_DOUBLE_EQ(penalty_product(counts({{kCollisionsLayout, 1}}), 0), 0.65);
  EXPECT_DOUBLE_EQ(penalty_product(counts({{kRedLight, 1}}), 0), 0.7);
  EXPECT_DOUBLE_EQ(penalty_product(counts({{kStopInfraction, 1}}), 0), 0.8);
  EXPECT_DOUBLE_EQ(penalty_product(counts({{kScenarioTimeouts, 1}}), 0), 0.7);
  EXPECT_DOUBLE_EQ(penalty_product(counts({{kYieldEmergency, 1}}), 0), 0.7);

  // Through a record: the mixed record is accepted and its figures carry the product.
  Rec r;
  r.events = {
      {"collisions_pedestrian", 1}, {"collisions_vehicle", 2}, {"red_light", 1}, {"stop_infraction", 1}};
  r.outside_pct = 10;
  RouteFigures f = figs(record(r));
  EXPECT_NEAR(f.penalty, 0.5 * 0.36 * 0.7 * 0.8 * 0.9, 1e-6);
  EXPECT_NEAR(f.score, 100 * 0.5 * 0.36 * 0.7 * 0.8 * 0.9, 1e-4);
  EXPECT_EQ(f.counts[kCollisionsVehicle], 2);
  EXPECT_EQ(f.num_infractions, 1 + 2 + 1 + 1 + 1 + 2);
}

TEST(Penalty, OutsideLanesProportion) {
  EXPECT_DOUBLE_EQ(penalty_product(counts({{kOutsideRouteLanes, 1}}), 25.0), 0.75);
  EXPECT_DOUBLE_EQ(penalty_product(counts({{kOutsideRouteLanes, 1}}), 0.01), 0.9999);
  EXPECT_DOUBLE_EQ(penalty_product(counts({{kOutsideRouteLanes, 1}}), 100.0), 0.0);
  // Without the entry the percentage has no effect.
  EXPECT_DOUBLE_EQ(penalty_product(counts({}), 25.0), 1.0);
  double m = 0, pct = 0;
  ASSERT_TRUE(parse_outside_lanes(
      "Agent went outside its route lanes for about 29.0 meters (19.46% of the completed route)", &m, &pct));
  EXPECT_DOUBLE_EQ(m, 29.0);
  EXPECT_DOUBLE_EQ(pct, 19.46);
  EXPECT_FALSE(parse_outside_lanes("Agent went outside its route lanes", &m, &pct));

  // Imported record (no criticvla): the percentage comes from the message.
  Rec r;
  r.outside_pct = 12.5;
  r.outside_m = 125;
  r.criticvla = false;
  RouteFigures f = figs(record(r));
  EXPECT_DOUBLE_EQ(f.outside_lanes_pct, 12.5);
  EXPECT_DOUBLE_EQ(f.outside_lanes_m, 125);
  EXPECT_NEAR(f.penalty, 0.875, 1e-12);
  // A real record: the exact percentage from criticvla.events, the rounded one in the message.
  RouteFigures real = figs(cvla::testing::real_record(11));
  EXPECT_EQ(real.counts[kOutsideRouteLanes], 1);
  EXPECT_DOUBLE_EQ(real.outside_lanes_m, 29.0);
  EXPECT_NEAR(real.outside_lanes_pct, 19.46, 0.005);
  EXPECT_NEAR(1 - real.outside_lanes_pct / 100, real.penalty, 1e-6);
}

TEST(Penalty, RecordWhosePenaltyDisagreesWithItsListsIsRefused) {
  Rec r;
  r.events = {{"collisions_vehicle", 1}};
  nlohmann::json j = record(r);
  j["scores"]["score_penalty"] = 0.6 + 0.00009;  // within the 1e-4 tolerance of rounding
  j["scores"]["score_composed"] = 60.009;
  EXPECT_TRUE(route_figures(j).is_ok());
  j["scores"]["score_penalty"] = 0.6 + 0.0002;  // beyond it
  j["scores"]["score_composed"] = 60.02;
  EXPECT_NE(error_of(j).find("score_penalty"), std::string::npos);
  // score_composed must be RC x P.
  j = record(r);
  j["scores"]["score_composed"] = 61.0;
  EXPECT_NE(error_of(j).find("score_composed"), std::string::npos);
}

TEST(Success, OnlyMinSpeedEntriesStillSucceed) {
  Rec r;  // Completed, 2 min-speed entries
  RouteFigures f = figs(record(r));
  EXPECT_EQ(f.status, "Completed");
  EXPECT_TRUE(f.success);
  // One entry in any other list fails it, whatever the list.
  for (const char* key : {"collisions_layout", "collisions_pedestrian", "collisions_vehicle", "red_light",
                          "stop_infraction", "yield_emergency_vehicle_infractions", "scenario_timeouts",
                          "route_dev", "vehicle_blocked", "route_timeout"}) {
    Rec bad;
    bad.events = {{key, 1}};
    RouteFigures g = figs(record(bad));
    EXPECT_EQ(g.status, "Completed") << key;
    EXPECT_FALSE(g.success) << key;
  }
  Rec lanes;
  lanes.outside_pct = 0.01;
  EXPECT_FALSE(figs(record(lanes)).success);
}

TEST(Success, CompletedVersusPerfectVersusFailed) {
  Rec perfect;
  perfect.min_speed = {};
  RouteFigures p = figs(record(perfect));
  EXPECT_EQ(p.status, "Perfect");
  EXPECT_TRUE(p.success);
  EXPECT_EQ(p.efficiency, -1);  // no min-speed entries: no efficiency value

  Rec almost;
  almost.rc = 99.99;  // one step short of 100: Failed, whatever else
  RouteFigures f = figs(record(almost));
  EXPECT_EQ(f.status, "Failed - TickRuntime");
  EXPECT_FALSE(f.success);

  // A "Perfect" with an infraction, a Completed below 100 and a Failed at 100 are refused.
  nlohmann::json j = record(Rec());
  j["status"] = "Perfect";
  EXPECT_NE(error_of(j).find("Perfect"), std::string::npos);
  j = record(almost);
  j["status"] = "Completed";
  EXPECT_NE(error_of(j).find("score_route"), std::string::npos);
  j = record(Rec());
  j["status"] = "Failed";
  EXPECT_NE(error_of(j).find("status"), std::string::npos);
}

TEST(Efficiency, DropsValuesAboveOneThousandKeepsOneThousand) {
  Rec r;
  r.min_speed = {1000.01, 50};
  EXPECT_DOUBLE_EQ(figs(record(r)).efficiency, 50);
  r.min_speed = {1000, 50};
  EXPECT_DOUBLE_EQ(figs(record(r)).efficiency, 525);
  r.min_speed = {1000.01};  // all dropped: no value (the tool divides by zero)
  EXPECT_EQ(figs(record(r)).efficiency, -1);
  r.min_speed = {120, 80, 100};
  EXPECT_DOUBLE_EQ(figs(record(r)).efficiency, 100);
}

TEST(Validation, OneLineErrorsNameTheField) {
  nlohmann::json j = record(Rec());
  j.erase("scores");
  EXPECT_NE(error_of(j).find("field 'scores' is missing"), std::string::npos);
  j = record(Rec());
  j["status"] = "Failed - Agent exploded";
  EXPECT_NE(error_of(j).find("not a Bench2Drive status"), std::string::npos);
  j["status"] = "Started";  // never written out by Bench2Drive
  EXPECT_NE(error_of(j).find("not a Bench2Drive status"), std::string::npos);
  j = record(Rec());
  j["route_id"] = "Route_3";
  EXPECT_NE(error_of(j).find("RouteScenario_<id>_rep<k>"), std::string::npos);
  j = record(Rec());
  j["infractions"].erase("red_light");
  EXPECT_NE(error_of(j).find("infractions.red_light"), std::string::npos);
  j = record(Rec());
  j["infractions"]["speeding"] = nlohmann::json::array();
  EXPECT_NE(error_of(j).find("not a Bench2Drive infraction key"), std::string::npos);
  j = record(Rec());
  j["num_infractions"] = 5;
  EXPECT_NE(error_of(j).find("num_infractions"), std::string::npos);
  j = record(Rec());
  j["scores"]["score_route"] = "100";
  EXPECT_NE(error_of(j).find("scores.score_route' must be a finite number"), std::string::npos);
  j = record(Rec());
  j["infractions"]["min_speed_infractions"].push_back("Average speed is fast");
  j["num_infractions"] = j["num_infractions"].get<int>() + 1;
  EXPECT_NE(error_of(j).find("without a percentage"), std::string::npos);
  EXPECT_EQ(error_of(nlohmann::json::array()), "route record: not a JSON object");
}

TEST(Figures, ScenarioTypeFromOurObjectOrTheNamePrefix) {
  Rec r;
  r.type = "T_Junction";
  EXPECT_EQ(figs(record(r)).scenario_type, "T_Junction");
  r.criticvla = false;  // imported: "T_Junction_0" -> before the last '_'
  RouteFigures f = figs(record(r));
  EXPECT_EQ(f.scenario_type, "T_Junction");
  EXPECT_FALSE(f.has_criticvla);
  EXPECT_EQ(f.comfort, -1);
  EXPECT_EQ(f.route_points, 0);
  EXPECT_EQ(f.first_junction_point, -1);
  // A real record from the binary.
  RouteFigures real = figs(cvla::testing::real_record(7));
  EXPECT_EQ(real.route_index, 7);
  EXPECT_EQ(real.scenario_type, "Smoke");
  EXPECT_EQ(real.status, "Completed");
  EXPECT_EQ(real.counts[kRedLight], 1);
  EXPECT_DOUBLE_EQ(real.penalty, 0.7);
  EXPECT_DOUBLE_EQ(real.efficiency, 100);
  EXPECT_DOUBLE_EQ(real.comfort, 0.75);
  EXPECT_EQ(real.route_points, 121);
  EXPECT_EQ(real.first_junction_point, 54);
  EXPECT_FALSE(real.success);
}

TEST(Figures, ComfortIsAFractionWithinZeroAndOne) {
  Rec r;
  r.comfort = 1.0;
  EXPECT_DOUBLE_EQ(figs(record(r)).comfort, 1.0);
  r.comfort = 0.0;
  EXPECT_DOUBLE_EQ(figs(record(r)).comfort, 0.0);
  r.comfort = -1;  // "no value" (the tool would crash on <= 2 samples)
  EXPECT_EQ(figs(record(r)).comfort, -1);
  r.comfort = 1.0001;
  EXPECT_NE(error_of(record(r)).find("criticvla.comfort' must be at most 1"), std::string::npos);
}
