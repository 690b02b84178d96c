// Family E (spec 4.E): emergency braking at junctions. OppositeVehicleRunningRedLight,
// OppositeVehicleTakingPriority, VehicleTurningRoute, VehicleTurningRoutePedestrian,
// BlockedIntersection, PedestrianCrossing. The ego always approaches from the south arm ("Sin").
#include <fmt/format.h>

#include "scenarios/catalog.h"
#include "scenarios/family_junction_common.h"
#include "scenarios/templates_junction.h"

namespace cvla {

namespace {

using namespace jx;

int slot(const ScenarioParams& p) { return ((p.variant % 5) + 5) % 5; }

// Ego green from the trigger on (the lights hold while the scenario runs), for the types whose
// hazard is not the signal.
void ego_green(ScenarioScript& sc) {
  sc.lights = LightPlan::EgoGreenOthersRed;
  sc.ego_edges = {"Sin"};
}

// --- 18 OppositeVehicleRunningRedLight, 19 OppositeVehicleTakingPriority -----------------------

// Movements whose path a straight runner from `dir` crosses (right-hand traffic).
std::string moves_for(const std::string& dir) {
  if (dir == "opposite") return "L";
  if (dir == "right") return "SL";
  return "SLR";  // left
}

std::string runner_arm(const std::string& dir) { return dir == "left" ? "W" : (dir == "right" ? "E" : "N"); }
std::string opposite_arm(const std::string& arm) {
  return arm == "W" ? "E" : (arm == "E" ? "W" : (arm == "N" ? "S" : "N"));
}

Result<RouteDefinition> build_runner(const ScenarioParams& p, bool signalized) {
  const std::string type = signalized ? "OppositeVehicleRunningRedLight" : "OppositeVehicleTakingPriority";
  int k = slot(p);
  Draws g(p, "geometry");
  RouteShape shape = route_shape(p);
  char move = move_of_turn(shape.turn);
  // Default directions: the original routes' (spec 4.E).
  static const char* kDirRed[5] = {"opposite", "left", "left", "right", "right"};
  static const char* kDirPrio[5] = {"right", "right", "right", "right", "left"};
  std::string dir = p.text("direction", signalized ? kDirRed[k] : kDirPrio[k]);
  // A runner from the right never meets a right-turning ego on right-hand roads (nor an oncoming
  // one a straight ego): then it comes from the left.
  std::string note;
  if (moves_for(dir).find(move) == std::string::npos) {
    note = fmt::format(" (drawn direction {} cannot meet a {} turn)", dir, move_name(move));
    dir = "left";
  }
  std::string control = "traffic_light";
  if (!signalized) control = g.chance(0.5) ? "priority" : "priority_stop";  // stops on the violator's road
  JunctionPlan j = plan_junction(p, g, move, shape.turn, shape.length, 0, true, control);
  j.tp.major_arms = {"S", "N"};
  RouteDefinition r = base_definition(
      p, type,
      fmt::format("{} junction ({} lane{}), ego {}; an emergency-class car from the {} crosses at 60 km/h {}{}",
                  signalized ? "signalised" : control, j.tp.lanes, j.tp.lanes > 1 ? "s" : "", move_name(move), dir,
                  signalized ? "through its red light" : "without yielding", note));
  set_junction_route(r.setup, j.tp, "S", j.exit, j.lane, j.entry_s, j.exit_len);
  JunctionGeometry geo(j.tp);
  ScenarioScript sc;
  sc.trigger_s = std::round((signalized ? g.uniform(3.9, 10.0) : g.uniform(2.0, 8.0)) * 10) / 10;
  if (signalized) ego_green(sc);
  RunnerSpec run;
  std::string arm = runner_arm(dir);
  run.edges = {arm + "in", opposite_arm(arm) + "out"};
  run.lanes.clear();
  for (int k = 0; k < j.tp.lanes; ++k) run.lanes.push_back(geo.sumo_lane(LaneSlot::Driving, k));
  sc.runner = run;
  sc.bg.junction_clear = sc.bg.clear_ego_entry = sc.bg.entry_sources_off = true;
  sc.bg.freeze_entries = !signalized;  // the priority variant freezes every other entry
  for (int lane : run.lanes) {         // the adversary's entry and exit emptied
    sc.bg.close_lanes.push_back(fmt::format("{}_{}", run.edges[0], lane));
    sc.bg.close_lanes.push_back(fmt::format("{}_{}", run.edges[1], lane));
  }
  sc.end = EndKind::JunctionExit;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

// --- 20 VehicleTurningRoute, 21 VehicleTurningRoutePedestrian ----------------------------------

// Urban junction for the turning types: J-X or J-T, signalised (ego green) or priority (ego on
// the major road).
struct TurnLayout {
  JunctionPlan j;
  std::string control;
};

// lanes: 0 = draw 1 or 2. The crossing cyclist / pedestrian types use one lane per direction: a
// left turn ends in the exit road's left lane, beyond the crosser's reach at the TTA of spec 4.E.
TurnLayout draw_turn(const ScenarioParams& p, Draws& g, int lanes = 0, double sidewalk = 2.0) {
  TurnLayout t;
  RouteShape shape = route_shape(p);
  bool four = g.chance(0.6);
  t.control = g.chance(0.5) ? "traffic_light" : "priority";
  t.j = plan_junction(p, g, move_of_turn(shape.turn), shape.turn, shape.length, lanes, four, t.control, 0.0, 20.0,
                      26.0, sidewalk);
  t.j.tp.major_arms = {"S", t.j.exit};
  return t;
}

Result<RouteDefinition> build_turning_cyclist(const ScenarioParams& p) {
  Draws g(p, "geometry");
  TurnLayout t = draw_turn(p, g, 1);
  RouteDefinition r = base_definition(
      p, "VehicleTurningRoute",
      fmt::format("{}-arm junction, ego turns {}; a cyclist crosses the exit road 11 m past the junction",
                  t.j.tp.arms.size(), move_name(t.j.move)));
  const std::string& out = t.j.exit;
  set_junction_route(r.setup, t.j.tp, "S", out, t.j.lane, t.j.entry_s, t.j.exit_len);
  JunctionGeometry geo(t.j.tp);
  double d = t.j.tp.radius + 11.0;
  Vec2 point = geo.point(out, false, d, LaneSlot::Driving, t.j.lane);
  Vec2 from = geo.point(out, false, d, LaneSlot::Sidewalk);
  Vec2 to = point + (point - from);  // twice its distance to the point: across the whole road
  Polyline route = approximate_route(geo, "S", out, t.j.lane, t.j.entry_s, t.j.exit_len);
  PathTrigger trig = path_trigger(route, route.project(point).s, 1.8, 6.0);
  r.setup.scripted.push_back(crossing_actor("sc_cyclist", true, from, to, 1.8, trig));
  ScenarioScript sc;
  sc.trigger_s = std::round(g.uniform(2.0, 8.0) * 10) / 10;
  if (t.control == "traffic_light") ego_green(sc);
  sc.walkers = {"sc_cyclist"};
  sc.bg.clearout = true;
  sc.bg.clearout_point = point;
  sc.end = EndKind::AfterCrossing;
  sc.end_extra = 40.0;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

Result<RouteDefinition> build_turning_pedestrian(const ScenarioParams& p) {
  Draws g(p, "geometry");
  // Wide urban sidewalks (3-3.5 m): the pedestrian starts at the sidewalk's middle, as Town12's do.
  double sidewalk = std::round(g.uniform(3.0, 3.5) * 10) / 10;
  TurnLayout t = draw_turn(p, g, 1, sidewalk);
  RouteDefinition r = base_definition(
      p, "VehicleTurningRoutePedestrian",
      fmt::format("{}-arm junction, ego turns {}; a pedestrian crosses the exit road at the junction mouth",
                  t.j.tp.arms.size(), move_name(t.j.move)));
  const std::string& out = t.j.exit;
  set_junction_route(r.setup, t.j.tp, "S", out, t.j.lane, t.j.entry_s, t.j.exit_len);
  JunctionGeometry geo(t.j.tp);
  double d = t.j.tp.radius + 0.5;
  Vec2 point = geo.point(out, false, d, LaneSlot::Driving, t.j.lane);
  // Left turn: from the exit road's right sidewalk; right turn: from its far (left) one.
  Vec2 right_sw = geo.point(out, false, d, LaneSlot::Sidewalk);
  Vec2 left_sw = geo.point(out, true, d, LaneSlot::Sidewalk);
  Vec2 from = t.j.move == 'L' ? right_sw : left_sw, to = t.j.move == 'L' ? left_sw : right_sw;
  Polyline route = approximate_route(geo, "S", out, t.j.lane, t.j.entry_s, t.j.exit_len);
  PathTrigger trig = path_trigger(route, route.project(point).s, 2.2, 6.0);
  r.setup.scripted.push_back(crossing_actor("sc_walker", false, from, to, 1.8, trig));
  ScenarioScript sc;
  sc.trigger_s = std::round(g.uniform(4.0, 8.0) * 10) / 10;
  if (t.control == "traffic_light") ego_green(sc);
  sc.extra_collision = true;
  sc.walkers = {"sc_walker"};
  sc.bg.clearout = true;
  sc.bg.clearout_point = point;
  sc.end = EndKind::AfterCrossing;
  sc.end_extra = 40.0;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

// --- 22 BlockedIntersection --------------------------------------------------------------------

Result<RouteDefinition> build_blocked(const ScenarioParams& p) {
  Draws g(p, "geometry");
  TurnLayout t = draw_turn(p, g);
  RouteDefinition r = base_definition(
      p, "BlockedIntersection",
      fmt::format("{}-arm junction, ego turns {} into an exit lane blocked by a stopped car 5 m past the junction",
                  t.j.tp.arms.size(), move_name(t.j.move)));
  const std::string& out = t.j.exit;
  set_junction_route(r.setup, t.j.tp, "S", out, t.j.lane, t.j.entry_s, t.j.exit_len);
  ScenarioScript sc;
  sc.trigger_s = std::round(g.uniform(3.9, 9.7) * 10) / 10;
  sc.timeout = true;
  if (t.control == "traffic_light") ego_green(sc);
  BlockerSpec b;  // on the ego's exit lane (resolved on the network)
  b.pos = 5.0 + 4.6;  // its rear 5 m past the junction exit
  sc.blocker = b;
  sc.bg.junction_clear = sc.bg.clear_ego_entry = sc.bg.freeze_entries = true;
  sc.end = EndKind::BlockerGone;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

// --- 23 PedestrianCrossing ---------------------------------------------------------------------

Result<RouteDefinition> build_pedestrian_crossing(const ScenarioParams& p) {
  Draws g(p, "geometry");
  TurnLayout t = draw_turn(p, g);
  RouteDefinition r = base_definition(
      p, "PedestrianCrossing",
      fmt::format("{}-arm junction, ego {}; three pedestrians cross the ego's road at the junction entry",
                  t.j.tp.arms.size(), move_name(t.j.move)));
  set_junction_route(r.setup, t.j.tp, "S", t.j.exit, t.j.lane, t.j.entry_s, t.j.exit_len);
  JunctionGeometry geo(t.j.tp);
  const double R = t.j.tp.radius;
  Vec2 fwd = geo.heading("S", true), right = geo.right_of("S", true);
  Vec2 point = geo.point("S", true, R, LaneSlot::Driving, t.j.lane);  // the ego-lane point at the entry
  Vec2 kerb = geo.arm_dir("S") * R + right * geo.kerb_offset();
  Polyline route = approximate_route(geo, "S", t.j.exit, t.j.lane, t.j.entry_s, t.j.exit_len);
  const double offsets[3][2] = {{0.4, 1.5}, {1.0, 2.5}, {1.6, 0.5}};  // (forward, right), spec 4.E.23
  ScenarioScript sc;
  sc.trigger_s = std::round(g.uniform(4.0, 8.2) * 10) / 10;
  if (t.control == "traffic_light") ego_green(sc);
  Draws w(p, "walkers");
  for (int i = 0; i < 3; ++i) {
    Vec2 from = kerb + fwd * offsets[i][0] + right * offsets[i][1];
    double dist = (from - point).dot(right);  // lateral distance to the ego lane point
    Vec2 to = from - right * (2.3 * dist);
    double speed = w.uniform(1.3, 2.0), delay = w.uniform(0.0, 1.5);
    PathTrigger trig = path_trigger(route, t.j.entry_s, 3.5, 12.0, delay);
    std::string id = fmt::format("sc_walker_{}", i);
    r.setup.scripted.push_back(crossing_actor(id, false, from, to, speed, trig));
    sc.walkers.push_back(id);
  }
  sc.bg.clear_ego_entry = true;
  sc.end = EndKind::AfterWalkStart;
  sc.end_extra = 40.0;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

ScenarioType make_type(const std::string& name, const std::string& tmpl, std::vector<ParamSpec> params,
                       std::function<Result<RouteDefinition>(const ScenarioParams&)> build) {
  return ScenarioType{name, "E", tmpl, std::move(params), std::move(build)};
}

}  // namespace

void register_junction_e_scenarios() {
  // Geometry ranges: the lengths and net turns of each type's 5 original routes (spec 4.E).
  auto with = [](std::vector<ParamSpec> a, std::vector<ParamSpec> b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
  };
  register_scenario_type(make_type(
      "OppositeVehicleRunningRedLight", "J-X (TLS)",
      with({choice_spec("direction", {"left", "opposite", "right"}, "entry the runner comes from, seen from the ego approach")},
           geometry_params(76, 88, -88, 87)),
      [](const ScenarioParams& p) { return build_runner(p, true); }));
  register_scenario_type(make_type(
      "OppositeVehicleTakingPriority", "J-X (priority/stop)",
      with({choice_spec("direction", {"left", "right"}, "entry the violator comes from, seen from the ego approach")},
           geometry_params(75, 79, -90, 93)),
      [](const ScenarioParams& p) { return build_runner(p, false); }));
  register_scenario_type(make_type("VehicleTurningRoute", "J-X/J-T", geometry_params(65, 78, -90, 90), build_turning_cyclist));
  register_scenario_type(
      make_type("VehicleTurningRoutePedestrian", "J-X/J-T", geometry_params(72, 78, -91, 72), build_turning_pedestrian));
  register_scenario_type(make_type("BlockedIntersection", "J-X/J-T", geometry_params(69, 84, -59, 90), build_blocked));
  register_scenario_type(
      make_type("PedestrianCrossing", "J-X (crosswalk)", geometry_params(67, 86, 0, 112), build_pedestrian_crossing));
}

}  // namespace cvla
