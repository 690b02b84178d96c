#include "worker/world_settings.h"

#include <fmt/format.h>

#include "engine/agents.h"
#include "engine/dataset/collector.h"

namespace cvla {

const SettingsDecl<WorldSettings>& WorldSettings::decl() {
  static const SettingsDecl<WorldSettings> d = [] {
    using W = WorldSettings;
    const std::vector<std::pair<std::string, bool>> on_off = {{"on", true}, {"off", false}};
    SettingsDecl<W> d("the world", "sim.");
    d.choice("camera", &W::camera, on_off, "render the front camera every agent step")
        .choice("rear_camera", &W::rear_camera, on_off, "render a rear camera too")
        .integer("camera_width", &W::camera_width, 32, 1024, "camera image width (px)")
        .integer("camera_height", &W::camera_height, 32, 1024, "camera image height (px)")
        .integer("max_ticks", &W::max_ticks, 1, kMaxTicks, "tick cap of a route (Bench2Drive's is 4000)");
    // Not fields of WorldSettings: read by the collector and the worker's fault hooks.
    SettingsSchema extra("the world", "sim.");
    extra.include(dataset::collect_settings_schema());
    extra.flag("crash_worker", std::nullopt, "tests only: abort the worker before the route")
        .integer("crash_worker_route", std::nullopt, 0, 1 << 20, "tests only: ...only for this route")
        .integer("crash_worker_attempts", std::nullopt, 0, 1000, "tests only: ...only while attempt <= A")
        .flag("hang_worker", std::nullopt, "tests only: sleep forever instead of running")
        .number("sleep_s", std::nullopt, 0.0, 3600.0, "tests only: sleep this long, then run");
    d.include(extra);
    return d;
  }();
  return d;
}

const SettingsSchema& world_settings_schema() { return WorldSettings::decl().schema(); }

Status apply_world_settings(const std::map<std::string, std::string>& settings, RunOptions* o) {
  std::map<std::string, std::string> sim;
  for (const auto& [k, v] : settings)
    if (k.rfind("sim.", 0) == 0) sim[k] = v;
  auto w = [&]() -> Result<WorldSettings> {
    auto s = world_settings_schema().read_full(sim);
    if (!s) return s.status();
    return WorldSettings::decl().from(*s);
  }();
  if (!w) return w.status();
  o->render_camera = w->camera;
  o->sensors.rear_enabled = w->rear_camera;
  o->sensors.front.width = o->sensors.rear.width = w->camera_width;
  o->sensors.front.height = o->sensors.rear.height = w->camera_height;
  o->max_ticks = w->max_ticks;
  return Status::ok();
}

Result<CheckedSettings> check_settings(const std::string& agent, const std::map<std::string, std::string>& settings,
                                       std::string* bad_key) {
  auto a = make_agent(agent);
  if (!a) return a.status();
  std::map<std::string, std::string> agent_keys, sim_keys;
  for (const auto& [k, v] : settings) {
    if (k.rfind("agent.", 0) == 0) agent_keys[k] = v;
    else if (k.rfind("sim.", 0) == 0) sim_keys[k] = v;
    else {
      if (bad_key) *bad_key = k;
      return Status::error(fmt::format("{}: a setting key starts with agent. or sim.", k));
    }
  }
  auto as = (*a)->settings_schema().read_full(agent_keys, bad_key);
  if (!as) return as.status();
  auto ws = world_settings_schema().read_full(sim_keys, bad_key);
  if (!ws) return ws.status();
  CheckedSettings out;
  out.given = as->given_canonical();
  for (auto& [k, v] : ws->given_canonical()) out.given[k] = v;
  out.resolved = as->all_canonical();
  for (auto& [k, v] : ws->all_canonical()) out.resolved[k] = v;
  return out;
}

}  // namespace cvla
