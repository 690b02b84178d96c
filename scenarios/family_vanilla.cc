// Family H (spec 4.H): traffic rules only, no scenario actors. The four Vanilla* turns (route
// starting about 4 m before the junction) and T_Junction (a 3-arm junction 20-26 m ahead).
#include <fmt/format.h>

#include "scenarios/catalog.h"
#include "scenarios/family_junction_common.h"
#include "scenarios/templates_junction.h"

namespace cvla {

namespace {

using namespace jx;

ScenarioType make_type(const std::string& name, const std::string& tmpl, std::vector<ParamSpec> params,
                       std::function<Result<RouteDefinition>(const ScenarioParams&)> build) {
  return ScenarioType{name, "H", tmpl, std::move(params), std::move(build)};
}

enum class Vanilla { Green, Red, Priority, Stop };

Result<RouteDefinition> build_vanilla(Vanilla kind, const std::string& type, const ScenarioParams& p) {
  Draws g(p, "geometry");
  RouteShape shape = route_shape(p);
  char move = move_of_turn(shape.turn);
  if (move == 'S') move = kind == Vanilla::Stop ? 'L' : 'R';  // these routes all turn
  std::string control = "traffic_light";
  std::vector<std::string> major = {"W", "E"};
  if (kind == Vanilla::Priority) control = g.chance(0.7) ? "priority" : "right_before_left";
  if (kind == Vanilla::Stop) control = g.chance(0.7) ? "priority_stop" : "allway_stop";
  // The route starts about 4 m before the junction (spec 7: entry at s ~ 4 m).
  JunctionPlan j = plan_junction(p, g, move, shape.turn, shape.length, 0, true, control, 0.0, 3.9, 4.1);
  j.tp.major_arms = major;  // the ego comes from the minor road (it yields / stops)
  const char* what = kind == Vanilla::Green ? "its light turns green as it arrives"
                     : kind == Vanilla::Red ? "its light is red on arrival, then green"
                     : kind == Vanilla::Priority ? "it yields to the major road"
                                                 : "a stop sign on its approach";
  RouteDefinition r = base_definition(p, type,
                                      fmt::format("{} junction ({} lane{}), ego turns {}; {}", control, j.tp.lanes,
                                                  j.tp.lanes > 1 ? "s" : "", move_name(move), what));
  set_junction_route(r.setup, j.tp, "S", j.exit, j.lane, j.entry_s, j.exit_len);
  ScenarioScript sc;
  sc.trigger_s = 0.0;
  sc.end = EndKind::JunctionExit;
  sc.end_extra = 10.0;
  sc.ego_edges = {"Sin"};
  if (kind == Vanilla::Green) sc.lights = LightPlan::VanillaGreen;
  if (kind == Vanilla::Red) {
    sc.lights = LightPlan::VanillaRed;
    sc.red_time = std::round(g.uniform(5.0, 8.0) * 10) / 10;
  }
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

Result<RouteDefinition> build_t_junction(const ScenarioParams& p) {
  Draws g(p, "geometry");
  RouteShape shape = route_shape(p);
  char move = move_of_turn(shape.turn);
  if (move == 'S') move = g.chance(0.5) ? 'L' : 'R';  // the stem of a T has no straight ahead
  const char* controls[] = {"traffic_light", "priority", "priority_stop"};
  std::string control = controls[g.pick(3)];
  JunctionPlan j = plan_junction(p, g, move, shape.turn, shape.length, 0, false, control);
  j.tp.major_arms = {"W", "E"};  // the ego comes up the stem
  RouteDefinition r = base_definition(
      p, "T_Junction",
      fmt::format("{} T-junction ({} lane{}), ego turns {} by {:.0f} deg from the stem", control, j.tp.lanes,
                  j.tp.lanes > 1 ? "s" : "", move_name(move), std::max(std::abs(shape.turn), 30.0)));
  set_junction_route(r.setup, j.tp, "S", j.exit, j.lane, j.entry_s, j.exit_len);
  ScenarioScript sc;
  sc.trigger_s = j.entry_s;  // the original routes trigger at the junction entry (s = 20-26 m)
  sc.timeout = true;          // 200 m driven or 240 s: the route ends first
  sc.end = EndKind::None;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

}  // namespace

void register_vanilla_scenarios() {
  register_scenario_type(make_type(
      "VanillaSignalizedTurnEncounterGreenLight", "J-X (TLS)", geometry_params(51, 60, -93, 93),
      [](const ScenarioParams& p) { return build_vanilla(Vanilla::Green, "VanillaSignalizedTurnEncounterGreenLight", p); }));
  register_scenario_type(make_type(
      "VanillaSignalizedTurnEncounterRedLight", "J-X (TLS)", geometry_params(53, 64, -93, 90),
      [](const ScenarioParams& p) { return build_vanilla(Vanilla::Red, "VanillaSignalizedTurnEncounterRedLight", p); }));
  register_scenario_type(make_type(
      "VanillaNonSignalizedTurn", "J-X (priority)", geometry_params(61, 65, 87, 94),
      [](const ScenarioParams& p) { return build_vanilla(Vanilla::Priority, "VanillaNonSignalizedTurn", p); }));
  register_scenario_type(make_type(
      "VanillaNonSignalizedTurnEncounterStopsign", "J-X (stop)", geometry_params(54, 63, -90, -87),
      [](const ScenarioParams& p) { return build_vanilla(Vanilla::Stop, "VanillaNonSignalizedTurnEncounterStopsign", p); }));
  register_scenario_type(make_type("T_Junction", "J-T", geometry_params(75, 156, -90, 90), build_t_junction));
}

}  // namespace cvla
