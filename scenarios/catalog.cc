#include "scenarios/catalog.h"

#include <fmt/format.h>

#include <algorithm>

namespace cvla {

// The family registration functions (one per scenarios/family_*.cc). Add a line per family.
void register_all_scenario_families() {
  void register_overtaking_scenarios(); register_overtaking_scenarios();  // A, B (family_overtaking.cc)
  void register_giveway_scenarios(); register_giveway_scenarios();        // C (family_giveway.cc)
  void register_brake_scenarios(); register_brake_scenarios();            // D (family_brake.cc)
  void register_midblock_scenarios(); register_midblock_scenarios();      // G mid-block (family_midblock.cc)
  void register_junction_e_scenarios(); register_junction_e_scenarios();
  void register_junction_f_scenarios(); register_junction_f_scenarios();
  void register_highway_scenarios(); register_highway_scenarios();
  void register_vanilla_scenarios(); register_vanilla_scenarios();
}

namespace {
std::map<std::string, ScenarioType>& table() {
  static std::map<std::string, ScenarioType> r;
  return r;
}
std::map<std::string, ScenarioType>& registry() {
  static bool once = [] {
    register_all_scenario_families();
    return true;
  }();
  (void)once;
  return table();
}
}  // namespace

bool register_scenario_type(ScenarioType t) {
  std::string name = t.name;
  return table().emplace(name, std::move(t)).second;
}

const ScenarioType* find_scenario_type(const std::string& name) {
  auto it = registry().find(name);
  return it == registry().end() ? nullptr : &it->second;
}

std::vector<const ScenarioType*> all_scenario_types() {
  std::vector<const ScenarioType*> out;
  for (const auto& [k, v] : registry()) out.push_back(&v);
  return out;
}

Status check_params(const ScenarioType& t, const ScenarioParams& p) {
  auto spec = [&](const std::string& k) -> const ParamSpec* {
    for (const auto& s : t.params)
      if (s.name == k) return &s;
    return nullptr;
  };
  for (const auto& [k, v] : p.num) {
    const ParamSpec* s = spec(k);
    if (!s || !s->choices.empty()) return Status::error(fmt::format("{}: unknown numeric parameter '{}'", t.name, k));
    if (!(v >= s->lo && v <= s->hi))
      return Status::error(fmt::format("{}: parameter '{}' = {} outside [{}, {}]", t.name, k, v, s->lo, s->hi));
  }
  for (const auto& [k, v] : p.str) {
    const ParamSpec* s = spec(k);
    if (!s || s->choices.empty()) return Status::error(fmt::format("{}: unknown parameter '{}'", t.name, k));
    if (std::find(s->choices.begin(), s->choices.end(), v) == s->choices.end())
      return Status::error(fmt::format("{}: parameter '{}' = '{}' is not one of its choices", t.name, k, v));
  }
  return Status::ok();
}

}  // namespace cvla
