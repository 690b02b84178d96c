#include "engine/controller.h"

#include <algorithm>
#include <cmath>
#include <numeric>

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
  d.aim = point_along_route(plan, d.aim_distance);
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
