// Drives a route definition with the cruise agent (its default settings, camera off; at most
// `max_ticks`) and hands every tick to a watcher together with the scripted scenario's log
// (family tests share it).
#pragma once
#include <functional>
#include <map>
#include <memory>
#include <string>

#include "engine/cruise_agent.h"
#include "scenarios/family_junction_common.h"
#include "scenarios/suite.h"
#include "sim/road_network.h"
#include "sim/route_runner.h"
#include "sim/world.h"

namespace cvla::testing {

struct Outcome {
  RouteRecord rec;
  jx::ScenarioLog log;
  std::map<std::string, double> marks;  // what the per-type watcher saw
};

using Watch = std::function<void(const World&, const jx::ScenarioLog&, std::map<std::string, double>&)>;

inline Outcome drive(const RouteDefinition& d, const Watch& watch = {}, int max_ticks = kMaxTicks) {
  Outcome o;
  CruiseAgent agent;
  RunOptions opt;
  opt.agent = "cruise";
  opt.settings = d.default_settings;
  opt.render_camera = false;
  opt.cache_dir = default_cache_dir();
  opt.max_ticks = max_ticks;
  std::unique_ptr<ScenarioHooks> hooks = d.make_hooks ? d.make_hooks() : nullptr;
  jx::ScriptedScenario* sc = jx::scripted_scenario(hooks.get());
  static const jx::ScenarioLog kEmpty;
  opt.on_tick = [&](const World& w, const SensorFrame&, const AgentOutput*) {
    if (watch) watch(w, sc ? sc->log() : kEmpty, o.marks);
  };
  o.rec = run_route(d.setup, d.meta, agent, hooks.get(), opt);
  if (sc) o.log = sc->log();
  return o;
}

}  // namespace cvla::testing
