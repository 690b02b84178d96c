#include "scenarios/midblock.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "sim/world.h"

namespace cvla::midblock {

ParamSpec num(const std::string& name, double lo, double hi, const std::string& doc) {
  ParamSpec p;
  p.name = name;
  p.lo = lo;
  p.hi = hi;
  p.doc = doc;
  return p;
}

ParamSpec choice(const std::string& name, std::vector<std::string> choices, const std::string& doc) {
  ParamSpec p;
  p.name = name;
  p.choices = std::move(choices);
  p.doc = doc;
  return p;
}

std::vector<ParamSpec> geometry(const GeometryRanges& g) {
  std::vector<ParamSpec> v;
  v.push_back(num("length", g.length_lo, g.length_hi, "route length, m"));
  if (g.turn_max > 0) v.push_back(num("turn", -g.turn_max, g.turn_max, "net turn of the road's bend, deg, negative = left"));
  v.push_back(num("lane_width", g.width_lo, g.width_hi, "lane width, m"));
  v.push_back(num("speed_limit", 40, 60, "speed limit, km/h"));
  v.push_back(num("trigger", g.trigger_lo, g.trigger_hi, "route metre where the scenario triggers"));
  if (g.lanes_hi > g.lanes_lo) v.push_back(num("lanes", g.lanes_lo, g.lanes_hi, "driving lanes in the ego direction"));
  if (g.back_hi > g.back_lo) v.push_back(num("lanes_back", g.back_lo, g.back_hi, "driving lanes in the opposite direction"));
  return v;
}

Result<MidblockRoad> make_road(const ScenarioParams& p, MidblockRoadParams b) {
  b.route_length = p.number("length", b.route_length);
  b.turn_deg = p.number("turn", b.turn_deg);
  if (std::abs(b.turn_deg) < 20) b.turn_deg = 0;  // "straight" in the spec's labels
  b.lane_width = p.number("lane_width", b.lane_width);
  b.speed = p.number("speed_limit", b.speed * 3.6) / 3.6;
  b.lanes_fwd = static_cast<int>(p.number("lanes", b.lanes_fwd));
  b.lanes_back = static_cast<int>(p.number("lanes_back", b.lanes_back));
  b.ego_lane = std::min(b.ego_lane, b.lanes_fwd - 1);
  // A bend must leave the inner kerb at least 9 m from the bend's centre.
  for (int attempt = 0; attempt < 8; ++attempt) {
    auto r = MidblockRoad::make(b);
    if (r || b.turn_deg == 0) return r;
    if (r.message().find("too tight") == std::string::npos) return r;
    double L = b.route_length;
    double len = b.bend_length > 0 ? b.bend_length : 0.45 * L;
    b.bend_length = std::min(len * 1.2, 0.75 * L);
    b.bend_start = std::min(b.bend_start >= 0 ? b.bend_start : 0.30 * L, 0.95 * L - b.bend_length);
  }
  return MidblockRoad::make(b);
}

RouteDefinition make_definition(const MidblockRoad& road, const ScenarioParams& p, const std::string& description) {
  RouteDefinition d;
  road.apply(d.setup);
  d.setup.weather = p.weather;
  d.description = description;
  return d;
}

PropSpec prop(const std::string& id, const std::string& type, const Pose2& pose, double hl, double hw, ActorRole role) {
  PropSpec s;
  s.id = id;
  s.type_id = type;
  s.role = role;
  s.box = {pose.p, pose.yaw, hl, hw};
  return s;
}

void park_along(WorldSetup& s, const MidblockRoad& road, Rng& rng, double y, double from, double to,
                const std::vector<std::pair<double, double>>& keep_out, const std::string& prefix) {
  int n = 0;
  for (double x = from + rng.uniform(0, 4); x < to; x += rng.uniform(6.5, 9.0)) {
    bool blocked = false;
    for (const auto& [a, b] : keep_out) blocked = blocked || (x > a - 10 && x < b + 10);
    if (blocked || rng.chance(0.35)) continue;
    s.props.push_back(prop(fmt::format("{}_{}", prefix, n++), "static.prop.mesh", road.pose(x, y), 2.3, 0.92,
                           ActorRole::Parked));
  }
}

// ---- MidblockBehaviour --------------------------------------------------------------------------

void MidblockBehaviour::remove_static(const std::string& id) {
  for (auto it = statics.begin(); it != statics.end(); ++it)
    if (it->first.id == id) {
      it->first.remove();
      statics.erase(it);
      return;
    }
}

Status MidblockBehaviour::on_start(World& w, RouteCriteria& c) {
  for (const auto& [v, pose] : statics)
    if (Status st = v.add(pose, edge); !st) return st;
  return start(w, c);
}

Status MidblockBehaviour::on_tick(World& w, RouteCriteria& c) {
  for (const auto& [v, pose] : statics)
    if (Status st = v.place(pose); !st) return st;
  if (!triggered_) {
    if (progress(w, c) < trigger_s) return before_trigger(w, c);
    triggered_ = true;
    trigger_time_ = w.time();
    if (use_timeout) {
      c.start_scenario_timeout(w.time());
      timeout_ = true;
    }
    if (Status st = trigger(w, c); !st) return st;
  }
  if (!ended_) {
    bool end = false;
    if (Status st = running(w, c, &end); !st) return st;
    if (timeout_ && c.scenario_timeout_fired()) end = true;
    if (end) {
      ended_ = true;
      if (timeout_) c.stop_scenario_timeout(w.time());
      timeout_ = false;
      finish(w, c);
    }
    return Status::ok();
  }
  return after(w, c);
}

void MidblockBehaviour::on_finish(World& w, RouteCriteria& c) {
  if (triggered_ && !ended_) {
    ended_ = true;
    finish(w, c);
  }
}

}  // namespace cvla::midblock
