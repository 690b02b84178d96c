// criticvla bench: speed numbers for the README, from commands anyone can rerun.
#include <iostream>

#include "apps/commands.h"
#include "bench/sim_bench.h"

namespace cvla::app {

void add_bench_commands(CLI::App& app) {
  auto* bench = app.add_subcommand("bench", "Benchmarks (numbers, not tests)");
  bench->require_subcommand(1);
  auto* sim = bench->add_subcommand("sim", "Microseconds per tick for SUMO, Box2D, sensors and criteria (~30 vehicles)");
  auto o = std::make_shared<SimBenchOptions>();
  sim->add_option("--ticks", o->ticks, "Ticks to measure")->check(CLI::Range(10, 100000));
  sim->add_option("--seed", o->seed, "Seed");
  sim->add_flag("!--no-camera", o->camera, "Skip the camera render");
  sim->callback([o] {
    auto r = run_sim_bench(*o);
    if (!r) return fail(kExitFailed, r.message());
    std::cout << r->to_text();
  });
}

}  // namespace cvla::app
