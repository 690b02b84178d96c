#include "scenarios/suite.h"

#include <fmt/format.h>

#include "scenarios/catalog.h"
#include "scenarios/suite_file.h"

namespace cvla {

namespace {

// Suites whose routes come from suite files (scenarios/data/<name>.toml).
struct FileSuite {
  const char* name;
  const char* fallback_description;
};
const FileSuite kFileSuites[] = {
    {"b2d220", "the 220 Bench2Drive routes (44 scenario types x 5)"},
    {"core44", "the Bench2Drive Core Set (CriticVLA paper): 44 routes of b2d220"},
    {"train", "training routes, never equal to an evaluation route"},
};

Result<RouteDefinition> make_file_route(const std::string& suite, int index, uint64_t seed) {
  auto s = cached_suite(suite);
  if (!s) return s.status();
  const SuiteFile& f = **s;
  if (index < 0 || index >= static_cast<int>(f.routes.size()))
    return Status::error(fmt::format("route {} is not in suite '{}' (0..{})", index, suite, f.routes.size() - 1));
  const SuiteRoute& r = f.routes[index];
  const ScenarioType* t = find_scenario_type(r.type);
  if (!t) return Status::error(fmt::format("route {} of suite '{}': scenario type '{}' has no builder yet", index, suite, r.type));
  ScenarioParams p = to_params(f, r, seed);
  if (Status st = check_params(*t, p); !st)
    return Status::error(fmt::format("route {} of suite '{}': {}", index, suite, st.message()));
  Result<RouteDefinition> def = Status::error("not built");
  try {
    def = t->build(p);
  } catch (const std::exception& e) {
    def = Status::error(e.what());
  }
  if (!def) return Status::error(fmt::format("route {} of suite '{}' ({}): {}", index, suite, r.type, def.message()));
  RouteDefinition d = std::move(def).value();
  d.meta.suite = suite;
  d.meta.index = index;
  d.meta.scenario_type = r.type;
  d.meta.scenario_name = fmt::format("{}_{}", r.type, r.variant);
  d.meta.weather_id = std::to_string(r.weather);
  d.setup.weather = p.weather;
  return d;
}

}  // namespace

std::vector<SuiteInfo> list_suites() {
  std::vector<SuiteInfo> out = {
      {"smoke", "purpose-built routes on which each infraction fires, each beside a twin on which it must not",
       smoke_suite_size()}};
  for (const auto& fs : kFileSuites) {
    auto s = cached_suite(fs.name);
    SuiteInfo i;
    i.name = fs.name;
    i.description = s && !(*s)->description.empty() ? (*s)->description : fs.fallback_description;
    i.size = s ? static_cast<int>((*s)->routes.size()) : 0;
    out.push_back(i);
  }
  return out;
}

Result<RouteDefinition> make_route(const std::string& suite, int index, uint64_t seed) {
  if (suite == "smoke") {
    if (index < 0 || index >= smoke_suite_size())
      return Status::error(fmt::format("route {} is not in suite '{}' (0..{})", index, suite, smoke_suite_size() - 1));
    return make_smoke_route(index, seed);
  }
  for (const auto& fs : kFileSuites)
    if (suite == fs.name) return make_file_route(suite, index, seed);
  std::string names = "smoke";
  for (const auto& fs : kFileSuites) names += std::string(", ") + fs.name;
  return Status::error(fmt::format("unknown suite '{}' (known: {})", suite, names));
}

}  // namespace cvla
