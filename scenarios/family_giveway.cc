// Family C of the scenario spec (Give_Way): InvadingTurn (oncoming cars cut over the centre
// line) and YieldToEmergencyVehicle (an emergency vehicle from behind).
#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include <algorithm>
#include <cmath>

#include "scenarios/midblock.h"
#include "sim/world.h"

namespace cvla {

namespace {
using namespace midblock;

// ---- InvadingTurn -------------------------------------------------------------------------------
class InvadingTurnBehaviour : public MidblockBehaviour {
 public:
  Polyline path;           // the invaders' path, source -> sink (world)
  double src_s = 0;        // route metre of the flow source
  double spawn_gap = 40;   // next car once the previous one is this far from the source
  double speed = 13.89;
  std::string ego_lane;

  struct Car {
    PosedVehicle v;
    double s = 0, v_now = 0;
  };
  std::vector<Car> cars;
  int counter = 0;

 protected:
  Status trigger(World& w, RouteCriteria& c) override {
    ego_lane = w.route()[0].lane_id;
    bg->close_lane(ego_lane, true);
    bg->set_oncoming(false);
    return spawn();
  }

  Status spawn() {
    Car car;
    car.v.id = fmt::format("sc_invader_{}", counter++);
    car.v.length = 4.6;
    car.v.width = 1.85;
    car.v_now = speed;
    if (Status st = car.v.add(pose(0), edge); !st) return st;
    cars.push_back(car);
    return Status::ok();
  }

  Pose2 pose(double s) const { return {path.at(s), path.heading_at(s)}; }

  // Moves the invaders: the road's limit, braking for what stands in their corridor.
  Status drive(World& w, bool spawn_more) {
    const EgoState& e = w.ego();
    for (size_t i = 0; i < cars.size(); ++i) {
      Car& c = cars[i];
      Pose2 p = pose(c.s);
      double gap = 1e9;
      Vec2 rel = p.to_local(e.position);
      if (rel.x() > 0 && std::abs(rel.y()) < 0.925 + e.half_width + 0.2) gap = rel.x() - 2.3 - e.half_length;
      if (i > 0) gap = std::min(gap, cars[i - 1].s - c.s - 4.6);
      double v_safe = std::sqrt(2 * 4.5 * std::max(0.0, gap - 3.0));
      double target = std::min(speed, v_safe);
      double dv = std::clamp(target - c.v_now, -6.0 * kTickSeconds, 2.5 * kTickSeconds);
      c.v_now = std::max(0.0, c.v_now + dv);
      c.s += c.v_now * kTickSeconds;
    }
    while (!cars.empty() && cars.front().s >= path.length()) {
      cars.front().v.remove();
      cars.erase(cars.begin());
    }
    for (const auto& c : cars)
      if (Status st = c.v.place(pose(c.s)); !st) return st;
    if (spawn_more && (cars.empty() || cars.back().s >= spawn_gap)) return spawn();
    return Status::ok();
  }

  Status running(World& w, RouteCriteria& c, bool* end) override {
    if (Status st = drive(w, true); !st) return st;
    *end = progress(w, c) >= src_s;
    return Status::ok();
  }
  void finish(World& w, RouteCriteria& c) override {
    bg->close_lane(ego_lane, false);
    bg->set_oncoming(true);
  }
  Status after(World& w, RouteCriteria& c) override { return drive(w, false); }
};

Result<RouteDefinition> build_invading_turn(const ScenarioParams& p) {
  MidblockRoadParams base;
  base.after = 90;
  auto road_r = make_road(p, base);
  if (!road_r) return road_r.status();
  const MidblockRoad& road = *road_r;
  const double lw = road.lane_width();
  const double trig = p.number("trigger", 12), dist = p.number("distance", 55), off = p.number("offset", 0.25);
  RouteDefinition d = make_definition(road, p, "");
  auto beh = std::make_shared<InvadingTurnBehaviour>();
  beh->trigger_s = trig;
  beh->use_timeout = true;
  beh->edge = road.route_edges()[0];
  beh->src_s = trig + dist + 30;
  beh->speed = road.params().speed;
  // The invaders' ego-side edge reaches `offset` metres into the space of an ego centred in its
  // lane (our ego is narrower than CARLA's, so the original's centre-line anchor would miss it).
  const double ego_half = 0.93, car_half = 0.925;
  const double edge_y = road.driving_y(0) + ego_half - off;  // `off` inside a lane-centred ego's left side
  const double y_c = edge_y + car_half;
  beh->path = Polyline(road.path(beh->src_s, trig, y_c));
  // Cones on the far edge of the oncoming lane push them over.
  const double far = road.back_y(0) + lw / 2 - 0.25;
  for (int k = 0; 5.0 * k <= 0.5 * dist; ++k)
    d.setup.props.push_back(prop(fmt::format("sc_cone_{}", k), "static.prop.constructioncone",
                                 road.pose(beh->src_s - 15 - 5.0 * k, far), 0.2, 0.2));
  d.description = fmt::format("oncoming cars cut {:.2f} m into the ego's space over {:.0f} m; move right or slow down",
                              off, dist);
  BackgroundConfig cfg;
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<InvadingTurnBehaviour>(*beh); });
  return d;
}

// ---- YieldToEmergencyVehicle ------------------------------------------------------------------------
class YieldBehaviour : public MidblockBehaviour {
 public:
  std::string ev = "sc_emergency";
  std::vector<std::string> route_edges;
  int lane_index = 0;
  double depart_pos = 0;
  std::string ego_lane;
  bool ev_running = false, ev_done = false;
  double near_since = -1, front_at = -1, driven = 0;

 protected:
  Status start(World& w, RouteCriteria& c) override {
    try {
      libsumo::VehicleType::copy("DEFAULT_VEHTYPE", "vt_emergency");
      libsumo::VehicleType::setVehicleClass("vt_emergency", "emergency");
      libsumo::VehicleType::setLength("vt_emergency", 5.6);
      libsumo::VehicleType::setWidth("vt_emergency", 2.1);
      libsumo::VehicleType::setMaxSpeed("vt_emergency", 40);
      libsumo::VehicleType::setAccel("vt_emergency", 4.0);
      libsumo::VehicleType::setDecel("vt_emergency", 7.5);
      libsumo::VehicleType::setEmergencyDecel("vt_emergency", 9.0);
      libsumo::VehicleType::setMinGap("vt_emergency", 1.0);
      libsumo::Route::add("rt_emergency", route_edges);
      libsumo::Vehicle::add(ev, "rt_emergency", "vt_emergency", "now", std::to_string(lane_index),
                            fmt::format("{:.2f}", depart_pos), "0");
      libsumo::Vehicle::setLaneChangeMode(ev, 0);
      libsumo::Vehicle::setSpeed(ev, 0);
    } catch (const std::exception& e) {
      return Status::error(fmt::format("YieldToEmergencyVehicle: {}", e.what()));
    }
    return Status::ok();
  }

  Status trigger(World& w, RouteCriteria& c) override {
    ego_lane = w.route()[0].lane_id;
    bg->close_lane(ego_lane, true);
    try {
      // scenario_runner drives it with CARLA's constant-velocity agent: its velocity is set, not
      // reached, so no acceleration or deceleration limit (and no SUMO safe gap: see running()).
      libsumo::Vehicle::setSpeedMode(ev, 0);
    } catch (const std::exception& e) {
      return Status::error(fmt::format("YieldToEmergencyVehicle: {}", e.what()));
    }
    c.start_ev_test();
    ev_running = true;
    return Status::ok();
  }

  Status running(World& w, RouteCriteria& c, bool* end) override {
    const ActorState* a = actor(w, ev);
    if (!a) {  // left the road
      *end = true;
      return Status::ok();
    }
    const EgoState& e = w.ego();
    // The ego's speed + 25 m/s (the original's km/h + 25 * 3.6), up to the type's 40 m/s; a
    // vehicle within 10 m + 0.15 s * v ahead makes it take that vehicle's speed at once (the
    // constant-velocity agent's hazard speed). The ego is found by its box in the EV's course (the
    // agent's bounding-box detection: SUMO's leader misses an ego changing lanes across it).
    double target = std::min(e.speed + 25.0, 40.0);
    try {
      const double reach = 10.0 + 0.15 * a->speed;
      const double ego_along = std::max(0.0, heading_vec(a->box.yaw).dot(e.velocity));
      if (ego_yield_speed(w, ev, a->box.center, a->speed, a->box.half_length, a->box.half_width, reach) >= 0)
        target = std::min(target, ego_along);
      auto leader = libsumo::Vehicle::getLeader(ev, reach);
      if (!leader.first.empty() && leader.first != "ego" && leader.second < reach) {
        const ActorState* l = actor(w, leader.first);
        target = std::min(target, l ? l->speed : 0.0);
      }
      libsumo::Vehicle::setSpeed(ev, target);
    } catch (const std::exception& ex) {
      return Status::error(fmt::format("YieldToEmergencyVehicle: {}", ex.what()));
    }
    bool ego_ahead = heading_vec(a->box.yaw).dot(e.position - a->box.center) > 0;
    c.ev_status(ego_ahead);
    driven += a->speed * kTickSeconds;
    if ((e.position - a->box.center).norm() < 50 && near_since < 0) near_since = w.time();
    if (!ego_ahead && front_at < 0) front_at = driven;
    *end = (near_since >= 0 && w.time() - near_since > 10.0) || (front_at >= 0 && driven - front_at > 50.0);
    return Status::ok();
  }

  void finish(World& w, RouteCriteria& c) override {
    if (ev_running) c.stop_ev_test(w.time(), w.ego().position);
    ev_running = false;
    try {
      libsumo::Vehicle::remove(ev);
    } catch (const std::exception&) {
    }
    if (!ego_lane.empty()) bg->close_lane(ego_lane, false);
  }
};

Result<RouteDefinition> build_yield(const ScenarioParams& p) {
  MidblockRoadParams base;
  base.lanes_fwd = 2;
  base.lanes_back = 0;
  base.before = 50;
  int lanes = static_cast<int>(p.number("lanes", 2));
  base.ego_lane = lanes >= 3 ? 1 : 0;
  auto road_r = make_road(p, base);
  if (!road_r) return road_r.status();
  const MidblockRoad& road = *road_r;
  const double trig = p.number("trigger", 10), dist = p.number("distance", 28);
  RouteDefinition d = make_definition(road, p, "");
  auto beh = std::make_shared<YieldBehaviour>();
  beh->trigger_s = trig;
  beh->edge = road.route_edges()[0];
  beh->route_edges = road.route_edges();
  beh->lane_index = d.setup.network.first_driving_lane(road.route_edges()[0]) + road.params().ego_lane;
  beh->depart_pos = road.params().before + trig - dist + 2.8;  // SUMO positions are front bumpers
  d.description = fmt::format("an emergency vehicle {:.0f} m behind the trigger comes up fast in the ego lane; "
                              "change lanes and let it pass", dist);
  BackgroundConfig cfg;
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<YieldBehaviour>(*beh); });
  return d;
}

}  // namespace

void register_giveway_scenarios() {
  {
    ScenarioType t;
    t.name = "InvadingTurn";
    t.family = "C";
    t.template_name = "S-2W";
    GeometryRanges g;
    g.trigger_hi = 14.1;
    t.params = {num("distance", 50, 60, "flow source, m ahead of the trigger (minus 30)"),
                num("offset", 0.18, 0.34, "how far the invaders reach into the ego's space, m")};
    for (auto& x : geometry(g)) t.params.push_back(x);
    t.build = build_invading_turn;
    register_scenario_type(std::move(t));
  }
  {
    ScenarioType t;
    t.name = "YieldToEmergencyVehicle";
    t.family = "C";
    t.template_name = "S-1W";
    GeometryRanges g;
    g.trigger_lo = 10, g.trigger_hi = 10.1;
    g.lanes_lo = 2, g.lanes_hi = 3;
    g.back_lo = 0, g.back_hi = 2;
    g.length_lo = 96, g.length_hi = 150;
    g.turn_max = 0;
    t.params = {num("distance", 26, 30, "emergency vehicle, m behind the trigger")};
    for (auto& x : geometry(g)) t.params.push_back(x);
    t.build = build_yield;
    register_scenario_type(std::move(t));
  }
}

}  // namespace cvla
