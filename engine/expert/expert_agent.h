// `expert`: the privileged rule-based driver, in the spirit of PDM-Lite. It sees the whole
// PrivilegedSnapshot and plans in the engine's plan format, so its plans are the ground truth
// for training and for the critic; engine/controller.h drives the car from that plan.
//
// Each step:
//  1. Route following: the ego's place on the dense route; the path = the route around it,
//     shifted sideways where the lane-shift planner (engine/expert/lane_shift.h) decided to leave
//     the middle of the lane: a nudge inside the lane past an obstacle that sticks into it, the
//     adjacent same-direction lane, the oncoming lane only when the overtake span is clear, a
//     move to the right for oncoming cars cutting in, another lane for an emergency vehicle.
//  2. Target speed: 0.72 x the lane's speed limit, capped within 30 m of a junction (64 km/h),
//     in bends (lateral acceleration) and while overtaking (50 km/h).
//  3. Obstacles for the IDM (PDM-Lite's parameters): leading vehicles, pedestrians and cyclists in
//     the ego's corridor (pedestrians also where their forecast boxes will enter it), red lights
//     (and yellow ones it can stop for), stop signs until served (standing < 0.05 m/s within 3 m
//     of the sign for 0.5 s, then never again for that sign), the entry of a junction while a
//     forecast conflict exists there, a wait point well behind a blocked site. Each obstacle's
//     IDM desired speed is bounded so a comfortable deceleration stops at its minimum gap. The
//     IDM is integrated over 2.5 s: the speed plan.
//  4. Junction check (before entering): the ego going now, rolled out 6 s along its path, against
//     every moving vehicle's forecast with space and time margins; a gap that only a brisk start
//     makes is taken briskly; after waiting, tighter margins and background traffic that brakes
//     for us. Vehicles about to stop at a red light or their own stop sign do not count. While a
//     conflict holds it, it waits just before the first conflict zone (where its path first
//     meets a crossing actor's course; latched per junction, never moved forward) rather than
//     at the entry when that zone lies well inside the junction: the check goes on there.
//  5. Collision forecast: a kinematic bicycle rolls the ego's box along the plan for 2 s at
//     20 Hz against every actor's forecast box (ground-truth futures where present, re-anchored
//     on the current box, sped up for vehicles seen accelerating, plus the heading course of a car
//     leaving its lane; constant velocity without futures). A hit adds a stop before the point of
//     contact and the plan is redone (or, in a junction or when a crossing car would hit our rear,
//     a brisk plan that clears it); after kForecastIterations the plan brakes hard. A follower
//     running into our back is not the ego's to avoid.
//  6. Plan: 20 route points at 1..20 m along the path; 10 speed points = the bicycle rollout of
//     the speed plan at 0.25..2.5 s. Control = PlanController(plan, speed), creeping off.
//
// Settings: ExpertSettings below (`criticvla agents show expert`).
#pragma once
#include <map>
#include <set>
#include <string>

#include "core/agent.h"
#include "engine/controller.h"
#include "engine/expert/expert_config.h"
#include "engine/expert/lane_shift.h"
#include "engine/expert/local_path.h"
#include "engine/expert/speed_planner.h"

namespace cvla {

// The expert's settings (agent.<name>); the initialisers are the defaults.
struct ExpertSettings {
  double speed_cap = 1e9;                           // agent.speed: cap on the cruise target, m/s
  double target_ratio = expert::kTargetSpeedRatio;  // share of the speed limit to cruise at
  bool lane_shift = true;                           // on|off
  bool forecast = true;                             // on|off: the collision forecast
  bool junction_check = true;                       // on|off
  bool trace = false;                               // on|off: one line of ExpertDebug per step on stderr
  static const SettingsDecl<ExpertSettings>& decl();
};

// What the expert decided on its last step (tests, logs, the report).
struct ExpertDebug {
  size_t route_index = 0;
  double route_s = 0.0;
  double target_speed = 0.0;
  std::string limiting;          // "<kind>:<id>" of the constraint that set the first step, or ""
  std::string shift_state;       // none | blocked | nudge | shift_same | shift_oncoming | ev_yield | ev_no_lane
  std::string shift_reason;      // why the candidate shifts were turned down
  std::string forecast_hit;      // actor id of the last forecast hit, or ""
  double forecast_t = 0.0;       // its time (s from now)
  Vec2 forecast_rel = Vec2::Zero();  // the actor in the ego frame at that time
  bool hard_brake = false;       // the forecast ended in the emergency profile
  bool brisk = false;            // planning with the brisk acceleration
  std::string junction_conflict; // actor id that holds the ego before a junction, or ""
  double junction_t = 0.0;       // when (s from now) the conflict would happen
  double junction_wait = 0.0;    // s held at this junction so far
  double creep_ahead = -1.0;     // m from the front to where it waits before the first conflict zone, or -1
  int constraints = 0;
};

class ExpertAgent : public Agent {
 public:
  ExpertAgent();
  std::string name() const override { return "expert"; }
  const SettingsSchema& settings_schema() const override { return ExpertSettings::decl().schema(); }
  Status setup(const AgentContext& ctx) override;
  Result<AgentOutput> step(const SensorFrame& frame, const PrivilegedSnapshot* priv) override;
  bool wants_privileged() const override { return true; }
  const ExpertDebug& debug() const { return debug_; }
  const ExpertSettings& settings() const { return settings_; }

 private:
  void track(const EgoState& ego);

  const DenseRoute* route_ = nullptr;
  ExpertSettings settings_;
  PlanController controller_;
  expert::LaneShiftPlanner shifter_;
  size_t index_ = 0;
  bool tracked_ = false;
  double last_time_ = -1.0;
  std::set<std::string> stops_served_;
  std::map<std::string, double> stop_hold_;  // sign id -> seconds standing at it
  std::map<std::string, std::pair<double, double>> actor_motion_;  // id -> (last speed, accel)
  double junction_wait_ = 0.0;               // s held before the current junction
  bool brisk_ = false;                       // taking a gap / clearing a junction briskly
  double gap_taken_ = -1.0;                  // time a gap at the junction was accepted, or -1
  bool junction_ahead_ = false;              // a junction entry was checked last step
  // The wait point before the first conflict zone of the junction ahead (route s of the ego
  // front; never moves forward once seen, so we never wait in a lane that carried traffic).
  double creep_entry_ = -1.0;                // route s of that junction's entry, or -1
  double creep_front_ = 0.0;                 // route s of the front at the wait point
  bool creep_crossing_ = false;              // the zone's actor crosses our course (not a merge)
  ExpertDebug debug_;
};

}  // namespace cvla
