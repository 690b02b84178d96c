#include "engine/expert/lane_shift.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "engine/expert/expert_config.h"

namespace cvla {
namespace expert {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

struct RoutePoint {
  Vec2 p, f;
};

RoutePoint route_point_at(const DenseRoute& r, double s) {
  const auto& cum = r.cumulative();
  if (s <= 0) return {r[0].p + r[0].forward * s, r[0].forward};
  if (s >= cum.back()) return {r[r.size() - 1].p + r[r.size() - 1].forward * (s - cum.back()), r[r.size() - 1].forward};
  size_t i = std::upper_bound(cum.begin(), cum.end(), s) - cum.begin();
  double t = (s - cum[i - 1]) / std::max(cum[i] - cum[i - 1], 1e-9);
  return {r[i - 1].p + (r[i].p - r[i - 1].p) * t, r[i - 1].forward};
}

bool route_in_junction(const DenseRoute& r, double s) {
  const auto& cum = r.cumulative();
  size_t i = std::lower_bound(cum.begin(), cum.end(), std::clamp(s, 0.0, cum.back())) - cum.begin();
  return r[std::min(i, r.size() - 1)].in_junction;
}

// An actor relative to the unshifted route: route arc lengths and lateral offsets.
struct RouteBox {
  FrenetBox f;
  double along = 0.0;  // velocity along the route direction there
};

RouteBox route_box(const ShiftInput& in, const ActorState& a) {
  RouteBox rb;
  rb.f = in.base->frenet(a.box);
  const double s0 = in.base->route_s(0);
  rb.f.s_min += s0, rb.f.s_max += s0, rb.f.s_center += s0;
  rb.along = a.velocity.dot(route_point_at(*in.route, rb.f.s_center).f);
  return rb;
}

struct Site {
  double s_min = kInf, s_max = -kInf;
  std::string first_id;
  std::vector<size_t> members;
};

struct LaneChoice {
  double offset = 0.0;
  double width = 3.5;
  bool opposite = false;
};

// The driving lane beside the route on `side` (+1 left, -1 right) at route s, if one is there.
std::optional<LaneChoice> probe_lane(const ShiftInput& in, double s, int side, double own_width) {
  RoutePoint rp = route_point_at(*in.route, s);
  Vec2 n(-rp.f.y(), rp.f.x());
  Vec2 q = rp.p + n * (side * own_width);
  LaneQuery lq = in.lanes->nearest(q, LaneKind::Driving);
  if (!lq.found()) return std::nullopt;
  const Lane& l = in.lanes->lane(lq.lane);
  if (l.in_junction || lq.proj.distance > std::max(l.width / 2, kLaneMatchDistance)) return std::nullopt;
  double off = (lq.proj.point - rp.p).dot(n);
  if (std::abs(off) < own_width * 0.5 || off * side <= 0) return std::nullopt;
  double hd = std::abs(wrap_angle(lq.proj.heading - std::atan2(rp.f.y(), rp.f.x())));
  LaneChoice c;
  c.offset = off;
  c.width = l.width;
  if (hd < kSameDirMaxHeading) c.opposite = false;
  else if (hd > kOppositeMinHeading) c.opposite = true;
  else return std::nullopt;
  return c;
}

// The same lane kind on `side` at every sample of [s0, s1]; the offset at the middle.
std::optional<LaneChoice> lane_along(const ShiftInput& in, double s0, double s1, int side, double own_width) {
  std::optional<LaneChoice> mid;
  const double ss[] = {s0, 0.5 * (s0 + s1), s1};
  std::optional<bool> opp;
  for (int k = 0; k < 3; ++k) {
    auto c = probe_lane(in, ss[k], side, own_width);
    if (!c) return std::nullopt;
    if (opp && *opp != c->opposite) return std::nullopt;
    opp = c->opposite;
    if (k == 1) mid = c;
  }
  return mid;
}

// Shortest comfortable ramp for a lateral move of `offset`: two arcs of kShiftRampRadius (of
// kShiftRampRadiusStanding when starting from a standstill, where the car can steer harder).
double min_ramp(double offset, double v = 1e9) {
  const double r = v < kStandingRampSpeed ? kShiftRampRadiusStanding : kShiftRampRadius;
  return std::max(kNudgeRampMin, kPi * std::sqrt(std::abs(offset) * r / 2.0));
}

double ramp_length(double v, double offset) {
  const double lo = min_ramp(offset);
  return std::clamp(kShiftRampTime * std::max(v, 0.0), lo, std::max(lo, kShiftRampMax));
}

// Time to drive `dist` metres from speed v0, accelerating at `a` up to v_max.
double travel_time(double dist, double v0, double v_max, double a) {
  if (dist <= 0) return 0.0;
  v_max = std::max(v_max, 0.5);
  if (v0 >= v_max) return dist / v_max;
  double d_acc = (v_max * v_max - v0 * v0) / (2 * a);
  if (dist <= d_acc) return (-v0 + std::sqrt(v0 * v0 + 2 * a * dist)) / a;
  return (v_max - v0) / a + (dist - d_acc) / v_max;
}

}  // namespace

bool is_passable_obstacle(const ActorState& a, double target_speed) {
  switch (a.kind) {
    case ActorKind::Static: return true;
    case ActorKind::Vehicle:
      return a.speed < kStaticSpeed && (a.role == ActorRole::Scenario || a.role == ActorRole::Parked);
    case ActorKind::Bicycle:
      return a.role == ActorRole::Scenario && a.speed < kSlowObstacleRatio * target_speed;
    case ActorKind::Pedestrian: return false;
  }
  return false;
}

ShiftDecision LaneShiftPlanner::update(const ShiftInput& in) {
  ShiftDecision d = decide(in);
  const double dt = last_time_ < 0 ? 0.0 : std::max(0.0, in.time - last_time_);
  last_time_ = in.time;
  if (d.state == "blocked" && in.ego->speed < kJunctionMovingSpeed) blocked_wait_ += dt;
  else if (d.state != "blocked") blocked_wait_ = 0.0;
  return d;
}

ShiftDecision LaneShiftPlanner::decide(const ShiftInput& in) {
  ShiftDecision d;
  if (!in.lanes || !in.base || in.base->size() < 2) {
    active_.reset();
    return d;
  }
  const EgoState& ego = *in.ego;
  const auto& actors = *in.actors;
  const double hl = ego.half_length, hw = ego.half_width;
  const double s_ego = in.ego_route_s;
  double own_width = 3.5;
  {
    auto q = in.lanes->nearest(route_point_at(*in.route, s_ego).p, LaneKind::Driving);
    if (q.found()) own_width = in.lanes->lane(q.lane).width;
  }

  std::vector<RouteBox> boxes(actors.size());
  std::vector<char> near(actors.size(), 0);
  for (size_t i = 0; i < actors.size(); ++i) {
    if ((actors[i].box.center - ego.position).norm() > kActorRange + kShiftLookahead) continue;
    boxes[i] = route_box(in, actors[i]);
    near[i] = 1;
  }
  auto in_band = [&](const FrenetBox& f, double center, double half) {
    return f.lat_min < center + half && f.lat_max > center - half;
  };
  const double pass_half = hw + kStaticClearance;

  // Static obstacles whose boxes clip a band at `offset` between route s a and b.
  auto band_blocked = [&](double offset, double a, double b, const std::vector<size_t>& except) {
    for (size_t i = 0; i < actors.size(); ++i) {
      if (!near[i] || !is_passable_obstacle(actors[i], in.target_speed)) continue;
      if (std::find(except.begin(), except.end(), i) != except.end()) continue;
      const FrenetBox& f = boxes[i].f;
      if (f.s_max < a || f.s_min > b) continue;
      if (in_band(f, offset, pass_half)) return true;
    }
    return false;
  };

  // Same-direction lane at `offset` free for a pass that runs alongside the site until route s
  // `beside_end` and is back by `end`? Cars behind must not be closing in; nothing may be beside
  // us or standing in the lane alongside the site. A car ahead that moves (or stands beyond the
  // site) is just a leader to follow there.
  auto same_dir_clear = [&](double offset, double width, double beside_end, double end, const std::string& ignore_id,
                            double rear_gap = kSameDirRearGap, double rear_ttc = kSameDirRearTtc) {
    for (size_t i = 0; i < actors.size(); ++i) {
      if (!near[i] || actors[i].id == ignore_id) continue;
      if (actors[i].kind == ActorKind::Static) continue;  // statics: band_blocked
      const RouteBox& rb = boxes[i];
      if (std::abs(rb.f.lat_center - offset) > width / 2 + 0.3) continue;
      if (rb.f.s_min > end + kSameDirFrontGap) continue;
      if (rb.f.s_max < s_ego - hl - kActorRange) continue;
      if (rb.f.s_max <= s_ego - hl) {  // behind
        double gap = s_ego - hl - rb.f.s_max;
        double closing = rb.along - ego.speed;
        if (gap < rear_gap || (closing > 0 && gap / closing < rear_ttc)) return false;
        continue;
      }
      if (rb.f.s_min < s_ego + hl + 2.0) return false;                          // beside
      if (rb.along < kJunctionMovingSpeed && rb.f.s_min < beside_end) return false;  // standing alongside the site
    }
    return true;
  };

  const double v_ov = std::min(in.target_speed, kOvertakeSpeed);
  // Oncoming lane at `offset` clear for the whole overtake up to route s `end`?
  // After waiting a while, the oncoming stream (which brakes for us) only has to be able to stop
  // before the point where we are back in our lane.
  const bool coop = blocked_wait_ > kOvertakePatience;
  // `band_hi`: only cars whose right side reaches left of it matter (a nudge that leans over the
  // centre line passes cars that keep to their lane).
  auto oncoming_clear = [&](double offset, double width, double end, const std::vector<size_t>& site,
                            double band_hi = kInf) {
    const double T = travel_time(end - s_ego, ego.speed, v_ov, 0.8 * kPlanMaxAccel) + kOncomingTimeMargin;
    for (size_t i = 0; i < actors.size(); ++i) {
      if (!near[i] || actors[i].kind == ActorKind::Static) continue;
      if (std::find(site.begin(), site.end(), i) != site.end()) continue;
      const RouteBox& rb = boxes[i];
      if (std::abs(rb.f.lat_center - offset) > width / 2 + 0.5) continue;
      if (rb.f.lat_min > band_hi) continue;          // clear of our band
      if (rb.f.s_max < s_ego - hl - 5.0) continue;  // behind us
      if (rb.along > -0.5) {                        // standing or going our way in that lane
        if (rb.f.s_min < end + 5.0) return false;
        continue;
      }
      const double vo = std::abs(rb.along);
      const bool passes_in_time = rb.f.s_min - vo * T >= end + kOncomingSafetyGap;
      const bool can_stop = coop && actors[i].kind == ActorKind::Vehicle &&
                            rb.f.s_min - (vo * kCoopReaction + vo * vo / (2.0 * kCoopDecel)) >= end + kOncomingSafetyGap;
      if (!passes_in_time && !can_stop) return false;
    }
    return true;
  };

  // Oncoming vehicles that cut into our lane ahead (InvadingTurn): the right offset that keeps
  // kNudgeClearance from all of them, or nullopt when none intrudes. Also nullopt (and
  // `*impossible` set) when that would push our centre out of our lane.
  double intruder_far = s_ego;  // route s of the farthest intruder's far end
  auto intruder_offset = [&](bool* impossible) -> std::optional<double> {
    double need = 0.0;
    intruder_far = s_ego;
    for (size_t i = 0; i < actors.size(); ++i) {
      if (!near[i] || actors[i].kind != ActorKind::Vehicle || actors[i].speed < kCrossingSpeedMin) continue;
      const RouteBox& rb = boxes[i];
      if (rb.along > -kCrossingSpeedMin) continue;  // not coming toward us
      if (rb.f.s_max < s_ego - hl || rb.f.s_min > s_ego + kIntruderLookahead) continue;
      if (rb.f.lat_center < 0) continue;  // on our right: not an oncoming-lane intruder
      if (route_in_junction(*in.route, rb.f.s_center) || route_in_junction(*in.route, s_ego)) continue;  // turning traffic
      need = std::min(need, rb.f.lat_min - kNudgeClearance - hw);
      intruder_far = std::max(intruder_far, rb.f.s_max);
    }
    if (need >= 0.0) return std::nullopt;
    if (-need > own_width / 2 - kNudgeCentreMargin) {
      *impossible = true;
      return std::nullopt;
    }
    return need;
  };

  // --- An active shift: keep, extend, finish or abort. ---
  if (active_) {
    Active& A = *active_;
    if (A.keep_right) {
      bool impossible = false;
      auto o = intruder_offset(&impossible);
      if (o && *o < A.shift.offset && s_ego >= A.shift.start + A.shift.ramp_in) A.shift.offset = *o;  // lean further
      if (o || impossible) A.shift.hold_end = std::max(A.shift.hold_end, intruder_far + kIntruderHold);
    } else if (A.ev) {
      const ActorState* ev = nullptr;
      for (size_t i = 0; i < actors.size(); ++i)
        if (actors[i].id == A.ev_id && near[i]) ev = &actors[i];
      bool passed = !ev;
      if (ev) passed = route_box(in, *ev).f.s_min > s_ego + hl + kEvPassedDistance;
      if (passed && A.shift.hold_end > s_ego + 1e6) {
        A.shift.hold_end = s_ego + 5.0;
        A.shift.ramp_out = ramp_length(ego.speed, A.shift.offset);
      }
    } else if (s_ego < A.shift.hold_end) {
      // More obstacles right behind the site keep us out longer.
      for (size_t i = 0; i < actors.size(); ++i) {
        if (!near[i] || !is_passable_obstacle(actors[i], in.target_speed)) continue;
        const FrenetBox& f = boxes[i].f;
        if (!in_band(f, 0.0, pass_half)) continue;
        double need = f.s_max + hl + kShiftClearBack;
        if (f.s_min < A.shift.hold_end + kClusterGap && need > A.shift.hold_end) A.shift.hold_end = need;
      }
      // Oncoming traffic ahead while we are out in its lane: it brakes for us, and stops short of
      // us; we head back as soon as our rear is past the site, on the tightest ramp (slowing down
      // for it), so that we are out of its lane before we reach it.
      if (A.oncoming && !A.hurried && s_ego > A.shift.start + A.shift.ramp_in) {
        const double t_end = (A.shift.end() - s_ego) / std::max(ego.speed, 1.0);
        bool threat = false, moving_site = false;
        double site_end = -kInf;
        for (size_t i = 0; i < actors.size(); ++i) {
          if (!near[i]) continue;
          const RouteBox& rb = boxes[i];
          if (is_passable_obstacle(actors[i], in.target_speed)) {
            if (in_band(rb.f, 0.0, pass_half) && rb.f.s_max > A.site_start - 1.0 && rb.f.s_min < A.shift.hold_end) {
              site_end = std::max(site_end, rb.f.s_max);
              moving_site |= rb.along > kStaticSpeed;
            }
            continue;
          }
          if (actors[i].kind != ActorKind::Vehicle) continue;
          if (std::abs(rb.f.lat_center - A.shift.offset) > A.lane_width / 2 + 0.5) continue;
          if (rb.f.s_min < s_ego + hl || rb.along > 0.5) continue;  // behind our front, or going our way
          if (rb.f.s_min < A.shift.end() + kOncomingSafetyGap + std::max(0.0, -rb.along) * t_end) threat = true;
        }
        const double back = std::max(s_ego, site_end + hl + kOncomingClearBack);
        if (threat && !moving_site && site_end > -kInf && back < A.shift.hold_end) {
          A.shift.hold_end = back;
          A.shift.ramp_out = std::min(A.shift.ramp_out, min_ramp(A.shift.offset, ego.speed));
          A.hurried = true;
          d.reason += "hurry_back ";
        }
      }
      // Abort an oncoming overtake that became unsafe only while we can still wait properly:
      // in our lane and at least the waiting gap behind the site.
      if (A.oncoming && std::abs(in.ego_lateral) < kOvertakeAbortLateral &&
          A.site_start - (s_ego + hl) >= kOvertakeStopGap + kOvertakeAbortMargin &&
          !oncoming_clear(A.shift.offset, A.lane_width, A.shift.end(), {})) {
        active_.reset();
      }
      // A nudge that no longer clears the site (a door opened further): plan again.
      if (active_ && A.nudge && band_blocked(A.shift.offset, s_ego, A.shift.hold_end, {})) {
        active_.reset();
        d.reason += "nudge_outgrown ";
      }
    }
    if (active_ && s_ego > active_->shift.end()) active_.reset();
    if (active_) {
      d.shifts.push_back(active_->shift);
      d.state = active_->keep_right ? "keep_right"
                : active_->ev       ? "ev_yield"
                : active_->oncoming ? "shift_oncoming"
                : active_->nudge    ? "nudge"
                                    : "shift_same";
      if (active_->oncoming) d.speed_cap = v_ov;
      return d;
    }
  }

  // --- Oncoming vehicles cutting into our lane: keep right inside it. ---
  {
    bool impossible = false;
    if (auto o = intruder_offset(&impossible)) {
      Active A;
      A.keep_right = true;
      A.lane_width = own_width;
      A.shift.offset = *o;
      A.shift.start = s_ego;
      A.shift.ramp_in = ramp_length(ego.speed, *o);
      A.shift.hold_end = std::max(s_ego + A.shift.ramp_in, intruder_far) + kIntruderHold;
      A.shift.ramp_out = ramp_length(in.target_speed, *o);
      active_ = A;
      d.shifts.push_back(A.shift);
      d.state = "keep_right";
      return d;
    }
  }

  // --- An emergency vehicle behind us in our lane: move to a free same-direction lane. ---
  for (size_t i = 0; i < actors.size(); ++i) {
    if (!near[i] || actors[i].role != ActorRole::Emergency) continue;
    const RouteBox& rb = boxes[i];
    if (rb.f.s_max > s_ego - hl + 1.0 || rb.f.s_max < s_ego - kEvDetectDistance) continue;
    if (std::abs(rb.f.lat_center - in.ego_lateral) > own_width / 2 + 0.5) continue;
    if (rb.along < 0) continue;
    for (int side : {+1, -1}) {
      double end = s_ego + kShiftLookahead;
      auto lane = lane_along(in, s_ego, end, side, own_width);
      if (!lane || lane->opposite) {
        d.reason += fmt::format("ev{}:no_lane ", side);
        continue;
      }
      if (band_blocked(lane->offset, s_ego, end, {})) {
        d.reason += fmt::format("ev{}:obstacle ", side);
        continue;
      }
      if (!same_dir_clear(lane->offset, lane->width, s_ego + kSameDirRearGap, end, actors[i].id, kEvRearGap, kEvRearTtc)) {
        d.reason += fmt::format("ev{}:traffic ", side);
        continue;
      }
      Active A;
      A.ev = true;
      A.ev_id = actors[i].id;
      A.lane_width = lane->width;
      A.shift.offset = lane->offset;
      A.shift.start = s_ego;
      A.shift.ramp_in = ramp_length(ego.speed, lane->offset);
      A.shift.hold_end = 1e12;
      A.shift.ramp_out = ramp_length(ego.speed, lane->offset);
      active_ = A;
      d.shifts.push_back(A.shift);
      d.state = "ev_yield";
      return d;
    }
    d.state = "ev_no_lane";
  }

  // --- The first blocking site ahead. ---
  std::vector<size_t> blockers;
  for (size_t i = 0; i < actors.size(); ++i) {
    if (!near[i] || !is_passable_obstacle(actors[i], in.target_speed)) continue;
    const FrenetBox& f = boxes[i].f;
    if (f.s_max < s_ego + hl || f.s_min > s_ego + hl + kShiftLookahead) continue;
    if (!in_band(f, 0.0, pass_half)) continue;
    blockers.push_back(i);
  }
  if (blockers.empty()) return d;
  std::sort(blockers.begin(), blockers.end(), [&](size_t a, size_t b) { return boxes[a].f.s_min < boxes[b].f.s_min; });
  Site site;
  for (size_t i : blockers) {
    const FrenetBox& f = boxes[i].f;
    if (site.members.empty() || f.s_min <= site.s_max + kClusterGap) {
      if (site.members.empty()) site.first_id = actors[i].id;
      site.s_min = std::min(site.s_min, f.s_min);
      site.s_max = std::max(site.s_max, f.s_max);
      site.members.push_back(i);
    }
  }
  // Moving cyclists: the site moves on while we pass it.
  double v_site = 0.0;
  for (size_t i : site.members) v_site = std::max(v_site, std::max(0.0, boxes[i].along));
  if (v_site > 0.1) {
    double rel = std::max(v_ov - v_site, 1.0);
    double t_pass = (site.s_max - s_ego + 2 * hl + kShiftClearBack) / rel;
    site.s_max += v_site * t_pass;
  }
  // A site in a junction or right after one (a car blocking the exit): no shift, no waiting
  // gap; the IDM stops behind it and we wait for it to go.
  for (double q = site.s_min - kNoShiftAfterJunction; q <= site.s_min; q += 1.0)
    if (route_in_junction(*in.route, q)) {
      d.state = "blocked_junction";
      return d;
    }
  d.wait_route_s = site.s_min;
  d.wait_id = site.first_id;
  d.state = "blocked";

  const double front_gap = site.s_min - (s_ego + hl);
  // Through the oncoming lane we start from the waiting point behind a standing site; moving
  // cyclists are passed on the move (there is no waiting point behind them).
  const double oncoming_commit = v_site > kStaticSpeed ? kOncomingCommitDistanceMoving : kOncomingCommitDistance;
  const double ramp_done = site.s_min - kShiftClearFront - hl;  // ego centre fully shifted here
  const double hold_end = site.s_max + hl + kShiftClearBack;

  // Candidates, least intrusive first: a nudge inside our lane, an adjacent same-direction lane,
  // the oncoming lane.
  struct Candidate {
    double offset;
    int kind;  // 0 nudge, 1 same direction, 2 oncoming
    double width;
    std::optional<LaneChoice> neighbour;  // nudges: the lane they lean into
  };
  std::vector<Candidate> cands;
  {
    double lat_lo = kInf, lat_hi = -kInf;
    bool vru = false;
    for (size_t i : site.members) {
      lat_lo = std::min(lat_lo, boxes[i].f.lat_min);
      lat_hi = std::max(lat_hi, boxes[i].f.lat_max);
      vru |= actors[i].kind == ActorKind::Bicycle || actors[i].kind == ActorKind::Pedestrian;
    }
    const double clr = vru ? kNudgeClearanceVru : kNudgeClearance;
    const double own_half = own_width / 2;
    std::vector<Candidate> nudges;
    // Left of the site (it lies to our right) or right of it; either must move away from it.
    for (int side : {+1, -1}) {
      const double o = side > 0 ? lat_hi + clr + hw : lat_lo - clr - hw;
      if (o * side <= 0) continue;
      if (std::abs(o) > own_half - kNudgeCentreMargin || std::abs(o) + hw > own_half + kNudgeIntrusion) continue;
      Candidate c{o, 0, own_width, std::nullopt};
      if (std::abs(o) + hw > own_half) c.neighbour = lane_along(in, site.s_min - 5.0, site.s_max + 5.0, side, own_width);
      nudges.push_back(c);
    }
    std::sort(nudges.begin(), nudges.end(),
              [](const Candidate& a, const Candidate& b) { return std::abs(a.offset) < std::abs(b.offset); });
    cands = nudges;
  }

  for (int pass = 1; pass <= 2; ++pass)
    for (int side : {+1, -1}) {
      const double L = ramp_length(ego.speed, own_width);
      auto lane = lane_along(in, ramp_done - L, hold_end + L, side, own_width);
      if (!lane || lane->opposite != (pass == 2)) continue;
      if (lane->opposite && side < 0) continue;  // never pass on the right through oncoming traffic
      cands.push_back({lane->offset, pass, lane->width, std::nullopt});
    }

  for (const Candidate& c : cands) {
    const double L_nominal = ramp_length(ego.speed, c.offset);
    double start = ramp_done - L_nominal, L_in = L_nominal;
    if (start < s_ego) {
      start = s_ego;
      L_in = ramp_done - s_ego;
    }
    const char* kinds[] = {"nudge", "same", "oncoming"};
    auto why = [&](const char* r) { d.reason += fmt::format("{}({:.1f}):{} ", kinds[c.kind], c.offset, r); };
    if (L_in < min_ramp(c.offset, ego.speed)) {  // too close to swing out: wait (further back) first
      why("too_close");
      continue;
    }
    const double L_out = ramp_length(c.kind == 2 ? v_ov : in.target_speed, c.offset);
    const double end = hold_end + L_out;
    if (band_blocked(c.offset, start, end, {})) {
      why("obstacle");
      continue;
    }
    bool ok = true;
    if (c.kind == 0) {
      if (front_gap > kSameDirCommitDistance) ok = false;
      else if (c.neighbour && !c.neighbour->opposite) ok = same_dir_clear(c.neighbour->offset, c.neighbour->width, hold_end, end, "");
      else if (c.neighbour && c.neighbour->opposite)
        ok = oncoming_clear(c.neighbour->offset, c.neighbour->width, end, site.members,
                            c.offset + hw + kNudgeOncomingClearance);
    } else if (c.kind == 1) {
      ok = front_gap <= kSameDirCommitDistance && same_dir_clear(c.offset, c.width, hold_end, end, "");
    } else {
      ok = front_gap <= oncoming_commit && oncoming_clear(c.offset, c.width, end, site.members);
    }
    if (!ok) {
      if (front_gap > (c.kind == 2 ? oncoming_commit : kSameDirCommitDistance))
        why(fmt::format("far{:.0f}", front_gap).c_str());
      else
        why("traffic");
      continue;
    }
    Active A;
    A.oncoming = c.kind == 2;
    A.nudge = c.kind == 0;
    A.lane_width = c.width;
    A.site_start = site.s_min;
    A.shift.offset = c.offset;
    A.shift.start = start;
    A.shift.ramp_in = L_in;
    A.shift.hold_end = hold_end;
    A.shift.ramp_out = L_out;
    active_ = A;
    d.shifts.push_back(A.shift);
    d.state = c.kind == 0 ? "nudge" : (A.oncoming ? "shift_oncoming" : "shift_same");
    d.speed_cap = A.oncoming ? v_ov : 1e9;
    d.wait_route_s.reset();
    d.wait_id.clear();
    return d;
  }
  return d;
}

}  // namespace expert
}  // namespace cvla
