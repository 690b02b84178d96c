#include "engine/cruise_agent.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

namespace cvla {

namespace {
constexpr double kWheelbase = 2.9;
constexpr double kMaxSteer = 0.61;  // rad at steer = 1, the simulator's ego

}  // namespace

double Pid::step(double e, double dt) {
  integral_ = std::clamp(integral_ + e * dt, -limit_, limit_);
  double d = first_ || dt <= 0 ? 0.0 : (e - prev_) / dt;
  first_ = false;
  prev_ = e;
  return g_.kp * e + g_.ki * integral_ + g_.kd * d;
}

const SettingsDecl<CruiseSettings>& CruiseSettings::decl() {
  static const SettingsDecl<CruiseSettings> d = [] {
    SettingsDecl<CruiseSettings> d("agent 'cruise'", "agent.");
    d.number("speed", &CruiseSettings::speed, 0.0, 40.0, "target speed (m/s)")
        .number("offset", &CruiseSettings::offset, -50.0, 50.0, "lateral offset from the centreline (m, left positive)")
        .number("offset_from", &CruiseSettings::offset_from, -1e9, 1e9, "route metre where the offset starts")
        .number("offset_to", &CruiseSettings::offset_to, -1e9, 1e9, "route metre where the offset ends")
        .number("stop_at", &CruiseSettings::stop_at, -1.0, 1e6, "route metre to stop at (-1: none)")
        .number("stop_for", &CruiseSettings::stop_for, 0.0, 1e9, "seconds to stand at the stop")
        .number("stop_before_junction", &CruiseSettings::stop_before_junction, -1.0, 1e3,
                "stop this many metres before the route's first junction (-1: off)");
    return d;
  }();
  return d;
}

Status CruiseAgent::setup(const AgentContext& ctx) {
  if (!ctx.route || ctx.route->size() < 2) return Status::error("cruise: needs a route");
  route_ = ctx.route;
  auto s = CruiseSettings::decl().read(ctx.settings);
  if (!s) return s.status();
  speed_ = s->speed, offset_ = s->offset, offset_from_ = s->offset_from, offset_to_ = s->offset_to;
  stop_at_ = s->stop_at, stop_for_ = s->stop_for;
  const double before = s->stop_before_junction;
  if (before >= 0) {
    int j = route_->first_junction_index();
    if (j < 0) return Status::error("cruise: agent.stop_before_junction set but the route has no junction");
    stop_at_ = std::max(0.0, route_->cumulative()[j] - before);
  }
  return Status::ok();
}

Result<AgentOutput> CruiseAgent::step(const SensorFrame& f, const PrivilegedSnapshot*) {
  const auto& pts = route_->points();
  const auto& cum = route_->cumulative();
  Pose2 ego{f.gnss, f.compass};
  // Track the nearest route point, searching forward only so loops in the route are not skipped.
  size_t best = index_;
  double best_d = (pts[index_].p - ego.p).norm();
  for (size_t i = index_; i < std::min(pts.size(), index_ + 30); ++i) {
    double d = (pts[i].p - ego.p).norm();
    if (d < best_d) best_d = d, best = i;
  }
  index_ = best;
  double s_now = cum[index_];
  auto offset_at = [&](double s) { return (s >= offset_from_ && s <= offset_to_) ? offset_ : 0.0; };
  auto target_point = [&](double s) {
    s = std::min(s, route_->length());
    size_t i = std::upper_bound(cum.begin(), cum.end(), s) - cum.begin();
    i = std::clamp<size_t>(i, 1, pts.size() - 1);
    double t = (s - cum[i - 1]) / std::max(cum[i] - cum[i - 1], 1e-9);
    Vec2 p = pts[i - 1].p + (pts[i].p - pts[i - 1].p) * t;
    Vec2 fw = pts[i - 1].forward;
    return Vec2(p + Vec2(-fw.y(), fw.x()) * offset_at(s));
  };
  double dt = last_time_ < 0 ? 0.05 : std::max(f.time - last_time_, 1e-3);
  last_time_ = f.time;

  // Lateral: pure pursuit on a speed-dependent lookahead, PID on the cross-track error.
  double lookahead = std::clamp(3.0 + 0.6 * f.speed, 4.0, 15.0);
  Vec2 aim = ego.to_local(target_point(s_now + lookahead));
  double alpha = std::atan2(aim.y(), aim.x());
  double delta = std::atan(2.0 * kWheelbase * std::sin(alpha) / std::max(aim.norm(), 1.0));
  Vec2 here = ego.to_local(target_point(s_now));
  double cte = here.y();  // positive: the path is to our left
  delta += lateral_pid_.step(cte, dt);
  AgentOutput out;
  out.control.steer = std::clamp(delta / kMaxSteer, -1.0, 1.0);

  // Longitudinal: PID to the target speed; stop at stop_at (and stand stop_for seconds); stop at
  // the route's end.
  // No stop at the route's end: the route ends when it is completed.
  double target = speed_;
  if (stop_at_ >= 0 && !stop_done_) {
    double to_stop = stop_at_ - s_now;
    if (to_stop <= 0.5 || stopped_since_ >= 0) {
      target = 0.0;
      if (f.speed < 0.05 && stopped_since_ < 0) stopped_since_ = f.time;
      if (stopped_since_ >= 0 && f.time - stopped_since_ >= stop_for_) stop_done_ = true;
    } else {
      // Brake so as to stand at the stop point: v = sqrt(2 a d) with a comfortable 2.5 m/s^2.
      target = std::min(target, std::sqrt(2.0 * 2.5 * std::max(to_stop - 0.5, 0.0)));
    }
  }
  double e = target - f.speed;
  double u = speed_pid_.step(e, dt);
  if (target <= 0.0 && f.speed < 0.5) {
    out.control.throttle = 0.0;
    out.control.brake = 1.0;
  } else if (u >= 0) {
    out.control.throttle = std::clamp(u, 0.0, 0.75);
  } else {
    out.control.brake = std::clamp(-u, 0.0, 1.0);
  }
  return out;
}

}  // namespace cvla
