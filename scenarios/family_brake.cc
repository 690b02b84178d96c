// Family D of the scenario spec (Emergency_Brake away from junctions): HardBreakRoute,
// ControlLoss, ParkingCutIn, StaticCutIn, DynamicObjectCrossing, ParkingCrossingPedestrian.
#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include <algorithm>
#include <cmath>

#include "scenarios/midblock.h"
#include "sim/world.h"

namespace cvla {

namespace {
using namespace midblock;

// Scripted walkers start by distance: the spec's time-to-arrival rule is evaluated at this ego
// speed (the world starts scripted actors on distance only; see the walkers' trigger below).
constexpr double kTtaReferenceSpeed = 8.0;

// ---- HardBreakRoute -----------------------------------------------------------------------------
class HardBreakBehaviour : public MidblockBehaviour {
 public:
  double restart_time = -1, restart_s = -1;

 protected:
  Status trigger(World& w, RouteCriteria& c) override {
    bg->stop_front(true);
    return Status::ok();
  }
  Status running(World& w, RouteCriteria& c, bool* end) override {
    if (restart_time < 0 && w.time() - trigger_time_ >= 10.0) {
      bg->stop_front(false);
      restart_time = w.time();
      restart_s = progress(w, c);
    }
    *end = restart_time >= 0 && progress(w, c) >= restart_s + 15.0;
    return Status::ok();
  }
  void finish(World& w, RouteCriteria& c) override { bg->stop_front(false); }
};

Result<RouteDefinition> build_hard_break(const ScenarioParams& p) {
  MidblockRoadParams base;
  auto road = make_road(p, base);
  if (!road) return road.status();
  RouteDefinition d = make_definition(*road, p, "the cars ahead brake to a stop for 10 s at the trigger; do not rear-end them");
  auto beh = std::make_shared<HardBreakBehaviour>();
  beh->trigger_s = p.number("trigger", 13);
  beh->edge = road->route_edges()[0];
  BackgroundConfig cfg;
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<HardBreakBehaviour>(*beh); });
  return d;
}

// ---- ControlLoss --------------------------------------------------------------------------------
class ControlLossBehaviour : public MidblockBehaviour {
 public:
  std::vector<Vec2> patches;
  std::vector<double> sign_steer, sign_throttle;
  double end_s = 0;

 protected:
  Status trigger(World& w, RouteCriteria& c) override {
    for (size_t i = 0; i < patches.size(); ++i) {
      sign_steer.push_back(rng.chance(0.5) ? 1.0 : -1.0);
      sign_throttle.push_back(rng.chance(0.5) ? 1.0 : -1.0);
    }
    return Status::ok();
  }
  Status running(World& w, RouteCriteria& c, bool* end) override {
    double steer = 0, throttle = 0;
    for (size_t i = 0; i < patches.size(); ++i)
      if ((w.ego().position - patches[i]).norm() < 2.0) {
        steer = rng.normal(sign_steer[i] * 0.055, 0.015);
        throttle = rng.normal(sign_throttle[i] * 0.03, 0.01);
      }
    w.set_control_noise(steer, throttle);
    *end = progress(w, c) >= end_s;
    return Status::ok();
  }
  void finish(World& w, RouteCriteria& c) override { w.set_control_noise(0, 0); }
};

Result<RouteDefinition> build_control_loss(const ScenarioParams& p) {
  MidblockRoadParams base;
  auto road = make_road(p, base);
  if (!road) return road.status();
  RouteDefinition d = make_definition(*road, p,
                                      "three debris patches 14, 48 and 74 m past the trigger perturb throttle and "
                                      "steering; stay in lane");
  auto beh = std::make_shared<ControlLossBehaviour>();
  beh->trigger_s = p.number("trigger", 12);
  beh->edge = road->route_edges()[0];
  for (double off : {14.0, 48.0, 74.0}) {
    double s = beh->trigger_s + off;
    beh->patches.push_back(road->at(s, road->route_y(s)));
  }
  beh->end_s = beh->trigger_s + 110;
  BackgroundConfig cfg;
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<ControlLossBehaviour>(*beh); });
  return d;
}

// ---- Cut-ins: a posed car following a path with its own speed profile ------------------------------
struct CutInCar {
  PosedVehicle v;
  Polyline path;
  double s = 0, speed = 0;
  Pose2 pose() const {
    double t = std::clamp(s, 0.0, path.length());
    return {path.at(t), path.heading_at(t)};
  }
};

// A path from `from` (a pose in a side lane) into the lane at lateral y_to of the road, blending
// over `blend` metres, then along the lane for `along` metres.
Polyline cut_in_path(const MidblockRoad& road, double s0, double y0, double y1, double blend, double along) {
  std::vector<Vec2> pts;
  for (double x = 0; x <= blend + along + 1e-9; x += 0.5) {
    double t = std::clamp(x / blend, 0.0, 1.0);
    double k = t * t * (3 - 2 * t);  // smoothstep
    pts.push_back(road.at(s0 + x, y0 + (y1 - y0) * k));
  }
  return Polyline(pts);
}

class ParkingCutInBehaviour : public MidblockBehaviour {
 public:
  CutInCar cut;
  Vec2 point = Vec2::Zero();  // ego-lane point abreast of the cut-in car
  bool moving = false;
  double driven_end = 30;

 protected:
  Status start(World& w, RouteCriteria& c) override {
    bg->clear_lane_ahead(45);
    return cut.v.add(cut.pose(), edge);
  }
  Status before_trigger(World& w, RouteCriteria& c) override { return cut.v.place(cut.pose()); }
  Status running(World& w, RouteCriteria& c, bool* end) override {
    if (!moving && tta_trigger(w, point, 2.35, 10.0)) {
      moving = true;
      bg->set_extra_space(20);
    }
    if (moving) {
      cut.speed = std::min(20.0 / 3.6, cut.speed + 2.5 * kTickSeconds);
      cut.s += cut.speed * kTickSeconds;
    }
    if (Status st = cut.v.place(cut.pose()); !st) return st;
    *end = cut.s >= driven_end;
    return Status::ok();
  }
  void finish(World& w, RouteCriteria& c) override {
    cut.v.remove();
    remove_static("sc_blocker");
    bg->set_extra_space(0);
  }
};

Result<RouteDefinition> build_parking_cut_in(const ScenarioParams& p) {
  bool left = p.text("direction", "right") == "left";
  MidblockRoadParams base;
  base.parking = 2.5;
  if (left) {
    base.parking_left = true;
    base.lanes_back = 0;
  }
  int lanes = static_cast<int>(p.number("lanes", 1));
  base.ego_lane = left ? lanes - 1 : 0;
  ScenarioParams q = p;
  if (left) q.num["lanes_back"] = 0;
  auto road_r = make_road(q, base);
  if (!road_r) return road_r.status();
  const MidblockRoad& road = *road_r;
  const double trig = p.number("trigger", 13);
  const double y_ego = road.driving_y(road.params().ego_lane);
  const double pw = road.params().parking;
  const double push = kerb_push(pw, 0.925) * (left ? 1 : -1);
  const double y_park = road.parking_y() + push;
  RouteDefinition d = make_definition(road, p, fmt::format("a car pulls out of the {} parking lane from behind a parked "
                                                           "car, 35 m ahead", left ? "left" : "right"));
  auto beh = std::make_shared<ParkingCutInBehaviour>();
  beh->trigger_s = trig;
  beh->edge = road.route_edges()[0];
  PosedVehicle blocker;
  blocker.id = "sc_blocker";
  beh->statics.push_back({blocker, road.pose(trig + 28, y_park)});
  beh->cut.v.id = "sc_cut_in";
  beh->cut.path = cut_in_path(road, trig + 35, y_park, y_ego, 12.0, 40.0);
  beh->point = road.at(trig + 35, y_ego);
  Rng layout(p.seed, "layout");
  park_along(d.setup, road, layout, y_park, -road.params().before + 5, road.route_length() + 30,
             {{trig + 26, trig + 37}});
  BackgroundConfig cfg;
  if (left)  // the left parking strip is a lane SUMO traffic must not use
    cfg.closed_lanes.push_back(fmt::format("{}_{}", road.route_edges()[0],
                                           d.setup.network.first_driving_lane(road.route_edges()[0]) + road.params().lanes_fwd));
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<ParkingCutInBehaviour>(*beh); });
  return d;
}

class StaticCutInBehaviour : public MidblockBehaviour {
 public:
  CutInCar cut;
  Vec2 point = Vec2::Zero();
  std::string queue_lane;
  std::vector<std::string> queue;  // ids of the other queue cars
  bool moving = false;
  double move_time = 0, target_speed = 0, blend_len = 0, done_s = 0;

 protected:
  Status start(World& w, RouteCriteria& c) override {
    bg->clear_lane_ahead(p_clear);
    return cut.v.add(cut.pose(), edge);
  }
  Status before_trigger(World& w, RouteCriteria& c) override { return cut.v.place(cut.pose()); }
  Status running(World& w, RouteCriteria& c, bool* end) override {
    if (!moving && tta_trigger(w, point, 2.7, 15.0)) {
      moving = true;
      move_time = w.time();
      target_speed = std::max(2.0, w.ego().speed);
      bg->set_extra_space(30);
      bg->close_lane(queue_lane, true);
    }
    if (moving) {
      double t = w.time() - move_time;
      // A heavy pull-out from the queue toward the ego's speed during the 3 s change and the 2 s
      // of settling, then 60 km/h.
      double goal = t < 5.0 ? target_speed : 60.0 / 3.6;
      double acc = t < 5.0 ? 1.5 : 2.5;
      cut.speed = std::min(goal, cut.speed + acc * kTickSeconds);
      cut.s += cut.speed * kTickSeconds;
      *end = cut.s >= done_s || t > 30.0;
    }
    return cut.v.place(cut.pose());
  }
  void finish(World& w, RouteCriteria& c) override {
    cut.v.remove();
    for (const auto& id : queue) remove_static(id);
    bg->close_lane(queue_lane, false);
    bg->set_extra_space(0);
  }

 public:
  double p_clear = 100;
};

Result<RouteDefinition> build_static_cut_in(const ScenarioParams& p) {
  MidblockRoadParams base;
  base.lanes_fwd = 2;
  base.lanes_back = 1;
  base.ego_lane = 1;
  auto road_r = make_road(p, base);
  if (!road_r) return road_r.status();
  const MidblockRoad& road = *road_r;
  const double trig = p.number("trigger", 12), dist = p.number("distance", 42);
  const double y_ego = road.driving_y(1), y_q = road.driving_y(0);
  RouteDefinition d = make_definition(road, p, fmt::format("a car of a stopped queue in the right lane cuts into the ego "
                                                           "lane {:.0f} m ahead",
                                                           dist + 22));
  auto beh = std::make_shared<StaticCutInBehaviour>();
  beh->trigger_s = trig;
  beh->edge = road.route_edges()[0];
  beh->p_clear = dist + 66;
  beh->queue_lane = fmt::format("{}_{}", road.route_edges()[0], d.setup.network.first_driving_lane(road.route_edges()[0]));
  for (int k = 0; k < 6; ++k) {
    if (k == 2) continue;
    PosedVehicle v;
    v.id = fmt::format("sc_queue_{}", k);
    beh->statics.push_back({v, road.pose(trig + dist + 11.0 * k, y_q)});
    beh->queue.push_back(v.id);
  }
  beh->cut.v.id = "sc_cut_in";
  double s_cut = trig + dist + 22;
  beh->cut.path = cut_in_path(road, s_cut, y_q, y_ego, 14.0, 80.0);
  beh->done_s = 14.0 + 70.0;
  beh->point = road.at(s_cut, y_ego);
  BackgroundConfig cfg;
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<StaticCutInBehaviour>(*beh); });
  return d;
}

// ---- Crossing pedestrians ----------------------------------------------------------------------------
class CrossingBehaviour : public MidblockBehaviour {
 public:
  std::string walker = "sc_walker";
  Vec2 crossing = Vec2::Zero();
  double clear = 10;
  bool started = false, done = false;
  double done_s = 0;

 protected:
  Status start(World& w, RouteCriteria& c) override {
    bg->clear_lane_ahead(clear);
    return Status::ok();
  }
  Status running(World& w, RouteCriteria& c, bool* end) override {
    const ActorState* a = actor(w, walker);
    if (!started && a && a->speed > 0) {
      started = true;
      bg->oncoming_clearout(crossing);
    }
    if (started && !done && !a) {  // the walker is gone: so is the car it came from
      done = true;
      done_s = progress(w, c);
      while (!statics.empty()) remove_static(statics.front().first.id);
    }
    *end = done && progress(w, c) >= done_s + 40;
    return Status::ok();
  }
  void finish(World& w, RouteCriteria& c) override { bg->release_stopped(); }
};

ScriptedActorSpec walker_spec(const Vec2& from, double heading, double length, const Vec2& trigger_point,
                              double tta, double min_d) {
  ScriptedActorSpec a;
  a.id = "sc_walker";
  a.kind = ActorKind::Pedestrian;
  a.role = ActorRole::Scenario;
  a.type_id = "walker.pedestrian";
  a.half_length = 0.25;
  a.half_width = 0.3;
  a.path = {from, from + heading_vec(heading) * length};
  a.speed = 2.0;
  a.trigger_point = trigger_point;
  a.trigger_distance = std::max(min_d, tta * kTtaReferenceSpeed);
  a.remove_at_end = true;
  return a;
}

Result<RouteDefinition> build_dynamic_crossing(const ScenarioParams& p) {
  MidblockRoadParams base;
  base.sidewalk = 2.0;
  auto road_r = make_road(p, base);
  if (!road_r) return road_r.status();
  const MidblockRoad& road = *road_r;
  const double trig = p.number("trigger", 11), dist = p.number("distance", 45), angle = p.number("crossing_angle", 0);
  const std::string model = p.text("blocker_model", "static.prop.advertisement");
  const bool container = model == "static.prop.container";
  const double bl = container ? 3.0 : 1.0, bw = container ? 1.2 : 0.25;  // half sizes
  const double y_ego = road.driving_y(0), y_sw = road.sidewalk_y();
  RouteDefinition d = make_definition(road, p, fmt::format("a pedestrian steps out from behind a{} {:.0f} m ahead and "
                                                           "crosses the road",
                                                           container ? " container" : "n advertisement", dist));
  const double s_b = trig + dist;
  d.setup.props.push_back(prop("sc_blocker", model, road.pose(s_b, y_sw), bl, bw));
  const double s_w = s_b + bl + 0.5;
  double lat = y_ego - y_sw;  // lateral distance to the ego lane centre (positive)
  double heading = road.yaw(s_w) + kPi / 2 + deg2rad(angle);
  double tta = 2.1 + 0.1 * std::floor(angle / 5.0);
  d.setup.scripted.push_back(walker_spec(road.at(s_w, y_sw), heading, 2.0 * lat / std::cos(deg2rad(angle)),
                                         road.at(s_w, y_ego), tta, 6.0));
  auto beh = std::make_shared<CrossingBehaviour>();
  beh->trigger_s = trig;
  beh->edge = road.route_edges()[0];
  beh->crossing = road.at(s_w, y_ego);
  beh->clear = dist + 10;
  BackgroundConfig cfg;
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<CrossingBehaviour>(*beh); });
  return d;
}

Result<RouteDefinition> build_parking_crossing(const ScenarioParams& p) {
  MidblockRoadParams base;
  base.parking = 2.5;
  base.lanes_back = 1;
  auto road_r = make_road(p, base);
  if (!road_r) return road_r.status();
  const MidblockRoad& road = *road_r;
  const double trig = p.number("trigger", 12), dist = p.number("distance", 40), angle = p.number("crossing_angle", 0);
  const double y_ego = road.driving_y(0), y_car = road.parking_y();
  RouteDefinition d = make_definition(road, p, fmt::format("a pedestrian steps out in front of a parked car {:.0f} m "
                                                           "ahead and crosses the ego lane",
                                                           dist));
  auto beh = std::make_shared<CrossingBehaviour>();
  beh->trigger_s = trig;
  beh->edge = road.route_edges()[0];
  PosedVehicle car;
  car.id = "sc_parked";
  const double s_c = trig + dist;
  beh->statics.push_back({car, road.pose(s_c, y_car)});
  const double s_w = s_c + 2.3 + 0.5;
  double heading = road.yaw(s_w) + kPi / 2 + deg2rad(angle);
  double tta = 2.15 + 0.1 * std::floor(angle / 5.0);
  d.setup.scripted.push_back(walker_spec(road.at(s_w, y_car), heading, 8.0, road.at(s_w, y_ego), tta, 6.0));
  beh->crossing = road.at(s_w, y_ego);
  beh->clear = dist + 15;
  Rng layout(p.seed, "layout");
  park_along(d.setup, road, layout, y_car - kerb_push(road.params().parking, 0.92), -road.params().before + 5,
             road.route_length() + 30, {{s_c - 3, s_w + 3}});
  BackgroundConfig cfg;
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<CrossingBehaviour>(*beh); });
  return d;
}

void add(const std::string& name, const std::string& tmpl, std::vector<ParamSpec> params, GeometryRanges g,
         std::function<Result<RouteDefinition>(const ScenarioParams&)> build) {
  ScenarioType t;
  t.name = name;
  t.family = "D";
  t.template_name = tmpl;
  for (auto& x : geometry(g)) params.push_back(x);
  t.params = std::move(params);
  t.build = std::move(build);
  register_scenario_type(std::move(t));
}

}  // namespace

void register_brake_scenarios() {
  GeometryRanges any;  // S-*: 1-2 lanes each way or one-way
  any.lanes_lo = 1, any.lanes_hi = 2;
  any.back_lo = 0, any.back_hi = 2;
  GeometryRanges g = any;
  g.trigger_lo = 12, g.trigger_hi = 14;
  add("HardBreakRoute", "S-*", {}, g, build_hard_break);
  g = any;
  g.length_lo = 100;
  add("ControlLoss", "S-*", {}, g, build_control_loss);
  g = any;
  g.trigger_lo = 12, g.trigger_hi = 14;
  g.back_lo = 0, g.back_hi = 1;
  add("ParkingCutIn", "S-*+P", {choice("direction", {"left", "right"}, "side of the parking lane")}, g,
      build_parking_cut_in);
  g = GeometryRanges();
  g.lanes_lo = 2, g.lanes_hi = 3;
  g.back_lo = 0, g.back_hi = 2;
  g.trigger_hi = 14.2;
  add("StaticCutIn", "S-1W",
      {num("distance", 40, 45, "first queue car, m ahead of the trigger"),
       choice("direction", {"right"}, "side of the queue")},
      g, build_static_cut_in);
  g = any;
  g.back_lo = 1;
  g.trigger_lo = 10.1, g.trigger_hi = 12;
  add("DynamicObjectCrossing", "S-*+sidewalk",
      {num("distance", 40, 50, "blocker, m ahead of the trigger"), choice("direction", {"right"}, "walker's side"),
       choice("blocker_model", {"static.prop.advertisement", "static.prop.container"}, "what hides the walker"),
       num("crossing_angle", 0, 11, "walker's heading skew, deg")},
      g, build_dynamic_crossing);
  g = any;
  g.back_lo = 0, g.back_hi = 1;
  add("ParkingCrossingPedestrian", "S-*+P",
      {num("distance", 36, 45, "parked car, m ahead of the trigger"), choice("direction", {"right"}, "walker's side"),
       num("crossing_angle", 0, 12, "walker's heading skew, deg")},
      g, build_parking_crossing);
}

}  // namespace cvla
