// The privileged expert before the B-flow junction streams of b2d220 (seed 0, real SUMO and
// Box2D), and the privileged futures it reads: SUMO vehicles are forecast along their route's
// lanes through the junction, so a stream that turns into our exit road is seen as joining it.
#include <gtest/gtest.h>
#include <libsumo/libsumo.h>

#include <cmath>

#include "engine/cruise_agent.h"
#include "scenarios/b2d_routes.h"
#include "scenarios/suite.h"
#include "sim/criteria.h"
#include "sim/world.h"
#include "tests/scenarios/state_frame.h"
#include "tests/scenarios/expert_routes.h"

using namespace cvla;
using cvla::testing::collisions;

// Route 210 (SignalizedJunctionLeftTurnEnterFlow): the stream comes from the N arm and turns
// right into the W road. While a stream car is still on its approach lane (not yet in the
// junction), its futures already turn with it (before, they ran straight past the lane's end),
// and they are continuous: one step apart is the car's speed times 0.25 s.
TEST(PrivilegedFutures, SumoVehiclesAreForecastAlongTheirRouteThroughTheJunction) {
  auto def = make_route("b2d220", 210, 0);
  ASSERT_TRUE(def.is_ok()) << def.message();
  World w;
  ASSERT_TRUE(w.load(def->setup, 0, cvla::testing::scenario_net_cache()).is_ok());
  RouteCriteria crit(w.route(), w.lanes());
  auto hooks = def->make_hooks ? def->make_hooks() : nullptr;
  if (hooks) {
    ASSERT_TRUE(hooks->on_start(w, crit).is_ok());
  }
  CruiseAgent agent;  // drives up to the trigger, which starts the stream
  AgentContext ctx;
  ctx.route = &w.route();
  ASSERT_TRUE(agent.setup(ctx).is_ok());
  Control control;
  int turning_seen = 0, checked = 0;
  for (int tick = 0; tick < 1200 && turning_seen == 0; ++tick) {
    ASSERT_TRUE(w.step(control).is_ok());
    const SensorFrame f = cvla::testing::state_frame(w);
    auto out = agent.step(f, nullptr);
    ASSERT_TRUE(out.is_ok());
    control = out->control;
    if (hooks) {
      ASSERT_TRUE(hooks->on_tick(w, crit).is_ok());
    }
    crit.tick(w.criteria_tick());
    const PrivilegedSnapshot snap = w.snapshot(true);
    for (const auto& a : snap.actors) {
      if (a.id.rfind("sc_flow", 0) != 0 || a.speed < 5.0) continue;
      ASSERT_EQ(a.future.size(), static_cast<size_t>(kFutureSteps));
      const std::string lane = libsumo::Vehicle::getLaneID(a.id);
      if (lane.empty() || lane[0] == ':') continue;  // in the junction already
      ++checked;
      for (size_t k = 1; k < a.future.size(); ++k)
        EXPECT_NEAR((a.future[k].center - a.future[k - 1].center).norm(), a.speed * kFutureDt, 0.3)
            << a.id << " step " << k;
      if (std::abs(wrap_angle(a.future.back().yaw - a.box.yaw)) > 1.2) ++turning_seen;
    }
  }
  EXPECT_GT(turning_seen, 0) << "no stream car on its approach lane was forecast through its turn ("
                             << checked << " looked at)";
}

// Dense crossing streams (left turns across an oncoming B-flow of 8-11 m/s with gaps of 15-30 m):
// the expert waits with a run-up before the conflict zone and, after a long wait, accepts a gap
// with the committed margins; these three completed only by timing out before.
TEST(ExpertJunctionStreams, DenseCrossingStreamsAreCrossedInAGap) {
  for (int idx : {12, 106, 198}) {
    RouteRecord r = cvla::testing::run_expert_route(idx);
    EXPECT_TRUE(r.success()) << idx << " " << r.status() << " " << r.score();
    EXPECT_EQ(collisions(r), 0) << idx;
  }
}

// Streams that turn into our exit road are merges, not crossings: no tight margins and no run-up
// there (with them, and the stream forecast straight on, 210 and 219 were hit from behind).
TEST(ExpertJunctionStreams, StreamsEnteringOurExitRoadAreJoinedWithoutACollision) {
  for (int idx : {210, 219}) {
    RouteRecord r = cvla::testing::run_expert_route(idx);
    EXPECT_EQ(r.end, RouteEnd::Completed) << idx << " " << r.status();
    EXPECT_EQ(collisions(r), 0) << idx;
  }
}

// Background cars brake for the ego standing in their course, as CARLA's traffic manager does
// (SUMO does not see the externally moved ego as a foe inside a junction): on route 29 (a left
// turn from a stop sign) and 136 (InterurbanActorFlow) the expert was hit by background cars
// with the right of way that drove on into it; now neither route has a collision.
TEST(BackgroundYield, BackgroundCarsDoNotDriveIntoTheEgoInTheirCourse) {
  for (int idx : {29, 136}) {
    RouteRecord r = cvla::testing::run_expert_route(idx);
    EXPECT_EQ(collisions(r), 0) << idx << " " << r.status();
  }
}

// A left turner waiting inside the junction leaves room for a crossing turn: on route 29 (our
// left turn from a stop sign) a background car turning left from the major road waited, at
// SUMO's default waiting point, with its nose in our way out while SUMO held it for us; the
// expert stood for the rest of the route (blocked, 32.8). With the waiting points computed for a
// wider car (netconvert's internal-junctions.vehicle-width) the route completes.
TEST(ExpertJunctionStreams, LeftTurnersWaitingInsideTheJunctionLeaveRoomForACrossingTurn) {
  RouteRecord r = cvla::testing::run_expert_route(29);
  EXPECT_EQ(r.end, RouteEnd::Completed) << r.status() << " " << r.score();
  EXPECT_EQ(collisions(r), 0);
}
