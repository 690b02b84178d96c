// Suites as data: a route is fully defined by suite + index + seed.
#pragma once
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core/status.h"
#include "sim/route_runner.h"
#include "sim/world_setup.h"

namespace cvla {

struct RouteDefinition {
  RouteMeta meta;
  WorldSetup setup;
  std::string description;
  // Settings the route brings (e.g. a smoke route's cruise speed); --set overrides them.
  std::map<std::string, std::string> default_settings;
  // Builds the route's scenario behaviour; empty when the route has none.
  std::function<std::unique_ptr<ScenarioHooks>()> make_hooks;
  // What the route is built to show (smoke routes): the infraction key expected to fire, or ""
  // for a twin in which nothing may fire.
  std::string expect;
};

struct SuiteInfo {
  std::string name;
  std::string description;
  int size = 0;
};

std::vector<SuiteInfo> list_suites();
// One-line error for an unknown suite or an index out of range.
Result<RouteDefinition> make_route(const std::string& suite, int index, uint64_t seed);

// The smoke suite (scenarios/smoke.cc).
int smoke_suite_size();
RouteDefinition make_smoke_route(int index, uint64_t seed);

}  // namespace cvla
