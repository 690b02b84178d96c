#include "engine/expert/expert_agent.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/lane_map.h"
#include "engine/expert/expert_config.h"
#include "engine/expert/forecast.h"

namespace cvla {

using namespace expert;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kEgoMaxSteer = ctrl::kEgoMaxSteerRad;
constexpr double kStepSeconds = 0.05;

bool is_vru(const ActorState& a) { return a.kind == ActorKind::Pedestrian || a.kind == ActorKind::Bicycle; }

ConstraintKind kind_of(const ActorState& a) {
  switch (a.kind) {
    case ActorKind::Pedestrian: return ConstraintKind::Pedestrian;
    case ActorKind::Bicycle: return ConstraintKind::Bicycle;
    case ActorKind::Static: return ConstraintKind::Obstacle;
    case ActorKind::Vehicle: break;
  }
  return ConstraintKind::Leader;
}

// Does the path pass through `lane_id` near arc length s?
bool path_has_lane_near(const LocalPath& path, double s, const std::string& lane_id, double window) {
  size_t a = path.index_at(std::max(0.0, s - window)), b = path.index_at(s + window);
  for (size_t i = a; i <= b && i < path.size(); ++i)
    if (path.lane_id(i) == lane_id) return true;
  return false;
}

}  // namespace

ExpertAgent::ExpertAgent() {
  ControllerConfig c;
  c.creep = false;  // the expert waits at a red light for as long as it is red
  controller_ = PlanController(c);
}

const SettingsDecl<ExpertSettings>& ExpertSettings::decl() {
  static const SettingsDecl<ExpertSettings> d = [] {
    const std::vector<std::pair<std::string, bool>> on_off = {{"on", true}, {"off", false}};
    SettingsDecl<ExpertSettings> d("agent 'expert'", "agent.");
    d.number("speed", &ExpertSettings::speed_cap, 0.0, 1e9, "cap on the cruise target speed (m/s)")
        .number("target_ratio", &ExpertSettings::target_ratio, 0.05, 1.5, "share of the speed limit to cruise at")
        .choice("lane_shift", &ExpertSettings::lane_shift, on_off, "leave the lane's middle past obstacles")
        .choice("forecast", &ExpertSettings::forecast, on_off, "the 2 s collision forecast")
        .choice("junction_check", &ExpertSettings::junction_check, on_off, "check crossing traffic before a junction")
        .choice("trace", &ExpertSettings::trace, on_off, "one line of ExpertDebug per step on stderr");
    return d;
  }();
  return d;
}

Status ExpertAgent::setup(const AgentContext& ctx) {
  if (!ctx.route || ctx.route->size() < 2) return Status::error("expert: needs a route");
  route_ = ctx.route;
  auto s = ExpertSettings::decl().read(ctx.settings);
  if (!s) return s.status();
  settings_ = *s;
  index_ = 0;
  tracked_ = false;
  last_time_ = -1.0;
  stops_served_.clear();
  stop_hold_.clear();
  actor_motion_.clear();
  junction_wait_ = 0.0;
  gap_taken_ = -1.0;
  brisk_ = false;
  junction_ahead_ = false;
  creep_entry_ = -1.0;
  creep_front_ = 0.0;
  creep_crossing_ = false;
  shifter_.reset();
  controller_.reset();
  return Status::ok();
}

void ExpertAgent::track(const EgoState& ego) {
  const auto& pts = route_->points();
  size_t lo = tracked_ ? (index_ > static_cast<size_t>(kTrackerBackSearch) ? index_ - kTrackerBackSearch : 0) : 0;
  size_t hi = tracked_ ? std::min(pts.size(), index_ + kTrackerForwardSearch) : pts.size();
  size_t best = lo;
  double best_d = kInf;
  for (size_t i = lo; i < hi; ++i) {
    double d = (pts[i].p - ego.position).squaredNorm();
    if (d < best_d) best_d = d, best = i;
  }
  index_ = best;
  tracked_ = true;
}

Result<AgentOutput> ExpertAgent::step(const SensorFrame& frame, const PrivilegedSnapshot* priv) {
  if (!priv) return Status::error("expert: needs the privileged snapshot");
  if (!route_) return Status::error("expert: step before setup");
  const PrivilegedSnapshot& S = *priv;
  const EgoState& ego = S.ego;
  const double dt = last_time_ < 0 ? kStepSeconds : std::max(S.time - last_time_, 1e-3);
  last_time_ = S.time;
  // The actors as the expert predicts them: the snapshot's futures assume the current speed, so
  // a vehicle that is speeding up (observed over the last steps) gets futures that keep speeding
  // up toward its lane's limit.
  std::vector<ActorState> predicted = S.actors;
  {
    std::map<std::string, std::pair<double, double>> seen;  // id -> (speed, smoothed accel)
    for (ActorState& a : predicted) {
      double acc = 0.0;
      auto it = actor_motion_.find(a.id);
      if (it != actor_motion_.end())
        acc = (1.0 - kAccelSmoothing) * it->second.second + kAccelSmoothing * (a.speed - it->second.first) / dt;
      acc = std::clamp(acc, -kAccelClamp, kAccelClamp);
      seen[a.id] = {a.speed, acc};
      if (a.kind != ActorKind::Vehicle || acc < kAccelMin || a.future.empty()) continue;
      const double v_max = std::max(a.speed, S.speed_limit);
      Vec2 prev = a.box.center;
      for (size_t k = 0; k < a.future.size(); ++k) {
        const double t = (k + 1) * kFutureDt;
        const double t_acc = std::min(t, (v_max - a.speed) / acc);  // until it reaches v_max
        const double extra = 0.5 * acc * t_acc * t_acc + acc * t_acc * (t - t_acc);
        Vec2 d = a.future[k].center - prev;
        prev = a.future[k].center;
        if (d.norm() < 1e-6) d = heading_vec(a.box.yaw);
        a.future[k].center += d.normalized() * extra;
      }
    }
    actor_motion_ = std::move(seen);
  }
  const auto& actors = predicted;
  const double hl = ego.half_length, hw = ego.half_width;
  const double v = ego.speed;
  const double grip = std::clamp(S.weather.grip(), 0.3, 1.0);
  const double max_decel = kPlanMaxDecelDry * grip;
  ExpertDebug dbg;

  // --- 1. Where we are on the route; the unshifted route around us. ---
  track(ego);
  dbg.route_index = index_;
  const size_t first = index_ > static_cast<size_t>(kPathBehind) ? index_ - static_cast<size_t>(kPathBehind) : 0;
  const size_t last = std::min(route_->size() - 1, index_ + static_cast<size_t>(kPathAhead));
  LocalPath base;
  base.build(*route_, first, last, {}, kPathExtension);
  const auto base_proj = base.project(ego.position);
  const double ego_route_s = base.route_s(0) + base_proj.s;
  dbg.route_s = ego_route_s;

  // --- 2. Cruise target. ---
  const double limit = (*route_)[index_].speed_limit;
  double target = std::min(settings_.target_ratio * limit, settings_.speed_cap);
  dbg.target_speed = target;

  // --- 3. Lane shifts. ---
  ShiftDecision shift;
  if (settings_.lane_shift) {
    ShiftInput si;
    si.route = route_;
    si.lanes = S.lanes;
    si.ego = &ego;
    si.actors = &actors;
    si.base = &base;
    si.ego_route_s = ego_route_s;
    si.ego_lateral = base_proj.lateral;
    si.target_speed = target;
    si.time = S.time;
    shift = shifter_.update(si);
  }
  dbg.shift_state = shift.state;
  dbg.shift_reason = shift.reason;
  LocalPath path;
  if (shift.shifts.empty()) path = base;
  else path.build(*route_, first, last, shift.shifts, kPathExtension);
  const double s_ego = path.project(ego.position).s;

  // Speed cap along the path.
  std::vector<double> cruise(path.size());
  double next_junction = 1e9;  // path s of the next junction point at or after vertex i
  for (size_t k = path.size(); k-- > 0;) {
    if (path.in_junction(k)) next_junction = path.s(k);
    double c = std::min(settings_.target_ratio * path.speed_limit(k), settings_.speed_cap);
    if (next_junction - path.s(k) <= kJunctionSpeedLookahead) c = std::min(c, kMaxSpeedInJunction);
    cruise[k] = std::min(c, shift.speed_cap);
  }
  SpeedCap cap;
  cap.build(path, cruise, kMaxLateralAccel * grip, kCurveApproachDecel);

  // --- 4. Constraints for the IDM. ---
  std::vector<SpeedConstraint> cons;
  auto add = [&](ConstraintKind k, const std::string& id, double s, double v_lead, bool from_front, double s0,
                 double T) {
    SpeedConstraint c;
    c.kind = k;
    c.id = id;
    c.s = s;
    c.v_lead = v_lead;
    c.from_front = from_front;
    c.idm = {s0, T};
    cons.push_back(c);
  };

  // Actors in the corridor (now, or for cyclists and pedestrians, in their forecast).
  for (const ActorState& a : actors) {
    if ((a.box.center - ego.position).norm() > kActorRange) continue;
    const FrenetBox f = path.frenet(a.box);
    if (f.s_max < s_ego || f.s_min > s_ego + kActorRange) continue;
    const double path_yaw = path.line().heading_at(f.s_center);
    const double v_par = a.velocity.dot(heading_vec(path_yaw));
    const double hd = std::abs(wrap_angle(a.box.yaw - path_yaw));
    // A car standing across our path (waiting at its own stop line beside a junction turn) only
    // blocks us if we would really touch it: a small margin.
    const bool standing_across = a.kind == ActorKind::Vehicle && a.speed < kStaticSpeed && hd > kSameDirMaxHeading;
    const double w = hw + (is_vru(a) ? kCorridorMarginVru : standing_across ? kCorridorMarginStanding : kCorridorMarginVehicle);
    const bool in_now = f.lat_min < w && f.lat_max > -w;
    const bool static_like = a.kind == ActorKind::Static;
    if (in_now && f.s_min > s_ego) {
      // Crossing or oncoming vehicles on the move are for the forecast and the junction check,
      // not the IDM (which would stop us behind a car that is about to clear our path).
      if ((a.kind == ActorKind::Vehicle || a.kind == ActorKind::Bicycle) && hd > kLeaderMaxHeadingDiff &&
          a.speed > kCrossingMovingSpeed)
        continue;
      double v_lead = (a.speed > 0.05 && hd < kLeaderMaxHeadingDiff) ? std::max(0.0, v_par) : 0.0;
      if (static_like) add(ConstraintKind::Obstacle, a.id, f.s_min, 0.0, true, kObstacleS0, kObstacleT);
      else add(kind_of(a), a.id, f.s_min, v_lead, true, kLeaderS0, kLeaderT);
      continue;
    }
    // Pedestrians whose forecast enters our corridor: stop before where they will be (they are
    // slow and change their minds). Crossing cyclists are timed by the forecast instead.
    if (a.kind == ActorKind::Pedestrian && a.speed > 0.05) {
      for (int k = 1; k <= kPedestrianForecastSteps; ++k) {
        const FrenetBox fk = path.frenet(actor_box_at(a, k * kFutureDt));
        if (fk.lat_min < w && fk.lat_max > -w && fk.s_min > s_ego && fk.s_min < s_ego + kActorRange) {
          add(kind_of(a), a.id, fk.s_min, 0.0, true, kLeaderS0, kLeaderT);
          break;
        }
      }
    }
  }

  // Traffic lights governing our lanes.
  for (const TrafficLightState& light : S.lights) {
    if (light.color != SignalColor::Red && light.color != SignalColor::Yellow) continue;
    for (const StopLine& sl : light.stop_lines) {
      const auto pr = path.project(sl.point);
      if (pr.distance > sl.lane_width) continue;
      if (std::abs(wrap_angle(std::atan2(sl.forward.y(), sl.forward.x()) - pr.heading)) > kSignalMaxHeadingDiff) continue;
      if (pr.s - s_ego > kSignalLookahead || pr.s < s_ego - hl - 1.0) continue;
      if (!path_has_lane_near(path, pr.s - 0.5, sl.lane_id, 2.0)) continue;
      const double front_to_line = pr.s - (s_ego + hl);
      bool stop = light.color == SignalColor::Red;
      if (light.color == SignalColor::Yellow) {
        double d = front_to_line - 0.5;
        stop = d > 0 && v * v / (2.0 * d) <= kYellowMaxDecel;
      }
      if (stop && front_to_line < 0) {
        // The front is over the line: stop only if the tail still stays behind it.
        double d_stop = v * v / (2.0 * max_decel);
        stop = (s_ego - hl) + d_stop < pr.s - 0.2;
        if (stop) add(ConstraintKind::RedLight, light.id, s_ego + hl + d_stop, 0.0, true, 0.0, 0.0);
        continue;
      }
      if (stop) add(ConstraintKind::RedLight, light.id, pr.s, 0.0, false, kRedLightS0, kRedLightT);
    }
  }

  // Stop signs on our route: stop, stand a moment, then go; never twice for the same sign.
  for (const StopSign& sg : S.stop_signs) {
    if (stops_served_.count(sg.id)) continue;
    const auto pr = path.project(sg.trigger_center);
    if (pr.distance > kStopSignLateral) continue;
    if (!path_has_lane_near(path, pr.s, sg.lane_id, 3.0)) continue;
    const double d = pr.s - s_ego;
    if (d > kSignalLookahead) continue;
    if (d < -kStopSignServeDistance) {  // behind us already: nothing left to do for it
      stops_served_.insert(sg.id);
      continue;
    }
    if (v < kStopSignStopSpeed && std::abs(d) < kStopSignServeDistance) {
      double& held = stop_hold_[sg.id];
      held += dt;
      if (held >= kStopSignHold) {
        stops_served_.insert(sg.id);
        continue;
      }
    } else {
      stop_hold_[sg.id] = 0.0;
    }
    add(ConstraintKind::StopSign, sg.id, pr.s, 0.0, false, kStopSignS0, kStopSignT);
  }

  // Wait well behind a blocked site, so that a lane shift has room when it frees.
  if (shift.wait_route_s)
    add(ConstraintKind::Wait, shift.wait_id, path.path_s_of_route_s(*shift.wait_route_s), 0.0, true, kOvertakeStopGap,
        kObstacleT);

  SpeedPlanInput spi;
  spi.s0 = s_ego;
  spi.v0 = v;
  spi.half_length = hl;
  spi.cap = &cap;
  spi.max_accel = kPlanMaxAccel;
  spi.max_decel = max_decel;
  spi.comfort_decel = kPlanComfortDecelDry * grip;
  spi.horizon = kSpeedPoints * kFutureDt;
  spi.dt = kRolloutDt;

  // The brisk alternative: the car's own acceleration and more lateral acceleration in the
  // bend, for taking a gap in a stream or clearing a junction (latched until past the junction).
  SpeedCap cap_brisk;
  cap_brisk.build(path, cruise, kBriskLateralAccel * grip, kCurveApproachDecel);
  SpeedPlanInput spi_brisk = spi;
  spi_brisk.cap = &cap_brisk;
  spi_brisk.max_accel = kBriskAccel;
  const bool ego_in_junction = path.in_junction(path.index_at(s_ego)) || path.in_junction(path.index_at(s_ego + hl));
  if (brisk_ && !ego_in_junction && !path.in_junction(path.index_at(std::max(0.0, s_ego - kJunctionExitCheck))) &&
      !junction_ahead_)
    brisk_ = false;
  junction_ahead_ = false;

  // --- 5. Junction conflict check: do not enter while a forecast conflict exists. ---
  if (settings_.junction_check) {
    // In the junction once our centre is; before that the check runs (a car that starts with its
    // nose in a junction, pulling out of a parking spot, still looks before it goes). Waiting at
    // the first conflict zone inside the junction, it runs until we are past that point.
    // Route s <-> path s (the same offset along the unshifted stretch around us).
    auto route_s_of = [&](double ps) {
      const size_t i = path.index_at(ps);
      return path.route_s(i) + (ps - path.s(i));
    };
    size_t i_centre = path.index_at(s_ego);
    size_t i_entry = path.size();
    bool inside = path.in_junction(i_centre);
    if (!inside) {
      for (size_t i = i_centre; i < path.size(); ++i)
        if (path.in_junction(i)) {
          i_entry = i;
          break;
        }
    } else if (creep_entry_ >= 0.0 && ego_route_s + hl < creep_front_ + kCreepPassed) {
      size_t i = i_centre;
      while (i > 0 && path.in_junction(i - 1)) --i;
      if (std::abs(route_s_of(path.s(i)) - creep_entry_) < 1.0) i_entry = i;
    }
    if (i_entry < path.size() && (inside || path.s(i_entry) - (s_ego + hl) < kJunctionCheckDistance)) {
      const double s_entry = path.s(i_entry);
      size_t i_exit = i_entry;
      while (i_exit + 1 < path.size() && path.in_junction(i_exit)) ++i_exit;
      const double s_exit = path.s(i_exit);
      junction_ahead_ = true;
      // Actors that take part: moving vehicles and cyclists that are not our leader or follower
      // and will not stop at a red light before the junction.
      std::vector<size_t> cand;
      for (size_t k = 0; k < actors.size(); ++k) {
        const ActorState& a = actors[k];
        if (a.kind != ActorKind::Vehicle && a.kind != ActorKind::Bicycle) continue;
        if (a.speed < kJunctionMovingSpeed) continue;
        if ((a.box.center - ego.position).norm() > kActorRange) continue;
        const FrenetBox f = path.frenet(a.box);
        const double path_yaw = path.line().heading_at(f.s_center);
        const double hd = std::abs(wrap_angle(a.box.yaw - path_yaw));
        const bool in_corr = f.lat_min < hw + kCorridorMarginVehicle && f.lat_max > -(hw + kCorridorMarginVehicle);
        if (in_corr && hd < kSameDirMaxHeading && f.s_center < s_entry) continue;  // leader / follower on our lane
        // Only background traffic keeps to lights and signs; scripted scenario actors (streams,
        // red-light runners) do not.
        bool stops = false;
        if (S.lanes && a.role == ActorRole::Background) {
          auto q = S.lanes->nearest_aligned(a.box.center, a.box.yaw, kSameDirMaxHeading);
          if (q.found() && !S.lanes->lane(q.lane).in_junction) {
            const std::string& lid = S.lanes->lane(q.lane).id;
            const Lane& lane = S.lanes->lane(q.lane);
            const double d_end = lane.shape.length() - q.proj.s - a.box.half_length;  // to its stop line
            const bool can_stop = d_end > a.speed * a.speed / (2.0 * kRedLightStopDecel);
            for (const auto& light : S.lights) {
              if (light.color != SignalColor::Red && light.color != SignalColor::Yellow) continue;
              for (const auto& sl : light.stop_lines) {
                if (sl.lane_id != lid) continue;
                double d_line = (sl.point - a.box.center).dot(sl.forward) - a.box.half_length;
                if (d_line > a.speed * a.speed / (2.0 * kRedLightStopDecel)) stops = true;
              }
            }
            // Approaching its own stop sign: it will stop there first.
            for (const auto& sg : S.stop_signs)
              if (sg.lane_id == lid && can_stop && d_end > kStopSignAheadMin) stops = true;
          }
        }
        if (!stops) cand.push_back(k);
      }
      // The first conflict zone: the first place past the usual stop where our box (tight margins)
      // touches the course of a crossing actor over the check's horizon. Same-direction actors in
      // our corridor (leaders) are followed, not waited for.
      const double s_stop_front = s_entry - kJunctionStopS0;
      if (creep_entry_ >= 0.0 && std::abs(route_s_of(s_entry) - creep_entry_) > 1.0) creep_entry_ = -1.0;
      {
        std::vector<OrientedBox> sweep;
        std::vector<size_t> sweep_actor;  // the first box of each actor's course in `sweep`
        for (size_t k : cand) {
          const ActorState& a = actors[k];
          const FrenetBox f = path.frenet(a.box);
          const double hd = std::abs(wrap_angle(a.box.yaw - path.line().heading_at(f.s_center)));
          const bool in_corr = f.lat_min < hw + kCorridorMarginVehicle && f.lat_max > -(hw + kCorridorMarginVehicle);
          if (in_corr && hd < kSameDirMaxHeading) continue;
          const bool cv = leaves_its_lane(a);
          sweep_actor.push_back(sweep.size());
          for (double t = 0.0; t <= kJunctionHorizon + kJunctionTimeBuffer + 1e-9; t += kCreepSweepDt) {
            sweep.push_back(actor_box_at(a, t));
            if (cv) sweep.push_back(actor_box_cv(a, t));
          }
        }
        double zone_front = kInf;
        bool zone_crossing = false;
        for (double se = std::max(s_ego, s_stop_front - hl); !sweep.empty() && se - hl <= s_exit + kJunctionExitCheck;
             se += kCreepStep) {
          const Pose2 pe = path.pose_at(se);
          const OrientedBox eb{pe.p, pe.yaw, hl + kCreepMarginLong, hw + kJunctionMarginLat};
          const double reach = eb.half_length + eb.half_width;
          auto hit = std::find_if(sweep.begin(), sweep.end(), [&](const OrientedBox& b) {
            return (b.center - eb.center).norm() < reach + b.half_length + b.half_width && boxes_overlap(eb, b);
          });
          if (hit != sweep.end()) {
            zone_front = se + hl;
            // A crossing: the actor meets our course at a wide angle and never runs along it in
            // our corridor afterwards (a stream entering our exit road is a merge).
            const size_t h = static_cast<size_t>(hit - sweep.begin());
            const size_t first = *std::prev(std::upper_bound(sweep_actor.begin(), sweep_actor.end(), h));
            const auto next = std::upper_bound(sweep_actor.begin(), sweep_actor.end(), h);
            const size_t last = next == sweep_actor.end() ? sweep.size() : *next;
            zone_crossing = std::abs(wrap_angle(hit->yaw - pe.yaw)) > kCrossingMinHeading;
            for (size_t b = first; zone_crossing && b < last; ++b) {
              const FrenetBox f = path.frenet(sweep[b]);
              const bool in_corr = f.lat_min < hw && f.lat_max > -hw;
              if (in_corr && std::abs(wrap_angle(sweep[b].yaw - path.line().heading_at(f.s_center))) < kSameDirMaxHeading)
                zone_crossing = false;
            }
            break;
          }
        }
        // Latched at the nearest zone seen for this junction.
        if (zone_front < kInf) {
          const double zr = route_s_of(zone_front);
          if (creep_entry_ < 0.0 || zr < creep_front_) creep_crossing_ = zone_crossing;
          if (creep_entry_ < 0.0) creep_entry_ = route_s_of(s_entry), creep_front_ = zr;
          else creep_front_ = std::min(creep_front_, zr);
        }
      }
      // Margins: a space margin around the ego and a time tolerance on the others' forecasts;
      // after waiting kJunctionPatience seconds at the entry, tighter ones (a smaller gap is
      // accepted, as drivers do), and after kJunctionPatienceLong, before a stream that crosses
      // our course, nearly the committed ones: we are in its lane only briefly, and dense streams
      // have no wider gaps. (Not before a merge: there the stream follows us for a long while.)
      // Once a gap is taken, the following checks only look for a real collision (no margins),
      // so the decision does not flip-flop while the car gets going.
      const bool committed = gap_taken_ >= 0.0 && S.time - gap_taken_ < kJunctionCommitTime;
      const bool impatient = junction_wait_ > kJunctionPatience;
      const bool very_impatient = junction_wait_ > kJunctionPatienceLong && creep_crossing_;
      const double jhl = hl + (committed        ? kJunctionMarginLongCommitted
                               : very_impatient ? kJunctionMarginLongTightest
                               : impatient      ? kJunctionMarginLongTight
                                                : kJunctionMarginLong);
      const double jhw = hw + (committed ? 0.0 : kJunctionMarginLat);
      const double tb = committed        ? 0.0
                        : very_impatient ? kJunctionTimeBufferTightest
                        : impatient      ? kJunctionTimeBufferTight
                                         : kJunctionTimeBuffer;
      std::vector<char> cand_cv(actors.size(), 0), coop(actors.size(), 0);
      for (size_t k : cand) cand_cv[k] = leaves_its_lane(actors[k]);
      // After a long wait, background traffic (which brakes for us, unlike scripted streams) is
      // assumed to brake moderately once we are in its way: we take a gap it can stop for.
      if (junction_wait_ > kJunctionCoopPatience)
        for (size_t k : cand) coop[k] = actors[k].role == ActorRole::Background;
      // The ego going now: without the constraints of the actors under test.
      std::vector<SpeedConstraint> jcons;
      for (const auto& c : cons)
        if (std::none_of(cand.begin(), cand.end(), [&](size_t k) { return actors[k].id == c.id; })) jcons.push_back(c);
      auto find_conflict = [&](const SpeedPlanInput& base_in, double* when) -> std::string {
        SpeedPlanInput jin = base_in;
        jin.horizon = kJunctionHorizon;
        SpeedProfile jp = plan_speed(jin, jcons);
        for (double t = kJunctionSampleDt; t <= kJunctionHorizon + 1e-9; t += kJunctionSampleDt) {
          const double se = jp.s_at(t);
          if (se + hl < s_entry - 1.0) continue;
          if (se - hl > s_exit + kJunctionExitCheck) break;
          Pose2 pe = path.pose_at(se);
          OrientedBox eb{pe.p, pe.yaw, jhl, jhw};
          for (size_t k : cand)
            for (double dt_b : {0.0, -0.5 * tb, 0.5 * tb, -tb, tb})
              if (coop[k] ? boxes_overlap(eb, actor_box_braking(actors[k], std::max(0.0, t + dt_b), kCoopDecel))
                          : (boxes_overlap(eb, actor_box_at(actors[k], std::max(0.0, t + dt_b))) ||
                             (cand_cv[k] && boxes_overlap(eb, actor_box_cv(actors[k], std::max(0.0, t + dt_b)))))) {
                *when = t;
                return actors[k].id;
              }
        }
        return "";
      };
      double conflict_t = 0.0;
      std::string conflict = find_conflict(brisk_ ? spi_brisk : spi, &conflict_t);
      if (!conflict.empty() && !brisk_) {
        double tb_when = 0.0;
        if (find_conflict(spi_brisk, &tb_when).empty()) {
          brisk_ = true;  // the gap is there for a brisk start
          conflict.clear();
        }
      }
      if (conflict.empty()) {
        if (!committed && v < kJunctionMovingSpeed && junction_wait_ > 0.0) gap_taken_ = S.time;
      } else {
        gap_taken_ = -1.0;
      }
      // Where we wait: the usual stop before the entry, or just before the first conflict zone.
      double s_wait = s_stop_front;
      // (Only worth it well past the usual stop.)
      // Before a crossing stream we keep a run-up, so that we cross its lane at speed (a standing
      // start spends too long in it for the short gaps of a dense stream); before a merge we pull
      // up close, as the stream's course is ours afterwards.
      const double creep_gap = creep_crossing_ ? kCreepRunUp : kCreepGap;
      if (creep_entry_ >= 0.0 && path.path_s_of_route_s(creep_front_) - creep_gap > s_stop_front + kCreepMin) {
        s_wait = path.path_s_of_route_s(creep_front_) - creep_gap;
        dbg.creep_ahead = std::max(0.0, s_wait - (s_ego + hl));
      }
      if (!conflict.empty()) {
        const double d = s_wait - (s_ego + hl);
        if (d <= 0 && v < kJunctionHoldSpeed) {  // nose already in: hold where we are
          add(ConstraintKind::Junction, conflict, s_ego + hl + kJunctionHoldGap, 0.0, true, 0.0, 0.0);
          dbg.junction_conflict = conflict;
          dbg.junction_t = conflict_t;
        } else if (d > 0 && (v < 0.5 || v * v / (2.0 * d) <= kJunctionMaxStopDecel)) {
          add(ConstraintKind::Junction, conflict, s_wait + kJunctionStopS0, 0.0, true, kJunctionStopS0, kObstacleT);
          dbg.junction_conflict = conflict;
          dbg.junction_t = conflict_t;
        }
      }
    }
  }

  // Time spent waiting at a junction entry (standing, held by the check).
  // Time spent standing before this junction's entry; it ends once we are in the junction.
  if (!junction_ahead_) junction_wait_ = 0.0, gap_taken_ = -1.0, creep_entry_ = -1.0, creep_crossing_ = false;
  else if (v < kJunctionMovingSpeed) junction_wait_ += dt;

  dbg.junction_wait = junction_wait_;

  // --- 6. Speed plan and collision forecast. ---
  const SpeedPlanInput& plan_in = brisk_ ? spi_brisk : spi;
  SpeedProfile prof = plan_speed(plan_in, cons);
  dbg.brisk = brisk_;
  if (settings_.forecast) {
    // Safety margins grow with speed: manoeuvring slowly past a parked car needs less room.
    const double fm_scale = std::clamp(v / kForecastMarginFullSpeed, kForecastMarginMinScale, 1.0);
    double fm_long = kForecastMarginLong * fm_scale, fm_lat = kForecastMarginLat * fm_scale;
    // Just after taking a gap across a crossing stream the forecast keeps to the junction check's
    // committed margins: a wider look would brake us to a halt in the stream's lane, the worst
    // place to be. (Merging, the wider look stays: it is a second opinion on a long exposure.)
    if (gap_taken_ >= 0.0 && S.time - gap_taken_ < kJunctionCommitTime && creep_crossing_)
      fm_long = std::min(fm_long, kJunctionMarginLongCommitted), fm_lat = 0.0;
    std::vector<char> ignored(actors.size(), 0);
    // Committed to a pass through the oncoming lane: the oncoming cars brake for us (stopping
    // there would leave us nose to nose with them); a car that could not stop still counts.
    std::vector<double> braking(actors.size(), 0.0);
    if (shift.state == "shift_oncoming")
      for (size_t i = 0; i < actors.size(); ++i)
        if (actors[i].kind == ActorKind::Vehicle &&
            std::abs(wrap_angle(actors[i].box.yaw - ego.yaw)) > kPi - kSameDirMaxHeading)
          braking[i] = kOncomingCoopDecel;
    bool rear_escape_tried = false;
    for (int iter = 0; iter <= kForecastIterations; ++iter) {
      auto samples = rollout_ego(path, ego, prof, kForecastHorizon, kForecastDt, kEgoMaxSteer);
      auto hit = first_collision(samples, ego, actors, fm_long, fm_lat,
                                 [&](size_t i) { return !ignored[i]; }, &braking);
      if (!hit) break;
      const ActorState& a = actors[hit->actor];
      // A follower running into our back is not ours to avoid (braking would make it worse).
      const double rel_heading = std::abs(wrap_angle(a.box.yaw - ego.yaw));
      const bool crossing = a.kind != ActorKind::Static && a.kind != ActorKind::Pedestrian &&
                            rel_heading > kSameDirMaxHeading && rel_heading < kPi - kSameDirMaxHeading;
      // (Beside us, a car we would move over into while merging is ours to avoid.)
      const bool in_line = std::abs(hit->rel.y()) < kForecastInLineFactor * (hw + a.box.half_width);
      // Anything about to hit our rear half (a follower, a car merging into us from behind):
      // getting out of its way is better than braking: up to the speed limit, briskly, if that
      // avoids it.
      if (hit->rel.x() < 0.0 && a.kind != ActorKind::Static && !rear_escape_tried) {
        rear_escape_tried = true;
        std::vector<double> at_limit(path.size());
        for (size_t k = 0; k < path.size(); ++k) at_limit[k] = std::min(path.speed_limit(k), settings_.speed_cap);
        SpeedCap cap_limit;
        cap_limit.build(path, at_limit, kBriskLateralAccel * grip, kCurveApproachDecel);
        SpeedPlanInput esc = spi_brisk;
        esc.cap = &cap_limit;
        SpeedProfile fast = plan_speed(esc, cons);
        auto fs = rollout_ego(path, ego, fast, kForecastHorizon, kForecastDt, kEgoMaxSteer);
        if (!first_collision(fs, ego, actors, fm_long, fm_lat, [&](size_t i) { return !ignored[i]; }, &braking)) {
          prof = fast;
          dbg.brisk = true;
          dbg.forecast_hit = a.id;
          break;
        }
      }
      if (hit->rel.x() < -kForecastRearFactor * hl && !crossing && in_line) {
        ignored[hit->actor] = 1;
        --iter;
        continue;
      }
      dbg.forecast_hit = a.id;
      dbg.forecast_t = hit->t;
      dbg.forecast_rel = hit->rel;
      if (iter == kForecastIterations) {
        prof = brake_profile(s_ego, v, max_decel, spi.horizon, spi.dt);
        dbg.hard_brake = true;
        break;
      }
      // Inside a junction, or when a crossing car would hit our rear half, stopping may leave us
      // in its way: clear it briskly if that avoids the contact.
      const bool escape = (ego_in_junction && a.kind != ActorKind::Static && a.kind != ActorKind::Pedestrian) ||
                          (crossing && hit->rel.x() < 0.0);
      if (escape && iter == 0) {
        SpeedProfile fast = plan_speed(spi_brisk, cons);
        auto fs = rollout_ego(path, ego, fast, kForecastHorizon, kForecastDt, kEgoMaxSteer);
        if (!first_collision(fs, ego, actors, fm_long, fm_lat,
                             [&](size_t i) { return !ignored[i]; }, &braking)) {
          prof = fast;
          brisk_ = true;
          dbg.brisk = true;
          break;
        }
      }
      if (v < kForecastHoldSpeed)  // (nearly) standing: hold here rather than creep toward the contact
        add(ConstraintKind::Forecast, a.id, s_ego + hl + kJunctionHoldGap, 0.0, true, 0.0, 0.0);
      else
        add(ConstraintKind::Forecast, a.id, std::max(hit->s_ego + hl, s_ego + hl + 0.01), 0.0, true, kForecastStopS0,
            kObstacleT);
      prof = plan_speed(plan_in, cons);
    }
  }
  if (prof.limited) dbg.limiting = fmt::format("{}:{}", to_string(prof.limiting_kind), prof.limiting_id);
  dbg.constraints = static_cast<int>(cons.size());

  // --- 7. The plan and the control. ---
  AgentOutput out;
  Plan plan;
  const Pose2 ep = ego.pose();
  for (int k = 0; k < kRoutePoints; ++k) plan.route[k] = ep.to_local(path.line().at(s_ego + (k + 1)));
  auto samples = rollout_ego(path, ego, prof, kSpeedPoints * kFutureDt, kRolloutDt, kEgoMaxSteer);
  const int per = static_cast<int>(std::lround(kFutureDt / kRolloutDt));
  for (int k = 0; k < kSpeedPoints; ++k)
    plan.speed[k] = ep.to_local(samples[std::min(samples.size() - 1, static_cast<size_t>((k + 1) * per))].pose.p);
  out.control = controller_.step(plan, v);
  out.plan = plan;
  debug_ = dbg;
  if (settings_.trace) {
    std::string near;
    for (const ActorState& a : S.actors)
      if ((a.box.center - ego.position).norm() < 25.0)
        near += fmt::format(" [{} ({:.1f},{:.1f}) y{:.2f} v{:.1f}]", a.id, a.box.center.x(), a.box.center.y(), a.box.yaw,
                            a.speed);
    if (!shift.shifts.empty()) {
      const LateralShift& ls = shift.shifts.front();
      near += fmt::format(" shift[off {:.2f} from {:.1f} in {:.1f} hold {:.1f} out {:.1f}]", ls.offset, ls.start,
                          ls.ramp_in, ls.hold_end, ls.ramp_out);
    }
    fmt::print(stderr, "{}\n", near);
    fmt::print(stderr,
               "t={:.2f} i={} s={:.1f} lat={:.2f} p=({:.1f},{:.1f}) v={:.2f} tgt={:.1f} lim={} shift={}{} fc={}@{:.2f}({:.1f},{:.1f}){}{} "
               "jc={}@{:.1f} jw={:.1f} cr={:.1f} thr={:.2f} brk={:.2f} st={:.2f}\n",
               S.time, dbg.route_index, dbg.route_s, base_proj.lateral, ego.position.x(), ego.position.y(), v, dbg.target_speed,
               dbg.limiting, dbg.shift_state, dbg.shift_reason.empty() ? "" : "(" + dbg.shift_reason + ")",
               dbg.forecast_hit, dbg.forecast_t, dbg.forecast_rel.x(), dbg.forecast_rel.y(),
               dbg.hard_brake ? " HARD" : "", dbg.brisk ? " brisk" : "", dbg.junction_conflict, dbg.junction_t,
               dbg.junction_wait, dbg.creep_ahead, out.control.throttle, out.control.brake, out.control.steer);
  }
  (void)frame;
  return out;
}

}  // namespace cvla
