// criticvla bench scenarios: wall-clock seconds per route for the privileged expert over a suite
// (b2d220 by default), one seed: mean, median and max, one line per number, or --json.
//
//   criticvla bench scenarios [--suite b2d220] [--seed 0] [--routes N] [--no-camera] [--json]
//
// Each route runs as `criticvla route run` runs it (camera on unless --no-camera), in this
// process, one after the other; the clock covers building the route, SUMO and the drive. The
// numbers are timings, not test results.
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <iostream>
#include <nlohmann/json.hpp>

#include "apps/commands.h"
#include "scenarios/suite.h"
#include "worker/route_job.h"

namespace cvla::app {

void add_bench_scenarios_command(CLI::App& app) {
  auto* bench = app.get_subcommand("bench");  // add_bench_commands ran first (main.cc)
  auto* cmd = bench->add_subcommand("scenarios", "Wall seconds per route for the expert over a suite (mean, median, max)");
  struct Opts {
    std::string suite = "b2d220", agent = "expert";
    uint64_t seed = 0;
    int routes = -1;
    bool json = false, camera = true;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("--suite", o->suite, "Suite (default b2d220)");
  cmd->add_option("--agent", o->agent, "Agent (default expert)");
  cmd->add_option("--seed", o->seed, "Seed of every route (default 0)");
  cmd->add_option("--routes", o->routes, "Only the first N routes (default: all)")->check(CLI::Range(1, 100000));
  cmd->add_flag("!--no-camera", o->camera, "Skip the camera render (the expert does not use it)");
  cmd->add_flag("--json", o->json, "Print {suite, agent, seed, routes, mean_s, median_s, max_s, max_route}");
  cmd->callback([o] {
    int size = -1;
    for (const auto& s : list_suites())
      if (s.name == o->suite) size = s.size;
    if (size < 0) return fail(kExitBadInput, fmt::format("unknown suite '{}'", o->suite));
    const int n = o->routes > 0 ? std::min(o->routes, size) : size;
    std::vector<double> secs;
    int slowest = -1;
    for (int i = 0; i < n; ++i) {
      RouteJob job;
      job.suite = o->suite;
      job.route = i;
      job.seed = o->seed;
      job.agent = o->agent;
      if (!o->camera) job.settings = {{"sim.camera", "off"}};
      auto t0 = std::chrono::steady_clock::now();
      auto rec = run_route_job(job);
      double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (!rec) return fail(kExitBadInput, fmt::format("route {}: {}", i, rec.message()));
      if (secs.empty() || dt > *std::max_element(secs.begin(), secs.end())) slowest = i;
      secs.push_back(dt);
    }
    if (secs.empty()) return fail(kExitBadInput, "no routes");
    std::vector<double> sorted = secs;
    std::sort(sorted.begin(), sorted.end());
    const size_t m = sorted.size();
    const double median = m % 2 ? sorted[m / 2] : 0.5 * (sorted[m / 2 - 1] + sorted[m / 2]);
    double mean = 0;
    for (double s : secs) mean += s;
    mean /= static_cast<double>(m);
    if (o->json) {
      nlohmann::json j = {{"suite", o->suite},   {"agent", o->agent},   {"seed", o->seed},
                          {"routes", n},         {"mean_s", mean},      {"median_s", median},
                          {"max_s", sorted.back()}, {"max_route", slowest}};
      std::cout << j.dump(2) << std::endl;
    } else {
      std::cout << fmt::format("routes    {} ({} agent {}, seed {})\n", n, o->suite, o->agent, o->seed)
                << fmt::format("mean_s    {:.3f}\n", mean) << fmt::format("median_s  {:.3f}\n", median)
                << fmt::format("max_s     {:.3f} (route {})\n", sorted.back(), slowest);
    }
  });
}

}  // namespace cvla::app
