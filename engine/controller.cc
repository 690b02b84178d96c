#include "engine/controller.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>

#include "core/pchip.h"

namespace cvla {

double WindowPid::step(double error) {
  w_.push_back(error);
  while (w_.size() > n_) w_.pop_front();
  double integral = 0.0, derivative = 0.0;
  if (w_.size() >= 2) {
    integral = std::accumulate(w_.begin(), w_.end(), 0.0) / static_cast<double>(w_.size());
    derivative = w_[w_.size() - 1] - w_[w_.size() - 2];
  }
  return kp_ * error + ki_ * integral + kd_ * derivative;
}

Plan move_plan(const Plan& p, const Pose2& from, const Pose2& to) {
  Plan out;
  for (int i = 0; i < kRoutePoints; ++i) out.route[i] = to.to_local(from.to_world(p.route[i]));
  for (int i = 0; i < kSpeedPoints; ++i) out.speed[i] = to.to_local(from.to_world(p.speed[i]));
  return out;
}

void cap_plan_speed(Plan* plan, double cap) {
  if (double v = plan_desired_speed(*plan); v > cap) {
    const double k = cap / v;
    for (auto& p : plan->speed) p *= k;
  }
}

double plan_desired_speed(const Plan& plan) {
  const Vec2& a = plan.speed[ctrl::kDesiredFrom];
  const Vec2& b = plan.speed[ctrl::kDesiredTo];
  return (b - a).norm() / ((ctrl::kDesiredTo - ctrl::kDesiredFrom) * ctrl::kSpeedPointDt);
}

double aim_distance_for_speed(double speed) {
  double dm = std::clamp(ctrl::kLookaheadSlope * speed * ctrl::kMsToKmh + ctrl::kLookaheadOffset,
                         ctrl::kLookaheadMinDm, ctrl::kLookaheadMaxDm);
  return dm / ctrl::kDecimetresPerMetre;
}

Vec2 point_along_route(const Plan& plan, double distance) {
  Vec2 prev = Vec2::Zero();
  double s = 0.0;
  for (const Vec2& p : plan.route) {
    double seg = (p - prev).norm();
    if (seg > 1e-9 && s + seg >= distance) return prev + (p - prev) * ((distance - s) / seg);
    s += seg;
    prev = p;
  }
  return plan.route.back();
}

namespace {

// Walks the PCHIP curve through origin -> route points, sample by sample (every `step` m of chord
// length, each knot a sample); `visit(point)` returns true to stop. Returns false when it ran out.
template <typename Visit>
bool walk_pchip_route(const Plan& plan, double step, Visit&& visit) {
  constexpr int kKnots = kRoutePoints + 1;
  std::array<double, kKnots> t{}, x{}, y{}, dx{}, dy{};
  int n = 1;  // knot 0: the origin
  for (const Vec2& p : plan.route) {
    const double chord = std::hypot(p.x() - x[n - 1], p.y() - y[n - 1]);
    if (!(chord > 1e-9)) continue;
    t[n] = t[n - 1] + chord;
    x[n] = p.x(), y[n] = p.y();
    ++n;
  }
  if (visit(Vec2(x[0], y[0]))) return true;
  if (n < 2) return false;
  pchip_slopes(t.data(), x.data(), n, dx.data());
  pchip_slopes(t.data(), y.data(), n, dy.data());
  for (int k = 0; k + 1 < n; ++k) {
    const double h = t[k + 1] - t[k];
    const int m = std::max(1, static_cast<int>(std::ceil(h / step - 1e-9)));
    for (int j = 1; j < m; ++j) {
      const double u = t[k] + h * j / m;
      if (visit(Vec2(hermite(t[k], t[k + 1], x[k], x[k + 1], dx[k], dx[k + 1], u),
                     hermite(t[k], t[k + 1], y[k], y[k + 1], dy[k], dy[k + 1], u))))
        return true;
    }
    if (visit(Vec2(x[k + 1], y[k + 1]))) return true;  // the knot itself
  }
  return false;
}

}  // namespace

std::vector<Vec2> pchip_route(const Plan& plan, double step) {
  std::vector<Vec2> out;
  walk_pchip_route(plan, step, [&](const Vec2& p) {
    out.push_back(p);
    return false;
  });
  return out;
}

Vec2 point_along_pchip_route(const Plan& plan, double distance) {
  Vec2 prev = Vec2::Zero(), found = plan.route.back();
  double s = 0.0;
  bool first = true;
  walk_pchip_route(plan, ctrl::kPchipStep, [&](const Vec2& p) {
    if (first) {  // the origin
      first = false;
      prev = p;
      return false;
    }
    const double seg = (p - prev).norm();
    if (seg > 1e-9 && s + seg >= distance) {
      found = prev + (p - prev) * ((distance - s) / seg);
      return true;
    }
    s += seg;
    prev = p;
    return false;
  });
  return found;
}

PlanController::PlanController(ControllerConfig cfg)
    : cfg_(cfg),
      turn_(cfg.turn_kp, cfg.turn_ki, cfg.turn_kd, cfg.turn_window),
      speed_(cfg.speed_kp, cfg.speed_ki, cfg.speed_kd, cfg.speed_window) {}

void PlanController::reset() {
  turn_.reset();
  speed_.reset();
  stuck_steps_ = 0;
  creep_left_ = 0;
  debug_ = {};
}

Control PlanController::step(const Plan& plan, double speed) {
  Control c;
  ControllerDebug d;
  // Lateral: heading to the aim point, normalised by 90 degrees, through the PID; then from the
  // reference car's steering scale to ours.
  d.aim_distance = aim_distance_for_speed(speed);
  d.aim = cfg_.route_interp == RouteInterp::Pchip ? point_along_pchip_route(plan, d.aim_distance)
                                                  : point_along_route(plan, d.aim_distance);
  d.heading_error = d.aim.squaredNorm() > 1e-12 ? std::atan2(d.aim.y(), d.aim.x()) : 0.0;
  double ref_steer = std::clamp(turn_.step(rad2deg(d.heading_error) / ctrl::kHeadingNormDeg), -1.0, 1.0);
  c.steer = std::clamp(ref_steer * cfg_.reference_max_steer / cfg_.ego_max_steer, -1.0, 1.0);

  // Longitudinal.
  d.desired_speed = plan_desired_speed(plan);
  d.brake = d.desired_speed < cfg_.brake_speed || speed / std::max(d.desired_speed, 1e-6) > cfg_.brake_ratio;
  double delta = std::clamp(d.desired_speed - speed, 0.0, cfg_.clip_delta);
  double throttle = std::clamp(speed_.step(delta), 0.0, cfg_.clip_throttle);
  if (d.brake) {
    c.throttle = 0.0;
    c.brake = ctrl::kBrakeValue;
  } else {
    c.throttle = throttle;
    c.brake = 0.0;
  }

  // Deadlock breaker.
  if (cfg_.creep) {
    stuck_steps_ = speed < ctrl::kStuckSpeed ? stuck_steps_ + 1 : 0;
    if (stuck_steps_ > cfg_.stuck_threshold) {
      creep_left_ = cfg_.creep_steps;
      stuck_steps_ = 0;
    }
    if (creep_left_ > 0) {
      --creep_left_;
      c.throttle = std::max(c.throttle, cfg_.creep_throttle);
      c.brake = 0.0;
      d.creeping = true;
    }
  }
  debug_ = d;
  return c;
}

}  // namespace cvla
