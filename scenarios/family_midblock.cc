// The mid-block types of family G: ParkingExit (leave a parallel-parking spot into traffic) and
// SequentialLaneChange (two lane changes the route requires, in traffic).
#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include <algorithm>
#include <cmath>

#include "scenarios/midblock.h"
#include "sim/world.h"

namespace cvla {

namespace {
using namespace midblock;

class ParkingExitBehaviour : public MidblockBehaviour {
 public:
  std::string side = "sc_side_car";
  std::vector<std::string> route_edges;
  int side_lane = 0;
  double side_pos = 0, end_s = 24, road_speed = 13.89;
  bool side_gone = false;

 protected:
  Status start(World& w, RouteCriteria& c) override {
    bg->set_road_spacing(25);
    try {
      libsumo::VehicleType::copy("DEFAULT_VEHTYPE", "vt_side_car");
      libsumo::VehicleType::setLength("vt_side_car", 4.6);
      libsumo::VehicleType::setWidth("vt_side_car", 1.85);
      libsumo::VehicleType::setSpeedFactor("vt_side_car", 1.0);
      libsumo::VehicleType::setSpeedDeviation("vt_side_car", 0.0);
      libsumo::VehicleType::setImperfection("vt_side_car", 0.0);
      std::vector<std::string> edges(route_edges.begin(), route_edges.end());
      libsumo::Route::add("rt_side_car", edges);
      libsumo::Vehicle::add(side, "rt_side_car", "vt_side_car", "now", std::to_string(side_lane),
                            fmt::format("{:.2f}", side_pos), "0");
      libsumo::Vehicle::setLaneChangeMode(side, 0);
      // It drives off on its own, without waiting for an ego that pulls out beside it.
      libsumo::Vehicle::setSpeedMode(side, 6);
      libsumo::Vehicle::setSpeed(side, road_speed);
    } catch (const std::exception& e) {
      return Status::error(fmt::format("ParkingExit: {}", e.what()));
    }
    return Status::ok();
  }
  void side_car(World& w) {
    if (side_gone) return;
    const ActorState* a = actor(w, side);
    if (!a) return;
    try {
      double driven = libsumo::Vehicle::getDistance(side);
      if (driven > 50) {
        libsumo::Vehicle::remove(side);
        side_gone = true;
      }
    } catch (const std::exception&) {
      side_gone = true;
    }
  }
  Status running(World& w, RouteCriteria& c, bool* end) override {
    side_car(w);
    *end = progress(w, c) >= end_s;
    return Status::ok();
  }
  void finish(World& w, RouteCriteria& c) override { bg->set_road_spacing(-1); }
  Status after(World& w, RouteCriteria& c) override {
    side_car(w);
    return Status::ok();
  }
};

Result<RouteDefinition> build_parking_exit(const ScenarioParams& p) {
  MidblockRoadParams base;
  base.parking = 2.5;
  base.start_in_parking = true;
  base.exit_length = 9.0;
  base.before = 45;
  auto road_r = make_road(p, base);
  if (!road_r) return road_r.status();
  const MidblockRoad& road = *road_r;
  const double front = p.number("front_vehicle_distance", 9), behind = p.number("behind_vehicle_distance", 9);
  RouteDefinition d = make_definition(road, p, fmt::format("the ego starts in a parallel-parking spot between cars "
                                                           "{:.0f} m ahead and {:.0f} m behind; pull out into traffic",
                                                           front, behind));
  const double pw = road.params().parking;
  const double y_park = road.parking_y() - kerb_push(pw, 0.925);
  auto beh = std::make_shared<ParkingExitBehaviour>();
  beh->trigger_s = 0;
  beh->use_timeout = true;
  beh->edge = road.route_edges()[1];
  beh->end_s = front + 15;
  beh->route_edges = road.route_edges();
  const std::string first = road.route_edges()[0];
  const int f = d.setup.network.first_driving_lane(first);  // the parking strip lane of the first edge
  beh->side_lane = f + 1;
  beh->road_speed = road.params().speed;
  // Beside the ego, a little behind it: it drives off past the ego (SUMO positions are front bumpers).
  beh->side_pos = road.params().before - 1.5 + 2.3;
  PosedVehicle a, b;
  a.id = "sc_parked_front";
  b.id = "sc_parked_behind";
  beh->statics.push_back({a, road.pose(front, y_park)});
  beh->statics.push_back({b, road.pose(-behind, y_park)});
  Rng layout(p.seed, "layout");
  park_along(d.setup, road, layout, y_park, 20, road.route_length() + 30, {}, "parked");
  park_along(d.setup, road, layout, y_park, -road.params().before + 5, -behind - 12, {}, "parked_b");
  BackgroundConfig cfg;
  cfg.closed_lanes.push_back(fmt::format("{}_{}", first, f));
  cfg.spacing = 25;  // the scenario's road spacing from the start
  cfg.behind_start_speed = road.params().speed;
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<ParkingExitBehaviour>(*beh); });
  return d;
}

class SequentialBehaviour : public MidblockBehaviour {
 protected:
  Status running(World& w, RouteCriteria& c, bool* end) override {
    *end = progress(w, c) >= 200;
    return Status::ok();
  }
};

Result<RouteDefinition> build_sequential(const ScenarioParams& p) {
  MidblockRoadParams base;
  base.lanes_fwd = 3;
  base.lanes_back = 1;
  base.ego_lane = 0;
  base.shifts = {p.number("shift1", 32), p.number("shift2", 76)};
  base.shift_length = p.number("shift_length", 14);
  auto road_r = make_road(p, base);
  if (!road_r) return road_r.status();
  RouteDefinition d = make_definition(*road_r, p, fmt::format("the route moves one lane left at {:.0f} m and again at "
                                                              "{:.0f} m, through traffic in every lane",
                                                              base.shifts[0], base.shifts[1]));
  auto beh = std::make_shared<SequentialBehaviour>();
  beh->trigger_s = 0;
  beh->use_timeout = true;
  beh->edge = road_r->route_edges()[0];
  BackgroundConfig cfg;
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<SequentialBehaviour>(*beh); });
  return d;
}

}  // namespace

void register_midblock_scenarios() {
  {
    ScenarioType t;
    t.name = "ParkingExit";
    t.family = "G";
    t.template_name = "S-*+P";
    GeometryRanges g;
    g.lanes_lo = 1, g.lanes_hi = 2;
    g.back_lo = 0, g.back_hi = 1;
    g.trigger_lo = 0, g.trigger_hi = 0;
    t.params = {choice("direction", {"right"}, "side of the parking lane"),
                num("front_vehicle_distance", 9, 9, "parked car ahead, centre to centre, m"),
                num("behind_vehicle_distance", 9, 9, "parked car behind, centre to centre, m")};
    for (auto& x : geometry(g)) t.params.push_back(x);
    t.build = build_parking_exit;
    register_scenario_type(std::move(t));
  }
  {
    ScenarioType t;
    t.name = "SequentialLaneChange";
    t.family = "G";
    t.template_name = "S-1W";
    GeometryRanges g;
    g.lanes_lo = 3, g.lanes_hi = 4;
    g.back_lo = 0, g.back_hi = 2;
    g.length_lo = 117, g.length_hi = 160;
    g.turn_max = 0;
    g.trigger_lo = 0, g.trigger_hi = 0;
    t.params = {num("shift1", 30, 35, "route metre of the first lane change"),
                num("shift2", 71, 81, "route metre of the second lane change"),
                num("shift_length", 11, 16, "metres each lane change is spread over")};
    for (auto& x : geometry(g)) t.params.push_back(x);
    t.build = build_sequential;
    register_scenario_type(std::move(t));
  }
}

}  // namespace cvla
