// The critic reasoning creator (CriticDrive): the four-step risk analysis of a rough action A0
// against the expert action A* and the privileged scene, the hierarchical action suggestions, the
// canonical critique text, the detail block and Q(A). The contract is
// ../shared/spec/criticdrive.md; every threshold is in constants.h.
//
// Everything here is in the ego frame at the current instant (x forward, y left, metres, seconds).
// annotate() allocates nothing once `out` has been used before (its strings keep their capacity).
#pragma once
#include <array>
#include <limits>
#include <string>
#include <vector>

#include "core/lane_map.h"
#include "core/scene.h"
#include "engine/criticdrive/constants.h"
#include "engine/criticdrive/kinematics.h"
#include "engine/criticdrive/zones.h"

namespace cvla::criticdrive {

// ---------------------------------------------------------------- input

enum class ActorClass { Vehicle, Pedestrian, Bicycle, Static };
const char* to_string(ActorClass c);  // "vehicle", "pedestrian", "bicycle", "static"
bool parse_actor_class(const std::string& s, ActorClass* out);

struct CriticActor {
  std::string id;
  ActorClass cls = ActorClass::Vehicle;
  bool dynamic = true;  // a dynamic participant (not parked, not a prop, not static)
  double half_length = 2.25, half_width = 0.95;
  PoseAt now;                                // t = 0
  std::array<PoseAt, kSpeedPoints> future;  // t = 0.25 s .. 2.5 s (the simulator's ground truth)
};

enum class LightColor { None, Red, Yellow, Green };
const char* to_string(LightColor c);  // "none", "red", "yellow", "green"

struct CriticInput {
  Plan rough;   // A0
  Plan expert;  // A*
  double ego_speed = 0.0;  // m/s now
  double ego_half_length = 2.45, ego_half_width = 0.93;
  double wheelbase = 2.9;
  double speed_limit = 13.89;  // m/s on the ego's lane
  std::vector<CriticActor> actors;
  LightColor traffic_light = LightColor::None;  // the light governing the ego's lane ahead
  bool stop_sign = false;                       // an active, not yet served stop sign ahead
  Weather weather;
  // Optional: the lane map for the rule-violation flag, and the ego's pose in the map's frame.
  const LaneMap* lanes = nullptr;
  Pose2 lane_pose;
};

// What a world adds that the snapshot itself does not know: the stop signs the ego has served.
struct SnapshotContext {
  std::vector<std::string> served_stop_signs;
};

// The critic's input from a privileged snapshot (world frame) and the two plans (ego frame):
// actors within kActorRange, transformed into the ego frame (future boxes from the snapshot, or
// constant velocity when it has none); the colour of the first traffic-light stop line the expert
// route (extended straight to kSignalLookahead) crosses in its direction; a stop sign whose
// trigger box (scaled kStopTriggerScale) that route passes through and that is not served; speed
// limit, weather and lanes from the snapshot.
CriticInput input_from_snapshot(const PrivilegedSnapshot& snap, const Plan& rough, const Plan& expert,
                                const SnapshotContext& ctx = SnapshotContext());

// ---------------------------------------------------------------- output

enum class Topology { Straight, LeftTurn, RightTurn, LaneChangeLeft, LaneChangeRight };
enum class Intent { Accelerating, Decelerating, Maintaining, BrakingToStop };
enum class Side { Left, Right };
const char* to_string(Topology t);  // "straight", "left_turn", "right_turn", "lane_change_left", ...
const char* to_string(Intent i);    // "accelerating", "decelerating", "maintaining", "braking_to_stop"
const char* to_string(Side s);      // "left", "right"

// The six reported risks, in the contract's order.
enum RiskIndex { kCollision = 0, kSpeed, kDirection, kPedestrian, kStopSign, kTrafficLight, kRiskCount };
const char* risk_name(int i);  // "collision", "speed", "direction", "pedestrian", "stop_sign", "traffic_light"

struct LateralDetail {
  double heading_rough_deg = 0, heading_expert_deg = 0, angle_deg = 0;
  bool angle_risk = false;
  double max_cte = 0;  // m
  int max_cte_index = 0;  // rough route point (0-based)
  bool offset_risk = false;
  Topology topology_rough = Topology::Straight, topology_expert = Topology::Straight;
  double turn_rough_deg = 0, turn_expert_deg = 0;  // total heading change
  double lateral_rough = 0, lateral_expert = 0;    // final lateral displacement, m
  bool topology_risk = false;
  double offset_mean = 0;  // mean signed offset of the last 5 rough points (left positive)
  Side offset_side = Side::Left;
};

struct LongitudinalDetail {
  double speed_now = 0, speed_limit = 0;
  bool limit_risk = false;
  std::array<double, kSpeedPoints> v_rough{}, v_expert{};
  double avg_rough = 0, avg_expert = 0, avg_rel = 0, avg_abs = 0;
  bool avg_risk = false;
  double future_rough = 0, future_expert = 0, future_rel = 0, future_abs = 0;
  bool future_risk = false;
  double slope_rough = 0, slope_expert = 0;  // weighted least-squares, m/s^2
  Intent intent_rough = Intent::Maintaining, intent_expert = Intent::Maintaining;
  bool intent_risk = false;
};

struct CollisionDetail {
  bool hit = false;
  int actor = -1;  // index into CriticInput::actors
  int step = -1;   // speed-waypoint index 0..9 (time = 0.25 (step + 1))
  double time = 0.0;
  double distance_now = 0.0;  // ego centre to actor centre at t = 0
  int box_tests = 0;          // pairs that passed the bounding-circle early-out
  int pairs = 0;              // pairs considered
  std::array<PoseAt, kSpeedPoints> ego;  // the bicycle rollout at the waypoint instants
};

struct EnvironmentDetail {
  double nearest_pedestrian = std::numeric_limits<double>::infinity();  // m now, inf if none
  int pedestrian_actor = -1;
  int dynamic_participants = 0;
  bool rain = false, fog = false, night = false, wet = false;
  bool lanes_checked = false;  // a lane map was given
  int violation_index = -1;    // first rough route point in a forbidden zone
  ZoneKind violation_zone = ZoneKind::OppositeLane;
};

struct Critique {
  std::array<bool, kRiskCount> risks{};
  bool complex = false, adverse = false, rule_violation = false;
  std::string longitudinal;  // e.g. "reduce speed from 7.4 m/s to 3.5 m/s"
  std::string lateral;       // e.g. "maintain direction"
  std::string text;          // the canonical two-line critique (no trailing newline)
  double q = 1.0;            // fraction of the six risks not triggered
  LateralDetail lat;
  LongitudinalDetail lon;
  CollisionDetail col;
  EnvironmentDetail env;
};

// The four steps, the suggestions, the text and Q(A). Inputs must be finite (annotate_io checks).
void annotate(const CriticInput& in, Critique* out);
inline Critique annotate(const CriticInput& in) {
  Critique c;
  annotate(in, &c);
  return c;
}

// The detail block as human-readable lines (for --format text and reports).
std::string detail_text(const CriticInput& in, const Critique& c);

// ---------------------------------------------------------------- the steps, for tests and tools

// Heading (radians) of a route: direction from the origin to the mean of its last k points.
double route_heading(const std::array<Vec2, kRoutePoints>& route);
// Topology of a route: total heading change from the ego heading (+x) over origin, p1..p20, and
// the final lateral displacement (y of p20).
Topology classify_topology(const std::array<Vec2, kRoutePoints>& route, double* turn_deg = nullptr,
                           double* lateral = nullptr);
// Weighted least-squares slope (w_k = k) of v_1..v_10 over t_k = 0.25 k, and the intent class.
double intent_slope(const std::array<double, kSpeedPoints>& v);
Intent classify_intent(const std::array<double, kSpeedPoints>& v, double current_speed, double* slope = nullptr);
// Step 3 alone: the rollout of `action` and the first overlapping (instant, actor).
void check_collisions(const CriticInput& in, const Plan& action, CollisionDetail* out);
// The ego's box at waypoint index k of a collision rollout.
inline OrientedBox ego_box(const CriticInput& in, const CollisionDetail& c, int k) {
  return {c.ego[k].p, c.ego[k].yaw, in.ego_half_length, in.ego_half_width};
}
inline OrientedBox actor_box(const CriticActor& a, int k) {
  return {a.future[k].p, a.future[k].yaw, a.half_length, a.half_width};
}

}  // namespace cvla::criticdrive
