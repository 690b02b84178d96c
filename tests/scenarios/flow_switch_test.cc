// The B-flow switch (spec bench2drive_scenarios.md section 3, scenario_runner's ActorFlow): the
// first collision of any car of a flow, with the ego or anything else, turns constant velocity
// off for the whole flow; its cars then brake for vehicles and queue, and cars it spawns later
// respect vehicles from the start. A flow that touches nothing keeps its constant speed.
// Real SUMO, Box2D and background traffic; the ego is the cruise agent told where to stop.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <libsumo/libsumo.h>

#include <algorithm>
#include <map>
#include <set>
#include <string>

#include "scenarios/catalog.h"
#include "scenarios/family_junction_common.h"
#include "sim/world.h"
#include "tests/scenarios/scripted_drive.h"
#include "tests/scenarios/type_route.h"

using namespace cvla;
using cvla::testing::drive;
using cvla::testing::Outcome;
using cvla::testing::Watch;

namespace {

RouteDefinition build(const std::string& type, int variant, uint64_t seed = 0) {
  return cvla::testing::type_route(type, variant, seed);
}

bool is_flow_car(const std::string& id) { return id.rfind("sc_flow", 0) == 0 || id.rfind("sc_bike", 0) == 0; }

int speed_mode(const std::string& id) {
  try {
    return libsumo::Vehicle::getSpeedMode(id);
  } catch (const std::exception&) {
    return -1;
  }
}

// The first route metre a flow car comes within 1 m of, the ego standing well before the junction.
double conflict_metre(RouteDefinition d) {
  d.default_settings["agent.stop_before_junction"] = "8";
  double s = -1;
  drive(d, [&](const World& w, const jx::ScenarioLog&, std::map<std::string, double>&) {
    for (const auto& a : w.actors()) {
      if (!is_flow_car(a.id)) continue;
      auto pr = w.route().polyline().project(a.box.center);
      if (pr.distance < 1.0 && (s < 0 || pr.s < s)) s = pr.s;
    }
  }, 900);
  return s;
}

// What the flow did around an ego standing across its path.
struct FlowSeen {
  std::set<std::string> touched_ego;          // flow cars in contact with the ego
  std::map<std::string, int> mode_after;      // cars spawned after the switch: their speed mode
  std::set<std::string> stood_after;          // ... those that came to a stop
  int overlaps_after = 0;                     // flow car boxes overlapping after the switch
  int standing_at_end = 0;                    // flow cars standing within 40 m of the ego at the end
  int constant_mode = 0, other_mode = 0;      // speed modes seen on flow cars (no switch runs)
  std::set<std::string> seen;
};

Watch flow_watch(FlowSeen& f) {
  return [&f](const World& w, const jx::ScenarioLog& log, std::map<std::string, double>&) {
    for (const auto& c : w.contacts())
      if (is_flow_car(c.other_id)) f.touched_ego.insert(c.other_id);
    const bool switched = !log.flow_switches.empty();
    std::vector<const ActorState*> cars;
    for (const auto& a : w.actors())
      if (is_flow_car(a.id)) cars.push_back(&a);
    f.standing_at_end = 0;
    for (const ActorState* a : cars) {
      f.seen.insert(a->id);
      const int mode = speed_mode(a->id);
      if (mode >= 0) (mode == 0 ? f.constant_mode : f.other_mode)++;
      const auto& late = log.flow_spawned_after_switch;
      if (std::find(late.begin(), late.end(), a->id) != late.end()) {
        f.mode_after[a->id] = mode;
        if (a->speed < 0.3) f.stood_after.insert(a->id);
      }
      if (a->speed < 0.3 && (a->box.center - w.ego().position).norm() < 40.0) ++f.standing_at_end;
    }
    if (!switched) return;
    for (size_t i = 0; i < cars.size(); ++i)
      for (size_t j = i + 1; j < cars.size(); ++j) f.overlaps_after += boxes_overlap(cars[i]->box, cars[j]->box);
  };
}

// A flow whose first car hits a stopped ego: that car is the only one to touch it, the whole flow
// switches and queues behind the ego without touching itself, and cars spawned afterwards respect
// vehicles from the start.
void expect_switch_and_queue(const std::string& type) {
  RouteDefinition d = build(type, 0);
  const double s = conflict_metre(d);
  ASSERT_GT(s, 0) << type << ": the flow never reached the ego route";
  d.default_settings["agent.stop_at"] = std::to_string(s + 1.0);
  FlowSeen f;
  Outcome o = drive(d, flow_watch(f), 1600);
  ASSERT_EQ(o.log.flow_switches.size(), 1u) << type;
  const auto& sw = o.log.flow_switches[0];
  EXPECT_EQ(sw.other, "ego") << type;
  EXPECT_EQ(f.touched_ego, std::set<std::string>{sw.car}) << type << ": a second flow car touched the ego";
  EXPECT_EQ(f.overlaps_after, 0) << type;
  EXPECT_GE(f.standing_at_end, 2) << type << ": the flow does not queue behind the ego";
  ASSERT_FALSE(f.mode_after.empty()) << type << ": nothing spawned after the switch";
  for (const auto& [id, mode] : f.mode_after) EXPECT_NE(mode, 0) << type << " " << id;
  EXPECT_FALSE(f.stood_after.empty()) << type << ": no car spawned after the switch joined the queue";
}

}  // namespace

TEST(FlowSwitch, LeftTurnEnterFlowQueuesBehindAStoppedEgo) {
  expect_switch_and_queue("NonSignalizedJunctionLeftTurnEnterFlow");
}

TEST(FlowSwitch, BicycleFlowQueuesBehindAStoppedEgo) { expect_switch_and_queue("CrossingBicycleFlow"); }

// The other side of the rule: an ego that stays out of the flow's way leaves it at constant speed.
TEST(FlowSwitch, AFlowThatTouchesNothingKeepsItsConstantVelocity) {
  RouteDefinition d = build("NonSignalizedJunctionLeftTurnEnterFlow", 0);
  d.default_settings["agent.stop_before_junction"] = "8";
  FlowSeen f;
  Outcome o = drive(d, flow_watch(f), 1200);
  EXPECT_TRUE(o.log.flow_switches.empty());
  EXPECT_TRUE(f.touched_ego.empty());
  EXPECT_GE(f.seen.size(), 3u);
  EXPECT_GT(f.constant_mode, 0);
  EXPECT_EQ(f.other_mode, 0);
  EXPECT_TRUE(o.log.flow_spawned_after_switch.empty());
}

// A collision with anything, not only the ego, switches a flow: two streams crossing the junction
// at constant velocity run into each other, and each switches on its own car's collision.
TEST(FlowSwitch, ACollisionBetweenTwoFlowsSwitchesBoth) {
  const std::string type = "NonSignalizedJunctionLeftTurnEnterFlow";
  RouteDefinition d = build(type, 0);
  ScenarioParams p;
  p.type = type;
  jx::ScenarioScript sc;
  sc.trigger_s = 0.0;  // at once: the ego stands at the route start
  for (const char* fw : {"N", "W"}) {
    jx::FlowSpec f;
    f.prefix = fmt::format("sc_flow_{}_", fw);
    f.edges = std::string(fw) == "N" ? std::vector<std::string>{"Nin", "Sout"} : std::vector<std::string>{"Win", "Eout"};
    f.lane = 1;  // SUMO lane 0 is the sidewalk
    f.source_pos = -25.0;
    f.sink_pos = 20.0;
    f.speed = 9.0;
    f.gap_lo = 12.0;
    f.gap_hi = 16.0;
    sc.flows.push_back(f);
  }
  sc.bg.enabled = false;
  jx::attach_script(d, p, sc);
  d.default_settings["agent.speed"] = "0";
  FlowSeen f;
  Outcome o = drive(d, flow_watch(f), 1200);
  ASSERT_EQ(o.log.flow_switches.size(), 2u) << o.rec.status() << " " << o.rec.agent_stats["error"];
  std::set<int> flows;
  for (const auto& sw : o.log.flow_switches) {
    flows.insert(sw.flow);
    EXPECT_TRUE(is_flow_car(sw.other)) << sw.other;
    EXPECT_NE(sw.car.substr(0, 10), sw.other.substr(0, 10)) << "a car of the other flow";
  }
  EXPECT_EQ(flows, (std::set<int>{0, 1}));
  EXPECT_TRUE(f.touched_ego.empty());
}
