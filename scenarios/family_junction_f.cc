// Family F (spec 4.F): junction merging and crossing streams. (Non)SignalizedJunctionLeftTurn,
// (Non)SignalizedJunctionRightTurn, the LeftTurnEnterFlow pair, EnterActorFlow and
// CrossingBicycleFlow. The ego approaches from the south arm ("Sin"); the streams are B-flows.
#include <fmt/format.h>

#include "scenarios/catalog.h"
#include "scenarios/family_junction_common.h"
#include "scenarios/templates_highway.h"
#include "scenarios/templates_junction.h"

namespace cvla {

namespace {

using namespace jx;

ScenarioType make_type(const std::string& name, const std::string& tmpl, std::vector<ParamSpec> params,
                       std::function<Result<RouteDefinition>(const ScenarioParams&)> build) {
  return ScenarioType{name, "F", tmpl, std::move(params), std::move(build)};
}

std::vector<ParamSpec> flow_param_specs(double v_lo, double v_hi, double f_lo, double f_hi, double t_lo, double t_hi) {
  std::vector<ParamSpec> v = {num_spec("flow_speed", v_lo, v_hi, "speed of the scripted stream, m/s")};
  for (auto& s : interval_params("source_dist_interval", f_lo, f_hi, t_lo, t_hi, "gap between spawned cars"))
    v.push_back(s);
  return v;
}

std::vector<ParamSpec> operator+(std::vector<ParamSpec> a, const std::vector<ParamSpec>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

// --- 24-29: turns across / into a stream --------------------------------------------------------

struct TurnFlowType {
  const char* name;
  bool signalized;
  const char* flow_from;  // arm the stream enters from
  const char* flow_to;    // arm it leaves by
  double source_mult;     // source this many flow_speed metres upstream of the junction
  double sink_mult;       // sink this many flow_speed metres past its exit
  bool prefill;
  bool single_lane;       // one lane per direction (the stream and the ego share the exit lane)
  FlowDefaults defaults;  // the original routes' flow_speed and interval (spec 4.F)
  double trigger_lo, trigger_hi;  // the original routes' trigger metres (spec 4.F)
};

const TurnFlowType kTurnFlows[] = {
    {"SignalizedJunctionLeftTurn", true, "N", "S", 4.0, 2.5, false, false,
     {{9, 10, 11, 10, 9}, {15, 15, 24, 20, 18}, {25, 28, 28, 27, 28}}, 2, 10},
    {"NonSignalizedJunctionLeftTurn", false, "N", "S", 4.0, 2.5, false, false,
     {{10, 8, 11, 10, 9}, {15, 24, 24, 21, 22}, {26, 25, 29, 30, 30}}, 0, 6},
    {"SignalizedJunctionRightTurn", true, "W", "E", 5.0, 3.0, true, false,
     {{13, 10, 12, 14, 13}, {24, 19, 22, 23, 22}, {26, 37, 38, 31, 26}}, 0, 10},
    {"NonSignalizedJunctionRightTurn", false, "W", "E", 5.0, 3.0, true, false,
     {{8, 14, 9, 10, 8}, {21, 22, 20, 21, 16}, {26, 26, 29, 25, 30}}, 0, 6},
    {"SignalizedJunctionLeftTurnEnterFlow", true, "N", "W", 4.0, 2.5, false, true,
     {{8, 10, 8, 10, 10}, {24, 16, 21, 23, 22}, {28, 25, 27, 30, 25}}, 4.1, 8},
    {"NonSignalizedJunctionLeftTurnEnterFlow", false, "N", "W", 4.0, 2.5, false, true,
     {{10, 9, 9, 8, 8}, {19, 16, 16, 17, 15}, {26, 27, 30, 27, 26}}, 4, 8},
};

Result<RouteDefinition> build_turn_flow(const TurnFlowType& t, const ScenarioParams& p) {
  Draws g(p, "geometry");
  RouteShape shape = route_shape(p);
  // These types turn by definition: the ego's movement follows the type, the angle the drawn turn.
  char move = std::string(t.flow_from) == "W" ? 'R' : 'L';
  double turn = move == 'L' ? -std::max(std::abs(shape.turn), 30.0) : std::max(std::abs(shape.turn), 30.0);
  std::string control = "traffic_light";
  std::vector<std::string> major = {"S", "N"};
  if (!t.signalized) {
    if (move == 'R') {
      control = g.chance(0.4) ? "priority" : "priority_stop";  // the stream's road is the major one
      major = {"W", "E"};
    } else {
      // Left turns yield to oncoming traffic on a priority road; or every approach stops; or the
      // ego's road (the stream's too) is the minor one, with stop signs.
      double u = g.unit();
      control = u < 0.3 ? "priority" : (u < 0.65 ? "allway_stop" : "priority_stop");
      if (control == "priority_stop") major = {"W", "E"};
    }
  }
  JunctionPlan j = plan_junction(p, g, move, turn, shape.length, t.single_lane ? 1 : 0, true, control);
  j.tp.major_arms = major;
  FlowParams fp = flow_params(p, t.defaults);
  JunctionGeometry geo(j.tp);
  FlowSpec f;
  f.prefix = "sc_flow_";
  f.edges = {std::string(t.flow_from) + "in", std::string(t.flow_to) + "out"};
  // Straight oncoming streams come in one (drawn) lane; the others in the rightmost lane.
  int flow_lane = std::string(t.flow_to) == "S" ? g.pick(j.tp.lanes) : 0;
  f.lane = geo.sumo_lane(LaneSlot::Driving, flow_lane);
  f.source_pos = -t.source_mult * fp.speed;
  f.sink_pos = t.sink_mult * fp.speed;
  f.speed = fp.speed;
  f.gap_lo = fp.gap_lo;
  f.gap_hi = fp.gap_hi;
  f.prefill = t.prefill;
  RouteDefinition r = base_definition(
      p, t.name,
      fmt::format("{} junction ({} lane{}), ego turns {} {} a stream from the {} arm at {:.1f} m/s, gaps U({:.0f}, {:.0f}) m",
                  t.signalized ? "signalised" : control, j.tp.lanes, j.tp.lanes > 1 ? "s" : "", move_name(move),
                  std::string(t.flow_to) == "W" ? "into the road entered by" : "across",
                  t.flow_from, fp.speed, fp.gap_lo, fp.gap_hi));
  set_junction_route(r.setup, j.tp, "S", j.exit, j.lane, j.entry_s, j.exit_len);
  ScenarioScript sc;
  sc.trigger_s = std::round(g.uniform(t.trigger_lo, t.trigger_hi) * 10) / 10;
  sc.timeout = true;
  if (t.signalized) {
    sc.lights = LightPlan::FlowGreenThenBoth;
    sc.ego_edges = {"Sin"};
    sc.flow_edges = {f.edges.front()};
  }
  sc.flows = {f};
  // B-junction: junction and ego entry cleared, the stream's road emptied, exit space extended;
  // oncoming background off for the left turns; other entries frozen when unsignalised.
  sc.bg.junction_clear = sc.bg.clear_ego_entry = sc.bg.entry_sources_off = true;
  sc.bg.close_lanes = {fmt::format("{}_{}", f.edges.front(), f.lane)};
  sc.bg.extend_exit = 20.0;
  sc.bg.oncoming_off = move == 'L';
  sc.bg.freeze_entries = !t.signalized;
  sc.end = EndKind::JunctionExit;
  sc.end_extra = 10.0;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

// --- 30 EnterActorFlow --------------------------------------------------------------------------

const FlowDefaults kEnterDefaults = {{17, 19, 13, 14, 12}, {30, 23, 17, 26, 25}, {38, 36, 39, 30, 33}};

Result<RouteDefinition> build_enter_flow(const ScenarioParams& p) {
  Draws g(p, "geometry");
  RouteShape shape = route_shape(p);
  char move = move_of_turn(shape.turn);
  FlowParams fp = flow_params(p, kEnterDefaults);
  ScenarioScript sc;
  sc.timeout = true;
  sc.end = EndKind::FlowEnd;
  sc.bg.junction_clear = sc.bg.clear_ego_entry = sc.bg.entry_sources_off = sc.bg.route_sources_off = true;
  sc.bg.extend_exit = 20.0;
  sc.seed = behaviour_seed(p);
  RouteDefinition r;
  if (move == 'S') {
    // M-ON: the stream comes down a road that joins from the right and flows on in the ego's lane.
    OnRampParams op;
    op.lanes = g.chance(0.5) ? 1 : 2;
    op.lane_width = std::round(g.uniform(3.3, 3.7) * 10) / 10;
    op.speed = 16.67;
    op.ramp_speed = 16.67;
    op.zone = std::round(g.uniform(30, 45));
    op.angle_deg = std::round(g.uniform(20, 45));
    op.parallel = 35;
    double entry = g.uniform(20, 24);
    double exit_part = std::clamp(shape.length - entry - op.zone, 15.0, op.out_length - 20);
    r = base_definition(p, "EnterActorFlow",
                        fmt::format("main road ({} lane{}) with a joining road on the right whose stream ({:.1f} m/s, "
                                    "gaps U({:.0f}, {:.0f}) m) merges into the ego's lane over {:.0f} m",
                                    op.lanes, op.lanes > 1 ? "s" : "", fp.speed, fp.gap_lo, fp.gap_hi, op.zone));
    r.setup.network = on_ramp_network(op);
    r.setup.route_edges = {"Hin", "Hout"};
    r.setup.ego_lane = 0;
    r.setup.start_s = op.in_length - entry;
    r.setup.end_margin = op.out_length - exit_part;
    FlowSpec f;
    f.prefix = "sc_flow_";
    f.edges = {"Rin", "Hout"};
    f.lane = 0;
    f.source_pos = -g.uniform(30, 45);
    f.sink_pos = std::min(g.uniform(8, 15), exit_part - 3);
    f.speed = fp.speed;
    f.gap_lo = fp.gap_lo;
    f.gap_hi = fp.gap_hi;
    f.prefill = true;
    sc.flows = {f};
    sc.bg.close_lanes = {"Rin_0"};
    sc.trigger_s = std::round(g.uniform(4, 6) * 10) / 10;
  } else {
    // J-X: the stream crosses in front of the ego and continues on the ego's exit road (from the
    // right for a left turn, from the left for a right turn); one flow per lane of its road.
    std::string control = g.chance(0.5) ? "priority" : "priority_stop";
    JunctionPlan j = plan_junction(p, g, move, shape.turn, shape.length, 0, true, control);
    j.tp.major_arms = {"W", "E"};
    JunctionGeometry geo(j.tp);
    std::string from = move == 'L' ? "E" : "W";
    r = base_definition(p, "EnterActorFlow",
                        fmt::format("{} junction ({} lane{}), ego turns {} into a road carrying a stream from the {} "
                                    "({:.1f} m/s, gaps U({:.0f}, {:.0f}) m)",
                                    control, j.tp.lanes, j.tp.lanes > 1 ? "s" : "", move_name(move), from, fp.speed,
                                    fp.gap_lo, fp.gap_hi));
    set_junction_route(r.setup, j.tp, "S", j.exit, j.lane, j.entry_s, j.exit_len);
    double source = -g.uniform(20, 35), sink = std::min(g.uniform(8, 18), j.exit_len - 3);
    for (int k = 0; k < j.tp.lanes; ++k) {
      FlowSpec f;
      f.prefix = fmt::format("sc_flow{}_", k);
      f.edges = {from + "in", j.exit + "out"};
      f.lane = geo.sumo_lane(LaneSlot::Driving, k);
      f.source_pos = source;
      f.sink_pos = sink;
      f.speed = fp.speed;
      f.gap_lo = fp.gap_lo;
      f.gap_hi = fp.gap_hi;
      f.prefill = true;
      sc.flows.push_back(f);
      sc.bg.close_lanes.push_back(fmt::format("{}_{}", f.edges.front(), f.lane));
    }
    sc.trigger_s = std::round(g.uniform(4, 6) * 10) / 10;
  }
  attach_script(r, p, sc);
  return r;
}

// --- 31 CrossingBicycleFlow ---------------------------------------------------------------------

const FlowDefaults kBikeDefaults = {{8, 10, 11, 12, 12}, {15, 10, 14, 5, 12}, {29, 29, 30, 26, 25}};

Result<RouteDefinition> build_bicycle_flow(const ScenarioParams& p) {
  Draws g(p, "geometry");
  RouteShape shape = route_shape(p);
  double turn = -std::max(std::abs(shape.turn), 30.0);  // every route turns left
  bool signalized = g.chance(0.5);
  std::string control = signalized ? "traffic_light" : "priority";
  double bike = std::round(g.uniform(1.5, 2.0) * 10) / 10;
  JunctionPlan j = plan_junction(p, g, 'L', turn, shape.length, 0, true, control, bike);
  j.tp.major_arms = {"S", "N"};
  JunctionGeometry geo(j.tp);
  FlowParams fp = flow_params(p, kBikeDefaults);
  RouteDefinition r = base_definition(
      p, "CrossingBicycleFlow",
      fmt::format("{} junction with bike lanes ({} lane{}), ego turns left across cyclists coming from the far arm's "
                  "bike lane ({:.1f} m/s, gaps U({:.0f}, {:.0f}) m)",
                  signalized ? "signalised" : control, j.tp.lanes, j.tp.lanes > 1 ? "s" : "", fp.speed, fp.gap_lo,
                  fp.gap_hi));
  set_junction_route(r.setup, j.tp, "S", j.exit, j.lane, j.entry_s, j.exit_len);
  FlowSpec f;
  f.prefix = "sc_bike_";
  f.vclass = "bicycle";
  f.edges = {"Nin", "Sout"};
  f.lane = geo.sumo_lane(LaneSlot::Bike);
  f.source_pos = -g.uniform(15, 30);
  f.sink_pos = 40.0;
  f.speed = fp.speed;
  f.gap_lo = fp.gap_lo;
  f.gap_hi = fp.gap_hi;
  f.prefill = true;
  // scenario_runner's BicycleFlow has no collision sensor, but CARLA's physics stop a bicycle at
  // what it hits and the stream piles up behind it; our SUMO bicycles are kinematic and would ride
  // through the ego, so the flow-wide switch stands in for that (docs/scenario_fidelity.md).
  f.switch_on_collision = true;
  ScenarioScript sc;
  sc.trigger_s = std::round(g.uniform(6, 8) * 10) / 10;
  sc.timeout = true;
  if (signalized) {
    sc.lights = LightPlan::AllRedThenEgoGreen;
    sc.ego_edges = {"Sin"};
  }
  sc.flows = {f};
  sc.bg.junction_clear = sc.bg.clear_ego_entry = sc.bg.freeze_entries = true;
  sc.end = EndKind::JunctionExit;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

}  // namespace

void register_junction_f_scenarios() {
  // Flow ranges: spec section 9; geometry ranges: the lengths and turns of the original routes.
  struct Ranges {
    double v_lo, v_hi, f_lo, f_hi, t_lo, t_hi, len_lo, len_hi, turn_lo, turn_hi;
  };
  const Ranges ranges[] = {
      {9, 11, 15, 24, 25, 28, 71, 81, -93, -90},   // SignalizedJunctionLeftTurn
      {8, 11, 15, 24, 25, 30, 75, 83, -109, -90},  // NonSignalizedJunctionLeftTurn
      {10, 14, 19, 24, 26, 38, 64, 77, 86, 90},    // SignalizedJunctionRightTurn
      {8, 14, 16, 22, 25, 30, 71, 81, 87, 96},     // NonSignalizedJunctionRightTurn
      {8, 10, 16, 24, 25, 30, 76, 86, -115, -90},  // SignalizedJunctionLeftTurnEnterFlow
      {8, 10, 15, 19, 26, 30, 78, 87, -90, -87},   // NonSignalizedJunctionLeftTurnEnterFlow
  };
  for (size_t i = 0; i < std::size(kTurnFlows); ++i) {
    const TurnFlowType& t = kTurnFlows[i];
    const Ranges& q = ranges[i];
    register_scenario_type(make_type(
        t.name, t.signalized ? "J-X (TLS)" : "J-X (priority/stop)",
        flow_param_specs(q.v_lo, q.v_hi, q.f_lo, q.f_hi, q.t_lo, q.t_hi) +
            geometry_params(q.len_lo, q.len_hi, q.turn_lo, q.turn_hi),
        [&t](const ScenarioParams& p) { return build_turn_flow(t, p); }));
  }
  register_scenario_type(make_type("EnterActorFlow", "J-X / M-ON",
                                   flow_param_specs(12, 19, 17, 30, 30, 39) + geometry_params(77, 86, -93, 90),
                                   build_enter_flow));
  register_scenario_type(make_type("CrossingBicycleFlow", "J-X (+bike lane)",
                                   flow_param_specs(8, 12, 5, 15, 25, 30) + geometry_params(79, 85, -90, -90),
                                   build_bicycle_flow));
}

}  // namespace cvla
