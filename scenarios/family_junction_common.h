// Shared machinery of the junction (E, F, H) and highway (G) families: deterministic draws, the
// parameter tables, and one data-driven ScenarioHooks implementation that runs the behaviours
// these families are made of (spec sections 3 and 8):
//   - a trigger (route metre), the 240 s ScenarioTimeout, the extra collision test;
//   - B-lights signal overrides and their restore;
//   - a red-light runner / priority violator (emergency class, 60 km/h, checks off, TTA start,
//     placed so that it reaches the conflict point when the ego does);
//   - B-flow scripted streams (U(interval) gaps, constant flow_speed, optionally pre-filled,
//     ignoring everything until the first collision of any of their cars; then the whole flow
//     respects vehicles);
//   - a blocker car that leaves 10 s after the ego comes near;
//   - a highway cut-in (speed-matched ramp car, scripted 2 s lane change at 0.8 v_ego);
//   - watching scripted walkers / cyclists (WorldSetup.scripted, started by the world when the ego
//     comes near their trigger point: see path_trigger) for the end condition;
//   - the background traffic hooks of spec 3 (B-junction takeover, oncoming / route sources off,
//     closed lanes, oncoming clear-out), set at the trigger and undone at the end;
//   - the end condition.
// SUMO actors are created at on_start through libsumo (ids "sc_..."), so their lanes and
// positions are resolved on the compiled network.
#pragma once
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "scenarios/behaviour.h"
#include "scenarios/catalog.h"
#include "scenarios/templates_junction.h"
#include "sim/route_runner.h"

namespace cvla::jx {

// A small deterministic generator (SplitMix64) for geometry and parameter draws, stable on every
// platform (std distributions are not).
class Draws {
 public:
  explicit Draws(uint64_t seed) : s_(seed) {}
  Draws(const ScenarioParams& p, std::string_view purpose);  // from type, variant and seed
  double unit();                                  // [0, 1)
  double uniform(double lo, double hi) { return lo + (hi - lo) * unit(); }
  int pick(int n) { return std::min(n - 1, static_cast<int>(unit() * n)); }
  bool chance(double p) { return unit() < p; }

 private:
  uint64_t s_;
};

// Numeric parameter spec of a "from/to" interval parameter (`<name>_from`, `<name>_to`).
std::vector<ParamSpec> interval_params(const std::string& name, double from_lo, double from_hi, double to_lo,
                                       double to_hi, const std::string& doc);
ParamSpec num_spec(const std::string& name, double lo, double hi, const std::string& doc);
ParamSpec choice_spec(const std::string& name, std::vector<std::string> choices, const std::string& doc);

// The original routes' values (spec section 4) used as defaults, by variant % 5.
struct FlowDefaults {
  double flow_speed[5];
  double from[5];
  double to[5];
};

// Flow parameters of a route: the suite's draws, else the defaults of this variant.
struct FlowParams {
  double speed = 10, gap_lo = 15, gap_hi = 30;
};
FlowParams flow_params(const ScenarioParams& p, const FlowDefaults& d);

// ---------------------------------------------------------------------------------------------
// Behaviour description (plain data, copied into every hooks instance).

enum class LightPlan {
  None,
  EgoGreenOthersRed,   // from the trigger to the end (red-light runner)
  FlowGreenThenBoth,   // B-lights: ego red + flow green 5 s, then ego + flow green, others red
  AllRedThenEgoGreen,  // all red 5 s from the trigger, then ego green, others red
  VanillaGreen,        // ego green from the start; from 5 s after the ego passes 2 m into the
                       // junction all red for 5 s; then the normal program
  VanillaRed,          // all red from the start for `red_time` s, then ego green, others red
};

struct RunnerSpec {  // red-light runner / priority violator
  std::string id = "sc_runner";
  std::vector<std::string> edges;  // entry edge, exit edge
  std::vector<int> lanes = {0};    // SUMO lane indices on the entry edge, in order of preference:
                                   // the first whose path meets the ego route is used
  double upstream = 30.0;          // nominal; it is placed to reach the conflict `tta` s after starting
  double speed = 60.0 / 3.6;
  double tta = 2.2, dist = 12.0;   // TTA trigger
  double remove_past_exit = 10.0;  // removed this far along the exit edge
};

struct FlowSpec {
  std::string prefix;              // vehicle ids "<prefix><n>", starting with "sc_"
  std::vector<std::string> edges;
  int lane = 0;                    // SUMO lane index on the first edge
  std::string vclass = "passenger";
  double source_pos = 0;           // on edges.front(); < 0: from its end
  double sink_pos = 0;             // on edges.back(); < 0: from its end
  double speed = 10, gap_lo = 15, gap_hi = 30;
  bool prefill = false;
  bool prefill_junction = true;    // pre-fill places cars inside junctions too
  // scenario_runner's ActorFlow: the first collision of any car of the flow (with the ego or
  // anything else) turns constant velocity off for every car of it; from then on they, and the
  // cars it spawns later, brake for vehicles and queue (lights and signs still ignored).
  bool switch_on_collision = true;
};

struct BlockerSpec {
  std::string id = "sc_blocker";
  std::string edge;                // empty: the ego route's lane just past its junction
  int lane = 0;
  double pos = 10;                 // front bumper position on the edge
  double near = 13.0;              // the ego within this distance ...
  double leave_after = 10.0;       // ... starts this timer; then the blocker disappears
};

struct CutInSpec {
  std::string id = "sc_cutin";
  std::string start_edge;          // where the car waits (the ramp)
  int start_lane = 0;
  double start_pos = 0;            // front bumper on start_edge
  std::vector<std::string> edges;  // its route (ramp, then the lane beside the ego)
  std::string side_lane;           // SUMO lane id it reaches past the junction ("Hout_0")
  std::string ego_lane;            // the ego's lane there ("Hout_1")
  double target_pos = 10.0;        // it reaches side_lane at this position ...
  // ... when the ego reaches the end of its junction (route metre, from the dense route).
  double delay = 0.3, change = 2.0, settle = 3.0, speed_factor = 0.8;
};

enum class EndKind {
  None,             // the route ends first
  JunctionExit,     // ego `end_extra` m past the route's junction exit (and the runner gone)
  AfterCrossing,    // ego `end_extra` m after every watched walker finished crossing
  AfterWalkStart,   // ego `end_extra` m after the first watched walker started
  FlowEnd,          // ego within 2 m (along its route) of a flow's end point
  BlockerGone,
  CutInDone,
  RouteMetre,       // ego within 2 m of route metre `end_s` (a flow's end point)
};

// What the scenario asks of the background traffic (scenarios/background.h) from its trigger to
// its end.
struct BackgroundPlan {
  bool enabled = true;
  bool junction_clear = false;     // B-junction: delete cars inside the junction, and any entering
  bool clear_ego_entry = false;    // one shot: the ego's entry lanes ahead emptied
  bool freeze_entries = false;     // cars on non-route entries held at 0
  bool entry_sources_off = false;  // junction entry sources off
  bool oncoming_off = false;
  bool route_sources_off = false;
  double extend_exit = 0;          // exit seeding pushed this much further down
  std::vector<std::string> close_lanes;  // SUMO lanes emptied of background for the scenario
  bool clearout = false;           // oncoming clear-out around `clearout_point` when the walkers start
  Vec2 clearout_point = Vec2::Zero();
};

struct ScenarioScript {
  double trigger_s = 5.0;        // route metre where the behaviour starts
  bool timeout = false;          // the 240 s ScenarioTimeout
  bool extra_collision = false;  // VehicleTurningRoutePedestrian's second CollisionTest
  LightPlan lights = LightPlan::None;
  std::string tls = "C";
  std::vector<std::string> ego_edges;   // incoming edges whose links show the ego colour
  std::vector<std::string> flow_edges;  // incoming edges whose links show the flow colour
  double red_time = 8.0;                // VanillaRed
  std::optional<RunnerSpec> runner;
  std::vector<FlowSpec> flows;
  std::optional<BlockerSpec> blocker;
  std::optional<CutInSpec> cutin;
  std::vector<std::string> walkers;     // scripted actor ids to watch
  BackgroundPlan bg;
  EndKind end = EndKind::None;
  double end_extra = 0.0;
  double end_s = 0.0;
  uint64_t seed = 0;                    // gap draws
};

// What the hooks saw, for tests: the key events of the scenario.
struct ScenarioLog {
  bool triggered = false;
  double trigger_time = -1;
  bool runner_started = false, runner_in_junction = false, runner_gone = false;
  double runner_start_time = -1;
  double runner_conflict_s = -1;          // route metre of the conflict point
  double flow_speed = 0;                  // the first flow's speed
  int flow_spawned = 0;                   // cars spawned by the flows (pre-fill included)
  int flow_prefilled = 0;
  std::vector<double> flow_gaps;          // drawn gaps (m), every flow
  // Each spawn at a source after the first: its flow, the gap it had to wait for, and how far
  // the flow's previous car had driven then.
  struct Spawn {
    int flow = 0;
    double gap = 0, driven = 0;
  };
  std::vector<Spawn> flow_spawns;
  int flow_max_alive = 0;
  bool flow_crossed_ego_route = false;    // a flow car was within 1.5 m of the ego route
  // The flow-wide switch: when a flow's first collision happened, its car and what it hit
  // ("ego" or an actor id); the cars each flow spawned after it.
  struct FlowSwitch {
    int flow = 0;
    double time = -1;
    std::string car, other;
  };
  std::vector<FlowSwitch> flow_switches;
  std::vector<std::string> flow_spawned_after_switch;
  bool blocker_present = false, blocker_gone = false;
  double blocker_ego_near_time = -1;
  bool cutin_started = false, cutin_done = false;
  double cutin_min_lateral = 1e9;         // |car - ego lane centre| during the cut-in
  bool cutin_in_ego_lane = false;
  bool walkers_started = false, walkers_done = false;
  std::string ego_light_at_entry;         // colour of the ego's light when it reached the entry
  bool ended = false;
  double end_time = -1;
  std::vector<std::string> errors;
};

class ScriptedScenario : public ScenarioBehaviour {
 public:
  explicit ScriptedScenario(ScenarioScript s, std::shared_ptr<ScenarioLog> log = nullptr);
  ~ScriptedScenario() override;
  Status on_start(World& world, RouteCriteria& criteria) override;
  Status on_tick(World& world, RouteCriteria& criteria) override;
  void on_finish(World& world, RouteCriteria& criteria) override;
  const ScenarioLog& log() const { return *log_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::shared_ptr<ScenarioLog> log_;
};

// Fills r.make_hooks: the route's background traffic (scenarios/behaviour.h make_route_hooks)
// composed with a ScriptedScenario running `s`.
void attach_script(RouteDefinition& r, const ScenarioParams& p, ScenarioScript s);
// The ScriptedScenario inside hooks made by attach_script (nullptr for other hooks).
ScriptedScenario* scripted_scenario(ScenarioHooks* hooks);

// ---------------------------------------------------------------------------------------------
// Builder helpers.

// A definition with meta (suite, index, "<Type>_<variant>"), weather and description filled.
RouteDefinition base_definition(const ScenarioParams& p, const std::string& type, const std::string& description);

// `length` and `turn` (the route's metres and net turn in degrees, negative = left): the suite
// generator copies the original route's values into these (scenarios/suite_file.h).
std::vector<ParamSpec> geometry_params(double len_lo, double len_hi, double turn_lo, double turn_hi);
// The seed of a route's behaviour draws (flow gaps): its suite seed and its run seed.
uint64_t behaviour_seed(const ScenarioParams& p);
// The original b2d220 route of this type and variant (variant % 5): its length and turn.
struct RouteShape {
  double length = 80;
  double turn = 0;
};
RouteShape route_shape(const ScenarioParams& p);
// 'L', 'S' or 'R' for a net turn (|turn| < 20: straight).
char move_of_turn(double turn);

// A junction route planned from the drawn length and turn: the exit arm points along the turn,
// the exit road makes up the length.
struct JunctionPlan {
  JunctionTemplateParams tp;
  char move = 'S';
  int lane = 0;  // ego driving lane
  double trigger_s = 5, entry_s = 23, exit_len = 28;
  std::string exit;  // exit arm
};
// `lanes` 0 = draw; `four_arms` false = J-T (S, W, E); `approach` = entry metre range.
JunctionPlan plan_junction(const ScenarioParams& p, Draws& g, char move, double turn, double length, int lanes,
                           bool four_arms, const std::string& control, double bike = 0.0, double entry_lo = 20.0,
                           double entry_hi = 26.0, double sidewalk = 2.0);

// Junction geometry drawn for a route: `lanes` (0 = draw 1 or 2), lane width 3.2-3.6 m, a radius
// that leaves room for the corners (chord 18-36 m), the N/W/E arms tilted by up to 6 degrees; three
// arms (S, W, E) when `four_arms` is false.
JunctionTemplateParams draw_junction(Draws& g, int lanes, bool four_arms, const std::string& control,
                                     double bike = 0.0, double sidewalk = 2.0);
// The exit arm of an ego movement from S: 'L' -> W, 'S' -> N, 'R' -> E.
std::string exit_arm(char move);
// The ego's driving lane for a movement: left turns from the leftmost, right from the rightmost,
// straight from a drawn one.
int ego_lane_for(char move, int lanes, Draws& g);
// 'L' / 'S' / 'R' as a word for descriptions.
const char* move_name(char move);

// Network and ego route of a junction movement: from arm `from` to arm `to` on driving lane
// `ego_lane`, the junction entry at route metre `entry_s`, `exit_len` metres of exit road.
void set_junction_route(WorldSetup& s, const JunctionTemplateParams& tp, const std::string& from,
                        const std::string& to, int ego_lane, double entry_s, double exit_len);


// A distance trigger standing in for a TTA trigger "TTA < tta s or d < dist m" at route metre
// `s_conflict` for a scripted actor (the world starts those by the ego's distance to a point only).
// The actor starts when the ego reaches route metre s_conflict - D, D = max(dist, tta * v) with v
// the speed an ego has there after starting from rest at the route start (2 m/s^2 up to
// kDesignSpeed): the TTA rule for a car driving the route at that speed profile. The point stands
// on the route `radius` metres past that metre, so the ego enters its circle at the metre itself.
constexpr double kDesignSpeed = 8.0, kDesignAccel = 2.0, kTriggerRadius = 2.0;
struct PathTrigger {
  Vec2 point = Vec2::Zero();
  double radius = kTriggerRadius;
  double route_s = 0;  // route metre of the trigger
  double speed = 0;    // design speed there
};
PathTrigger path_trigger(const Polyline& route, double s_conflict, double tta, double dist, double delay = 0.0);

// A scripted walker or cyclist crossing a road (WorldSetup.scripted) from `from` to `to`, started
// by `trigger`, removed at the end of its path.
ScriptedActorSpec crossing_actor(const std::string& id, bool bicycle, Vec2 from, Vec2 to, double speed,
                                 const PathTrigger& trigger);

}  // namespace cvla::jx
