#include "engine/expert/speed_planner.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "engine/expert/expert_config.h"

namespace cvla {
namespace expert {

const char* to_string(ConstraintKind k) {
  switch (k) {
    case ConstraintKind::Leader: return "leader";
    case ConstraintKind::Pedestrian: return "pedestrian";
    case ConstraintKind::Bicycle: return "bicycle";
    case ConstraintKind::Obstacle: return "obstacle";
    case ConstraintKind::RedLight: return "red_light";
    case ConstraintKind::StopSign: return "stop_sign";
    case ConstraintKind::Forecast: return "forecast";
    case ConstraintKind::Junction: return "junction";
    case ConstraintKind::Wait: return "wait";
  }
  return "?";
}

namespace {
double interp(const std::vector<double>& x, double dt, double t) {
  if (x.empty()) return 0.0;
  if (t <= 0) return x.front();
  double k = t / dt;
  size_t i = static_cast<size_t>(k);
  if (i + 1 >= x.size()) return x.back();
  return x[i] + (x[i + 1] - x[i]) * (k - i);
}
}  // namespace

double SpeedProfile::s_at(double t) const { return interp(s, dt, t); }
double SpeedProfile::v_at(double t) const { return interp(v, dt, t); }

SpeedProfile plan_speed(const SpeedPlanInput& in, const std::vector<SpeedConstraint>& cons) {
  SpeedProfile p;
  p.dt = in.dt;
  const int steps = static_cast<int>(std::lround(in.horizon / in.dt));
  double s = in.s0, v = std::max(0.0, in.v0);
  p.s.push_back(s);
  p.v.push_back(v);
  for (int k = 0; k < steps; ++k) {
    const double t = k * in.dt;
    const double v_cruise = in.cap->at(s);
    double a = idm_free_accel(v, v_cruise);
    int arg = -1;
    for (size_t j = 0; j < cons.size(); ++j) {
      const SpeedConstraint& c = cons[j];
      const double edge = c.s + c.v_lead * t;
      const double gap = edge - (c.from_front ? s + in.half_length : s);
      // The IDM toward the obstacle, its desired speed bounded by the speed from which a
      // comfortable deceleration still stops at the minimum gap (behind a moving leader: within
      // the leader's own stopping distance), so the plan slows down early instead of braking late.
      const double v_safe =
          std::sqrt(std::max(0.0, 2.0 * in.comfort_decel * (gap - c.idm.s0)) + c.v_lead * c.v_lead);
      double aj = idm_accel(v, std::min(v_cruise, v_safe), gap, c.v_lead, c.idm);
      if (v < kStandstillSpeed && c.v_lead < kStandstillSpeed && gap < c.idm.s0 + kStandstillGapTolerance)
        aj = std::min(aj, 0.0);
      if (aj < a) a = aj, arg = static_cast<int>(j);
    }
    if (k == 0) {
      p.limited = arg >= 0;
      if (arg >= 0) p.limiting_id = cons[arg].id, p.limiting_kind = cons[arg].kind;
    }
    a = std::clamp(a, -in.max_decel, in.max_accel);
    double v_next = std::max(0.0, v + a * in.dt);
    s += 0.5 * (v + v_next) * in.dt;
    v = v_next;
    p.s.push_back(s);
    p.v.push_back(v);
  }
  return p;
}

SpeedProfile brake_profile(double s0, double v0, double decel, double horizon, double dt) {
  SpeedProfile p;
  p.dt = dt;
  const int steps = static_cast<int>(std::lround(horizon / dt));
  double s = s0, v = std::max(0.0, v0);
  p.s.push_back(s);
  p.v.push_back(v);
  for (int k = 0; k < steps; ++k) {
    double v_next = std::max(0.0, v - decel * dt);
    s += 0.5 * (v + v_next) * dt;
    v = v_next;
    p.s.push_back(s);
    p.v.push_back(v);
  }
  p.limited = true;
  p.limiting_kind = ConstraintKind::Forecast;
  return p;
}

}  // namespace expert
}  // namespace cvla
