// Campaign specs (TOML) and their expansion into runs (variant x seed) and jobs (run x route).
//
// A spec (see campaigns/*.toml):
//   name = "smoke"                 # required; the campaign's name in the store (resume key)
//   description = "..."            # optional
//   tags = ["nightly"]             # optional
//   suite = "smoke"                # required; a suite the binary knows
//   routes = [0, 2, 4]             # optional subset of the suite's indices (default: all)
//   seeds = [0, 1, 2]              # a list of non-negative integers, or a count N (= 0..N-1)
//   agent = "cruise"               # required
//   checkpoint = "path"            # optional; becomes the setting agent.checkpoint
//   retries = 3                    # attempts before a job is stored "Failed - Simulation crashed"
//   job_timeout_s = 900            # wall-clock limit of one job
//   heartbeat_s = 1.0              # heartbeat period, both directions
//   dead_after_beats = 5           # a worker silent this many beats is dead
//   kind = "route"                 # job kind: "route" (evaluate the route, default) or "noop" (the
//                                  #   worker answers at once with an empty record of the job's route:
//                                  #   orchestration benchmarks and tests)
//   [settings]                     # every variant: agent.* / sim.* keys (`--set` keys); nested
//   agent.speed = 8                #   tables flatten with dots, so [settings.agent] speed = 8 is
//                                  #   the same key
//   [sweep]                        # cartesian product over axes, in file order; an axis name
//   speed = [6, 8]                 #   without a prefix means agent.<axis>; values scalar
//   [[variant]]                    # or explicit named variants (exclusive with [sweep])
//   name = "fast"
//   agent = "cruise"               #   optional override
//   checkpoint = "..."             #   optional override
//   settings = { "agent.speed" = 10 }
// No [sweep] and no [[variant]]: one variant named "default".
//
// Contract: parse_campaign() rejects every unknown key, wrong type, empty list, duplicate, unknown
// suite/agent and out-of-range route with ONE line "FILE:LINE: KEY: reason" (LINE when known).
// Expansion is deterministic: variants in file order (sweep: first axis slowest), runs variant-
// major then seed in the given order, jobs run-major then route in the given order.
#pragma once
#include <cstdint>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/status.h"

namespace cvla {

// What the binary knows, injected by the app (the coordinator does not link the simulator).
struct Catalog {
  std::map<std::string, int> suites;  // name -> number of routes
  std::vector<std::string> agents;
  // When set, called on every expanded variant's (agent, settings): it may add settings that pin
  // what the settings only name (the app pins a model agent's checkpoint by its content:
  // model::pin_model), so the config hash, the store's variant_config and the workers' jobs carry
  // them. An error fails the parse as "FILE: variant 'NAME': reason".
  std::function<Status(const std::string& agent, std::map<std::string, std::string>* settings)> pin;
  // When set, called on every expanded variant before `pin`: it validates the settings against the
  // agent's and the world's declarations (worker/world_settings.h check_settings), rewrites them in
  // canonical text and fills `resolved` with every default too. An error is one line "KEY: reason"
  // with the key in `bad_key`; the parse fails as "FILE:LINE: KEY: reason" at the line that set it.
  std::function<Status(const std::string& agent, std::map<std::string, std::string>* settings,
                       std::map<std::string, std::string>* resolved, std::string* bad_key)>
      check;
  // When set, the ways a variant's method departs from the paper's (model::setting_departures),
  // kept in Variant::departures; `campaign plan` and the report mark such variants.
  std::function<std::vector<std::string>(const std::string& agent, const std::map<std::string, std::string>& settings)>
      departures;
};

struct Variant {
  std::string name;
  std::string agent;
  std::map<std::string, std::string> settings;  // merged: [settings], then variant/sweep values
  // `settings` plus every declared default (Catalog::check); equal to `settings` without a check.
  std::map<std::string, std::string> resolved;
  // How its method departs from the paper's ("agent.gate=risk", ...); empty for the paper's.
  std::vector<std::string> departures;
  // {"agent": ..., "settings": {...}, "departures": [...] (when any)}: what the store keeps as the
  // run's variant_config.
  nlohmann::json config() const;
  // Stable hash (FNV-1a, hex) of the agent and the resolved settings: equal configs written
  // differently (agent.speed = 6 / 6.0, or a default given explicitly) hash the same.
  std::string config_hash() const;
};

// The first difference between a stored variant config and a planned one (both Variant::config()
// layouts), for a --resume refusal: "agent: A then, B now" or "KEY: X then, Y now" over the
// settings in key order, "(unset)" for a key one side lacks; "" when they are equal.
std::string config_difference(const nlohmann::json& then, const nlohmann::json& now);

struct CampaignSpec {
  std::string file;  // where it was read from ("" for a string)
  std::string text;  // the TOML as given
  std::string name, description;
  std::vector<std::string> tags;
  std::string suite;
  std::vector<int> routes;  // resolved: the subset, or every index of the suite
  std::vector<uint64_t> seeds;
  std::string agent, checkpoint;
  std::map<std::string, std::string> settings;
  std::vector<Variant> variants;  // expanded, >= 1
  int retries = 3;
  double job_timeout_s = 900;
  double heartbeat_s = 1.0;
  int dead_after_beats = 5;
  std::string kind = "route";  // job kind sent to workers: route | noop
};

struct PlannedRun {
  int variant = 0;  // index into spec.variants
  uint64_t seed = 0;
};

Result<CampaignSpec> parse_campaign(const std::string& toml_text, const std::string& file, const Catalog& catalog);
Result<CampaignSpec> load_campaign(const std::string& path, const Catalog& catalog);

// Runs in plan order; jobs of run i are spec.routes in order.
std::vector<PlannedRun> expand_runs(const CampaignSpec& spec);

}  // namespace cvla
