#include "worker/route_job.h"

#include <fmt/format.h>

#include "engine/agents.h"
#include "scenarios/suite.h"

namespace cvla {

namespace {

// sim.* settings: how the world is sensed, not how the agent drives.
Status apply_sim_settings(const std::map<std::string, std::string>& s, RunOptions* o) {
  for (const auto& [k, v] : s) {
    if (k.rfind("sim.", 0) != 0) continue;
    auto as_int = [&](int lo, int hi, int* out) -> Status {
      char* end = nullptr;
      long x = std::strtol(v.c_str(), &end, 10);
      if (end == v.c_str() || *end || x < lo || x > hi)
        return Status::error(fmt::format("{}: '{}' is not an integer in [{}, {}]", k, v, lo, hi));
      *out = static_cast<int>(x);
      return Status::ok();
    };
    Status st;
    if (k == "sim.camera") {
      if (v != "on" && v != "off") return Status::error(fmt::format("{}: expected on or off, got '{}'", k, v));
      o->render_camera = v == "on";
    } else if (k == "sim.rear_camera") {
      if (v != "on" && v != "off") return Status::error(fmt::format("{}: expected on or off, got '{}'", k, v));
      o->sensors.rear_enabled = v == "on";
    } else if (k == "sim.camera_width") {
      st = as_int(32, 1024, &o->sensors.front.width);
      o->sensors.rear.width = o->sensors.front.width;
    } else if (k == "sim.camera_height") {
      st = as_int(32, 1024, &o->sensors.front.height);
      o->sensors.rear.height = o->sensors.front.height;
    } else if (k == "sim.max_ticks") {
      st = as_int(1, kMaxTicks, &o->max_ticks);
    } else {
      return Status::error(fmt::format("unknown setting '{}' (sim.camera, sim.rear_camera, sim.camera_width, "
                                       "sim.camera_height, sim.max_ticks)", k));
    }
    if (!st) return st;
  }
  return Status::ok();
}

}  // namespace

Result<RouteRecord> run_route_job(const RouteJob& job,
                                  const std::function<void(const World&, const SensorFrame&, const AgentOutput*)>& on_tick) {
  auto def = make_route(job.suite, job.route, job.seed);
  if (!def) return def.status();
  auto agent = make_agent(job.agent);
  if (!agent) return agent.status();
  RunOptions opt;
  opt.seed = job.seed;
  opt.agent = job.agent;
  opt.settings = def->default_settings;
  for (const auto& [k, v] : job.settings) opt.settings[k] = v;
  if (Status st = apply_sim_settings(opt.settings, &opt); !st) return st;
  opt.attempt = job.attempt;
  opt.cache_dir = job.cache_dir.empty() ? default_cache_dir() : job.cache_dir;
  opt.on_tick = on_tick;
  std::unique_ptr<ScenarioHooks> hooks = def->make_hooks ? def->make_hooks() : nullptr;
  return run_route(def->setup, def->meta, **agent, hooks.get(), opt);
}

}  // namespace cvla
