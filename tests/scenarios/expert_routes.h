// Shared by the expert's route tests: one b2d220 route driven by the expert (seed 0, real SUMO
// and Box2D, no camera), and its collision count.
#pragma once
#include <gtest/gtest.h>

#include "tests/scenarios/net_cache.h"
#include "worker/route_job.h"

namespace cvla::testing {

inline RouteRecord run_expert_route(int idx) {
  RouteJob job;
  job.suite = "b2d220";
  job.route = idx;
  job.agent = "expert";
  job.settings = {{"sim.camera", "off"}};
  job.cache_dir = scenario_net_cache();
  auto r = run_route_job(job);
  EXPECT_TRUE(r.is_ok()) << idx << ": " << r.message();
  return r.is_ok() ? *r : RouteRecord();
}

inline int collisions(const RouteRecord& r) {
  int n = 0;
  for (const auto& e : r.events)
    n += e.kind == InfractionKind::CollisionVehicle || e.kind == InfractionKind::CollisionLayout ||
         e.kind == InfractionKind::CollisionPedestrian;
  return n;
}

}  // namespace cvla::testing
