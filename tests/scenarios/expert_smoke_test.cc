// The privileged expert in closed loop on the smoke suite: real SUMO, Box2D and criteria.
// It must avoid what cruise hits, wait at a held red light, serve the stop sign and finish a
// clean route with full score.
#include <gtest/gtest.h>

#include "scenarios/suite.h"
#include "worker/route_job.h"

using namespace cvla;

namespace {

RouteRecord run_expert(const std::string& name, uint64_t seed = 0) {
  int index = -1;
  for (int i = 0; i < smoke_suite_size(); ++i)
    if (make_smoke_route(i, 0).meta.scenario_name == "smoke_" + name) index = i;
  EXPECT_GE(index, 0) << "no smoke route " << name;
  RouteJob job;
  job.suite = "smoke";
  job.route = index;
  job.seed = seed;
  job.agent = "expert";
  auto r = run_route_job(job);
  EXPECT_TRUE(r.is_ok()) << r.message();
  return r.is_ok() ? *r : RouteRecord{};
}

int count(const RouteRecord& r, InfractionKind k) {
  int n = 0;
  for (const auto& e : r.events) n += e.kind == k;
  return n;
}

int collisions(const RouteRecord& r) {
  return count(r, InfractionKind::CollisionVehicle) + count(r, InfractionKind::CollisionPedestrian) +
         count(r, InfractionKind::CollisionLayout);
}

}  // namespace

TEST(ExpertSmoke, CleanRouteCompletesWithSuccess) {
  RouteRecord r = run_expert("clean");
  EXPECT_EQ(r.status(), "Completed");
  EXPECT_TRUE(r.success());
  EXPECT_DOUBLE_EQ(r.score(), 100.0);
  EXPECT_EQ(r.agent, "expert");
}

class ExpertSmokeObstacle : public ::testing::TestWithParam<const char*> {};

TEST_P(ExpertSmokeObstacle, NoCollision) {
  RouteRecord r = run_expert(GetParam());
  EXPECT_EQ(collisions(r), 0) << r.scenario_name << " " << r.status();
  EXPECT_GT(r.route_completion, 20.0);  // it drove up to the obstacle
}

INSTANTIATE_TEST_SUITE_P(ExpertStoppedCarWalkerCone, ExpertSmokeObstacle,
                         ::testing::Values("vehicle_collision", "pedestrian_collision", "layout_collision"));

TEST(ExpertSmoke, WaitsAtAHeldRedLight) {
  RouteRecord r = run_expert("red_light");
  EXPECT_EQ(count(r, InfractionKind::RedLight), 0);
  EXPECT_EQ(collisions(r), 0);
  // The light never turns green: the route ends blocked (or by the tick cap) before the junction.
  EXPECT_NE(r.status(), "Completed");
  EXPECT_GT(r.route_completion, 25.0);
}

TEST(ExpertSmoke, GreenTwinDrivesThrough) {
  RouteRecord r = run_expert("red_light_twin");
  EXPECT_EQ(count(r, InfractionKind::RedLight), 0);
  EXPECT_EQ(r.status(), "Completed");
  EXPECT_TRUE(r.success());
}

TEST(ExpertSmoke, StopsAtTheStopSignAndCompletes) {
  RouteRecord r = run_expert("stop_sign");
  EXPECT_EQ(count(r, InfractionKind::StopSign), 0);
  EXPECT_EQ(collisions(r), 0);
  EXPECT_EQ(r.status(), "Completed");
  EXPECT_TRUE(r.success());
}
