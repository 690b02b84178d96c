// The expert's longitudinal plan: the IDM integrated forward along its path against every
// obstacle it must respect (the minimum acceleration wins), limited to what the car can do.
#pragma once
#include <string>
#include <vector>

#include "engine/expert/idm.h"
#include "engine/expert/local_path.h"

namespace cvla {
namespace expert {

enum class ConstraintKind { Leader, Pedestrian, Bicycle, Obstacle, RedLight, StopSign, Forecast, Junction, Wait };
const char* to_string(ConstraintKind k);

// Something to stop behind: its near edge at path arc length `s` now, moving along the path at
// `v_lead` (>= 0). The gap is measured from the ego's front bumper (`from_front`) or its centre.
struct SpeedConstraint {
  ConstraintKind kind = ConstraintKind::Leader;
  std::string id;
  double s = 0.0;
  double v_lead = 0.0;
  bool from_front = true;
  IdmParams idm;
};

struct SpeedProfile {
  double dt = 0.05;
  std::vector<double> s, v;  // at t = 0, dt, 2 dt, ... (s: path arc length of the ego centre)
  double s_at(double t) const;
  double v_at(double t) const;
  double horizon() const { return dt * (s.size() - 1); }
  // The constraint that limited the first step ("" = the free road / speed cap), and its kind.
  std::string limiting_id;
  ConstraintKind limiting_kind = ConstraintKind::Leader;
  bool limited = false;
};

struct SpeedPlanInput {
  double s0 = 0.0;           // ego centre, path arc length
  double v0 = 0.0;           // ego speed
  double half_length = 2.45;
  const SpeedCap* cap = nullptr;  // cruise speed along the path (required)
  double max_accel = 2.5;
  double max_decel = 7.5;
  double comfort_decel = 3.0;  // for the safe-speed bound before obstacles
  double horizon = 2.5;
  double dt = 0.05;
};

SpeedProfile plan_speed(const SpeedPlanInput& in, const std::vector<SpeedConstraint>& constraints);
// A profile braking at `decel` from the current speed (the emergency plan).
SpeedProfile brake_profile(double s0, double v0, double decel, double horizon, double dt);

}  // namespace expert
}  // namespace cvla
