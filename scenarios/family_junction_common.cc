#include "scenarios/family_junction_common.h"

#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <unordered_set>

#include "core/hash.h"
#include "scenarios/b2d_routes.h"
#include "sim/world.h"

namespace cvla::jx {

// ---------------------------------------------------------------------------------------------
// Draws and parameters

Draws::Draws(const ScenarioParams& p, std::string_view purpose)
    : s_(derive_seed(p.seed * 1000003ULL + static_cast<uint64_t>(p.variant), p.type + "/" + std::string(purpose))) {}

double Draws::unit() {
  s_ = splitmix64(s_);
  return static_cast<double>(s_ >> 11) * (1.0 / 9007199254740992.0);
}

ParamSpec num_spec(const std::string& name, double lo, double hi, const std::string& doc) {
  ParamSpec s;
  s.name = name;
  s.lo = lo;
  s.hi = hi;
  s.doc = doc;
  return s;
}

ParamSpec choice_spec(const std::string& name, std::vector<std::string> choices, const std::string& doc) {
  ParamSpec s;
  s.name = name;
  s.choices = std::move(choices);
  s.doc = doc;
  return s;
}

std::vector<ParamSpec> interval_params(const std::string& name, double from_lo, double from_hi, double to_lo,
                                       double to_hi, const std::string& doc) {
  return {num_spec(name + "_from", from_lo, from_hi, doc + " (lower end of U(from, to), m)"),
          num_spec(name + "_to", to_lo, to_hi, doc + " (upper end of U(from, to), m)")};
}

FlowParams flow_params(const ScenarioParams& p, const FlowDefaults& d) {
  int k = ((p.variant % 5) + 5) % 5;
  FlowParams f;
  f.speed = p.number("flow_speed", d.flow_speed[k]);
  f.gap_lo = p.number("source_dist_interval_from", d.from[k]);
  f.gap_hi = p.number("source_dist_interval_to", d.to[k]);
  if (f.gap_hi < f.gap_lo) std::swap(f.gap_lo, f.gap_hi);
  return f;
}

RouteDefinition base_definition(const ScenarioParams& p, const std::string& type, const std::string& description) {
  RouteDefinition r;
  r.meta.suite = p.suite;
  r.meta.index = p.index;
  r.meta.scenario_type = type;
  r.meta.scenario_name = fmt::format("{}_{}", type, p.variant);
  r.meta.weather_id = p.weather_id.empty() ? std::to_string(p.weather.preset) : p.weather_id;
  r.setup.weather = p.weather;
  r.description = description;
  return r;
}

std::vector<ParamSpec> geometry_params(double len_lo, double len_hi, double turn_lo, double turn_hi) {
  return {num_spec("length", len_lo, len_hi, "route length, m"),
          num_spec("turn", turn_lo, turn_hi, "net turn of the route, degrees, negative = left, 0 = straight")};
}

uint64_t behaviour_seed(const ScenarioParams& p) {
  return derive_seed(p.seed ^ splitmix64(p.run_seed + 0x5bd1e995ULL), p.type + "/behaviour");
}

RouteShape route_shape(const ScenarioParams& p) {
  RouteShape r;
  auto idx = b2d220_indices_of(p.type);
  if (!idx.empty()) {
    const B2dRouteFacts& f = b2d220_route(idx[((p.variant % 5) + 5) % 5 % idx.size()]);
    r.length = f.length;
    r.turn = f.turn_deg;
  }
  r.length = p.number("length", r.length);
  r.turn = p.number("turn", r.turn);
  return r;
}

char move_of_turn(double turn) { return turn <= -20 ? 'L' : (turn >= 20 ? 'R' : 'S'); }

JunctionPlan plan_junction(const ScenarioParams& p, Draws& g, char move, double turn, double length, int lanes,
                           bool four_arms, const std::string& control, double bike, double entry_lo,
                           double entry_hi, double sidewalk) {
  JunctionPlan j;
  j.move = move;
  j.exit = exit_arm(move);
  if (move == 'S') four_arms = true;
  j.tp = draw_junction(g, lanes, four_arms, control, bike, sidewalk);
  // The exit arm along the turn: heading north (90 deg), a turn of t degrees (right positive)
  // leaves along 90 - t. Straight routes keep a small drawn tilt.
  double nominal = move == 'L' ? 180 : (move == 'R' ? 0 : 90);
  double a = move == 'S' ? nominal + std::clamp(-turn, -15.0, 15.0) : 90.0 - std::clamp(std::abs(turn), 30.0, 125.0) * (move == 'L' ? -1 : 1);
  for (auto& arm : j.tp.arms)
    if (arm.name == j.exit) arm.angle_deg = a;
  // Keep the other arms clear of the exit arm.
  for (auto& arm : j.tp.arms) {
    if (arm.name == j.exit || arm.name == "S") continue;
    double diff = std::abs(pymod(arm.angle_deg - a + 180.0, 360.0) - 180.0);
    if (diff < 50) arm.angle_deg += arm.angle_deg > a ? 50 - diff : diff - 50;
  }
  j.lane = ego_lane_for(move, j.tp.lanes, g);
  j.trigger_s = std::round(g.uniform(3.0, 9.0));
  j.entry_s = g.uniform(entry_lo, entry_hi);
  // The junction path: the chord from the ego's stop line to the exit lane's start, a quarter
  // circle being 11 % longer than its chord.
  JunctionGeometry geo(j.tp);
  Vec2 in = geo.point("S", true, j.tp.radius, LaneSlot::Driving, j.lane);
  Vec2 out = geo.point(j.exit, false, j.tp.radius, LaneSlot::Driving, j.lane);
  double path = (out - in).norm() * (1.0 + 0.11 * std::min(std::abs(turn), 90.0) / 90.0);
  double want = length - j.entry_s - path;
  // Long routes (T_Junction) get longer arms.
  if (want + 12.0 > geo.lane_length()) j.tp.arm_length = j.tp.radius + want + 15.0;
  JunctionGeometry geo2(j.tp);
  j.exit_len = std::clamp(want, 22.0, geo2.lane_length() - 10.0);
  return j;
}

JunctionTemplateParams draw_junction(Draws& g, int lanes, bool four_arms, const std::string& control, double bike,
                                     double sidewalk) {
  JunctionTemplateParams tp;
  tp.lanes = lanes > 0 ? lanes : (g.chance(0.5) ? 1 : 2);
  tp.lane_width = std::round(g.uniform(3.2, 3.6) * 10) / 10;
  tp.bike = bike;
  tp.sidewalk = sidewalk;
  tp.control = control;
  JunctionGeometry g0(tp);
  double hw = g0.half_width();
  tp.radius = std::round((hw + g.uniform(3.0, 7.0)) * 2) / 2;
  double jn = g.uniform(-6, 6), jw = g.uniform(-6, 6), je = g.uniform(-6, 6);
  if (four_arms) tp.arms = {{"S", 270}, {"N", 90 + jn}, {"W", 180 + jw}, {"E", je}};
  else tp.arms = {{"S", 270}, {"W", 180 + jw}, {"E", je}};
  return tp;
}

std::string exit_arm(char move) { return move == 'L' ? "W" : (move == 'R' ? "E" : "N"); }

int ego_lane_for(char move, int lanes, Draws& g) {
  if (lanes <= 1 || move == 'R') return 0;
  if (move == 'L') return lanes - 1;
  return g.pick(lanes);
}

const char* move_name(char move) { return move == 'L' ? "left" : (move == 'R' ? "right" : "straight"); }

void set_junction_route(WorldSetup& s, const JunctionTemplateParams& tp, const std::string& from,
                        const std::string& to, int ego_lane, double entry_s, double exit_len) {
  JunctionGeometry g(tp);
  s.network = junction_network(tp);
  s.route_edges = junction_movement(from, to);
  s.ego_lane = ego_lane;
  s.start_s = g.lane_length() - entry_s;
  s.end_margin = g.lane_length() - exit_len;
}

PathTrigger path_trigger(const Polyline& route, double s_conflict, double tta, double dist, double delay) {
  auto v = [](double s) { return std::min(kDesignSpeed, std::sqrt(2.0 * kDesignAccel * std::max(s, 0.0)) + 0.5); };
  // f(D) = D - max(dist, tta * v(s_c - D)) grows with D: bisect for its root.
  double lo = 0, hi = s_conflict + 50.0;
  for (int i = 0; i < 60; ++i) {
    double mid = (lo + hi) / 2;
    if (mid - std::max(dist, tta * v(s_conflict - mid)) < 0) lo = mid;
    else hi = mid;
  }
  PathTrigger t;
  // A start delay after the trigger moves the trigger that much later in time.
  double d = lo - delay * v(s_conflict - lo);
  t.route_s = s_conflict - std::max(d, 1.0);
  t.speed = v(t.route_s);
  t.point = route.at(std::max(t.route_s, 0.0) + t.radius);
  return t;
}

ScriptedActorSpec crossing_actor(const std::string& id, bool bicycle, Vec2 from, Vec2 to, double speed,
                                 const PathTrigger& trigger) {
  ScriptedActorSpec a;
  a.id = id;
  a.role = ActorRole::Scenario;
  if (bicycle) {
    a.kind = ActorKind::Bicycle;
    a.type_id = "vehicle.bicycle";
    a.half_length = 0.9;
    a.half_width = 0.35;
  } else {
    a.kind = ActorKind::Pedestrian;
    a.type_id = "walker.pedestrian";
    a.half_length = 0.25;
    a.half_width = 0.3;
  }
  a.path = {from, to};
  a.speed = speed;
  a.trigger_point = trigger.point;
  a.trigger_distance = trigger.radius;
  a.remove_at_end = true;
  return a;
}

// ---------------------------------------------------------------------------------------------
// Runtime helpers on the loaded SUMO network

namespace {

std::string edge_of_lane(const std::string& lane) {
  auto pos = lane.rfind('_');
  return pos == std::string::npos ? lane : lane.substr(0, pos);
}

bool is_internal(const std::string& lane) { return !lane.empty() && lane[0] == ':'; }

Polyline lane_shape(const std::string& lane) {
  std::vector<Vec2> pts;
  for (const auto& p : libsumo::Lane::getShape(lane).value) {
    Vec2 v(p.x, p.y);
    if (pts.empty() || (pts.back() - v).norm() > 1e-6) pts.push_back(v);
  }
  return Polyline(pts);
}

double yaw_to_sumo_angle(double yaw) { return pymod(90.0 - rad2deg(yaw), 360.0); }

// SUMO speed modes of flow cars. Constant velocity ignores everything (0). Respecting vehicles:
// safe speed behind leaders, acceleration and deceleration limits, foes already inside the
// junction (bit 5 clear); red lights (bit 4) and right of way at signs (bit 3) stay ignored, as
// the traffic manager's ignore_lights / ignore_signs at 100 % leave them.
constexpr int kFlowConstantMode = 0, kFlowRespectMode = 7;
// Ticks after its insertion (or its move into a junction lane) during which a flow car's box is
// not yet where the script put it: no collision is read from it then.
constexpr int kFlowSettleTicks = 2;

// A vehicle path through the network as lanes with their start metres.
struct LanePath {
  Polyline line;
  std::vector<std::string> lanes;
  std::vector<double> start;   // path metre where each lane begins
  std::vector<double> length;  // SUMO lane lengths
  // Path metre of a position on a lane of the path; -1 when the lane is not on it.
  double s_of(const std::string& lane, double pos) const {
    for (size_t i = 0; i < lanes.size(); ++i)
      if (lanes[i] == lane) return start[i] + pos;
    return -1;
  }
  int lane_at(double s) const {
    for (size_t i = lanes.size(); i-- > 0;)
      if (s >= start[i]) return static_cast<int>(i);
    return 0;
  }
};

Result<LanePath> resolve_path(const std::vector<std::string>& edges, int lane0) {
  LanePath p;
  std::vector<Vec2> pts;
  double s = 0;
  std::string lane = edges.front() + "_" + std::to_string(lane0);
  auto add = [&](const std::string& l) {
    Polyline sh = lane_shape(l);
    double len = libsumo::Lane::getLength(l);
    p.lanes.push_back(l);
    p.start.push_back(s);
    p.length.push_back(len);
    s += len;
    for (const auto& v : sh.points())
      if (pts.empty() || (pts.back() - v).norm() > 1e-6) pts.push_back(v);
  };
  for (size_t k = 0; k < edges.size(); ++k) {
    add(lane);
    if (k + 1 == edges.size()) break;
    const libsumo::TraCIConnection* link = nullptr;
    auto links = libsumo::Lane::getLinks(lane);
    for (const auto& c : links)
      if (edge_of_lane(c.approachedLane) == edges[k + 1]) {
        link = &c;
        break;
      }
    if (!link) return Status::error(fmt::format("path: lane '{}' does not connect to edge '{}'", lane, edges[k + 1]));
    std::string via = link->approachedInternal;
    std::string next = link->approachedLane;
    while (is_internal(via)) {
      add(via);
      auto nl = libsumo::Lane::getLinks(via);
      if (nl.empty()) break;
      // A lane split by an internal junction continues on its next internal piece.
      via = nl[0].approachedInternal;
    }
    lane = next;
  }
  p.line = Polyline(pts);
  return p;
}

struct TypeMaker {
  std::set<std::string> made;
  // A vehicle type per class, created once per simulation.
  std::string get(const std::string& vclass) {
    std::string id = "cvla_sc_" + vclass;
    if (made.count(id)) return id;
    bool bike = vclass == "bicycle";
    libsumo::VehicleType::copy(bike ? "DEFAULT_BIKETYPE" : "DEFAULT_VEHTYPE", id);
    libsumo::VehicleType::setVehicleClass(id, vclass);
    libsumo::VehicleType::setLength(id, bike ? 1.8 : (vclass == "emergency" ? 5.0 : 4.6));
    libsumo::VehicleType::setWidth(id, bike ? 0.65 : (vclass == "emergency" ? 2.0 : 1.85));
    libsumo::VehicleType::setMaxSpeed(id, bike ? 15.0 : 50.0);
    libsumo::VehicleType::setMinGap(id, 2.0);
    libsumo::VehicleType::setAccel(id, 3.0);
    libsumo::VehicleType::setDecel(id, 6.0);
    libsumo::VehicleType::setSpeedFactor(id, 1.0);
    libsumo::VehicleType::setSpeedDeviation(id, 0.0);
    if (vclass == "emergency") libsumo::VehicleType::setShapeClass(id, "emergency");
    made.insert(id);
    return id;
  }
};

}  // namespace

// ---------------------------------------------------------------------------------------------
// The hooks

struct ScriptedScenario::Impl {
  ScenarioScript s;
  ScenarioLog* log = nullptr;
  TypeMaker types;
  std::map<std::string, std::string> routes;  // edge list -> route id
  std::unordered_set<std::string> ids;        // SUMO vehicles this tick
  Polyline ego_line;
  double entry_s = -1, exit_s = -1;
  bool triggered = false, ended = false;
  double trigger_time = 0;
  bool timeout_running = false, extra_running = false;
  bool entry_logged = false;
  // Lights.
  int light_phase = 0;
  double light_t0 = 0;
  bool lights_touched = false;
  // Runner.
  enum class RState { None, Waiting, Moving, Gone } rstate = RState::None;
  LanePath rpath;
  Vec2 conflict = Vec2::Zero();
  bool runner_seen = false;
  // Flows.
  struct FlowRun {
    FlowSpec spec;
    LanePath path;
    Draws rng{0};
    double s0 = 0, s1 = 0;  // source and sink path metres
    std::string last;
    bool last_seen = false;
    double gap = 0;
    int n = 0;
    bool active = false;
    std::set<std::string> alive;
    std::map<std::string, std::pair<std::string, double>> moves;  // deferred moveTo into a junction lane
    std::map<std::string, int> prefill_tick;                       // pre-filled cars: tick they were added
    bool constant = true;                     // constant velocity, until the flow's first collision
    std::map<std::string, int> settled;       // tick from which a car's box counts for collisions
    std::map<std::string, double> set_speed;  // respecting vehicles: the last speed given
  };
  int tick = 0;
  // SUMO vehicles waiting for insertion: queued by add() and not yet inserted. SUMO lists a
  // vehicle as pending only after its first failed insertion, so cars added this tick count too.
  std::unordered_set<std::string> pending;
  std::map<std::string, int> added_tick;
  bool waiting(const std::string& id) const {
    auto a = added_tick.find(id);
    return pending.count(id) || (a != added_tick.end() && a->second == tick);
  }
  std::vector<FlowRun> flows;
  // Blocker.
  bool blocker_present = false;
  double blocker_near = -1;
  // Cut-in.
  enum class CState { None, Waiting, Approach, Cutting, Done } cstate = CState::None;
  LanePath cpath;
  double c_target_s = 0, c_ego_target_s = 0, c_t0 = 0, c_s = 0, c_v = 0;
  bool c_in_lane = false;
  Polyline c_side, c_lane;
  // Walkers.
  std::set<std::string> walkers_started, walkers_done;
  double walkers_done_s = -1, walkers_start_s = -1;
  double flow_end_s = -1;  // route metre of the nearest flow end point

  std::string route_id(const std::vector<std::string>& edges) {
    std::string key;
    for (const auto& e : edges) key += e + " ";
    auto it = routes.find(key);
    if (it != routes.end()) return it->second;
    std::string id = fmt::format("sc_route_{}", routes.size());
    libsumo::Route::add(id, edges);
    routes[key] = id;
    return id;
  }

  double ego_s(const World& w, const RouteCriteria& c) const {
    const auto& cum = w.route().cumulative();
    return cum[std::min<size_t>(c.route_index(), cum.size() - 1)];
  }

  // -------- lights
  void set_lights(char ego, char flow, char other) {
    auto links = libsumo::TrafficLight::getControlledLinks(s.tls);
    std::string st(links.size(), other);
    for (size_t i = 0; i < links.size(); ++i) {
      if (links[i].empty()) continue;
      std::string from = edge_of_lane(links[i][0].fromLane);
      if (std::find(s.ego_edges.begin(), s.ego_edges.end(), from) != s.ego_edges.end()) st[i] = ego;
      else if (std::find(s.flow_edges.begin(), s.flow_edges.end(), from) != s.flow_edges.end()) st[i] = flow;
    }
    libsumo::TrafficLight::setRedYellowGreenState(s.tls, st);
    lights_touched = true;
  }
  void restore_lights() {
    if (!lights_touched) return;
    libsumo::TrafficLight::setProgram(s.tls, "0");
    lights_touched = false;
  }
  void lights_start() {
    if (s.lights == LightPlan::VanillaGreen) set_lights('G', 'r', 'r');
    if (s.lights == LightPlan::VanillaRed) set_lights('r', 'r', 'r');
  }
  void lights_trigger(double now) {
    if (s.lights != LightPlan::EgoGreenOthersRed && s.lights != LightPlan::FlowGreenThenBoth &&
        s.lights != LightPlan::AllRedThenEgoGreen)
      return;  // the Vanilla plans run on their own clock
    light_t0 = now;
    light_phase = 1;
    switch (s.lights) {
      case LightPlan::EgoGreenOthersRed: set_lights('G', 'r', 'r'); break;
      case LightPlan::FlowGreenThenBoth: set_lights('r', 'G', 'r'); break;
      case LightPlan::AllRedThenEgoGreen: set_lights('r', 'r', 'r'); break;
      default: break;
    }
  }
  void lights_tick(double now, double s_ego) {
    switch (s.lights) {
      case LightPlan::FlowGreenThenBoth:
        if (light_phase == 1 && now - light_t0 >= 5.0) set_lights('G', 'G', 'r'), light_phase = 2;
        break;
      case LightPlan::AllRedThenEgoGreen:
        if (light_phase == 1 && now - light_t0 >= 5.0) set_lights('G', 'r', 'r'), light_phase = 2;
        break;
      case LightPlan::VanillaGreen:
        // The forcing starts at the junction mouth (2 m past the entry): green 5 s more, all red 5 s.
        if (light_phase == 0 && entry_s >= 0 && s_ego >= entry_s + 2.0) light_phase = 1, light_t0 = now;
        if (light_phase == 1 && now - light_t0 >= 5.0) set_lights('r', 'r', 'r'), light_phase = 2;
        if (light_phase == 2 && now - light_t0 >= 10.0) restore_lights(), light_phase = 3;
        break;
      case LightPlan::VanillaRed:
        if (light_phase <= 1 && now >= s.red_time) set_lights('G', 'r', 'r'), light_phase = 2;
        break;
      default: break;
    }
  }

  // -------- runner
  Status runner_start(World& w) {
    const RunnerSpec& r = *s.runner;
    // The conflict point: the first ego route point within 2 m of the runner's path, on the
    // first lane of the entry whose path meets the route.
    const auto& pts = w.route().points();
    int hit = -1, lane = -1;
    for (int cand : r.lanes) {
      auto path = resolve_path(r.edges, cand);
      if (!path) continue;
      for (size_t i = 0; i < pts.size(); ++i)
        if (path->line.project(pts[i].p).distance < 2.0) {
          hit = static_cast<int>(i);
          break;
        }
      if (hit >= 0) {
        rpath = *path;
        lane = cand;
        break;
      }
    }
    if (hit < 0) return Status::error("runner: its path never meets the ego route");
    // On to the crossing itself (or to where the paths merge).
    while (hit + 1 < static_cast<int>(pts.size())) {
      double d0 = rpath.line.project(pts[hit].p).distance, d1 = rpath.line.project(pts[hit + 1].p).distance;
      if (d0 < 0.2 || d1 >= d0) break;
      ++hit;
    }
    conflict = pts[hit].p;
    log->runner_conflict_s = w.route().cumulative()[hit];
    // Place it (about 30 m up its entry lane) so that it reaches the conflict point when the ego
    // does: an ego at kDesignSpeed starts it `tta` s of straight-line distance away, which on a
    // turning route is a longer way along the route.
    const auto& cum = w.route().cumulative();
    int k = hit;
    while (k > 0 && (pts[k].p - conflict).norm() < r.tta * kDesignSpeed) --k;
    double ego_time = (cum[hit] - cum[k]) / kDesignSpeed;
    double d_in = rpath.line.project(conflict).s - rpath.length[0];
    double upstream = std::clamp(ego_time * r.speed - d_in, 20.0, 45.0);
    double pos = std::max(1.0, rpath.length[0] - upstream);
    std::string type = types.get("emergency");
    libsumo::Vehicle::add(r.id, route_id(r.edges), type, "now", std::to_string(lane), fmt::format("{:.2f}", pos), "0");
    libsumo::Vehicle::setSpeedMode(r.id, 0);
    libsumo::Vehicle::setLaneChangeMode(r.id, 0);
    libsumo::Vehicle::setSpeed(r.id, 0.0);
    rstate = RState::Waiting;
    return Status::ok();
  }
  void runner_tick(World& w, double s_ego) {
    const RunnerSpec& r = *s.runner;
    bool exists = ids.count(r.id) > 0;
    if (exists) runner_seen = true;
    if (rstate == RState::Waiting && triggered && exists) {
      const EgoState& e = w.ego();
      double d = (e.position - conflict).norm();
      if (s_ego < log->runner_conflict_s && (d < r.dist || d < r.tta * e.speed)) {
        libsumo::Vehicle::setSpeed(r.id, r.speed);
        rstate = RState::Moving;
        log->runner_started = true;
        log->runner_start_time = w.time();
      }
    }
    if (rstate == RState::Moving) {
      if (!exists) {
        rstate = RState::Gone;
        log->runner_gone = true;
        return;
      }
      std::string lane = libsumo::Vehicle::getLaneID(r.id);
      if (is_internal(lane)) log->runner_in_junction = true;
      if (edge_of_lane(lane) == r.edges.back() && libsumo::Vehicle::getLanePosition(r.id) >= r.remove_past_exit) {
        libsumo::Vehicle::remove(r.id);
        rstate = RState::Gone;
        log->runner_gone = true;
      }
    }
  }

  // -------- flows
  Status flows_prepare() {
    for (size_t k = 0; k < s.flows.size(); ++k) {
      FlowRun f;
      f.spec = s.flows[k];
      auto path = resolve_path(f.spec.edges, f.spec.lane);
      if (!path) return Status::error(fmt::format("flow {}: {}", f.spec.prefix, path.message()));
      f.path = *path;
      double src = f.spec.source_pos < 0 ? f.path.length.front() + f.spec.source_pos : f.spec.source_pos;
      double snk = f.spec.sink_pos < 0 ? f.path.length.back() + f.spec.sink_pos : f.spec.sink_pos;
      f.s0 = f.path.start.front() + std::clamp(src, 0.5, f.path.length.front() - 0.5);
      f.s1 = f.path.start.back() + std::clamp(snk, 1.0, f.path.length.back() - 0.5);
      f.rng = Draws(derive_seed(s.seed, "flow/" + f.spec.prefix));
      if (flows.empty()) log->flow_speed = f.spec.speed;
      // Where the flow ends, as a metre of the ego route (when it ends on or beside the route).
      auto pr = ego_line.project(f.path.line.at(f.s1));
      if (pr.distance < 8.0 && (flow_end_s < 0 || pr.s < flow_end_s)) flow_end_s = pr.s;
      flows.push_back(std::move(f));
    }
    return Status::ok();
  }
  // Adds a flow car whose front is at path metre `at`.
  void flow_add(FlowRun& f, double at) {
    std::string id = fmt::format("{}{}", f.spec.prefix, f.n++);
    int i = f.path.lane_at(at);
    std::string type = types.get(f.spec.vclass);
    if (is_internal(f.path.lanes[i])) {
      // Insert at the far start of its route, where nothing stands, then move it into the
      // junction lane once it exists (the next tick).
      std::string lane = f.path.lanes[0];
      std::string idx = lane.substr(lane.rfind('_') + 1);
      libsumo::Vehicle::add(id, route_id(f.spec.edges), type, "now", idx, "0.50", "0");
      f.moves[id] = {f.path.lanes[i], at - f.path.start[i]};
    } else {
      std::string lane = f.path.lanes[i];
      std::vector<std::string> edges(std::find(f.spec.edges.begin(), f.spec.edges.end(), edge_of_lane(lane)),
                                     f.spec.edges.end());
      std::string idx = lane.substr(lane.rfind('_') + 1);
      double pos = std::clamp(at - f.path.start[i], 0.1, f.path.length[i] - 0.1);
      libsumo::Vehicle::add(id, route_id(edges), type, "now", idx, fmt::format("{:.2f}", pos), "0");
    }
    libsumo::Vehicle::setSpeedMode(id, f.constant ? kFlowConstantMode : kFlowRespectMode);
    libsumo::Vehicle::setSpeed(id, f.spec.speed);
    libsumo::Vehicle::setLaneChangeMode(id, 0);
    f.alive.insert(id);
    f.settled[id] = tick + kFlowSettleTicks;
    added_tick[id] = tick;
    log->flow_spawned++;
    if (!f.constant) log->flow_spawned_after_switch.push_back(id);
  }
  void flows_trigger() {
    for (auto& f : flows) {
      f.active = true;
      if (f.spec.prefill) {
        double at = f.s0;
        while (true) {
          double g = f.rng.uniform(f.spec.gap_lo, f.spec.gap_hi);
          at += g;
          if (at > f.s1 - 5.0) break;
          if (!f.spec.prefill_junction && is_internal(f.path.lanes[f.path.lane_at(at)])) continue;
          flow_add(f, at);
          f.prefill_tick[fmt::format("{}{}", f.spec.prefix, f.n - 1)] = tick;
        }
      }
      // The first car at the source now; the next when it is one drawn gap away.
      flow_add(f, f.s0);
      f.last = fmt::format("{}{}", f.spec.prefix, f.n - 1);
      f.last_seen = false;
      f.gap = f.rng.uniform(f.spec.gap_lo, f.spec.gap_hi);
      log->flow_gaps.push_back(f.gap);
    }
  }
  void flows_tick(World& w) {
    int alive_total = 0;
    pending.clear();  // again: cars added by this tick's trigger are queued by now
    for (const auto& id : libsumo::Simulation::getPendingVehicles()) pending.insert(id);
    for (auto& f : flows) {
      for (auto it = f.alive.begin(); it != f.alive.end();) {
        const std::string& id = *it;
        auto pre = f.prefill_tick.find(id);
        if (!ids.count(id)) {
          if (waiting(id)) {
            // A pre-filled car that cannot go in at once (its place is taken) is dropped: placed
            // later it would break the stream's gaps.
            if ((pre != f.prefill_tick.end() || f.moves.count(id)) && tick - added_tick[id] > 2) {
              libsumo::Vehicle::remove(id);
              f.prefill_tick.erase(pre);
              f.moves.erase(id);
              it = f.alive.erase(it);
              log->flow_spawned--;
              continue;
            }
            ++it;
            continue;
          }
          f.prefill_tick.erase(id);
          f.settled.erase(id);
          f.set_speed.erase(id);
          it = f.alive.erase(it);  // gone (arrived, removed)
          continue;
        }
        if (pre != f.prefill_tick.end()) {  // inserted: a pre-filled car counts from now on
          log->flow_prefilled++;
          f.prefill_tick.erase(pre);
        }
        auto mv = f.moves.find(id);
        if (mv != f.moves.end()) {  // into its place inside the junction
          libsumo::Vehicle::moveTo(id, mv->second.first, mv->second.second);
          f.moves.erase(mv);
          f.settled[id] = tick + kFlowSettleTicks;
          ++it;
          continue;
        }
        std::string lane = libsumo::Vehicle::getLaneID(id);
        double pos = libsumo::Vehicle::getLanePosition(id);
        double ps = f.path.s_of(lane, pos);
        if (ps >= f.s1 - 2.0) {
          libsumo::Vehicle::remove(id);
          f.settled.erase(id);
          f.set_speed.erase(id);
          it = f.alive.erase(it);
          continue;
        }
        if (!log->flow_crossed_ego_route) {
          auto xy = libsumo::Vehicle::getPosition(id);
          if (ego_line.project(Vec2(xy.x, xy.y)).distance < 1.5) log->flow_crossed_ego_route = true;
        }
        ++it;
      }
      alive_total += static_cast<int>(f.alive.size());
      if (!f.active) continue;
      bool last_exists = ids.count(f.last) > 0;
      bool spawn = false;
      double driven = 0;
      if (last_exists) {
        driven = libsumo::Vehicle::getDistance(f.last);
        spawn = driven >= f.gap;
      } else if (!waiting(f.last)) {
        spawn = true;  // it left (sink or removed) before the gap opened
        driven = f.gap;
      }
      if (spawn) {
        log->flow_spawns.push_back({static_cast<int>(&f - flows.data()), f.gap, driven});
        flow_add(f, f.s0);
        f.last = fmt::format("{}{}", f.spec.prefix, f.n - 1);
        f.last_seen = false;
        f.gap = f.rng.uniform(f.spec.gap_lo, f.spec.gap_hi);
        log->flow_gaps.push_back(f.gap);
      }
    }
    log->flow_max_alive = std::max(log->flow_max_alive, alive_total);
    flows_switch(w);
    for (auto& f : flows)
      if (!f.constant) flow_respect(w, f);
  }
  // A flow car's world box, once settled where the script put it (nullptr before, or unknown).
  const ActorState* settled_box(const FlowRun& f, const std::string& id,
                                const std::unordered_map<std::string, const ActorState*>& actors) const {
    auto st = f.settled.find(id);
    if (!ids.count(id) || f.moves.count(id) || (st != f.settled.end() && tick < st->second)) return nullptr;
    auto a = actors.find(id);
    return a == actors.end() ? nullptr : a->second;
  }
  // scenario_runner's ActorFlow gives each car a collision sensor whose first event switches the
  // whole flow: here a contact of a flow car with the ego (Box2D) or its box overlapping any other
  // actor's (SUMO cars among themselves are not in Box2D).
  void flows_switch(const World& w) {
    std::unordered_map<std::string, const ActorState*> actors;
    for (const auto& a : w.actors()) actors[a.id] = &a;
    std::unordered_set<std::string> unsettled;  // flow cars not where the script put them yet
    for (const auto& f : flows)
      for (const auto& id : f.alive)
        if (!settled_box(f, id, actors)) unsettled.insert(id);
    for (size_t k = 0; k < flows.size(); ++k) {
      FlowRun& f = flows[k];
      if (!f.constant || !f.spec.switch_on_collision) continue;
      std::string car, other;
      for (const auto& c : w.contacts())
        if (f.alive.count(c.other_id) && !unsettled.count(c.other_id)) {
          car = c.other_id, other = "ego";
          break;
        }
      for (auto it = f.alive.begin(); car.empty() && it != f.alive.end(); ++it) {
        const ActorState* a = settled_box(f, *it, actors);
        if (!a) continue;
        for (const auto& b : w.actors())
          if (b.id != *it && !unsettled.count(b.id) && boxes_overlap(a->box, b.box)) {
            car = *it, other = b.id;
            break;
          }
      }
      if (car.empty()) continue;
      f.constant = false;
      log->flow_switches.push_back({static_cast<int>(k), w.time(), car, other});
      for (const auto& id : f.alive)
        if (ids.count(id)) libsumo::Vehicle::setSpeedMode(id, kFlowRespectMode);
    }
  }
  // After the switch: the flow speed as the traffic manager's desired speed, SUMO's car
  // following behind leaders, and a stop short of the ego standing in a car's course.
  void flow_respect(const World& w, FlowRun& f) {
    for (const auto& a : w.actors()) {
      if (!f.alive.count(a.id) || !ids.count(a.id) || f.moves.count(a.id)) continue;
      double target = f.spec.speed;
      const double vy = ego_yield_speed(w, a.id, a.box.center, a.speed, a.box.half_length, a.box.half_width);
      if (vy >= 0) target = std::min(target, vy);
      auto last = f.set_speed.find(a.id);
      if (last != f.set_speed.end() && std::abs(last->second - target) <= 0.05) continue;
      libsumo::Vehicle::setSpeedMode(a.id, kFlowRespectMode);
      libsumo::Vehicle::setSpeed(a.id, target);
      f.set_speed[a.id] = target;
    }
  }

  // -------- blocker
  Status blocker_start(const World& w) {
    const BlockerSpec& b = *s.blocker;
    std::string edge = b.edge, lane = std::to_string(b.lane);
    if (edge.empty()) {
      // The lane the ego route takes out of its junction.
      const auto& pts = w.route().points();
      int j = w.route().first_junction_index();
      size_t k = j < 0 ? pts.size() : static_cast<size_t>(j);
      while (k < pts.size() && pts[k].in_junction) ++k;
      if (j < 0 || k >= pts.size()) return Status::error("blocker: the ego route has no junction exit");
      edge = edge_of_lane(pts[k].lane_id);
      lane = pts[k].lane_id.substr(pts[k].lane_id.rfind('_') + 1);
    }
    libsumo::Vehicle::add(b.id, route_id({edge}), types.get("passenger"), "now", lane, fmt::format("{:.2f}", b.pos), "0");
    libsumo::Vehicle::setSpeedMode(b.id, 0);
    libsumo::Vehicle::setLaneChangeMode(b.id, 0);
    libsumo::Vehicle::setSpeed(b.id, 0.0);
    blocker_present = true;
    log->blocker_present = true;
    return Status::ok();
  }
  void blocker_tick(World& w) {
    const BlockerSpec& b = *s.blocker;
    if (!blocker_present || !ids.count(b.id)) return;
    auto xy = libsumo::Vehicle::getPosition(b.id);
    double ang = deg2rad(90.0 - libsumo::Vehicle::getAngle(b.id));
    Vec2 centre = Vec2(xy.x, xy.y) - heading_vec(ang) * 2.3;
    if (blocker_near < 0 && (w.ego().position - centre).norm() <= b.near) {
      blocker_near = w.time();
      log->blocker_ego_near_time = blocker_near;
    }
    if (blocker_near >= 0 && w.time() - blocker_near >= b.leave_after) {
      libsumo::Vehicle::remove(b.id);
      blocker_present = false;
      log->blocker_gone = true;
    }
  }

  // -------- cut-in
  Status cutin_start(World& w) {
    const CutInSpec& c = *s.cutin;
    auto path = resolve_path(c.edges, c.start_lane);
    if (!path) return path.status();
    cpath = *path;
    c_target_s = cpath.s_of(c.side_lane, c.target_pos);
    if (c_target_s < 0) return Status::error(fmt::format("cut-in: lane '{}' is not on its path", c.side_lane));
    c_ego_target_s = exit_s;
    if (c_ego_target_s < 0) return Status::error("cut-in: the ego route has no junction");
    c_side = lane_shape(c.side_lane);
    c_lane = lane_shape(c.ego_lane);
    libsumo::Vehicle::add(c.id, route_id(c.edges), types.get("passenger"), "now", std::to_string(c.start_lane),
                          fmt::format("{:.2f}", c.start_pos), "0");
    // Bench2Drive times the car's centre to be target_pos metres past the junction exit when the
    // ego's centre reaches the end of its junction: measured abreast of the ego's exit point (the
    // side lane's own start can lie elsewhere), SUMO positions being front bumpers.
    {
      const double abreast = c_side.project(ego_line.at(exit_s)).s;
      const double front = abreast + c.target_pos + 0.5 * libsumo::Vehicle::getLength(c.id);
      if (cpath.s_of(c.side_lane, front) >= 0) c_target_s = cpath.s_of(c.side_lane, front);
    }
    libsumo::Vehicle::setSpeedMode(c.id, 0);
    libsumo::Vehicle::setLaneChangeMode(c.id, 0);
    libsumo::Vehicle::setSpeed(c.id, 0.0);
    cstate = CState::Waiting;
    return Status::ok();
  }
  void cutin_tick(World& w, double s_ego) {
    const CutInSpec& c = *s.cutin;
    if (cstate == CState::None || cstate == CState::Done) return;
    if (!ids.count(c.id)) {
      if (cstate != CState::Waiting) cstate = CState::Done, log->cutin_done = true;
      return;
    }
    const EgoState& e = w.ego();
    if (cstate == CState::Waiting && triggered) cstate = CState::Approach;
    if (cstate == CState::Approach) {
      std::string lane = libsumo::Vehicle::getLaneID(c.id);
      double cs = cpath.s_of(lane, libsumo::Vehicle::getLanePosition(c.id));
      if (s_ego >= c_ego_target_s && lane == c.side_lane) {
        cstate = CState::Cutting;
        c_t0 = w.time();
        c_s = libsumo::Vehicle::getLanePosition(c.id);
        // Bench2Drive's CutIn drives at speed_factor x the ego's speed when it starts (a fixed
        // target, not one that follows the ego down when the ego brakes for it).
        c_v = c.speed_factor * e.speed;
        log->cutin_started = true;
      } else {
        // Arrive at the target when the ego reaches the end of its junction.
        double t = (c_ego_target_s - s_ego) / std::max(e.speed, 1.0);
        double v = cs < 0 || cs >= c_target_s ? std::max(e.speed, 2.0) : (c_target_s - cs) / std::max(t, 0.1);
        libsumo::Vehicle::setSpeed(c.id, std::clamp(v, 0.0, 30.0));
        return;
      }
    }
    if (cstate == CState::Cutting) {
      double t = w.time() - c_t0;
      double v = c_v;
      c_s += v * kTickSeconds;
      // Lateral blend from its lane to the ego's: 0.3 s delay, a smoothstep over 2 s.
      auto frac = [&](double tt) {
        double f = std::clamp((tt - c.delay) / c.change, 0.0, 1.0);
        return f * f * (3 - 2 * f);
      };
      auto at = [&](double tt, double s) { return Vec2((1 - frac(tt)) * c_side.at(s) + frac(tt) * c_lane.at(s)); };
      double f = frac(t);
      Vec2 p = at(t, c_s), q = at(t + 0.2, c_s + std::max(v, 0.5) * 0.2);
      double yaw = std::atan2(q.y() - p.y(), q.x() - p.x());
      // Done: removed without a last moveToXY (libsumo crashes on a vehicle removed while a
      // remote move for it is pending).
      if (t >= c.delay + c.change + c.settle || c_s >= c_lane.length() - 1.0) {
        libsumo::Vehicle::remove(c.id);
        cstate = CState::Done;
        log->cutin_done = true;
        return;
      }
      libsumo::Vehicle::setSpeed(c.id, v);
      // In the ego lane: SUMO drives it on along the lane (remote moves there crashed libsumo).
      if (c_in_lane) return;
      libsumo::Vehicle::moveToXY(c.id, "", -1, p.x(), p.y(), yaw_to_sumo_angle(yaw), 2);
      if (f >= 1.0) c_in_lane = true;
      double lat = c_lane.project(p).distance;
      log->cutin_min_lateral = std::min(log->cutin_min_lateral, lat);
      if (f >= 1.0) log->cutin_in_ego_lane = true;
    }
  }

  // -------- walkers
  void walkers_tick(const World& w, double s_ego) {
    if (s.walkers.empty()) return;
    std::set<std::string> present;
    for (const auto& a : w.actors()) {
      if (std::find(s.walkers.begin(), s.walkers.end(), a.id) == s.walkers.end()) continue;
      present.insert(a.id);
      if (a.speed > 0) walkers_started.insert(a.id);
    }
    for (const auto& id : walkers_started)
      if (!present.count(id)) walkers_done.insert(id);
    if (!walkers_started.empty()) {
      log->walkers_started = true;
      if (walkers_start_s < 0) walkers_start_s = s_ego;
    }
    if (walkers_done_s < 0 && walkers_done.size() == s.walkers.size()) {
      walkers_done_s = s_ego;
      log->walkers_done = true;
    }
  }

  // -------- background hooks
  bool clearout_done = false;
  void background_trigger(BackgroundTraffic* bg) {
    if (!bg) return;
    const BackgroundPlan& b = s.bg;
    if (b.junction_clear) bg->junction_clear(true);
    if (b.clear_ego_entry) bg->clear_ego_entry();
    if (b.freeze_entries) bg->freeze_entries(true);
    if (b.entry_sources_off) bg->set_entry_sources(false);
    if (b.oncoming_off) bg->set_oncoming(false);
    if (b.route_sources_off) bg->set_route_sources(false);
    if (b.extend_exit > 0) bg->extend_exit(b.extend_exit);
    for (const auto& l : b.close_lanes) bg->close_lane(l, true);
  }
  void background_end(BackgroundTraffic* bg) {
    if (!bg) return;
    const BackgroundPlan& b = s.bg;
    if (b.junction_clear) bg->junction_clear(false);
    if (b.freeze_entries) bg->freeze_entries(false);
    if (b.entry_sources_off) bg->set_entry_sources(true);
    if (b.oncoming_off) bg->set_oncoming(true);
    if (b.route_sources_off) bg->set_route_sources(true);
    if (b.extend_exit > 0) bg->extend_exit(0);
    for (const auto& l : b.close_lanes) bg->close_lane(l, false);
    if (clearout_done) bg->release_stopped();
  }

  void end_scenario(World& w, RouteCriteria& c, BackgroundTraffic* bg) {
    background_end(bg);
    ended = true;
    log->ended = true;
    log->end_time = w.time();
    if (timeout_running) c.stop_scenario_timeout(w.time()), timeout_running = false;
    if (extra_running) c.stop_extra_collision_test(), extra_running = false;
    for (auto& f : flows) f.active = false;
    if (s.lights != LightPlan::VanillaGreen) restore_lights();
  }

  bool end_reached(const World& w, double s_ego) const {
    switch (s.end) {
      case EndKind::None: return false;
      case EndKind::JunctionExit: {
        if (exit_s < 0 || s_ego < exit_s + s.end_extra) return false;
        return !s.runner || rstate == RState::Gone || (rstate == RState::Waiting && s_ego > log->runner_conflict_s);
      }
      case EndKind::AfterCrossing: return walkers_done_s >= 0 && s_ego >= walkers_done_s + s.end_extra;
      case EndKind::AfterWalkStart: return walkers_start_s >= 0 && s_ego >= walkers_start_s + s.end_extra;
      case EndKind::FlowEnd: return flow_end_s >= 0 && s_ego >= flow_end_s - 2.0;
      case EndKind::BlockerGone: return log->blocker_gone;
      case EndKind::CutInDone: return cstate == CState::Done;
      case EndKind::RouteMetre: return s_ego >= s.end_s - 2.0;
    }
    return false;
  }
};

ScriptedScenario::ScriptedScenario(ScenarioScript s, std::shared_ptr<ScenarioLog> log)
    : impl_(std::make_unique<Impl>()), log_(log ? std::move(log) : std::make_shared<ScenarioLog>()) {
  impl_->s = std::move(s);
  impl_->log = log_.get();
}

ScriptedScenario::~ScriptedScenario() = default;

Status ScriptedScenario::on_start(World& w, RouteCriteria& c) {
  Impl& m = *impl_;
  m.ego_line = w.route().polyline();
  const auto& pts = w.route().points();
  const auto& cum = w.route().cumulative();
  int j = w.route().first_junction_index();
  if (j >= 0) {
    m.entry_s = cum[j];
    size_t k = j;
    while (k < pts.size() && pts[k].in_junction) ++k;
    m.exit_s = cum[std::min(k, pts.size() - 1)];
  }
  try {
    m.lights_start();
    if (m.s.runner) {
      if (Status st = m.runner_start(w); !st) return st;
    }
    if (Status st = m.flows_prepare(); !st) return st;
    if (m.s.blocker) {
      if (Status st = m.blocker_start(w); !st) return st;
    }
    if (m.s.cutin) {
      if (Status st = m.cutin_start(w); !st) return st;
    }
  } catch (const std::exception& e) {
    return Status::error(fmt::format("scenario {}: SUMO: {}", "start", e.what()));
  }
  return Status::ok();
}

Status ScriptedScenario::on_tick(World& w, RouteCriteria& c) {
  Impl& m = *impl_;
  try {
    m.ids.clear();
    for (const auto& id : libsumo::Vehicle::getIDList()) m.ids.insert(id);
    m.pending.clear();
    for (const auto& id : libsumo::Simulation::getPendingVehicles()) m.pending.insert(id);
    ++m.tick;
    double s_ego = m.ego_s(w, c);
    if (!m.entry_logged && m.entry_s >= 0 && s_ego >= m.entry_s - 0.5) {
      m.entry_logged = true;
      // The colour of the ego's light as it reaches the junction entry.
      const std::string& lane0 = w.route()[0].lane_id;
      log_->ego_light_at_entry = "none";
      for (const auto& l : w.lights())
        for (const auto& sl : l.stop_lines)
          if (sl.lane_id == lane0) log_->ego_light_at_entry = to_string(l.color);
    }
    if (!m.triggered && s_ego >= m.s.trigger_s) {
      m.triggered = true;
      m.trigger_time = w.time();
      log_->triggered = true;
      log_->trigger_time = w.time();
      if (m.s.timeout) c.start_scenario_timeout(w.time()), m.timeout_running = true;
      if (m.s.extra_collision) c.start_extra_collision_test(), m.extra_running = true;
      m.lights_trigger(w.time());
      m.flows_trigger();
      m.background_trigger(bg);
    }
    m.lights_tick(w.time(), s_ego);
    if (m.s.runner) m.runner_tick(w, s_ego);
    m.flows_tick(w);
    if (m.s.blocker) m.blocker_tick(w);
    if (m.s.cutin) m.cutin_tick(w, s_ego);
    m.walkers_tick(w, s_ego);
    if (bg && m.s.bg.clearout && !m.clearout_done && m.log->walkers_started) {
      m.clearout_done = true;
      bg->oncoming_clearout(m.s.bg.clearout_point);
    }
    if (m.triggered && !m.ended && (m.end_reached(w, s_ego) || (m.timeout_running && c.scenario_timeout_fired())))
      m.end_scenario(w, c, bg);
  } catch (const std::exception& e) {
    return Status::error(fmt::format("scenario at t={:.2f}: SUMO: {}", w.time(), e.what()));
  }
  return Status::ok();
}

void ScriptedScenario::on_finish(World& w, RouteCriteria& c) {
  Impl& m = *impl_;
  if (m.timeout_running) c.stop_scenario_timeout(w.time()), m.timeout_running = false;
  if (m.extra_running) c.stop_extra_collision_test(), m.extra_running = false;
}

void attach_script(RouteDefinition& r, const ScenarioParams& p, ScenarioScript s) {
  BackgroundConfig cfg;
  cfg.enabled = s.bg.enabled;
  auto shared = std::make_shared<const ScenarioScript>(std::move(s));
  r.make_hooks = make_route_hooks(cfg, p, [shared] { return std::make_unique<ScriptedScenario>(*shared); });
}

ScriptedScenario* scripted_scenario(ScenarioHooks* hooks) {
  if (auto* s = dynamic_cast<ScriptedScenario*>(hooks)) return s;
  if (auto* rh = dynamic_cast<RouteHooks*>(hooks)) return dynamic_cast<ScriptedScenario*>(rh->behaviour());
  return nullptr;
}

}  // namespace cvla::jx
