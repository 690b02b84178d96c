// The smoke suite end to end: real SUMO, Box2D and criteria, driven by `cruise`. Each route's
// infraction must fire, its twin must stay clean of it, and penalties/scores follow the rules.
#include <gtest/gtest.h>

#include <cmath>

#include "scenarios/suite.h"
#include "worker/route_job.h"

using namespace cvla;

namespace {

RouteRecord run(int index, uint64_t seed = 0, std::map<std::string, std::string> sets = {}) {
  RouteJob job;
  job.suite = "smoke";
  job.route = index;
  job.seed = seed;
  job.settings = std::move(sets);
  auto r = run_route_job(job);
  EXPECT_TRUE(r.is_ok()) << r.message();
  return r.is_ok() ? *r : RouteRecord{};
}

int count(const RouteRecord& r, InfractionKind k) {
  int n = 0;
  for (const auto& e : r.events) n += e.kind == k;
  return n;
}

// Every infraction kind other than min-speed, the ones a clean route must not have.
const InfractionKind kPenalised[] = {InfractionKind::CollisionLayout, InfractionKind::CollisionPedestrian,
                                     InfractionKind::CollisionVehicle, InfractionKind::RedLight,
                                     InfractionKind::StopSign, InfractionKind::OutsideRouteLanes,
                                     InfractionKind::YieldEmergency, InfractionKind::ScenarioTimeout,
                                     InfractionKind::RouteDeviation, InfractionKind::VehicleBlocked,
                                     InfractionKind::RouteTimeout};

void expect_clean(const RouteRecord& r) {
  for (auto k : kPenalised) EXPECT_EQ(count(r, k), 0) << json_key(k) << " on " << r.scenario_name;
  EXPECT_EQ(r.status(), "Completed") << r.scenario_name;
  EXPECT_DOUBLE_EQ(r.penalty(), 1.0);
  EXPECT_DOUBLE_EQ(r.score(), 100.0);
  EXPECT_TRUE(r.success());
}

int index_of(const std::string& name) {
  for (int i = 0; i < smoke_suite_size(); ++i)
    if (make_smoke_route(i, 0).meta.scenario_name == "smoke_" + name) return i;
  ADD_FAILURE() << "no smoke route " << name;
  return 0;
}

}  // namespace

TEST(SmokeSuite, CleanRouteCompletesWithFullScore) {
  RouteRecord r = run(index_of("clean"));
  expect_clean(r);
  EXPECT_EQ(r.route_completion, 100.0);
  // Checkpoints close when progress exceeds L/20 (strictly) on a 1 m grid, so each covers
  // ceil(L/20) m: fewer than 20 plus the final one beyond 95 %. They make the route Completed,
  // not Perfect, as in Bench2Drive.
  EXPECT_GE(count(r, InfractionKind::MinSpeed), 18);
  EXPECT_LE(count(r, InfractionKind::MinSpeed), 21);
  EXPECT_GT(r.route_length, 100.0);
  EXPECT_GT(r.comfort, 0.5);
}

struct CollisionCase {
  const char* name;
  InfractionKind kind;
  double factor;
};

class SmokeCollision : public ::testing::TestWithParam<CollisionCase> {};

TEST_P(SmokeCollision, FiresOnceWithItsPenaltyAndTwinIsClean) {
  const auto& c = GetParam();
  RouteRecord r = run(index_of(c.name));
  EXPECT_EQ(count(r, c.kind), 1);
  // The car pushes into the obstacle and stays: blocked after 60 s, partial RC x penalty.
  EXPECT_EQ(r.status(), "Failed - Agent got blocked");
  EXPECT_NEAR(r.penalty(), c.factor, 1e-12);
  EXPECT_NEAR(r.score(), std::round(r.route_completion * c.factor * 1e6) / 1e6, 1e-9);
  EXPECT_FALSE(r.success());
  expect_clean(run(index_of(std::string(c.name) + "_twin")));
}

INSTANTIATE_TEST_SUITE_P(Kinds, SmokeCollision,
                         ::testing::Values(CollisionCase{"vehicle_collision", InfractionKind::CollisionVehicle, 0.6},
                                           CollisionCase{"pedestrian_collision", InfractionKind::CollisionPedestrian, 0.5},
                                           CollisionCase{"layout_collision", InfractionKind::CollisionLayout, 0.65}),
                         [](const auto& info) { return std::string(info.param.name); });

TEST(SmokeSuite, RedLightFiresOnRedOnly) {
  RouteRecord r = run(index_of("red_light"));
  EXPECT_EQ(count(r, InfractionKind::RedLight), 1);
  EXPECT_EQ(r.status(), "Completed");
  EXPECT_NEAR(r.penalty(), 0.7, 1e-12);
  EXPECT_NEAR(r.score(), 70.0, 1e-9);
  EXPECT_FALSE(r.success());
  expect_clean(run(index_of("red_light_twin")));
}

TEST(SmokeSuite, StopSignFiresUnlessTheEgoStops) {
  RouteRecord r = run(index_of("stop_sign"));
  EXPECT_EQ(count(r, InfractionKind::StopSign), 1);
  EXPECT_NEAR(r.penalty(), 0.8, 1e-12);
  EXPECT_NEAR(r.score(), 80.0, 1e-9);
  expect_clean(run(index_of("stop_sign_twin")));
}

TEST(SmokeSuite, OutsideLanesIsProportional) {
  RouteRecord r = run(index_of("outside_lanes"));
  ASSERT_EQ(count(r, InfractionKind::OutsideRouteLanes), 1);
  double pct = 0;
  for (const auto& e : r.events)
    if (e.kind == InfractionKind::OutsideRouteLanes) pct = e.value;
  EXPECT_GT(pct, 10.0);
  EXPECT_LT(pct, 40.0);
  EXPECT_NEAR(r.penalty(), 1.0 - pct / 100.0, 1e-9);
  EXPECT_EQ(r.status(), "Completed");
  expect_clean(run(index_of("outside_lanes_twin")));
}

TEST(SmokeSuite, WrongLaneCountsUnlessTheCheckIsSwitchedOff) {
  RouteRecord r = run(index_of("wrong_lane"));
  EXPECT_EQ(count(r, InfractionKind::OutsideRouteLanes), 1);
  EXPECT_LT(r.penalty(), 0.9);
  expect_clean(run(index_of("wrong_lane_twin")));
}

TEST(SmokeSuite, DeviationEndsTheRouteWithoutPenalty) {
  RouteRecord r = run(index_of("route_deviation"));
  EXPECT_EQ(count(r, InfractionKind::RouteDeviation), 1);
  EXPECT_EQ(r.status(), "Failed - Agent deviated from the route");
  EXPECT_LT(r.route_completion, 60.0);
  // Only the off-lane part lowers P; the deviation itself has no factor.
  double pct = 0;
  for (const auto& e : r.events)
    if (e.kind == InfractionKind::OutsideRouteLanes) pct = e.value;
  EXPECT_NEAR(r.penalty(), 1.0 - pct / 100.0, 1e-9);
  // 12 m off the route is off-lane but inside the 15 m safe band: not deviated.
  RouteRecord t = run(index_of("route_deviation_twin"));
  EXPECT_EQ(count(t, InfractionKind::RouteDeviation), 0);
  EXPECT_EQ(t.status(), "Completed");
  EXPECT_EQ(count(t, InfractionKind::OutsideRouteLanes), 1);
}

TEST(SmokeSuite, BlockedAfterSixtySecondsNotAfterFiftyFive) {
  RouteRecord r = run(index_of("blocked"));
  EXPECT_EQ(count(r, InfractionKind::VehicleBlocked), 1);
  EXPECT_EQ(r.status(), "Failed - Agent got blocked");
  EXPECT_EQ(r.route_completion, 0.0);
  EXPECT_NEAR(r.duration_game, 60.05, 0.051);
  expect_clean(run(index_of("blocked_twin")));
}

TEST(SmokeSuite, MinSpeedRecordsEveryCheckpointAndFeedsEfficiency) {
  RouteRecord r = run(index_of("min_speed"));
  EXPECT_GE(count(r, InfractionKind::MinSpeed), 18);
  EXPECT_GT(r.efficiency, 25.0);  // 4 m/s beside ~9.7 m/s traffic
  EXPECT_LT(r.efficiency, 60.0);
  expect_clean(r);  // min-speed has no penalty and does not spoil success
  RouteRecord t = run(index_of("min_speed_twin"));
  EXPECT_GE(count(t, InfractionKind::MinSpeed), 18);
  for (const auto& e : t.events)
    if (e.kind == InfractionKind::MinSpeed) {
      EXPECT_EQ(e.value, 100.0);  // no background: exactly 100
    }
  EXPECT_DOUBLE_EQ(t.efficiency, 100.0);
}

TEST(SmokeSuite, EmergencyVehicleMustBeLetThrough) {
  RouteRecord r = run(index_of("yield_emergency"));
  EXPECT_EQ(count(r, InfractionKind::YieldEmergency), 1);
  EXPECT_NEAR(r.penalty(), 0.7, 1e-12);
  expect_clean(run(index_of("yield_emergency_twin")));
}

TEST(SmokeSuite, ScenarioTimeoutFiresThenBlockedResumes) {
  RouteRecord r = run(index_of("scenario_timeout"));
  EXPECT_EQ(count(r, InfractionKind::ScenarioTimeout), 1);
  EXPECT_NEAR(r.penalty(), 0.7, 1e-12);
  // The blocked test was off while the scenario ran and is back on after it.
  EXPECT_EQ(r.status(), "Failed - Agent got blocked");
  expect_clean(run(index_of("scenario_timeout_twin")));
}

TEST(SmokeSuite, TickCapEndsAWaitingRouteAt4000Ticks) {
  RouteRecord r = run(index_of("tick_cap"));
  EXPECT_EQ(r.status(), "Failed - TickRuntime");
  EXPECT_EQ(r.ticks, 4000);
  EXPECT_NEAR(r.duration_game, 200.05, 1e-6);
  EXPECT_EQ(count(r, InfractionKind::VehicleBlocked), 0);
  EXPECT_EQ(count(r, InfractionKind::ScenarioTimeout), 0);  // 240 s is unreachable under the cap
  EXPECT_DOUBLE_EQ(r.penalty(), 1.0);
  EXPECT_GT(r.route_completion, 0.0);
  EXPECT_NEAR(r.score(), r.route_completion, 1e-9);
}

TEST(SmokeSuite, SameRouteAndSeedGiveByteIdenticalRecords) {
  for (int index : {index_of("clean"), index_of("pedestrian_collision"), index_of("yield_emergency")}) {
    RouteRecord a = run(index, 7), b = run(index, 7);
    a.duration_system = b.duration_system = 0;
    a.wall_time = b.wall_time = "";
    EXPECT_EQ(to_json(a).dump(), to_json(b).dump()) << index;
  }
}

TEST(SmokeSuite, SettingsOverrideTheRouteDefaults) {
  RouteRecord slow = run(index_of("clean"), 0, {{"agent.speed", "5"}});
  RouteRecord fast = run(index_of("clean"), 0);
  EXPECT_GT(slow.duration_game, fast.duration_game * 1.3);
  EXPECT_NE(slow.config_hash, fast.config_hash);
}

TEST(SmokeSuite, BadInputIsAOneLineError) {
  RouteJob job;
  job.suite = "nope";
  auto r = run_route_job(job);
  ASSERT_FALSE(r.is_ok());
  EXPECT_NE(r.message().find("unknown suite 'nope'"), std::string::npos);
  job.suite = "smoke";
  job.route = 999;
  r = run_route_job(job);
  ASSERT_FALSE(r.is_ok());
  EXPECT_NE(r.message().find("route 999 is not in suite 'smoke'"), std::string::npos);
  job.route = 0;
  job.agent = "nobody";
  r = run_route_job(job);
  ASSERT_FALSE(r.is_ok());
  EXPECT_NE(r.message().find("unknown agent 'nobody'"), std::string::npos);
  job.agent = "cruise";
  job.settings = {{"sim.warp", "9"}};
  r = run_route_job(job);
  ASSERT_FALSE(r.is_ok());
  EXPECT_NE(r.message().find("sim.warp: unknown setting of the world"), std::string::npos) << r.message();
  for (const auto& msg : {r.message()}) EXPECT_EQ(msg.find('\n'), std::string::npos);
}

TEST(SmokeSuite, BadAgentSettingFailsSetup) {
  RouteRecord r = run(index_of("clean"), 0, {{"agent.speed", "fast"}});
  EXPECT_EQ(r.status(), "Failed - Agent couldn't be set up");
  EXPECT_EQ(r.route_completion, 0.0);
}
