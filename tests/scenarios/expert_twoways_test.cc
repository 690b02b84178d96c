// The privileged expert on the b2d220 two-way overtaking routes (seed 0, real SUMO and Box2D): it
// passes the site through the oncoming lane, where the B-oncoming stream stops for it, and gets
// back into its lane before it meets the stream's cars nose to nose.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include "scenarios/b2d_routes.h"
#include "tests/scenarios/expert_routes.h"

using namespace cvla;

using cvla::testing::collisions;

namespace {
RouteRecord run_expert(int idx) { return cvla::testing::run_expert_route(idx); }
}  // namespace

// AccidentTwoWays: the stream's first car meets the ego out in its lane on three of the five
// routes (before, the ego braked there and both stood nose to nose until the tick cap).
TEST(ExpertTwoWays, AccidentTwoWaysRoutesCompleteWithoutACollision) {
  for (int idx : b2d220_indices_of("AccidentTwoWays")) {
    RouteRecord r = run_expert(idx);
    EXPECT_EQ(r.end, RouteEnd::Completed) << idx << " " << r.status();
    EXPECT_EQ(collisions(r), 0) << idx;
  }
}

// VehicleOpensDoorTwoWays: the open door leaves room to pass with a lean of a few centimetres
// over the centre line; the stream (one car every 30-98 m) keeps to its lane and never leaves the
// whole oncoming lane free (before, 73 and 178 waited behind the door until the tick cap).
TEST(ExpertTwoWays, VehicleOpensDoorTwoWaysRoutesCompleteWithoutACollision) {
  for (int idx : b2d220_indices_of("VehicleOpensDoorTwoWays")) {
    RouteRecord r = run_expert(idx);
    EXPECT_EQ(r.end, RouteEnd::Completed) << idx << " " << r.status();
    EXPECT_EQ(collisions(r), 0) << idx;
  }
}

// Every route of the four B-oncoming types succeeds (Completed, no infraction but min-speed): the
// overtake starts from the waiting point, after the scenario has lifted its wrong-lane check
// (before, 6 and 36 pulled out on their way there and were counted 1-2 m in the wrong lane).
// HazardAtSideLaneTwoWays (moving cyclists, passed on the move) completes without a collision.
TEST(ExpertTwoWays, StreamTypesSucceedAndCyclistsArePassedWithoutACollision) {
  for (const char* type : {"AccidentTwoWays", "ParkedObstacleTwoWays", "ConstructionObstacleTwoWays",
                           "VehicleOpensDoorTwoWays"})
    for (int idx : b2d220_indices_of(type)) {
      RouteRecord r = run_expert(idx);
      EXPECT_TRUE(r.success()) << type << " " << idx << " " << r.status() << " " << r.score();
    }
  for (int idx : b2d220_indices_of("HazardAtSideLaneTwoWays")) {
    RouteRecord r = run_expert(idx);
    EXPECT_EQ(r.end, RouteEnd::Completed) << idx << " " << r.status();
    EXPECT_EQ(collisions(r), 0) << idx;
  }
}
