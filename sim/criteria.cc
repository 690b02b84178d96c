#include "sim/criteria.h"

#include "core/infractions.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/pyround.h"

namespace cvla {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

InfractionEvent make_event(InfractionKind kind, double time, const Vec2& where, std::string message,
                           std::string other_id = "", double value = 0.0, int source = 0) {
  InfractionEvent e;
  e.kind = kind;
  e.time = time;
  e.where = where;
  e.message = std::move(message);
  e.other_id = std::move(other_id);
  e.value = value;
  e.source = source;
  return e;
}

std::string at(const Vec2& p) { return "at " + fmt_location(p.x(), p.y(), 0.0); }

// Python's range(start, min(start + window + 1, n)) bound.
int window_end(int start, int window, size_t n) {
  return std::min(start + window + 1, static_cast<int>(n));
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Names

const char* json_key(InfractionKind k) {
  const int i = static_cast<int>(k);  // the enum is in the list order
  return i >= 0 && i < kInfractionKeyCount ? kInfractionKeys[i] : "?";
}

const std::vector<InfractionKind>& all_infraction_kinds() {
  static const std::vector<InfractionKind> kinds = {
      InfractionKind::CollisionLayout,  InfractionKind::CollisionPedestrian,
      InfractionKind::CollisionVehicle, InfractionKind::RedLight,
      InfractionKind::StopSign,         InfractionKind::OutsideRouteLanes,
      InfractionKind::MinSpeed,         InfractionKind::YieldEmergency,
      InfractionKind::ScenarioTimeout,  InfractionKind::RouteDeviation,
      InfractionKind::VehicleBlocked,   InfractionKind::RouteTimeout};
  return kinds;
}

std::optional<InfractionKind> infraction_kind_from_key(const std::string& key) {
  for (InfractionKind k : all_infraction_kinds())
    if (key == json_key(k)) return k;
  return std::nullopt;
}

const char* to_string(RouteEnd e) {
  switch (e) {
    case RouteEnd::Running: return "running";
    case RouteEnd::Completed: return "completed";
    case RouteEnd::Deviated: return "deviated";
    case RouteEnd::Blocked: return "blocked";
    case RouteEnd::RouteTimeout: return "route_timeout";
    case RouteEnd::TickCap: return "tick_cap";
    case RouteEnd::AgentCrashed: return "agent_crashed";
    case RouteEnd::SimulationCrashed: return "simulation_crashed";
    case RouteEnd::AgentSetupFailed: return "agent_setup_failed";
  }
  return "?";
}

std::optional<RouteEnd> route_end_from_string(const std::string& s) {
  for (RouteEnd e : {RouteEnd::Running, RouteEnd::Completed, RouteEnd::Deviated, RouteEnd::Blocked,
                     RouteEnd::RouteTimeout, RouteEnd::TickCap, RouteEnd::AgentCrashed,
                     RouteEnd::SimulationCrashed, RouteEnd::AgentSetupFailed})
    if (s == to_string(e)) return e;
  return std::nullopt;
}

// ---------------------------------------------------------------------------------------------
// CollisionTest

std::optional<InfractionKind> classify_collision(const std::string& type_id) {
  auto has = [&](const char* s) { return type_id.find(s) != std::string::npos; };
  if ((has("static") || has("traffic")) && !has("sidewalk")) return InfractionKind::CollisionLayout;
  if (has("vehicle")) return InfractionKind::CollisionVehicle;
  if (has("walker")) return InfractionKind::CollisionPedestrian;
  return std::nullopt;
}

void CollisionTest::tick(const CriteriaTick& t, int source, std::vector<InfractionEvent>& out) {
  const Vec2& p = t.ego.position;
  // The per-tick forgetting (update()); the sensor events of this frame are handled after it.
  if (last_location_ && (p - *last_location_).norm() > b2d::kCollisionRadius) last_location_.reset();
  if (last_id_ && t.game_time - last_time_ > b2d::kCollisionMemory) last_id_.reset();

  for (const EgoContact& c : t.contacts) {
    if (last_id_ && *last_id_ == c.other_id) continue;
    if (last_location_ && (p - *last_location_).norm() <= b2d::kCollisionRadius) continue;
    if (t.ego.speed < b2d::kCollisionMinSpeed) continue;  // not the ego's fault; memory unchanged
    last_time_ = t.game_time;
    last_location_ = p;
    if (c.other_id != "0") last_id_ = c.other_id;  // 0 = static geometry, never remembered
    auto kind = classify_collision(c.type_id);
    if (!kind) continue;
    out.push_back(make_event(*kind, t.game_time, p,
                             "Agent collided against object with type=" + c.type_id +
                                 " and id=" + c.other_id + " " + at(p),
                             c.other_id, 0.0, source));
  }
}

// ---------------------------------------------------------------------------------------------
// RouteCompletionTest

RouteCompletionTest::RouteCompletionTest(const DenseRoute& route) {
  const auto& cum = route.cumulative();
  const double total = route.length();
  pct_.resize(cum.size(), 0.0);
  for (size_t i = 0; i < cum.size(); ++i) pct_[i] = total > 0 ? cum[i] / total * 100 : 0.0;
}

void RouteCompletionTest::tick(const DenseRoute& route, const Vec2& ego) {
  if (success_) {  // the tick after the success: B2D's node returns SUCCESS now
    reported_ = true;
    return;
  }
  if (route.empty()) return;
  const int start = index_;
  const int end = window_end(start, b2d::kRcWindow, route.size());
  for (int j = start; j < end; ++j) {
    if (route.passed(j, ego)) {
      index_ = j;
      value_ = pct_[j];
    }
  }
  value_ = py_round(value_, b2d::kRcDigits);
  if (value_ > b2d::kRcSuccessPercent &&
      (ego - route.points().back().p).norm() < b2d::kRcSuccessDistance) {
    success_ = true;
    value_ = 100.0;
  }
}

// ---------------------------------------------------------------------------------------------
// OutsideRouteLanesTest

OutsideRouteLanesTest::OutsideRouteLanesTest(const DenseRoute& route, const LaneMap& map) {
  if (route.empty()) return;
  auto q = map.nearest(route[0].p, LaneKind::Driving);
  if (q.found()) {
    last_wp_heading_ = q.proj.heading;
    last_wp_junction_ = map.lane(q.lane).in_junction;
  }
}

void OutsideRouteLanesTest::tick(const DenseRoute& route, const LaneMap& map, const CriteriaTick& t,
                                 std::vector<InfractionEvent>& out) {
  const Vec2& p = t.ego.position;

  // Off-lane: the closer of the nearest driving and parking lane centres (a tie goes to parking).
  const LaneQuery dq = map.nearest(p, LaneKind::Driving);
  const LaneQuery pq = map.nearest(p, LaneKind::Parking);
  const double dd = dq.found() ? dq.proj.distance : kInf;
  const double pd = pq.found() ? pq.proj.distance : kInf;
  if (!dq.found() && !pq.found()) {
    outside_lane_ = true;
  } else if (dd >= pd) {
    outside_lane_ = pd > map.lane(pq.lane).width / 2 + b2d::kAllowedOutDistance;
  } else {
    outside_lane_ = dd > map.lane(dq.lane).width / 2 + b2d::kAllowedOutDistance;
  }

  // Wrong lane, from the driving-lane waypoint.
  if (dq.found()) {
    const Lane& lane = map.lane(dq.lane);
    const double wp_heading = dq.proj.heading;
    if (lane.in_junction) {
      wrong_lane_ = false;
    } else if (last_lane_ != dq.lane) {
      if (last_wp_junction_) {
        // Just left a junction: compare the lane heading with the ego's.
        const double wp_yaw = pymod(rad2deg(wp_heading), 360.0);
        const double actor_yaw = pymod(rad2deg(t.ego.yaw), 360.0);
        const double angle = pymod(wp_yaw - actor_yaw, 360.0);
        wrong_lane_ = !(angle < b2d::kMaxVehicleAngleDeg || angle > 360.0 - b2d::kMaxVehicleAngleDeg);
      } else {
        // Continuous road: a lane heading flip means entering or leaving an opposite lane.
        const double last_yaw = pymod(rad2deg(last_wp_heading_), 360.0);
        const double wp_yaw = pymod(rad2deg(wp_heading), 360.0);
        const double angle = pymod(last_yaw - wp_yaw, 360.0);
        if (angle > b2d::kMaxWaypointAngleDeg && angle < 360.0 - b2d::kMaxWaypointAngleDeg)
          wrong_lane_ = !wrong_lane_;
      }
    }
    last_lane_ = dq.lane;
    last_wp_heading_ = wp_heading;
    last_wp_junction_ = lane.in_junction;
  }

  const bool bad = outside_lane_ || (wrong_direction_active_ && wrong_lane_);

  // Distance bookkeeping over the passed dense points (window fixed at the start of the tick).
  if (route.empty()) return;
  const int start = current_index_;
  const int end = window_end(start, b2d::kOutsideLanesWindow, route.size());
  for (int j = start + 1; j < end; ++j) {
    if (!route.passed(j, p)) continue;
    const double d = (route[current_index_].p - route[j].p).norm();
    total_ += d;
    if (bad) wrong_ += d;
    if (wrong_ != 0.0) {
      const double percentage = wrong_ / total_ * 100;
      std::string msg = "Agent went outside its route lanes for about " +
                        py_repr(py_round(wrong_, 3)) + " meters (" +
                        py_repr(py_round(percentage, 2)) + "% of the completed route)";
      if (event_ < 0) {
        event_ = static_cast<int>(out.size());
        out.push_back(make_event(InfractionKind::OutsideRouteLanes, t.game_time, p, msg));
      }
      InfractionEvent& e = out[event_];
      e.time = t.game_time;
      e.where = p;
      e.message = std::move(msg);
      e.value = percentage;
    }
    current_index_ = j;
  }
}

// ---------------------------------------------------------------------------------------------
// RunningRedLightTest

void RunningRedLightTest::tick(const LaneMap& map, const CriteriaTick& t,
                               std::vector<InfractionEvent>& out) {
  const Vec2& p = t.ego.position;
  const Vec2 fwd = t.ego.forward();
  const double e = t.ego.half_length;
  const Vec2 tail_near = p - fwd * (b2d::kTailNearFactor * e);
  const Vec2 tail_far = p - fwd * (e + b2d::kTailFarExtra);
  const LaneQuery tail_wp = map.nearest(tail_far, LaneKind::Driving);

  for (const TrafficLightState& light : t.lights) {
    if (last_red_light_id_ && *last_red_light_id_ == light.id) continue;
    if ((light.location - p).norm() > b2d::kRedLightDistance) continue;
    if (light.color != SignalColor::Red) continue;
    for (const StopLine& sl : light.stop_lines) {
      if (!tail_wp.found() || map.lane(tail_wp.lane).id != sl.lane_id) continue;
      const double n = sl.forward.norm();
      if (n <= 0) continue;
      const Vec2 wp_dir = sl.forward / n;
      if (fwd.dot(wp_dir) <= 0) continue;
      const Vec2 left = Vec2(-wp_dir.y(), wp_dir.x()) * (b2d::kStopLineHalfWidth * sl.lane_width);
      if (segments_intersect(tail_near, tail_far, sl.point + left, sl.point - left)) {
        out.push_back(make_event(InfractionKind::RedLight, t.game_time, light.location,
                                 "Agent ran a red light " + light.id + " " + at(light.location),
                                 light.id));
        last_red_light_id_ = light.id;
        break;
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// RunningStopTest

std::vector<Vec2> RunningStopTest::lane_points(const LaneMap& map, const Vec2& ego,
                                               Vec2* lane_forward) {
  std::vector<Vec2> pts;
  const LaneQuery q = map.nearest(ego, LaneKind::Driving);
  if (!q.found()) return pts;
  pts.push_back(q.proj.point);
  if (lane_forward) *lane_forward = heading_vec(q.proj.heading);
  const Polyline& shape = map.lane(q.lane).shape;
  double s = q.proj.s;
  for (int k = 0; k < b2d::kStopLookaheadPoints; ++k) {
    s += b2d::kStopWaypointStep;
    if (s > shape.length() + 1e-9) break;  // the lane ends (no successor lanes in our map)
    pts.push_back(shape.at(s));
  }
  return pts;
}

namespace {
// B2D's point_inside_boundingbox: an axis-aligned rectangle, strict inequalities.
bool point_inside_box(const Vec2& m, const Vec2& c, const Vec2& ext) {
  const double mx = b2d::kStopBoxFactor * ext.x(), my = b2d::kStopBoxFactor * ext.y();
  const Vec2 a(c.x() - mx, c.y() - my), b(c.x() + mx, c.y() - my), d(c.x() - mx, c.y() + my);
  const Vec2 ab = b - a, ad = d - a, am = m - a;
  const double am_ab = am.x() * ab.x() + am.y() * ab.y();
  const double ab_ab = ab.x() * ab.x() + ab.y() * ab.y();
  const double am_ad = am.x() * ad.x() + am.y() * ad.y();
  const double ad_ad = ad.x() * ad.x() + ad.y() * ad.y();
  return am_ab > 0 && am_ab < ab_ab && am_ad > 0 && am_ad < ad_ad;
}
}  // namespace

bool RunningStopTest::affected(const std::vector<Vec2>& pts, const StopSign& s) {
  if (pts.empty()) return false;
  if ((s.trigger_center - pts.front()).norm() > b2d::kStopProximity) return false;
  for (const Vec2& pt : pts)
    if (point_inside_box(pt, s.trigger_center, s.trigger_extent)) return true;
  return false;
}

void RunningStopTest::tick(const LaneMap& map, const CriteriaTick& t,
                           std::vector<InfractionEvent>& out) {
  Vec2 lane_fwd(1, 0);
  const std::vector<Vec2> pts = lane_points(map, t.ego.position, &lane_fwd);

  if (!target_) {
    const Vec2 fwd = t.ego.forward();
    if (t.ego.velocity.dot(fwd) < b2d::kStopBackwardsDot) return;  // reversing
    if (pts.empty() || fwd.dot(lane_fwd) < b2d::kStopBackwardsDot) return;  // against the lane
    for (const StopSign& s : t.stop_signs) {
      if (affected(pts, s)) {
        target_ = s;
        break;
      }
    }
    return;  // nothing else is checked on the tick a sign is found
  }

  if (!stop_completed_ && t.ego.speed < b2d::kStopSpeed) stop_completed_ = true;

  if (!affected(pts, *target_)) {
    if (!stop_completed_ && (!last_failed_stop_ || *last_failed_stop_ != target_->id)) {
      out.push_back(make_event(InfractionKind::StopSign, t.game_time, target_->location,
                               "Agent ran a stop with id=" + target_->id + " " +
                                   at(target_->location),
                               target_->id));
      last_failed_stop_ = target_->id;
    }
    target_.reset();
    stop_completed_ = false;
  }
}

// ---------------------------------------------------------------------------------------------
// MinimumSpeedRouteTest

MinimumSpeedRouteTest::MinimumSpeedRouteTest(const DenseRoute& route, int checkpoints) {
  checkpoint_dist_ = route.empty() ? 0.0 : route.length() / checkpoints;
}

void MinimumSpeedRouteTest::close_checkpoint(const CriteriaTick& t,
                                             std::vector<InfractionEvent>& out) {
  double value;
  std::string text;
  if (speed_points_ > 0 && mean_speed_ != 0.0) {
    mean_speed_ /= speed_points_;
    actor_speed_ /= speed_points_;
    value = py_round(actor_speed_ / mean_speed_ * 100, 2);
    text = py_repr(value);
  } else {
    value = b2d::kMinSpeedNoData;
    text = "100";  // B2D stores the int 100 here
  }
  out.push_back(make_event(InfractionKind::MinSpeed, t.game_time, t.ego.position,
                           "Average speed is " + text + "% of the surrounding traffic's one", "",
                           value));
  values_.push_back(value);
}

void MinimumSpeedRouteTest::tick(const DenseRoute& route, const CriteriaTick& t,
                                 std::vector<InfractionEvent>& out) {
  if (route.empty()) return;
  const int start = index_;
  const int end = window_end(start, b2d::kMinSpeedWindow, route.size());
  for (int j = start; j < end; ++j)
    if (route.passed(j, t.ego.position)) index_ = j;

  const auto& cum = route.cumulative();
  if (cum[index_] - current_dist_ > checkpoint_dist_) {
    close_checkpoint(t, out);
    current_dist_ = cum[index_];
    mean_speed_ = actor_speed_ = 0.0;
    speed_points_ = 0;
  }
  // Speeds are added after the check: this tick belongs to the next checkpoint.
  if (t.background_count > 0) {
    mean_speed_ += t.background_mean_speed;
    actor_speed_ += t.ego.speed;
    speed_points_ += 1;
  }
}

void MinimumSpeedRouteTest::terminate(const DenseRoute& route, const CriteriaTick& last,
                                      std::vector<InfractionEvent>& out) {
  if (route.empty() || route.length() <= 0) return;
  if (route.cumulative()[index_] / route.length() > b2d::kMinSpeedFinalProgress)
    close_checkpoint(last, out);
}

// ---------------------------------------------------------------------------------------------
// InRouteTest

void InRouteTest::tick(const DenseRoute& route, const CriteriaTick& t,
                       std::vector<InfractionEvent>& out) {
  if (route.empty() || failed_) return;
  const Vec2& p = t.ego.position;
  double shortest = kInf;
  int closest = -1;
  const int end = window_end(current_index_, b2d::kInRouteWindow, route.size());
  for (int j = current_index_; j < end; ++j) {
    const double d = (p - route[j].p).norm();
    if (d <= shortest) {  // ties go to the later point
      closest = j;
      shortest = d;
    }
  }
  if (closest < 0 || shortest == kInf) return;

  bool off_route = true;
  if (shortest < b2d::kOffRouteMax) {
    off_route = false;
    in_safe_route_ = shortest < b2d::kOffRouteSafe;
  }
  if (current_index_ != closest) {
    const auto& cum = route.cumulative();
    const double gained = cum[closest] - cum[current_index_];
    if (!in_safe_route_) {
      out_route_distance_ += gained;
      const double total = route.length();
      if (total > 0 && 100 * out_route_distance_ / total > b2d::kOffRouteMaxPercent) off_route = true;
    }
    current_index_ = closest;
  }
  if (off_route) {
    out.push_back(make_event(InfractionKind::RouteDeviation, t.game_time, p,
                             "Agent deviated from the route " + at(p)));
    failed_ = true;
  }
}

// ---------------------------------------------------------------------------------------------
// ActorBlockedTest

void ActorBlockedTest::set_active(bool active, double now) {
  active_ = active;
  t_ok_ = now;
}

void ActorBlockedTest::tick(const CriteriaTick& t, std::vector<InfractionEvent>& out) {
  if (!active_ || failed_) return;
  // t_ok == 0 counts as unset, as B2D's truthiness test does.
  if (t.ego.speed < b2d::kBlockedMinSpeed && t_ok_ != 0.0) {
    if (t.game_time - t_ok_ > b2d::kBlockedMaxTime) {
      out.push_back(make_event(InfractionKind::VehicleBlocked, t.game_time, t.ego.position,
                               "Agent got blocked " + at(t.ego.position)));
      failed_ = true;
    }
  } else {
    t_ok_ = t.game_time;
  }
}

// ---------------------------------------------------------------------------------------------
// RouteTimeout

void RouteTimeout::tick(const DenseRoute& route, const CriteriaTick& t,
                        std::vector<InfractionEvent>& out) {
  if (fired_) return;
  if (!start_time_) start_time_ = t.game_time;  // initialise(): the first tick of the tree
  if (!route.empty()) {
    int new_index = current_index_;
    const int end = window_end(current_index_, b2d::kRouteTimeoutWindow, route.size());
    for (int j = current_index_; j < end; ++j)
      if (route.passed(j, t.ego.position)) new_index = j;
    if (new_index > current_index_) {
      const auto& cum = route.cumulative();
      const double dist = cum[new_index] - cum[current_index_];
      const double timeout_speed = t.speed_limit * b2d::kRouteTimeoutSpeedPercent / 100;
      if (timeout_speed > 0) timeout_value_ += dist / timeout_speed;
      current_index_ = new_index;
    }
  }
  if (t.game_time - *start_time_ > timeout_value_) {
    fired_ = true;
    out.push_back(make_event(InfractionKind::RouteTimeout, t.game_time, t.ego.position,
                             "Route timeout."));
  }
}

// ---------------------------------------------------------------------------------------------
// RouteCriteria

RouteCriteria::RouteCriteria(const DenseRoute& route, const LaneMap& map)
    : route_(route),
      map_(&map),
      rc_(route_),
      outside_(route_, map),
      min_speed_(route_) {
  if (!route_.empty()) last_.ego.position = route_[0].p;
}

void RouteCriteria::tick(const CriteriaTick& t) {
  if (end_ != RouteEnd::Running || finished_) return;
  last_ = t;
  // Route criteria, in route_scenario.py's order.
  rc_.tick(route_, t.ego.position);
  outside_.tick(route_, *map_, t, events_);
  collision_.tick(t, 0, events_);
  red_light_.tick(*map_, t, events_);
  stop_.tick(*map_, t, events_);
  min_speed_.tick(route_, t, events_);
  in_route_.tick(route_, t, events_);
  blocked_.tick(t, events_);
  // Scenario-level criteria and behaviours.
  if (extra_collision_) extra_collision_->tick(t, 1, events_);
  if (st_active_ && !st_fired_ && t.game_time - st_start_ > st_limit_) st_fired_ = true;
  // The route's timeout node.
  route_timeout_.tick(route_, t, events_);

  if (in_route_.failed()) end_ = RouteEnd::Deviated;
  else if (blocked_.failed()) end_ = RouteEnd::Blocked;
  else if (rc_.reported()) end_ = RouteEnd::Completed;
  else if (route_timeout_.fired()) end_ = RouteEnd::RouteTimeout;
}

void RouteCriteria::set_wrong_lane_check(bool enabled) { outside_.set_wrong_lane_check(enabled); }

void RouteCriteria::set_blocked_check(bool enabled, double now) { blocked_.set_active(enabled, now); }

void RouteCriteria::start_scenario_timeout(double now, double limit_s) {
  st_active_ = true;
  st_fired_ = false;
  st_start_ = now;
  st_limit_ = limit_s;
  blocked_.set_active(false, now);
}

void RouteCriteria::stop_scenario_timeout(double now) {
  if (!st_active_) return;
  if (st_fired_)
    events_.push_back(make_event(InfractionKind::ScenarioTimeout, now, last_.ego.position,
                                 "Agent timed out a scenario", "", 0.0, 1));
  st_active_ = false;
  st_fired_ = false;
  blocked_.set_active(true, now);
}

void RouteCriteria::start_ev_test() { ev_ = EvStatus::Init; }

void RouteCriteria::ev_status(bool ego_ahead_of_ev) {
  if (ev_ == EvStatus::None) return;
  ev_ = ego_ahead_of_ev ? EvStatus::Failure : EvStatus::Success;
}

void RouteCriteria::stop_ev_test(double now, Vec2 where) {
  if (ev_ == EvStatus::None) return;  // terminated once only
  if (ev_ == EvStatus::Failure)
    events_.push_back(make_event(InfractionKind::YieldEmergency, now, where,
                                 "Agent failed to yield to an emergency vehicle", "", 0.0, 1));
  ev_ = EvStatus::None;
}

void RouteCriteria::start_extra_collision_test() { extra_collision_.emplace(); }

void RouteCriteria::stop_extra_collision_test() { extra_collision_.reset(); }

void RouteCriteria::finish(RouteEnd reason, double game_time) {
  if (finished_) return;
  finished_ = true;
  CriteriaTick last = last_;
  last.game_time = game_time;
  min_speed_.terminate(route_, last, events_);
  if (ev_ != EvStatus::None) stop_ev_test(game_time, last_.ego.position);
  if (st_active_) stop_scenario_timeout(game_time);
  extra_collision_.reset();
  if (end_ == RouteEnd::Running) end_ = reason;
}

}  // namespace cvla
