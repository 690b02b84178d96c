// The smoke suite: small purpose-built routes driven by `cruise`. Each route makes one
// Bench2Drive infraction fire; its twin differs in one thing and must stay clean of it.
#include <fmt/format.h>

#include "scenarios/suite.h"
#include "scenarios/templates.h"

namespace cvla {

namespace {

// Scenario behaviour of the smoke routes: the hooks Bench2Drive's scenarios use on the criteria.
struct SmokeHooks : ScenarioHooks {
  bool wrong_lane_off = false;
  // A ScenarioTimeout window from route metre `timeout_from` to `timeout_to` (or the limit).
  double timeout_from = -1, timeout_to = 1e9, timeout_limit = 240.0;
  // Yield-to-emergency-vehicle test on the SUMO vehicle `ev_id`.
  std::string ev_id;

  bool timeout_running = false, timeout_done = false;
  bool ev_running = false, ev_done = false;
  double ev_near_since = -1;
  double ev_front_since_s = -1;  // EV's distance driven when it first got in front
  double ev_driven = 0;          // metres the EV has driven since it appeared

  double progress(const World& w, const RouteCriteria& c) const {
    return w.route().cumulative()[std::min<size_t>(c.route_index(), w.route().size() - 1)];
  }

  Status on_start(World& w, RouteCriteria& c) override {
    if (wrong_lane_off) c.set_wrong_lane_check(false);
    return Status::ok();
  }

  Status on_tick(World& w, RouteCriteria& c) override {
    double s = progress(w, c);
    if (timeout_from >= 0 && !timeout_running && !timeout_done && s >= timeout_from) {
      c.start_scenario_timeout(w.time(), timeout_limit);
      timeout_running = true;
    }
    // The scenario ends when the ego leaves its area or when its timer runs out.
    if (timeout_running && (s >= timeout_to || c.scenario_timeout_fired())) {
      c.stop_scenario_timeout(w.time());
      timeout_running = false;
      timeout_done = true;
    }
    if (!ev_id.empty() && !ev_done) {
      const ActorState* ev = nullptr;
      for (const auto& a : w.actors())
        if (a.id == ev_id) ev = &a;
      if (ev) {
        if (!ev_running) {
          c.start_ev_test();
          ev_running = true;
        }
        const EgoState& e = w.ego();
        bool ego_ahead = heading_vec(ev->box.yaw).dot(e.position - ev->box.center) > 0;
        c.ev_status(ego_ahead);
        double dist = (e.position - ev->box.center).norm();
        if (dist < 50 && ev_near_since < 0) ev_near_since = w.time();
        ev_driven += ev->speed * kTickSeconds;
        if (!ego_ahead && ev_front_since_s < 0) ev_front_since_s = ev_driven;
        bool end = (ev_near_since >= 0 && w.time() - ev_near_since > 10.0) ||
                   (ev_front_since_s >= 0 && ev_driven - ev_front_since_s > 50.0);
        if (end) {
          c.stop_ev_test(w.time(), e.position);
          ev_running = false;
          ev_done = true;
        }
      }
    }
    return Status::ok();
  }

  void on_finish(World& w, RouteCriteria& c) override {
    if (timeout_running) c.stop_scenario_timeout(w.time());
    if (ev_running) c.stop_ev_test(w.time(), w.ego().position);
  }
};

struct SmokeCase {
  const char* name;
  const char* expect;  // infraction key that must fire, "" = none, "status:<...>" = route end
  const char* description;
};

const SmokeCase kCases[] = {
    {"clean", "", "straight two-way road, cruise at 8 m/s: nothing fires"},
    {"vehicle_collision", "collisions_vehicle", "a stopped car stands in the ego lane"},
    {"vehicle_collision_twin", "", "the same car stands in the parking lane"},
    {"pedestrian_collision", "collisions_pedestrian", "a walker steps into the ego lane and stays"},
    {"pedestrian_collision_twin", "", "the same walker walks along the sidewalk"},
    {"layout_collision", "collisions_layout", "a traffic cone in the ego lane"},
    {"layout_collision_twin", "", "the same cone in the parking lane"},
    {"red_light", "red_light", "the ego's signal is held red; cruise drives through"},
    {"red_light_twin", "", "the signal is held green"},
    {"stop_sign", "stop_infraction", "stop sign on the minor road; cruise does not stop"},
    {"stop_sign_twin", "", "cruise stops for 1 s before the junction"},
    {"outside_lanes", "outside_route_lanes", "cruise swerves 5 m right over parking lane and sidewalk for 40 m"},
    {"outside_lanes_twin", "", "cruise keeps 0.6 m right of the centreline, inside its lane"},
    {"wrong_lane", "outside_route_lanes", "cruise drives 40 m in the oncoming lane"},
    {"wrong_lane_twin", "", "the same, with the wrong-lane check switched off as the TwoWays scenarios do"},
    {"route_deviation", "route_dev", "cruise leaves the road 40 m to the left"},
    {"route_deviation_twin", "outside_route_lanes", "cruise leaves the road 12 m to the left: off-lane, not deviated"},
    {"blocked", "vehicle_blocked", "cruise never moves"},
    {"blocked_twin", "", "cruise stands 55 s, then drives on"},
    {"min_speed", "min_speed_infractions", "cruise at 4 m/s beside oncoming traffic at about 9.7 m/s"},
    {"min_speed_twin", "min_speed_infractions", "no background traffic: every checkpoint is exactly 100 %"},
    {"yield_emergency", "yield_emergency_vehicle_infractions", "one-lane road, an emergency vehicle from behind cannot pass"},
    {"yield_emergency_twin", "", "two lanes: the emergency vehicle overtakes"},
    {"scenario_timeout", "scenario_timeouts", "cruise stops inside a scenario with a 20 s timeout (shortened for the smoke suite)"},
    {"scenario_timeout_twin", "", "cruise leaves the scenario area within its 20 s"},
    {"tick_cap", "status:Failed - TickRuntime", "cruise waits inside a 240 s scenario: the 4000-tick cap ends the route"},
};
constexpr int kNumCases = sizeof(kCases) / sizeof(kCases[0]);

// Lateral centre (y) of a lane of the `fwd` edge, counted from the right kerb, on a straight road.
double fwd_lane_y(const StraightRoadParams& p, const std::string& which, int driving_index = 0) {
  // Lanes stack leftwards from the kerb: sidewalk, parking, bike, driving 0..n-1; the edge's
  // left boundary is y = 0 (netconvert spreads lanes to the right of the centreline).
  double total = p.sidewalk + p.parking + p.bike + p.lanes_fwd * p.lane_width;
  double y = -total;  // right kerb
  if (which == "sidewalk") return y + p.sidewalk / 2;
  y += p.sidewalk;
  if (which == "parking") return y + p.parking / 2;
  y += p.parking + p.bike;
  return y + (driving_index + 0.5) * p.lane_width;
}

TrafficSpec oncoming_flow(double period) {
  TrafficSpec t;
  t.id = "bg_oncoming";
  t.edges = {"back"};
  t.depart = 0;
  t.end = 400;
  t.period = period;
  t.depart_speed = "max";
  return t;
}

}  // namespace

int smoke_suite_size() { return kNumCases; }

RouteDefinition make_smoke_route(int index, uint64_t seed) {
  const SmokeCase& c = kCases[index];
  RouteDefinition r;
  r.meta.suite = "smoke";
  r.meta.index = index;
  r.meta.scenario_type = "Smoke";
  r.meta.scenario_name = fmt::format("smoke_{}", c.name);
  r.meta.weather_id = "0";
  r.description = c.description;
  r.expect = c.expect;
  r.default_settings["agent.speed"] = "8";
  const std::string name = c.name;
  auto hooks = std::make_shared<SmokeHooks>();
  bool use_hooks = false;

  StraightRoadParams road;
  road.length = 160;
  road.parking = 2.5;
  auto& s = r.setup;
  s.weather.preset = 0;
  bool junction = name.rfind("red_light", 0) == 0 || name.rfind("stop_sign", 0) == 0;
  if (junction) {
    CrossJunctionParams j;
    j.control = name.rfind("red_light", 0) == 0 ? "traffic_light" : "priority_stop";
    j.minor_is_ns = true;
    s.network = cross_junction(j);
    s.route_edges = junction_route("S", "N");
    s.start_s = 20;
    s.end_margin = 20;
    if (name == "red_light") s.fixed_tls_states = {{"C", "all:r"}};
    if (name == "red_light_twin") s.fixed_tls_states = {{"C", "all:G"}};
    if (name == "stop_sign_twin") {
      r.default_settings["agent.stop_before_junction"] = "3.5";
      r.default_settings["agent.stop_for"] = "1";
    }
  } else {
    if (name.rfind("yield_emergency", 0) == 0) {
      road.length = 260;
      road.lanes_fwd = name == "yield_emergency" ? 1 : 2;
    }
    s.network = straight_road(road);
    s.route_edges = {"fwd"};
    s.start_s = 5;
    s.traffic.push_back(oncoming_flow(6.0));
  }
  const double lane_y = fwd_lane_y(road, "driving");
  auto cone = [](const std::string& id, Vec2 at) {
    PropSpec p;
    p.id = id;
    p.type_id = "static.prop.constructioncone";
    p.role = ActorRole::Prop;
    p.box = {at, 0.0, 0.3, 0.3};
    return p;
  };
  auto parked_car = [](const std::string& id, Vec2 at) {
    ScriptedActorSpec a;  // a car that never starts: a vehicle actor, not a parked mesh
    a.id = id;
    a.kind = ActorKind::Vehicle;
    a.role = ActorRole::Scenario;
    a.type_id = "vehicle.car";
    a.half_length = 2.3;
    a.half_width = 0.93;
    a.path = {at, at + Vec2(1, 0)};
    a.speed = 0;
    return a;
  };
  if (name == "vehicle_collision") s.scripted.push_back(parked_car("sc_car", {70, lane_y}));
  if (name == "vehicle_collision_twin") s.scripted.push_back(parked_car("sc_car", {70, fwd_lane_y(road, "parking")}));
  if (name.rfind("pedestrian_collision", 0) == 0) {
    ScriptedActorSpec w;
    w.id = "sc_walker";
    w.kind = ActorKind::Pedestrian;
    w.type_id = "walker.pedestrian";
    double sw = fwd_lane_y(road, "sidewalk");
    if (name == "pedestrian_collision") w.path = {Vec2(70, sw), Vec2(70, lane_y)};
    else w.path = {Vec2(60, sw), Vec2(90, sw)};
    w.speed = 1.6;
    w.trigger_point = Vec2(70, lane_y);
    w.trigger_distance = 30;
    s.scripted.push_back(w);
  }
  if (name == "layout_collision") s.props.push_back(cone("cone_0", {70, lane_y}));
  if (name == "layout_collision_twin") s.props.push_back(cone("cone_0", {70, fwd_lane_y(road, "parking")}));
  if (name == "outside_lanes") {
    r.default_settings["agent.offset"] = "-5";
    r.default_settings["agent.offset_from"] = "40";
    r.default_settings["agent.offset_to"] = "80";
  }
  if (name == "outside_lanes_twin") r.default_settings["agent.offset"] = "-0.6";
  if (name.rfind("wrong_lane", 0) == 0) {
    r.default_settings["agent.offset"] = fmt::format("{:.2f}", road.lane_width);
    r.default_settings["agent.offset_from"] = "40";
    r.default_settings["agent.offset_to"] = "80";
    if (name == "wrong_lane_twin") hooks->wrong_lane_off = use_hooks = true;
    s.traffic.clear();  // nothing oncoming: the lane is free, only the check differs
  }
  if (name == "route_deviation") {
    r.default_settings["agent.offset"] = "40";
    r.default_settings["agent.offset_from"] = "40";
  }
  if (name == "route_deviation_twin") {
    r.default_settings["agent.offset"] = "12";
    r.default_settings["agent.offset_from"] = "40";
    r.default_settings["agent.offset_to"] = "70";
  }
  if (name == "blocked") r.default_settings["agent.speed"] = "0";
  if (name == "blocked_twin") {
    r.default_settings["agent.stop_at"] = "20";
    r.default_settings["agent.stop_for"] = "55";
  }
  if (name == "min_speed") r.default_settings["agent.speed"] = "4";
  if (name == "min_speed_twin") {
    r.default_settings["agent.speed"] = "4";
    s.traffic.clear();
  }
  if (name.rfind("yield_emergency", 0) == 0) {
    s.start_s = 60;
    r.default_settings["agent.speed"] = "6";
    TrafficSpec ev;
    ev.id = "sc_ev";
    ev.edges = {"fwd"};
    ev.vclass = "emergency";
    ev.depart = 1.0;
    ev.depart_lane = name == "yield_emergency" ? "0" : "1";
    ev.depart_pos = "0";
    ev.max_speed = 22;
    ev.speed_factor = 1.5;
    ev.role = ActorRole::Emergency;
    // Lane indices in SUMO count the sidewalk and parking lanes.
    ev.depart_lane = std::to_string(s.network.first_driving_lane("fwd") + (name == "yield_emergency" ? 0 : 1));
    s.traffic.push_back(ev);
    hooks->ev_id = "sc_ev";
    use_hooks = true;
  }
  if (name.rfind("scenario_timeout", 0) == 0 || name == "tick_cap") {
    hooks->timeout_from = 20;
    hooks->timeout_to = 100;
    hooks->timeout_limit = name == "tick_cap" ? 240.0 : 20.0;
    use_hooks = true;
    if (name != "scenario_timeout_twin") r.default_settings["agent.stop_at"] = "40";
  }
  // A little weather variety so sensors and grip see it: every third route wet, every fourth at night.
  if (index % 3 == 2) s.weather = Weather{14, 100, 100, 50, 50, 100, 45, 10};
  if (index % 4 == 3) s.weather.sun_altitude = -90;
  r.meta.weather_id = std::to_string(s.weather.preset);
  (void)seed;
  if (use_hooks) r.make_hooks = [hooks] { return std::make_unique<SmokeHooks>(*hooks); };
  return r;
}

}  // namespace cvla
