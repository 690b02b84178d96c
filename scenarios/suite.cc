#include "scenarios/suite.h"

#include <fmt/format.h>

namespace cvla {

std::vector<SuiteInfo> list_suites() {
  return {{"smoke", "purpose-built routes on which each infraction fires, each beside a twin on which it must not",
           smoke_suite_size()}};
}

Result<RouteDefinition> make_route(const std::string& suite, int index, uint64_t seed) {
  for (const auto& s : list_suites()) {
    if (s.name != suite) continue;
    if (index < 0 || index >= s.size)
      return Status::error(fmt::format("route {} is not in suite '{}' (0..{})", index, suite, s.size - 1));
    if (suite == "smoke") return make_smoke_route(index, seed);
  }
  std::string names;
  for (const auto& s : list_suites()) names += (names.empty() ? "" : ", ") + s.name;
  return Status::error(fmt::format("unknown suite '{}' (known: {})", suite, names));
}

}  // namespace cvla
