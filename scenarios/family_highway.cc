// Family G (spec 4.G) less ParkingExit and SequentialLaneChange: HighwayCutIn, HighwayExit,
// MergerIntoSlowTraffic, MergerIntoSlowTrafficV2, InterurbanActorFlow, InterurbanAdvancedActorFlow,
// on the M-ON / M-OFF / M-IU templates (scenarios/templates_highway.h). The merge or diverge area
// is one long junction starting 20-24 m into the route.
#include <fmt/format.h>

#include "scenarios/catalog.h"
#include "scenarios/family_junction_common.h"
#include "scenarios/templates_highway.h"

namespace cvla {

namespace {

using namespace jx;

ScenarioType make_type(const std::string& name, const std::string& tmpl, std::vector<ParamSpec> params,
                       std::function<Result<RouteDefinition>(const ScenarioParams&)> build) {
  return ScenarioType{name, "G", tmpl, std::move(params), std::move(build)};
}

std::vector<ParamSpec> operator+(std::vector<ParamSpec> a, const std::vector<ParamSpec>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

std::vector<ParamSpec> flow_param_specs(double v_lo, double v_hi, double f_lo, double f_hi, double t_lo, double t_hi) {
  std::vector<ParamSpec> v = {num_spec("flow_speed", v_lo, v_hi, "speed of the scripted stream, m/s")};
  return v + interval_params("source_dist_interval", f_lo, f_hi, t_lo, t_hi, "gap between spawned cars");
}

FlowSpec make_flow(const std::string& prefix, std::vector<std::string> edges, int lane, double source, double sink,
                   const FlowParams& fp, bool prefill) {
  FlowSpec f;
  f.prefix = prefix;
  f.edges = std::move(edges);
  f.lane = lane;
  f.source_pos = source;
  f.sink_pos = sink;
  f.speed = fp.speed;
  f.gap_lo = fp.gap_lo;
  f.gap_hi = fp.gap_hi;
  f.prefill = prefill;
  return f;
}

double lane_width(Draws& g) { return std::round(g.uniform(3.4, 3.8) * 10) / 10; }

// --- 32 HighwayCutIn ------------------------------------------------------------------------------

Result<RouteDefinition> build_cut_in(const ScenarioParams& p) {
  Draws g(p, "geometry");
  RouteShape shape = route_shape(p);
  OnRampParams op;
  op.lanes = g.chance(0.5) ? 2 : 3;
  op.lane_width = lane_width(g);
  op.zone = std::round(g.uniform(54, 90));
  op.angle_deg = std::round(g.uniform(20, 40));
  op.accel_lane = true;
  double entry = g.uniform(20, 24);
  // The route's length decides how much of the merge area and the road after it it covers.
  op.zone = std::max(54.0, std::min(op.zone, shape.length - entry - 32.0));
  double exit_part = std::clamp(shape.length - entry - op.zone, 30.0, op.accel_length - 10);
  RouteDefinition r = base_definition(
      p, "HighwayCutIn",
      fmt::format("highway ({} lanes) past an on-ramp ({:.0f} m merge area, acceleration lane); a ramp car times its "
                  "arrival with the ego and cuts into the ego's lane at 80 % of its speed",
                  op.lanes, op.zone));
  r.setup.network = on_ramp_network(op);
  r.setup.route_edges = {"Hin", "Hout"};
  r.setup.ego_lane = 0;
  r.setup.start_s = op.in_length - entry;
  r.setup.end_margin = op.accel_length - exit_part;
  ScenarioScript sc;
  sc.trigger_s = std::round(g.uniform(2, 10) * 10) / 10;
  CutInSpec c;
  c.start_edge = "Rin";
  c.start_pos = on_ramp_lane_length(op) - g.uniform(3, 10);
  c.edges = {"Rin", "Hout"};
  c.side_lane = "Hout_0";
  c.ego_lane = "Hout_1";
  sc.cutin = c;
  sc.bg.junction_clear = sc.bg.entry_sources_off = true;
  sc.bg.close_lanes = {"Rin_0"};  // the ramp entry emptied
  sc.bg.extend_exit = 170.0;
  sc.end = EndKind::CutInDone;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

// --- 33 HighwayExit -------------------------------------------------------------------------------

Result<RouteDefinition> build_exit(const ScenarioParams& p) {
  static const FlowDefaults d = {{14, 10, 13, 13, 15}, {17, 20, 16, 11, 20}, {36, 40, 33, 46, 40}};
  Draws g(p, "geometry");
  RouteShape shape = route_shape(p);
  FlowParams fp = flow_params(p, d);
  OffRampParams op;
  op.lanes = g.chance(0.6) ? 2 : 3;
  op.lane_width = lane_width(g);
  op.zone = std::round(g.uniform(50, 80));
  op.angle_deg = std::clamp(std::abs(shape.turn), 12.0, 66.0);
  double entry = g.uniform(20, 24);
  double ramp_len = op.parallel + 50 * deg2rad(op.angle_deg) + 90;
  double exit_part = std::clamp(shape.length - entry - op.zone, 25.0, ramp_len - 10);
  RouteDefinition r = base_definition(
      p, "HighwayExit",
      fmt::format("highway ({} lanes) with an exit on the right ({:.0f} m diverge area); the ego must cross a dense "
                  "stream in the right lane ({:.1f} m/s, gaps U({:.0f}, {:.0f}) m) to take it",
                  op.lanes, op.zone, fp.speed, fp.gap_lo, fp.gap_hi));
  r.setup.network = off_ramp_network(op);
  r.setup.route_edges = {"Hin", "Rout"};
  r.setup.ego_lane = 1;
  r.setup.start_s = op.in_length - entry;
  r.setup.end_margin = ramp_len - exit_part;
  ScenarioScript sc;
  sc.trigger_s = std::round(g.uniform(0, 4.3) * 10) / 10;
  double source = r.setup.start_s + sc.trigger_s - g.uniform(26, 29);
  double sink = std::max(10.0, g.uniform(73, 145) - (entry - sc.trigger_s) - op.zone);
  sc.flows = {make_flow("sc_flow_", {"Hin", "Hout"}, 0, source, std::min(sink, op.out_length - 10), fp, true)};
  sc.bg.close_lanes = {"Hin_0", "Hout_0"};  // background removed from the flow lane
  sc.timeout = true;
  sc.end = EndKind::JunctionExit;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

// --- 34 MergerIntoSlowTraffic, 35 MergerIntoSlowTrafficV2 -----------------------------------------

Result<RouteDefinition> build_merger(const ScenarioParams& p, bool v2) {
  static const FlowDefaults d1 = {{9, 9, 9, 9, 10}, {16, 14, 15, 15, 15}, {33, 38, 36, 38, 42}};
  static const FlowDefaults d2 = {{10, 10, 10, 10, 10}, {11, 12, 14, 11, 14}, {33, 30, 30, 33, 34}};
  Draws g(p, "geometry");
  RouteShape shape = route_shape(p);
  FlowParams fp = flow_params(p, v2 ? d2 : d1);
  OnRampParams op;
  op.lanes = g.chance(0.5) ? 1 : 2;
  op.lane_width = lane_width(g);
  op.speed = 16.67;
  op.ramp_speed = 16.67;
  op.zone = std::round(v2 ? g.uniform(74, 103) : g.uniform(90, 140));
  // The ego's ramp bends by the route's turn (MergerIntoSlowTraffic); V2's ramp is the stream's.
  op.angle_deg = v2 ? std::round(g.uniform(25, 45)) : std::clamp(std::abs(shape.turn), 12.0, 40.0);
  op.parallel = 40;
  double entry = g.uniform(20, 24);
  double exit_part = std::clamp(shape.length - entry - op.zone, 30.0, op.out_length - 20);
  double ramp_len = on_ramp_lane_length(op);
  std::string type = v2 ? "MergerIntoSlowTrafficV2" : "MergerIntoSlowTraffic";
  RouteDefinition r = base_definition(
      p, type,
      v2 ? fmt::format("main road ({} lane{}); slow dense traffic ({:.1f} m/s, gaps U({:.0f}, {:.0f}) m) from a joining "
                       "road merges into the ego's lane over {:.0f} m",
                       op.lanes, op.lanes > 1 ? "s" : "", fp.speed, fp.gap_lo, fp.gap_hi, op.zone)
         : fmt::format("the ego's road converges over {:.0f} m with the right lane of a road ({} lane{}) carrying slow "
                       "dense traffic ({:.1f} m/s, gaps U({:.0f}, {:.0f}) m)",
                       op.zone, op.lanes, op.lanes > 1 ? "s" : "", fp.speed, fp.gap_lo, fp.gap_hi));
  r.setup.network = on_ramp_network(op);
  ScenarioScript sc;
  sc.trigger_s = std::round((v2 ? g.uniform(0, 6.1) : g.uniform(2, 6)) * 10) / 10;
  double behind = entry - sc.trigger_s;  // trigger point to the junction
  double sink = exit_part - 8.0;
  if (!v2) {
    r.setup.route_edges = {"Rin", "Hout"};
    r.setup.start_s = ramp_len - entry;
    // The stream: the main road's right lane, from 26-29 m behind the trigger (beside the ramp).
    sc.flows = {make_flow("sc_flow_", {"Hin", "Hout"}, 0, -(behind + g.uniform(26, 29)), sink, fp, true)};
    sc.bg.close_lanes = {"Hin_0"};
  } else {
    r.setup.route_edges = {"Hin", "Hout"};
    r.setup.start_s = op.in_length - entry;
    // The stream comes down the ramp from before its bend.
    double source = -(op.parallel + 50 * deg2rad(op.angle_deg) + g.uniform(5, 20));
    sc.flows = {make_flow("sc_flow_", {"Rin", "Hout"}, 0, source, sink, fp, true)};
    sc.bg.close_lanes = {"Rin_0"};
  }
  r.setup.ego_lane = 0;
  r.setup.end_margin = op.out_length - exit_part;
  sc.bg.clear_ego_entry = sc.bg.entry_sources_off = sc.bg.route_sources_off = true;
  sc.bg.junction_clear = !v2;
  sc.bg.extend_exit = 20.0;
  sc.timeout = true;
  sc.end = EndKind::FlowEnd;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

// --- 36 InterurbanActorFlow, 37 InterurbanAdvancedActorFlow ---------------------------------------

Result<RouteDefinition> build_interurban(const ScenarioParams& p, bool advanced) {
  static const FlowDefaults d1 = {{16, 16, 16, 15, 16}, {53, 49, 42, 46, 49}, {78, 86, 98, 82, 86}};
  static const FlowDefaults d2 = {{17, 18, 16, 17, 18}, {42, 36, 42, 42, 36}, {84, 94, 91, 84, 94}};
  Draws g(p, "geometry");
  RouteShape shape = route_shape(p);
  FlowParams fp = flow_params(p, advanced ? d2 : d1);
  InterurbanParams ip;
  ip.lane_width = lane_width(g);
  ip.side_joins = advanced;
  ip.lanes_east = advanced ? 1 : 2;
  ip.lanes_west = advanced ? 1 : (g.chance(0.5) ? 1 : 2);
  ip.zone = std::round(advanced ? g.uniform(66, 100) : g.uniform(60, 100));
  ip.angle_deg = advanced ? std::clamp(std::abs(shape.turn), 24.0, 66.0) : std::clamp(std::abs(shape.turn), 18.0, 46.0);
  double entry = g.uniform(20, 24);
  ip.zone = std::max(advanced ? 66.0 : 57.0, std::min(ip.zone, shape.length - entry - 25.0));
  double side_len = interurban_side_lane_length(ip);
  ScenarioScript sc;
  sc.trigger_s = std::round((advanced ? g.uniform(6, 8) : g.uniform(4, 8)) * 10) / 10;
  double behind = entry - sc.trigger_s;
  std::string type = advanced ? "InterurbanAdvancedActorFlow" : "InterurbanActorFlow";
  RouteDefinition r;
  if (!advanced) {
    r = base_definition(p, type,
                        fmt::format("two-way interurban road; the ego leaves it to the left ({:.0f} deg, {:.0f} m diverge "
                                    "area) across a fast stream in the lane left of it ({:.1f} m/s, gaps U({:.0f}, {:.0f}) m)",
                                    ip.angle_deg, ip.zone, fp.speed, fp.gap_lo, fp.gap_hi));
    r.setup.network = interurban_network(ip);
    r.setup.route_edges = {"Ein", "Sout"};
    r.setup.start_s = ip.in_length - entry;
    double exit_part = std::clamp(shape.length - entry - ip.zone, 25.0, side_len - 10);
    r.setup.end_margin = side_len - exit_part;
    double sink = std::max(15.0, g.uniform(84, 135) - behind - ip.zone);
    sc.flows = {make_flow("sc_flow_", {"Ein", "Eout"}, 1, -(behind + g.uniform(20, 30)), sink, fp, false)};
    sc.bg.clear_ego_entry = sc.bg.oncoming_off = true;
    sc.bg.close_lanes = {"Ein_1", "Eout_1"};
    sc.end = EndKind::JunctionExit;
  } else {
    r = base_definition(p, type,
                        fmt::format("a side road joins a two-way interurban road from the right ({:.0f} deg, {:.0f} m merge "
                                    "area); streams in both directions ({:.1f} m/s, gaps U({:.0f}, {:.0f}) m)",
                                    ip.angle_deg, ip.zone, fp.speed, fp.gap_lo, fp.gap_hi));
    r.setup.network = interurban_network(ip);
    r.setup.route_edges = {"Sin", "Eout"};
    r.setup.start_s = side_len - entry;
    double exit_part = std::clamp(shape.length - entry - ip.zone, 25.0, ip.out_length - 20);
    r.setup.end_margin = ip.out_length - exit_part;
    double src1 = g.uniform(20, 40), snk1 = g.uniform(20, 40);
    // Flow 1 in the direction the ego joins; flow 2 the other way, beside it.
    sc.flows = {make_flow("sc_flow1_", {"Ein", "Eout"}, 0, -src1, snk1, fp, false),
                make_flow("sc_flow2_", {"Win", "Wout"}, 0, ip.out_length - snk1, src1, fp, false)};
    sc.end = EndKind::None;  // 10 m past flow 2's end, behind the ego: the route ends first
    sc.bg.junction_clear = sc.bg.clear_ego_entry = sc.bg.entry_sources_off = true;
    sc.bg.route_sources_off = sc.bg.oncoming_off = true;
    sc.bg.close_lanes = {"Ein_0", "Win_0"};
    sc.bg.extend_exit = 20.0;
  }
  r.setup.ego_lane = 0;
  sc.timeout = true;
  sc.seed = behaviour_seed(p);
  attach_script(r, p, sc);
  return r;
}

}  // namespace

void register_highway_scenarios() {
  register_scenario_type(make_type("HighwayCutIn", "M-ON", geometry_params(106, 142, 0, 0), build_cut_in));
  register_scenario_type(make_type("HighwayExit", "M-OFF",
                                   flow_param_specs(10, 15, 11, 20, 33, 46) + geometry_params(100, 166, -23, 66),
                                   build_exit));
  register_scenario_type(make_type("MergerIntoSlowTraffic", "M-ON",
                                   flow_param_specs(9, 10, 14, 16, 33, 42) + geometry_params(138, 223, -20, 36),
                                   [](const ScenarioParams& p) { return build_merger(p, false); }));
  register_scenario_type(make_type("MergerIntoSlowTrafficV2", "M-ON",
                                   flow_param_specs(10, 10, 11, 14, 30, 34) + geometry_params(124, 151, 0, 0),
                                   [](const ScenarioParams& p) { return build_merger(p, true); }));
  register_scenario_type(make_type("InterurbanActorFlow", "M-IU",
                                   flow_param_specs(15, 16, 42, 53, 78, 98) + geometry_params(107, 160, -46, 0),
                                   [](const ScenarioParams& p) { return build_interurban(p, false); }));
  register_scenario_type(make_type(
      "InterurbanAdvancedActorFlow", "M-IU",
      std::vector<ParamSpec>{choice_spec("direction", {"right"}, "side the ego's road joins from")} +
          flow_param_specs(16, 18, 36, 42, 84, 94) + geometry_params(115, 155, 24, 66),
      [](const ScenarioParams& p) { return build_interurban(p, true); }));
}

}  // namespace cvla
