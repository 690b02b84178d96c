// The plan -> control controller: turns a Plan (20 route points at 1..20 m, 10 speed points at
// 0.25..2.5 s, ego frame, see core/scene.h) into steer / throttle / brake for our car. It drives
// every agent that plans (the privileged expert and the learned engine), so an agent's plan is
// the trajectory it actually executes.
//
// Design after SimLingo / TransFuser++ (values from ../shared/spec/expert_and_controller.md):
// - Lateral: the route points are interpolated with PCHIP (piecewise cubic Hermite, Fritsch-
//   Carlson slopes, core/pchip.h; the paper's "Vehicle control": "the predicted waypoints are
//   interpolated using piecewise cubic Hermite interpolation"): x(t) and y(t) over the cumulative
//   chord length t of origin -> route[0] -> ... -> route[19], sampled every kPchipStep m of t.
//   The aim point is the point at the aim distance along that curve (ControllerConfig::
//   route_interp = Linear: along the straight segments, as before). Then a PID on the heading
//   error to the aim point, the aim distance growing with speed (clip(0.9755 * v[km/h] + 1.915, 24, 105) / 10 m, i.e. 2.4 .. 10.5 m); the
//   heading error is normalised by 90 degrees; kp 3.118, ki 0.641, kd 1.378 over a 6-sample window
//   (carla_garage nav_planner LateralPIDController). The PID output is a steer command for the
//   reference car's steering (steer 1 = kReferenceMaxSteerRad road-wheel angle); it is rescaled
//   to our car's steering (steer 1 = kEgoMaxSteerRad) so a command means the same wheel angle.
// - Longitudinal: desired speed = distance between the 0.5 s and the 1.0 s speed points / 0.5 s
//   (TransFuser++ control_pid); brake when desired < 0.4 m/s or speed / desired > 1.1; otherwise
//   throttle = PID(clip(desired - speed, 0, 1.0)) with kp 1.75, ki 1.0, kd 2.0 over a 20-sample
//   window (SimLingo config), clipped to [0, 1].
// - Creeping: after 800 consecutive steps below 0.1 m/s, throttle 0.4 for 15 steps overrides the
//   brake (SimLingo's deadlock breaker). An agent that handles its own deadlocks (the expert,
//   which must wait at a red light for as long as it stays red) switches it off.
//
// PIDs follow carla_garage's PIDController: integral = mean of the window, derivative = the
// difference of the last two samples (per step, not per second): the gains assume 20 Hz steps.
#pragma once
#include <deque>
#include <vector>

#include "core/scene.h"

namespace cvla {

namespace ctrl {
// Lateral (carla_garage nav_planner LateralPIDController, inference mode).
constexpr double kTurnKp = 3.118;
constexpr double kTurnKi = 0.641;
constexpr double kTurnKd = 1.378;
constexpr int kTurnWindow = 6;
constexpr double kLookaheadSlope = 0.9755;   // decimetres per km/h
constexpr double kLookaheadOffset = 1.915;   // decimetres
constexpr double kLookaheadMinDm = 24.0;     // 2.4 m
constexpr double kLookaheadMaxDm = 105.0;    // 10.5 m
constexpr double kDecimetresPerMetre = 10.0;
constexpr double kHeadingNormDeg = 90.0;     // heading error is divided by this
constexpr double kMsToKmh = 3.6;
// Steering scale. The gains were tuned on CARLA's cars, whose wheel physics default to a 70 degree
// maximum steer angle at steer = 1; our car reaches 0.61 rad (35 degrees) at steer = 1
// (sim/ego_dynamics.h). The controller keeps the wheel angle, not the raw command.
constexpr double kReferenceMaxSteerRad = 70.0 * kPi / 180.0;
constexpr double kEgoMaxSteerRad = 0.61;
// Longitudinal (SimLingo config_simlingo.py; TransFuser++ control_pid for the desired speed).
constexpr double kSpeedKp = 1.75;
constexpr double kSpeedKi = 1.0;
constexpr double kSpeedKd = 2.0;
constexpr int kSpeedWindow = 20;
constexpr double kBrakeSpeed = 0.4;    // m/s: desired speed below this brakes
constexpr double kBrakeRatio = 1.1;    // speed / desired above this brakes
constexpr double kClipDelta = 1.0;     // m/s: speed error fed to the PID is clipped to [0, this]
constexpr double kClipThrottle = 1.0;
constexpr double kBrakeValue = 1.0;    // brake command when braking
// Desired speed from the speed points: |W[kDesiredTo] - W[kDesiredFrom]| / (their time gap).
constexpr int kDesiredFrom = 1;        // 0.50 s
constexpr int kDesiredTo = 3;          // 1.00 s
constexpr double kSpeedPointDt = 0.25; // s between speed points (core/scene.h kFutureDt)
// Creeping (SimLingo): stuck_threshold 800 frames, creep 15 frames at throttle 0.4.
constexpr int kStuckThreshold = 800;
constexpr int kCreepSteps = 15;
constexpr double kCreepThrottle = 0.4;
constexpr double kStuckSpeed = 0.1;    // m/s: slower counts as standing
// PCHIP route: the curve is sampled every this many metres of chord length (ours).
constexpr double kPchipStep = 0.1;
}  // namespace ctrl

// How the aim point is taken from the route points.
enum class RouteInterp {
  Pchip,   // along the PCHIP curve through the points (the paper's controller; default)
  Linear,  // along the straight segments between them
};

struct ControllerConfig {
  double turn_kp = ctrl::kTurnKp, turn_ki = ctrl::kTurnKi, turn_kd = ctrl::kTurnKd;
  int turn_window = ctrl::kTurnWindow;
  double speed_kp = ctrl::kSpeedKp, speed_ki = ctrl::kSpeedKi, speed_kd = ctrl::kSpeedKd;
  int speed_window = ctrl::kSpeedWindow;
  double brake_speed = ctrl::kBrakeSpeed;
  double brake_ratio = ctrl::kBrakeRatio;
  double clip_delta = ctrl::kClipDelta;
  double clip_throttle = ctrl::kClipThrottle;
  double reference_max_steer = ctrl::kReferenceMaxSteerRad;
  double ego_max_steer = ctrl::kEgoMaxSteerRad;
  bool creep = true;
  int stuck_threshold = ctrl::kStuckThreshold;
  int creep_steps = ctrl::kCreepSteps;
  double creep_throttle = ctrl::kCreepThrottle;
  RouteInterp route_interp = RouteInterp::Pchip;
};

// A PID over a sliding window, as carla_garage's PIDController: integral = window mean,
// derivative = last - previous sample.
class WindowPid {
 public:
  WindowPid(double kp, double ki, double kd, int window) : kp_(kp), ki_(ki), kd_(kd), n_(window) {}
  double step(double error);
  void reset() { w_.clear(); }

 private:
  double kp_, ki_, kd_;
  size_t n_;
  std::deque<double> w_;
};

// What the controller decided on its last step (for tests, logs and the report).
struct ControllerDebug {
  double desired_speed = 0.0;  // m/s, from the speed points
  double aim_distance = 0.0;   // m along the route points
  Vec2 aim = Vec2::Zero();     // aim point, ego frame
  double heading_error = 0.0;  // rad, to the aim point (left positive)
  bool brake = false;
  bool creeping = false;
};

// Desired speed of a plan: distance between the 0.5 s and 1.0 s speed points over 0.5 s.
double plan_desired_speed(const Plan& plan);
// A plan made in the ego frame at `from`, expressed in the ego frame at `to` (a held plan still
// points at the same place on the road).
Plan move_plan(const Plan& plan, const Pose2& from, const Pose2& to);
// Pulls the speed points towards the ego so the plan's desired speed is at most `cap` (m/s).
void cap_plan_speed(Plan* plan, double cap);
// Aim distance (m) for the current speed: clip(0.9755 v_kmh + 1.915, 24, 105) / 10.
double aim_distance_for_speed(double speed);
// The point `distance` metres along the polyline origin -> route[0] -> ... -> route[19], ego frame
// (the last point when the route is shorter).
Vec2 point_along_route(const Plan& plan, double distance);
// The PCHIP curve through origin -> route[0] -> ... -> route[19] (points closer than 1e-9 m to the
// previous kept one are dropped), sampled every `step` m of chord length: starts at the origin,
// passes through every kept route point (each is a sample) and ends at the last.
std::vector<Vec2> pchip_route(const Plan& plan, double step = ctrl::kPchipStep);
// The point `distance` metres along pchip_route(plan) (arc length of the sampled curve; the last
// point when the curve is shorter). Allocates nothing: the controller calls it every step.
Vec2 point_along_pchip_route(const Plan& plan, double distance);

class PlanController {
 public:
  explicit PlanController(ControllerConfig cfg = {});
  // One 20 Hz step: the plan (ego frame) and the ego's current speed (m/s) -> control.
  Control step(const Plan& plan, double speed);
  void reset();
  const ControllerDebug& debug() const { return debug_; }
  const ControllerConfig& config() const { return cfg_; }

 private:
  ControllerConfig cfg_;
  WindowPid turn_, speed_;
  int stuck_steps_ = 0;
  int creep_left_ = 0;
  ControllerDebug debug_;
};

}  // namespace cvla
