// Bench2Drive's route criteria (scenario_runner atomic_criteria.py as B2D ships it) over plain
// core types: route completion, outside route lanes, collisions, red lights, stop signs,
// minimum speed, in-route deviation, agent blocked, the route timeout, and the scenario-level
// tests (yield to emergency vehicle, scenario timeout, the extra collision test).
// Rules: /work/shared/spec/bench2drive_scoring.md sections 1-4, 8, 9.
#pragma once
#include <optional>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/lane_map.h"
#include "core/route.h"
#include "core/scene.h"

namespace cvla {

// Every Bench2Drive number the criteria and the score use, in one place.
namespace b2d {
constexpr double kStepSeconds = 0.05;  // fixed simulator step (20 Hz)
constexpr int kTickCap = 4000;         // the route aborts on tick 4001 ("TickRuntime")
// Route completion (RouteCompletionTest)
constexpr int kRcWindow = 2;                   // candidates index..index+2 per tick
constexpr double kRcSuccessPercent = 99.0;     // RC must exceed this ...
constexpr double kRcSuccessDistance = 10.0;    // ... and the ego be closer than this to the end
constexpr int kRcDigits = 2;
// Outside route lanes (OutsideRouteLanesTest)
constexpr double kAllowedOutDistance = 0.5;    // m beyond half the lane width
constexpr double kMaxVehicleAngleDeg = 120.0;  // after a junction: ego vs lane heading
constexpr double kMaxWaypointAngleDeg = 150.0; // lane heading jump that toggles wrong-lane
constexpr int kOutsideLanesWindow = 3;
// Collision (CollisionTest)
constexpr double kCollisionRadius = 5.0;       // m: a new hit this close to the last is ignored
constexpr double kCollisionMemory = 5.0;       // s: the same actor is ignored this long
constexpr double kCollisionMinSpeed = 0.1;     // m/s: slower contacts are not the ego's fault
// Red light (RunningRedLightTest)
constexpr double kRedLightDistance = 15.0;     // m from the trigger-volume centre
constexpr double kTailNearFactor = 0.8;        // tail-near point: 0.8 half-lengths behind
constexpr double kTailFarExtra = 1.0;          // tail-far point: half-length + 1 m behind
constexpr double kStopLineHalfWidth = 0.6;     // stop line reaches 0.6 lane widths each side
// Stop sign (RunningStopTest)
constexpr double kStopProximity = 4.0;         // m, trigger centre to the ego's lane point
constexpr double kStopSpeed = 0.1;             // m/s, below counts as stopped
constexpr double kStopWaypointStep = 0.5;      // m between the look-ahead lane points
constexpr int kStopLookaheadPoints = 8;        // int(4.0 / 0.5)
constexpr double kStopBoxFactor = 1.2;         // trigger extents are enlarged by this
constexpr double kStopBackwardsDot = -0.17;    // about 100 degrees
// Minimum speed (MinimumSpeedRouteTest)
constexpr int kMinSpeedCheckpoints = 20;
constexpr int kMinSpeedWindow = 2;
constexpr double kMinSpeedFinalProgress = 0.95;  // final checkpoint only beyond this fraction
constexpr double kMinSpeedNoData = 100.0;        // value of a checkpoint without background data
constexpr double kEfficiencyMaxValue = 1000.0;   // the efficiency tool drops larger values
// In route (InRouteTest)
constexpr double kOffRouteMax = 30.0;          // m: deviated at once
constexpr double kOffRouteSafe = 15.0;         // m: offroad_min = max / 2
constexpr double kOffRouteMaxPercent = 30.0;   // % of the route driven unsafe
constexpr int kInRouteWindow = 5;
// Agent blocked (ActorBlockedTest)
constexpr double kBlockedMinSpeed = 0.1;       // m/s
constexpr double kBlockedMaxTime = 60.0;       // s (B2D; 180 upstream)
// Route timeout (RouteTimeoutBehavior)
constexpr double kRouteTimeoutMin = 300.0;     // s initial budget
constexpr double kRouteTimeoutSpeedPercent = 10.0;  // each metre gets the time at 10 % of the limit
constexpr int kRouteTimeoutWindow = 3;
// Scenario timeout (ScenarioTimeout behaviour)
constexpr double kScenarioTimeout = 240.0;     // s
// Penalty factors (statistics_manager.py PENALTY_VALUE_DICT)
constexpr double kPenaltyPedestrian = 0.5;
constexpr double kPenaltyVehicle = 0.6;
constexpr double kPenaltyLayout = 0.65;
constexpr double kPenaltyRedLight = 0.7;
constexpr double kPenaltyStopSign = 0.8;
constexpr double kPenaltyScenarioTimeout = 0.7;
constexpr double kPenaltyYieldEmergency = 0.7;
constexpr int kScoreDigits = 6;                // score_route / score_penalty / score_composed
constexpr int kMetaDigits = 3;                 // route_length, durations
}  // namespace b2d

// A new ego contact this tick; other_id "0" = environment geometry.
struct EgoContact {
  std::string other_id;
  std::string type_id;
};

// Everything the criteria read on one tick (the state of this frame).
struct CriteriaTick {
  int tick = 0;            // 1-based tick counter of the route
  double game_time = 0.0;  // seconds; 0.05 after the first tick
  EgoState ego;
  std::vector<EgoContact> contacts;
  std::vector<TrafficLightState> lights;
  std::vector<StopSign> stop_signs;
  int background_count = 0;            // vehicles with role background in the world this tick
  double background_mean_speed = 0.0;  // their mean speed, m/s
  double speed_limit = 13.89;          // ego's current lane limit, m/s
};

// In the order of kInfractionKeys (core/infractions.h): json_key() indexes it.
enum class InfractionKind {
  CollisionLayout,
  CollisionPedestrian,
  CollisionVehicle,
  RedLight,
  StopSign,
  OutsideRouteLanes,
  MinSpeed,
  YieldEmergency,
  ScenarioTimeout,
  RouteDeviation,
  VehicleBlocked,
  RouteTimeout
};
constexpr int kInfractionKinds = 12;
// The 12 infraction list keys of spec 5.1 ("collisions_layout", ...), in the list order.
const char* json_key(InfractionKind k);
// All kinds in the JSON list order.
const std::vector<InfractionKind>& all_infraction_kinds();
std::optional<InfractionKind> infraction_kind_from_key(const std::string& key);

struct InfractionEvent {
  InfractionKind kind = InfractionKind::CollisionLayout;
  double time = 0.0;  // game time of the event (outside lanes: of its last update)
  Vec2 where = Vec2::Zero();
  std::string message;
  std::string other_id;  // collisions: other actor; red light / stop: light or sign id
  double value = 0;      // min speed: checkpoint %; outside lanes: unrounded % of route covered
  int source = 0;        // 0 = a route criterion, 1 = a scenario-level criterion
};

enum class RouteEnd {
  Running,
  Completed,
  Deviated,
  Blocked,
  RouteTimeout,
  TickCap,
  AgentCrashed,
  SimulationCrashed,
  AgentSetupFailed
};
const char* to_string(RouteEnd e);  // "running", "completed", "deviated", ...
std::optional<RouteEnd> route_end_from_string(const std::string& s);

// ---------------------------------------------------------------------------------------------
// The individual criteria. RouteCriteria runs them; they are public so they can be tested alone.

// CollisionTest (spec 3.1): one instance per tester; the memory is per instance.
class CollisionTest {
 public:
  // Forgets the remembered location / id, then handles this tick's contacts in order.
  void tick(const CriteriaTick& t, int source, std::vector<InfractionEvent>& out);

 private:
  std::optional<std::string> last_id_;
  std::optional<Vec2> last_location_;
  double last_time_ = 0.0;
};

// Classification of a collision partner's type_id; nullopt = no event (unknown type).
std::optional<InfractionKind> classify_collision(const std::string& type_id);

// RouteCompletionTest (spec 2.2).
class RouteCompletionTest {
 public:
  explicit RouteCompletionTest(const DenseRoute& route);
  void tick(const DenseRoute& route, const Vec2& ego);
  double value() const { return value_; }
  int index() const { return index_; }
  bool succeeded() const { return success_; }
  // True from the tick after the success: the tick on which B2D's tree reports SUCCESS.
  bool reported() const { return reported_; }

 private:
  std::vector<double> pct_;
  int index_ = 0;
  double value_ = 0.0;
  bool success_ = false, reported_ = false;
};

// OutsideRouteLanesTest (spec 3.2).
class OutsideRouteLanesTest {
 public:
  // The last waypoint starts as the lane under dense point 0 (where the ego spawns).
  OutsideRouteLanesTest(const DenseRoute& route, const LaneMap& map);
  void tick(const DenseRoute& route, const LaneMap& map, const CriteriaTick& t,
            std::vector<InfractionEvent>& out);
  void set_wrong_lane_check(bool enabled) { wrong_direction_active_ = enabled; }
  bool wrong_lane_check() const { return wrong_direction_active_; }
  bool outside_lane() const { return outside_lane_; }
  bool wrong_lane() const { return wrong_lane_; }
  double total_distance() const { return total_; }
  double wrong_distance() const { return wrong_; }
  double percentage() const { return total_ > 0 ? wrong_ / total_ * 100.0 : 0.0; }

 private:
  int current_index_ = 0;
  bool outside_lane_ = false, wrong_lane_ = false, wrong_direction_active_ = true;
  int last_lane_ = -1;  // -1 = none yet (B2D's None road/lane)
  double last_wp_heading_ = 0.0;
  bool last_wp_junction_ = false;
  double total_ = 0.0, wrong_ = 0.0;
  int event_ = -1;  // index of the single event in `out`, once created
};

// RunningRedLightTest (spec 3.3).
class RunningRedLightTest {
 public:
  void tick(const LaneMap& map, const CriteriaTick& t, std::vector<InfractionEvent>& out);

 private:
  std::optional<std::string> last_red_light_id_;
};

// RunningStopTest (spec 3.4).
class RunningStopTest {
 public:
  void tick(const LaneMap& map, const CriteriaTick& t, std::vector<InfractionEvent>& out);
  // The ego's lane point and up to 8 points 0.5 m further along the lane (stops at its end).
  static std::vector<Vec2> lane_points(const LaneMap& map, const Vec2& ego, Vec2* lane_forward);
  static bool affected(const std::vector<Vec2>& pts, const StopSign& s);
  const std::optional<StopSign>& target() const { return target_; }
  bool stop_completed() const { return stop_completed_; }

 private:
  std::optional<StopSign> target_;
  bool stop_completed_ = false;
  std::optional<std::string> last_failed_stop_;
};

// MinimumSpeedRouteTest (spec 3.7), 20 checkpoints, every checkpoint recorded (B2D).
class MinimumSpeedRouteTest {
 public:
  explicit MinimumSpeedRouteTest(const DenseRoute& route,
                                 int checkpoints = b2d::kMinSpeedCheckpoints);
  void tick(const DenseRoute& route, const CriteriaTick& t, std::vector<InfractionEvent>& out);
  // Route end: the final checkpoint when progress > 95 %.
  void terminate(const DenseRoute& route, const CriteriaTick& last,
                 std::vector<InfractionEvent>& out);
  const std::vector<double>& values() const { return values_; }
  int index() const { return index_; }

 private:
  void close_checkpoint(const CriteriaTick& t, std::vector<InfractionEvent>& out);
  double checkpoint_dist_ = 0.0;
  double mean_speed_ = 0.0, actor_speed_ = 0.0;
  int speed_points_ = 0;
  double current_dist_ = 0.0;
  int index_ = 0;
  std::vector<double> values_;
};

// InRouteTest (spec 3.5).
class InRouteTest {
 public:
  void tick(const DenseRoute& route, const CriteriaTick& t, std::vector<InfractionEvent>& out);
  bool failed() const { return failed_; }
  int index() const { return current_index_; }
  double out_route_distance() const { return out_route_distance_; }

 private:
  int current_index_ = 0;
  double out_route_distance_ = 0.0;
  bool in_safe_route_ = true;
  bool failed_ = false;
};

// ActorBlockedTest (spec 3.6), 0.1 m/s for 60 s.
class ActorBlockedTest {
 public:
  void tick(const CriteriaTick& t, std::vector<InfractionEvent>& out);
  // The AC_SwitchActorBlockedTest blackboard switch: sets the state and t_ok = now.
  void set_active(bool active, double now);
  bool active() const { return active_; }
  bool failed() const { return failed_; }

 private:
  bool active_ = true;
  double t_ok_ = 0.0;  // 0 = not set (B2D tests the value's truthiness)
  bool failed_ = false;
};

// RouteTimeoutBehavior (spec 1): 300 s plus each metre at 10 % of the lane's speed limit.
class RouteTimeout {
 public:
  void tick(const DenseRoute& route, const CriteriaTick& t, std::vector<InfractionEvent>& out);
  bool fired() const { return fired_; }
  double budget() const { return timeout_value_; }

 private:
  std::optional<double> start_time_;
  double timeout_value_ = b2d::kRouteTimeoutMin;
  int current_index_ = 0;
  bool fired_ = false;
};

// ---------------------------------------------------------------------------------------------

class RouteCriteria {
 public:
  // The route is copied; the map must outlive the criteria (copies share it).
  RouteCriteria(const DenseRoute& route, const LaneMap& map);

  // Updates every route-level criterion in the order of spec 3, then the scenario-level ones
  // and the route timeout. Does nothing once the route has ended or finish() was called.
  void tick(const CriteriaTick& t);
  // Running until completion success (reported the tick after it is reached, as in B2D),
  // deviation, blocked or route timeout; after finish() the reason given there if none of these.
  RouteEnd end() const { return end_; }

  // Scenario hooks.
  void set_wrong_lane_check(bool enabled);            // AC_SwitchWrongDirectionTest
  void set_blocked_check(bool enabled, double now);   // AC_SwitchActorBlockedTest; t_ok = now
  void start_scenario_timeout(double now, double limit_s = b2d::kScenarioTimeout);
  void stop_scenario_timeout(double now);
  bool scenario_timeout_running() const { return st_active_; }
  bool scenario_timeout_fired() const { return st_fired_; }  // the scenario should end now
  void start_ev_test();
  void ev_status(bool ego_ahead_of_ev);
  void stop_ev_test(double now, Vec2 where);
  void start_extra_collision_test();
  void stop_extra_collision_test();

  // Ends the route: closes the final min-speed checkpoint (> 95 %), terminates an open EV test,
  // scenario timeout and extra collision test. Only the first call has an effect.
  void finish(RouteEnd reason, double game_time);
  bool finished() const { return finished_; }

  double route_completion() const { return rc_.value(); }  // 0..100, 2 dp; exactly 100 on success
  bool completion_reached() const { return rc_.succeeded(); }
  int route_index() const { return rc_.index(); }  // furthest passed dense point (RC's index)
  const std::vector<InfractionEvent>& events() const { return events_; }
  double outside_lanes_percentage() const { return outside_.percentage(); }
  std::vector<double> min_speed_values() const { return min_speed_.values(); }
  const DenseRoute& route() const { return route_; }
  int ticks() const { return last_.tick; }
  double game_time() const { return last_.game_time; }
  double route_timeout_budget() const { return route_timeout_.budget(); }
  const OutsideRouteLanesTest& outside_lanes() const { return outside_; }
  const RunningStopTest& stop_test() const { return stop_; }

 private:
  DenseRoute route_;
  const LaneMap* map_;
  RouteCompletionTest rc_;
  OutsideRouteLanesTest outside_;
  CollisionTest collision_;
  RunningRedLightTest red_light_;
  RunningStopTest stop_;
  MinimumSpeedRouteTest min_speed_;
  InRouteTest in_route_;
  ActorBlockedTest blocked_;
  RouteTimeout route_timeout_;
  // Scenario-level criteria.
  std::optional<CollisionTest> extra_collision_;
  bool st_active_ = false, st_fired_ = false;
  double st_start_ = 0.0, st_limit_ = b2d::kScenarioTimeout;
  enum class EvStatus { None, Init, Failure, Success };
  EvStatus ev_ = EvStatus::None;

  std::vector<InfractionEvent> events_;
  CriteriaTick last_;  // the last tick seen (position and time for end-of-route events)
  RouteEnd end_ = RouteEnd::Running;
  bool finished_ = false;
};

}  // namespace cvla
