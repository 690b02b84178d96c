// A route of a registered scenario type built from its variant's defaults (tests of the families
// share it); a failed build is a test failure and an empty definition.
#pragma once
#include <gtest/gtest.h>

#include <string>

#include "scenarios/catalog.h"

namespace cvla::testing {

inline RouteDefinition type_route(const std::string& type, int variant, uint64_t seed = 0) {
  const ScenarioType* t = find_scenario_type(type);
  EXPECT_NE(t, nullptr) << type;
  if (!t) return {};
  ScenarioParams p;
  p.type = type;
  p.variant = variant;
  p.seed = seed;
  auto r = t->build(p);
  EXPECT_TRUE(r.is_ok()) << type << " " << variant << ": " << r.message();
  return r.is_ok() ? *r : RouteDefinition{};
}

}  // namespace cvla::testing
