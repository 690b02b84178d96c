#include "sim/ego_dynamics.h"

#include <algorithm>
#include <cmath>

namespace cvla {

namespace {
constexpr double kG = 9.81;
constexpr double kAirDensity = 1.2;
b2Vec2 to_b2(const Vec2& v) { return b2Vec2(static_cast<float>(v.x()), static_cast<float>(v.y())); }
Vec2 from_b2(const b2Vec2& v) { return Vec2(v.x, v.y); }
}  // namespace

EgoBody::EgoBody(b2World* world, const VehicleParams& p, const Pose2& start, double speed, void* user_data)
    : p_(p) {
  b2BodyDef def;
  def.type = b2_dynamicBody;
  def.position = to_b2(start.p);
  def.angle = static_cast<float>(start.yaw);
  def.linearVelocity = to_b2(start.forward() * speed);
  def.userData.pointer = reinterpret_cast<uintptr_t>(user_data);
  def.bullet = true;  // fast car against thin props
  body_ = world->CreateBody(&def);
  b2PolygonShape shape;
  shape.SetAsBox(static_cast<float>(p.half_length), static_cast<float>(p.half_width));
  b2FixtureDef fd;
  fd.shape = &shape;
  fd.density = static_cast<float>(p.mass / (4 * p.half_length * p.half_width));
  fd.friction = 0.3f;
  fd.restitution = 0.05f;
  body_->CreateFixture(&fd);
  last_velocity_ = start.forward() * speed;
  sync(0.0);
}

void EgoBody::apply(const Control& c, double grip, double dt) {
  const double steer = std::clamp(c.steer, -1.0, 1.0);
  const double throttle = std::clamp(c.throttle, 0.0, 1.0);
  const double brake = std::clamp(c.brake, 0.0, 1.0);
  // Road wheels follow the command at a finite rate.
  const double target = steer * p_.max_steer;
  delta_ += std::clamp(target - delta_, -p_.steer_rate * dt, p_.steer_rate * dt);

  const double yaw = body_->GetAngle();
  const Vec2 f = heading_vec(yaw), left(-std::sin(yaw), std::cos(yaw));
  const Vec2 v = from_b2(body_->GetLinearVelocity());
  const double v_long = v.dot(f), v_lat = v.dot(left);
  const double m = p_.mass;

  // Longitudinal: drive (power-limited), brakes (never reverse the car), resistances.
  double drive = throttle * std::min(p_.max_drive_accel * m, p_.power / std::max(std::abs(v_long), 1.0));
  double resist = 0.5 * kAirDensity * p_.drag_cda * v_long * v_long + p_.rolling * m * kG;
  double brake_force = brake * p_.max_brake_decel * m * std::min(grip, 1.0);
  double stop_force = (brake_force + resist) * dt;  // impulse that would bring v_long to 0
  double f_long = drive;
  if (std::abs(v_long) * m <= stop_force && drive <= brake_force + resist) {
    // Standing (or about to stand): brakes and resistances hold the car exactly.
    body_->ApplyLinearImpulseToCenter(to_b2(f * (-v_long * m)), true);
    f_long = std::max(0.0, drive - brake_force - resist);
  } else {
    f_long -= (brake_force + resist) * (v_long >= 0 ? 1.0 : -1.0);
  }
  body_->ApplyForceToCenter(to_b2(f * f_long), true);

  // Lateral: tyres cancel sideways slip up to the grip limit.
  const double a_max = p_.mu * grip * kG;
  double dv_lat = std::clamp(-v_lat, -a_max * dt, a_max * dt);
  body_->ApplyLinearImpulseToCenter(to_b2(left * (dv_lat * m)), true);

  // Yaw: the kinematic-bicycle rate, limited by the lateral acceleration the tyres can carry.
  double r_target = v_long * std::tan(delta_) / p_.wheelbase;
  if (std::abs(v_long) > 0.5) r_target = std::clamp(r_target, -a_max / std::abs(v_long), a_max / std::abs(v_long));
  double r = body_->GetAngularVelocity();
  // Yaw moment of inertia of a box; the tyres bring the rate to target within the grip budget.
  double max_dr = a_max * 4.0 * dt;  // rad/s per step the tyres can correct
  double r_new = r + std::clamp(r_target - r, -max_dr, max_dr);
  body_->SetAngularVelocity(static_cast<float>(r_new));
}

void EgoBody::sync(double dt) {
  Vec2 v = from_b2(body_->GetLinearVelocity());
  state_.position = from_b2(body_->GetPosition());
  state_.yaw = wrap_angle(body_->GetAngle());
  state_.velocity = v;
  state_.speed = v.norm();
  state_.acceleration = dt > 0 ? Vec2((v - last_velocity_) / dt) : Vec2(Vec2::Zero());
  state_.yaw_rate = body_->GetAngularVelocity();
  state_.half_length = p_.half_length;
  state_.half_width = p_.half_width;
  state_.wheelbase = p_.wheelbase;
  last_velocity_ = v;
}

}  // namespace cvla
