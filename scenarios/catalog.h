// The scenario catalogue: every Bench2Drive scenario type registers a builder that turns drawn
// parameters into a RouteDefinition (road template + actors + behaviour hooks + weather).
// Suites (b2d220, core44, train) are data files listing (index, type, parameters, weather);
// make_route() looks the type up here.
#pragma once
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "core/scene.h"
#include "core/status.h"
#include "scenarios/suite.h"

namespace cvla {

// One parameter of a scenario type with its admissible range (spec: bench2drive_scenarios.md).
struct ParamSpec {
  std::string name;
  double lo = 0, hi = 0;            // numeric range, inclusive
  std::vector<std::string> choices;  // non-empty: a string parameter with these values
  std::string doc;
};

// The drawn parameters of one route.
struct ScenarioParams {
  std::string type;
  std::string suite;
  int index = 0;       // route index in its suite
  int variant = 0;     // 0..4 in b2d220, 0..N in train
  uint64_t seed = 0;   // the route's seed (geometry and parameter draws are fixed by the suite file)
  uint64_t run_seed = 0;  // the seed the route is run with (make_route's seed: traffic, behaviours)
  std::map<std::string, double> num;
  std::map<std::string, std::string> str;
  Weather weather;
  std::string weather_id;
  double number(const std::string& k, double def) const {
    auto it = num.find(k);
    return it == num.end() ? def : it->second;
  }
  std::string text(const std::string& k, const std::string& def) const {
    auto it = str.find(k);
    return it == str.end() ? def : it->second;
  }
};

struct ScenarioType {
  std::string name;      // Bench2Drive type name, e.g. "ParkingCutIn"
  std::string family;    // spec section letter A..H
  std::string template_name;
  std::vector<ParamSpec> params;
  std::function<Result<RouteDefinition>(const ScenarioParams&)> build;
};

// Each family's .cc file defines one `void register_<family>_scenarios()` that calls
// register_scenario_type for its types; catalog.cc calls every family function once, on first
// use (explicit calls, because a static library drops objects nobody references).
bool register_scenario_type(ScenarioType t);
const ScenarioType* find_scenario_type(const std::string& name);
std::vector<const ScenarioType*> all_scenario_types();

// Checks `p` against the type's ParamSpecs: unknown keys and out-of-range values are errors.
Status check_params(const ScenarioType& t, const ScenarioParams& p);

}  // namespace cvla
