// Bench2Drive's multi-ability map (tools/ability_benchmark.py, v0.0.4; spec 6.3): the five
// abilities and the scenario types each one covers, verbatim from the spec (44 distinct types; a
// type can belong to two abilities; duplicates in the source's Traffic_Signs list are dropped
// since they have no effect).
#pragma once
#include <array>
#include <string>
#include <vector>

namespace cvla {

enum class Ability { Overtaking = 0, Merging, EmergencyBrake, GiveWay, TrafficSigns };
constexpr int kAbilities = 5;
constexpr std::array<Ability, kAbilities> kAllAbilities = {Ability::Overtaking, Ability::Merging,
                                                           Ability::EmergencyBrake,
                                                           Ability::GiveWay, Ability::TrafficSigns};

// Bench2Drive's key: "Overtaking", "Merging", "Emergency_Brake", "Give_Way", "Traffic_Signs".
const char* ability_name(Ability a);

// The scenario types of one ability, in the spec's order.
const std::vector<std::string>& ability_types(Ability a);

// The abilities a scenario type counts for (empty for a type outside the 44, e.g. "Smoke").
std::vector<Ability> abilities_of(const std::string& scenario_type);

// All 44 Bench2Drive scenario types, sorted.
const std::vector<std::string>& b2d_scenario_types();

}  // namespace cvla
