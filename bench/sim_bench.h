// `criticvla bench sim`: microseconds per tick of each part of the closed loop on a route with
// about 30 vehicles, medians over the run. Numbers, never assertions.
#pragma once
#include <string>

#include "core/status.h"

namespace cvla {

struct SimBenchOptions {
  int ticks = 2000;
  uint64_t seed = 0;
  std::string cache_dir;
  bool camera = true;
};

struct SimBenchResult {
  int ticks = 0;
  double mean_vehicles = 0;
  // medians, microseconds per tick
  double sumo = 0, world_sync = 0, box2d = 0, sensors = 0, criteria = 0, agent = 0, total = 0;
  double total_p90 = 0;
  double realtime_factor = 0;  // simulated seconds per wall second, agent included
  std::string to_text() const;
};

Result<SimBenchResult> run_sim_bench(const SimBenchOptions& opt);

}  // namespace cvla
