// Families A and B of the scenario spec: overtaking an obstacle on a multi-lane one-way road
// (Accident, ParkedObstacle, ConstructionObstacle, HazardAtSideLane) and through the oncoming
// lane of a two-way road (the TwoWays variants and VehicleOpensDoorTwoWays).
#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include <algorithm>
#include <cmath>

#include "scenarios/midblock.h"
#include "sim/world.h"

namespace cvla {

namespace {
using namespace midblock;

enum class Site { Accident, Parked, Construction, Bikes, Door };
enum class Mode { OneWay, Stream, Respace };

struct Bike {
  PosedVehicle v;
  Polyline path;  // world polyline it rides along
  double s0 = 0;  // route metre of its start
  double s = 0;   // metres ridden
  bool hit = false;  // knocked over by the ego: stays where it is
};

class OvertakeBehaviour : public MidblockBehaviour {
 public:
  Site site = Site::Accident;
  Mode mode = Mode::OneWay;
  double clear_ahead = 0, extra_space = 0;
  bool close_lane = false;
  Vec2 near_point = Vec2::Zero();
  double near_dist = 50;
  double end_s = 1e9;   // route metre past which the scenario ends (Bikes: computed)
  double cap_kmh = 0;   // OneWay: B-cap
  double freq_lo = 40, freq_hi = 80, respace = 40;
  double stream_offset = 0;  // B-oncoming source/sink distance from the obstacle
  Vec2 obstacle = Vec2::Zero();
  std::vector<Bike> bikes;
  double bike_speed = 2, bike_drive = 50;
  // Door
  PosedVehicle door;
  Pose2 door_closed, door_open;
  Vec2 door_point = Vec2::Zero();
  bool door_opened = false;
  double door_time = 0;

  LaneStream stream;
  double near_time = -1;
  bool acted = false;
  double ahead_s = -1;
  std::string ego_lane;

 protected:
  Status start(World& w, RouteCriteria& c) override {
    ego_lane = w.route()[0].lane_id;
    if (clear_ahead > 0) bg->clear_lane_ahead(clear_ahead);
    if (extra_space > 0) bg->set_extra_space(extra_space);
    if (close_lane) bg->close_lane(ego_lane, true);
    for (auto& b : bikes)
      if (Status st = b.v.add(pose_on(b, 0), edge); !st) return st;
    if (site == Site::Door)
      if (Status st = door.add(door_closed, edge); !st) return st;
    if (mode == Mode::Stream) {
      // B-oncoming on the opposite lane next to the obstacle.
      const LaneMap& lm = w.lanes();
      int best = -1;
      double best_d = 1e9;
      for (size_t i = 0; i < lm.lanes().size(); ++i) {
        const Lane& l = lm.lane(i);
        if (l.edge_id != "back" || l.kind != LaneKind::Driving) continue;
        double d = l.shape.project(obstacle).distance;
        if (d < best_d) best_d = d, best = static_cast<int>(i);
      }
      if (best < 0) return Status::error("overtaking: no oncoming lane for the stream");
      const Lane& l = lm.lane(best);
      double at = l.shape.project(obstacle).s;
      stream.lane = l.id;
      stream.source_pos = std::max(1.0, at - stream_offset);
      stream.sink_pos = std::min(l.shape.length() - 1.0, at + stream_offset);
      stream.gap_lo = freq_lo;
      stream.gap_hi = freq_hi;
      stream.speed = l.speed_limit;
      stream.prefix = "sc_onc";
    }
    return Status::ok();
  }

  Pose2 pose_on(const Bike& b, double s) const {
    s = std::clamp(s, 0.0, b.path.length());
    return {b.path.at(s), b.path.heading_at(s)};
  }

  Status hold(World& w) {
    for (auto& b : bikes)
      if (Status st = b.v.place(pose_on(b, b.s)); !st) return st;
    if (site == Site::Door) {
      double k = door_opened ? std::clamp((w.time() - door_time) / 1.0, 0.0, 1.0) : 0.0;
      Pose2 p{door_closed.p + (door_open.p - door_closed.p) * k, door_open.yaw};
      if (Status st = door.place(p); !st) return st;
    }
    return Status::ok();
  }

  Status before_trigger(World& w, RouteCriteria& c) override { return hold(w); }

  Status running(World& w, RouteCriteria& c, bool* end) override {
    for (auto& b : bikes) {
      for (const auto& ct : w.contacts()) b.hit = b.hit || ct.other_id == b.v.id;
      if (!b.hit) b.s = std::min(b.s + bike_speed * kTickSeconds, bike_drive);
    }
    if (site == Site::Door && !door_opened && tta_trigger(w, door_point, 3.0, 10.0)) {
      door_opened = true;
      door_time = w.time();
      bg->stop_behind(true);
      near_time = w.time();
    }
    if (Status st = hold(w); !st) return st;
    Vec2 near = site == Site::Bikes && !bikes.empty() ? pose_on(bikes[0], bikes[0].s).p : near_point;
    if (near_time < 0 && site != Site::Door && (w.ego().position - near).norm() < near_dist) near_time = w.time();
    if (!acted && near_time >= 0 && w.time() - near_time >= 5.0) {
      acted = true;
      if (mode == Mode::OneWay) {
        bg->set_speed_cap(cap_kmh);
      } else {
        c.set_wrong_lane_check(false);
        if (mode == Mode::Stream) {
          bg->set_oncoming(false);
          if (Status st = stream.start(rng); !st) return st;
        } else {
          bg->set_oncoming_spacing(respace);
        }
      }
    }
    if (Status st = stream.tick(w, rng); !st) return st;
    double s = progress(w, c);
    if (site == Site::Bikes && !bikes.empty()) {
      double bike2 = bikes.back().s0 + bikes.back().s;
      if (ahead_s < 0 && s > bike2 + 2.5) ahead_s = s;
      *end = ahead_s >= 0 && s >= ahead_s + 50;
    } else {
      *end = s >= end_s;
    }
    return Status::ok();
  }

  void finish(World& w, RouteCriteria& c) override {
    if (mode == Mode::OneWay) bg->set_speed_cap(0);
    if (mode == Mode::Stream) {
      stream.stop();
      bg->set_oncoming(true);
      c.set_wrong_lane_check(true);
    }
    if (mode == Mode::Respace) bg->set_oncoming_spacing(0);  // the wrong-lane check stays off, as in the original
    if (close_lane) bg->close_lane(ego_lane, false);
    if (site == Site::Door) bg->stop_behind(false);
    bg->set_extra_space(0);
  }

  Status after(World& w, RouteCriteria& c) override { return hold(w); }
};

PosedVehicle car(const std::string& id, double length = 4.6, double width = 1.85) {
  PosedVehicle v;
  v.id = id;
  v.length = length;
  v.width = width;
  return v;
}

// The family's geometry: one-way (A) or two-way one-lane-each (B) roads.
GeometryRanges ranges(Mode mode, double trig_lo, double trig_hi) {
  GeometryRanges g;
  g.trigger_lo = trig_lo;
  g.trigger_hi = trig_hi;
  if (mode == Mode::OneWay) {
    g.lanes_lo = 2, g.lanes_hi = 3;
    g.back_lo = 0, g.back_hi = 2;
  }
  return g;
}

Result<RouteDefinition> build(const ScenarioParams& p, Site site, Mode mode) {
  MidblockRoadParams base;
  base.lanes_fwd = mode == Mode::OneWay ? 2 : 1;
  base.lanes_back = mode == Mode::OneWay ? 1 : 1;
  base.ego_lane = 0;
  base.sidewalk = site == Site::Bikes ? 0.0 : 2.0;
  if (site == Site::Door) base.parking = 2.5;
  base.after = mode == Mode::OneWay ? 45 : 130;  // room for the B-oncoming source past the route
  auto road_r = make_road(p, base);
  if (!road_r) return road_r.status();
  const MidblockRoad& road = *road_r;
  const double lw = road.lane_width();
  const double y_ego = road.driving_y(0);
  const double trig = p.number("trigger", 12);
  const double dist = p.number("distance", 42);
  RouteDefinition d = make_definition(road, p, "");
  WorldSetup& s = d.setup;
  auto beh = std::make_shared<OvertakeBehaviour>();
  beh->site = site;
  beh->mode = mode;
  beh->trigger_s = trig;
  beh->use_timeout = true;
  beh->edge = road.route_edges()[0];
  beh->cap_kmh = p.number("speed", 50);
  beh->freq_lo = p.number("frequency_from", 40);
  beh->freq_hi = p.number("frequency_to", 100);
  beh->respace = p.number("frequency", 80);
  beh->stream_offset = 1.5 * (road.params().speed * 3.6) + 30.0;
  // The warning prop on the road's outer edge abreast of the trigger.
  double edge_y = road.right_kerb_y() + road.params().sidewalk;
  auto warning = [&](const char* type) {  // on the kerb, or just inside the lane edge without one
    double y = road.params().sidewalk > 0 || road.params().parking > 0 ? edge_y - 0.1 : edge_y + 0.25;
    s.props.push_back(prop("sc_warning", type, road.pose(trig, y), 0.2, 0.2));
  };
  const double s_obj = trig + dist;
  std::string what;
  switch (site) {
    case Site::Accident: {
      warning("static.prop.warningaccident");
      double y = y_ego - 0.30 * lw;
      auto police = car("sc_police", 4.9, 1.9);
      beh->statics.push_back({police, road.pose(s_obj, y)});
      beh->statics.push_back({car("sc_wreck_1"), road.pose(s_obj + 10, y)});
      beh->statics.push_back({car("sc_wreck_2"), road.pose(s_obj + 16, y)});
      beh->clear_ahead = dist + 36;
      beh->near_point = road.at(s_obj + 10, y);
      beh->end_s = s_obj + 16 + 50;
      beh->obstacle = road.at(s_obj + 8, y);
      what = fmt::format("a police car and two wrecks {:.0f} m ahead block the right of the ego lane", dist);
      break;
    }
    case Site::Parked: {
      warning("static.prop.warningaccident");
      double y = y_ego - 0.35 * lw;
      beh->statics.push_back({car("sc_parked"), road.pose(s_obj, y)});
      beh->clear_ahead = dist + 20;
      beh->near_point = road.at(s_obj, y);
      beh->end_s = s_obj + 50;
      beh->obstacle = road.at(s_obj, y);
      what = fmt::format("a badly parked car {:.0f} m ahead sticks into the ego lane", dist);
      break;
    }
    case Site::Construction: {
      warning("static.prop.warningconstruction");
      const double yl = y_ego + 0.425 * lw;
      s.props.push_back(prop("sc_board", "static.prop.trafficwarning", road.pose(s_obj - 5, y_ego), 0.4, 1.0));
      for (int k = 0; k < 4; ++k)
        s.props.push_back(prop(fmt::format("sc_cone_{}", k), "static.prop.constructioncone",
                               road.pose(s_obj - 4 + 2.0 * k, yl), 0.2, 0.2));
      for (int k = 0; k < 3; ++k)
        s.props.push_back(prop(fmt::format("sc_cone_{}", 4 + k), "static.prop.constructioncone",
                               road.pose(s_obj + 4, yl - (k + 1) * lw * 0.85 / 3.0), 0.2, 0.2));
      s.props.push_back(prop("sc_debris", "static.prop.dirtdebris02", road.pose(s_obj + 2, y_ego - 0.1 * lw), 0.6, 0.6));
      beh->close_lane = true;
      beh->near_point = road.at(s_obj, y_ego);
      beh->near_dist = 30;
      beh->end_s = s_obj + 50;
      beh->obstacle = road.at(s_obj, y_ego);
      what = fmt::format("a construction site {:.0f} m ahead closes the ego lane", dist);
      break;
    }
    case Site::Bikes: {
      double y = y_ego - 0.275 * lw;
      beh->bike_speed = p.number("bicycle_speed", 10) / 3.6;
      beh->bike_drive = p.number("bicycle_drive_distance", 60);
      for (int k = 0; k < 2; ++k) {
        Bike b;
        b.v.id = fmt::format("sc_bike_{}", k + 1);
        b.v.vclass = "bicycle";
        b.v.length = 1.8;
        b.v.width = 0.65;
        b.s0 = s_obj + 9.0 * k;
        b.path = Polyline(road.path(b.s0, b.s0 + beh->bike_drive + 1, y));
        beh->bikes.push_back(b);
      }
      beh->clear_ahead = dist + 29;
      beh->extra_space = 30;
      beh->obstacle = road.at(s_obj, y);
      what = fmt::format("two cyclists {:.0f} m ahead ride slowly on the right of the ego lane", dist);
      break;
    }
    case Site::Door: {
      double pw = road.params().parking;
      double y = road.parking_y() + kerb_push(pw, 0.925);
      Pose2 cp = road.pose(s_obj, y);
      beh->statics.push_back({car("sc_door_car"), cp});
      // The street-side front door: a thin panel that swings out about 1.1 m.
      beh->door = car("sc_door", 1.1, 0.16);
      double yaw_out = cp.yaw + kPi / 2;
      Vec2 hinge = cp.to_world(Vec2(0.9, 0.0));
      beh->door_closed = {hinge + heading_vec(yaw_out) * 0.2, yaw_out};
      beh->door_open = {hinge + heading_vec(yaw_out) * (0.925 + 0.55), yaw_out};
      beh->door_point = road.at(s_obj, y_ego);
      beh->clear_ahead = dist + 20;
      beh->end_s = s_obj + 50;
      beh->obstacle = road.at(s_obj, y);
      Rng layout(p.seed, "layout");
      park_along(s, road, layout, road.parking_y() + kerb_push(pw, 0.92), -road.params().before + 5,
                 road.route_length() + 30, {{s_obj - 2, s_obj + 2}}, "parked");
      what = fmt::format("a parked car {:.0f} m ahead opens its street-side door into the ego lane", dist);
      break;
    }
  }
  d.description = what + (mode == Mode::OneWay ? "; pass it in the left lane"
                                               : "; pass it through the oncoming lane");
  BackgroundConfig cfg;
  d.make_hooks = make_route_hooks(cfg, p, [beh] { return std::make_unique<OvertakeBehaviour>(*beh); });
  return d;
}

void add(const std::string& name, const std::string& family, Site site, Mode mode, std::vector<ParamSpec> params,
         double trig_lo, double trig_hi) {
  ScenarioType t;
  t.name = name;
  t.family = family;
  t.template_name = mode == Mode::OneWay ? "S-1W" : (site == Site::Door ? "S-2W+P" : "S-2W");
  auto g = geometry(ranges(mode, trig_lo, trig_hi));
  params.insert(params.end(), g.begin(), g.end());
  t.params = params;
  t.build = [site, mode](const ScenarioParams& p) { return build(p, site, mode); };
  register_scenario_type(std::move(t));
}

}  // namespace

void register_overtaking_scenarios() {
  const auto right = choice("direction", {"right"}, "side of the ego lane the obstacle is shifted to");
  add("Accident", "A", Site::Accident, Mode::OneWay,
      {num("distance", 40, 44, "police car, m ahead of the trigger"), right,
       num("speed", 53, 57, "B-cap once the ego is near, km/h")}, 9.9, 14.2);
  add("ParkedObstacle", "A", Site::Parked, Mode::OneWay,
      {num("distance", 40, 43, "parked car, m ahead of the trigger"), right,
       num("speed", 40, 59, "B-cap once the ego is near, km/h")}, 10, 12.3);
  add("ConstructionObstacle", "A", Site::Construction, Mode::OneWay,
      {num("distance", 40, 45, "construction site, m ahead of the trigger"), right,
       num("speed", 47, 55, "B-cap once the ego is near, km/h")}, 10.1, 14);
  add("HazardAtSideLane", "A", Site::Bikes, Mode::OneWay,
      {num("distance", 41, 45, "first cyclist, m ahead of the trigger"), num("speed", 32, 59, "B-cap, km/h"),
       num("bicycle_drive_distance", 40, 101, "metres the cyclists ride"),
       num("bicycle_speed", 6, 12, "cyclists' speed, km/h")}, 10, 17.5);
  add("AccidentTwoWays", "B", Site::Accident, Mode::Stream,
      {num("distance", 40, 44, "police car, m ahead of the trigger"), num("frequency_from", 32, 63, "oncoming gap min, m"),
       num("frequency_to", 109, 184, "oncoming gap max, m")}, 9.9, 14);
  add("ParkedObstacleTwoWays", "B", Site::Parked, Mode::Stream,
      {num("distance", 40, 44, "parked car, m ahead of the trigger"), num("frequency_from", 31, 56, "oncoming gap min, m"),
       num("frequency_to", 106, 151, "oncoming gap max, m")}, 10, 14);
  add("ConstructionObstacleTwoWays", "B", Site::Construction, Mode::Stream,
      {num("distance", 40, 45, "construction site, m ahead of the trigger"),
       num("frequency_from", 43, 70, "oncoming gap min, m"), num("frequency_to", 129, 200, "oncoming gap max, m")}, 10,
      14);
  add("HazardAtSideLaneTwoWays", "B", Site::Bikes, Mode::Respace,
      {num("distance", 41, 45, "first cyclist, m ahead of the trigger"),
       num("frequency", 75, 100, "oncoming background spacing once the ego is near, m"),
       num("bicycle_drive_distance", 80, 116, "metres the cyclists ride"),
       num("bicycle_speed", 7, 11, "cyclists' speed, km/h")}, 10, 12.2);
  add("VehicleOpensDoorTwoWays", "B", Site::Door, Mode::Stream,
      {num("distance", 37, 59, "parked car, m ahead of the trigger"), num("frequency_from", 30, 40, "oncoming gap min, m"),
       num("frequency_to", 89, 98, "oncoming gap max, m")}, 10, 14);
}

}  // namespace cvla
