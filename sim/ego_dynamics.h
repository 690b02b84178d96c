// The ego car as one Box2D dynamic body with a top-down vehicle model: a kinematic-bicycle yaw
// target limited by tyre grip, capped lateral-slip impulses (so it slides when grip runs out or
// after a hit), engine force limited by power, brakes, drag and rolling resistance.
#pragma once
#include <box2d/box2d.h>

#include "core/scene.h"

namespace cvla {

struct VehicleParams {
  double mass = 1845.0;        // kg (Lincoln MKZ class)
  double half_length = 2.45;   // m
  double half_width = 0.93;    // m
  double wheelbase = 2.9;      // m
  double max_steer = 0.61;     // rad (35 degrees) at steer = 1
  double steer_rate = 4.0;     // rad/s the wheels can turn
  double max_drive_accel = 3.5;  // m/s^2 at full throttle, low speed
  double power = 110e3;        // W, limits the drive force at speed
  double max_brake_decel = 8.0;  // m/s^2 on dry road
  double drag_cda = 0.7;       // m^2
  double rolling = 0.012;
  double mu = 1.0;             // peak tyre friction, dry
};

class EgoBody {
 public:
  EgoBody(b2World* world, const VehicleParams& p, const Pose2& start, double speed, void* user_data);
  // Applies one control for dt; call before b2World::Step.
  void apply(const Control& c, double grip, double dt);
  // Reads back after the step: pose, velocity, acceleration over the step.
  void sync(double dt);
  const EgoState& state() const { return state_; }
  b2Body* body() const { return body_; }
  const VehicleParams& params() const { return p_; }
  double steer_angle() const { return delta_; }

 private:
  b2Body* body_;
  VehicleParams p_;
  double delta_ = 0.0;  // current road-wheel angle
  Vec2 last_velocity_ = Vec2::Zero();
  EgoState state_;
};

}  // namespace cvla
