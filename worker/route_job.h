// One route job: suite + index + seed + agent + settings -> the route record. This is what a
// worker process runs; `criticvla route run` runs exactly one.
#pragma once
#include <map>
#include <string>

#include "core/status.h"
#include "sim/route_record.h"
#include "sim/route_runner.h"

namespace cvla {

struct RouteJob {
  std::string suite;
  int route = 0;
  uint64_t seed = 0;
  std::string agent = "cruise";
  std::map<std::string, std::string> settings;  // --set overrides of the route's own settings
  int attempt = 1;
  std::string cache_dir;  // empty: default_cache_dir()
};

// Bad input (unknown suite, route, agent, sim setting) is an error Status; anything that goes
// wrong once the route runs is a record with a Failed status.
// sim.collect.* settings (engine/dataset/collector.h) make the job a CriticDrive collection: the
// expert's frames go to one shard <sim.collect.dir>/<suite>_r<route>_s<seed>[_<variant>].h5,
// written atomically after the route; agent_stats gets collect_frames, collect_perturbations and
// collect_file, and a shard that cannot be written makes the record "Failed - Simulation crashed".
Result<RouteRecord> run_route_job(const RouteJob& job,
                                  const std::function<void(const World&, const SensorFrame&, const AgentOutput*)>& on_tick = {});

}  // namespace cvla
