// The world's settings (sim.*) and the one check of a job's whole settings map.
//
// sim.* settings say how the world is sensed and run, not how the agent drives: cameras, the tick
// cap, CriticDrive collection (sim.collect.*, engine/dataset/collector.h) and the fault-injection
// hooks of worker/job_exec.h (tests only). They are declared here once; `criticvla agents show
// world` lists them.
//
// check_settings() is what campaign planning, `route run` and `suite run` call before anything is
// stored or run: agent.* keys against the agent's settings_schema(), sim.* keys against the
// world's. It returns the settings in canonical text (what jobs carry and the store keeps) and the
// resolved map with every declared default filled (what a run's config hash is computed from), so
// agent.speed=6 and agent.speed=6.0 plan as one config.
#pragma once
#include <map>
#include <string>

#include "core/settings.h"
#include "core/status.h"
#include "sim/route_runner.h"

namespace cvla {

// The sim.* keys' values; the initialisers are the defaults.
struct WorldSettings {
  bool camera = true;       // render the front camera every agent step
  bool rear_camera = false;
  int camera_width = CameraConfig{}.width;
  int camera_height = CameraConfig{}.height;
  int max_ticks = kMaxTicks;
  static const SettingsDecl<WorldSettings>& decl();  // includes sim.collect.* and the fault hooks
};

const SettingsSchema& world_settings_schema();

// Applies the world's settings (sim.* keys of `settings`; others ignored) to the run options.
Status apply_world_settings(const std::map<std::string, std::string>& settings, RunOptions* options);

struct CheckedSettings {
  std::map<std::string, std::string> given;     // full keys, canonical text
  std::map<std::string, std::string> resolved;  // `given` plus every declared default
};

// One-line error "KEY: reason" for an unknown key (with the closest known one), a value of the
// wrong type or outside its range or choices, or an unknown agent; `bad_key` gets the key.
Result<CheckedSettings> check_settings(const std::string& agent, const std::map<std::string, std::string>& settings,
                                       std::string* bad_key = nullptr);

}  // namespace cvla
