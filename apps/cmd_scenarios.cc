// criticvla scenarios: list suites and routes.
#include <fmt/format.h>

#include <iostream>

#include "apps/commands.h"
#include "scenarios/suite.h"

namespace cvla::app {

void add_scenario_commands(CLI::App& app) {
  auto* sc = app.add_subcommand("scenarios", "Inspect suites and their routes");
  sc->require_subcommand(1);
  sc->add_subcommand("suites", "List the suites")->callback([] {
    for (const auto& s : list_suites()) std::cout << fmt::format("{:<10} {:>4} routes  {}\n", s.name, s.size, s.description);
  });
  auto* list = sc->add_subcommand("list", "List a suite's routes: index, type, name, weather, expectation");
  auto suite = std::make_shared<std::string>();
  list->add_option("--suite", *suite, "Suite name")->required();
  list->callback([suite] {
    int n = -1;
    for (const auto& s : list_suites())
      if (s.name == *suite) n = s.size;
    if (n < 0) return fail(kExitBadInput, fmt::format("unknown suite '{}'", *suite));
    for (int i = 0; i < n; ++i) {
      auto r = make_route(*suite, i, 0);
      if (!r) return fail(kExitFailed, r.message());
      std::cout << fmt::format("{:>4}  {:<12} {:<34} W{:<3} expect={:<36} {}\n", i, r->meta.scenario_type,
                               r->meta.scenario_name, r->meta.weather_id, r->expect.empty() ? "-" : r->expect,
                               r->description);
    }
  });
}

}  // namespace cvla::app
