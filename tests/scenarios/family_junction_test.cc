// Junction families E, F and H (spec 4.E, 4.F, 4.H) against real SUMO, Box2D, background traffic
// and criteria: the types are registered with the spec's ranges, every variant builds and loads,
// each type's key event happens, and the `cruise` baseline fails the types that spawn actors.
#include <gtest/gtest.h>
#include <libsumo/libsumo.h>

#include <cmath>
#include <functional>
#include <map>
#include <set>

#include "engine/cruise_agent.h"
#include "scenarios/b2d_routes.h"
#include "scenarios/catalog.h"
#include "scenarios/family_junction_common.h"
#include "scenarios/suite.h"
#include "scenarios/suite_file.h"
#include "sim/road_network.h"
#include "sim/route_runner.h"
#include "sim/world.h"
#include "tests/scenarios/scripted_drive.h"
#include "tests/scenarios/type_route.h"

using namespace cvla;

namespace {

RouteDefinition build(const std::string& type, int variant, uint64_t seed = 0) {
  return cvla::testing::type_route(type, variant, seed);
}

using cvla::testing::drive;
using cvla::testing::Outcome;
using cvla::testing::Watch;

int count(const RouteRecord& r, InfractionKind k) {
  int n = 0;
  for (const auto& e : r.events) n += e.kind == k;
  return n;
}

const ActorState* find_actor(const World& w, const std::string& id) {
  for (const auto& a : w.actors())
    if (a.id == id) return &a;
  return nullptr;
}

const TrafficLightState* light(const World& w, const std::string& id) {
  for (const auto& l : w.lights())
    if (l.id == id) return &l;
  return nullptr;
}

double route_s(const World& w, const Vec2& p) { return w.route().polyline().project(p).s; }
double route_dist(const World& w, const Vec2& p) { return w.route().polyline().project(p).distance; }

// Route metre where the ego route enters / leaves its first junction.
double entry_s(const World& w) {
  int j = w.route().first_junction_index();
  return j < 0 ? -1 : w.route().cumulative()[j];
}

std::string lane_of(const std::string& vehicle) {
  try {
    return libsumo::Vehicle::getLaneID(vehicle);
  } catch (const std::exception&) {
    return "";
  }
}

void mark(std::map<std::string, double>& m, const std::string& k, double v = 1.0) {
  if (!m.count(k)) m[k] = v;
}
bool has(const Outcome& o, const std::string& k) { return o.marks.count(k) > 0; }

// Watches a scripted crosser: when it starts, where the ego was; whether it crossed the ego route.
Watch crosser_watch(const std::string& id) {
  return [id](const World& w, const jx::ScenarioLog&, std::map<std::string, double>& m) {
    const ActorState* a = find_actor(w, id);
    if (!a) return;
    if (a->speed > 0) {
      mark(m, "started_ego_s", w.route().cumulative()[0] + route_s(w, w.ego().position));
      mark(m, "entry_s", entry_s(w));
      if (route_dist(w, a->box.center) < 0.8) mark(m, "crossed_route");
    }
  };
}

// Lights of a B-lights junction a second after the trigger and a second after the 5 s phase.
Watch flow_watch(const std::string& flow_edge, bool signalized, double flow_speed) {
  return [=](const World& w, const jx::ScenarioLog& log, std::map<std::string, double>& m) {
    for (const auto& a : w.actors()) {
      if (a.id.rfind("sc_flow", 0) != 0 && a.id.rfind("sc_bike", 0) != 0) continue;
      if (a.kind == ActorKind::Bicycle) mark(m, "bicycle");
      if (std::abs(a.speed - (flow_speed > 0 ? flow_speed : log.flow_speed)) < 0.05) mark(m, "at_flow_speed");
      std::string lane = lane_of(a.id);
      if (!lane.empty() && lane[0] == ':') mark(m, "in_junction");
      int li = w.lanes().find(lane);
      if (li >= 0 && w.lanes().lane(li).kind == LaneKind::Bike) mark(m, "on_bike_lane");
    }
    if (!signalized || !log.triggered) return;
    const TrafficLightState* ego = light(w, "C@Sin");
    const TrafficLightState* flow = light(w, "C@" + flow_edge);
    if (!ego || !flow) return;
    double t = w.time() - log.trigger_time;
    if (t > 1.0 && t < 4.0) {
      if (ego->color == SignalColor::Red) mark(m, "ego_red_first");
      if (flow->color == SignalColor::Green) mark(m, "flow_green_first");
    }
    if (t > 6.0 && t < 8.0) {
      if (ego->color == SignalColor::Green) mark(m, "ego_green_then");
      if (flow->color == SignalColor::Green) mark(m, "flow_green_then");
    }
  };
}

// The drawn gaps are kept: every spawn waited until the previous car had driven its gap (the
// previous car may leave first, at the sink).
void expect_gaps_kept(const jx::ScenarioLog& log, double lo, double hi, const std::string& what, size_t spawns = 1) {
  ASSERT_GE(log.flow_spawns.size() + 1, spawns) << what;
  for (double g : log.flow_gaps) {
    EXPECT_GE(g, lo - 1e-9) << what;
    EXPECT_LE(g, hi + 1e-9) << what;
  }
  for (size_t k = 0; k < log.flow_spawns.size(); ++k)
    EXPECT_GE(log.flow_spawns[k].driven, log.flow_spawns[k].gap - 1e-6) << what << " spawn " << k + 1;
}

const std::vector<std::string> kE = {"OppositeVehicleRunningRedLight", "OppositeVehicleTakingPriority",
                                     "VehicleTurningRoute", "VehicleTurningRoutePedestrian", "BlockedIntersection",
                                     "PedestrianCrossing"};
const std::vector<std::string> kF = {"SignalizedJunctionLeftTurn", "NonSignalizedJunctionLeftTurn",
                                     "SignalizedJunctionRightTurn", "NonSignalizedJunctionRightTurn",
                                     "SignalizedJunctionLeftTurnEnterFlow", "NonSignalizedJunctionLeftTurnEnterFlow",
                                     "EnterActorFlow", "CrossingBicycleFlow"};
const std::vector<std::string> kH = {"VanillaSignalizedTurnEncounterGreenLight", "VanillaSignalizedTurnEncounterRedLight",
                                     "VanillaNonSignalizedTurn", "VanillaNonSignalizedTurnEncounterStopsign",
                                     "T_Junction"};

const ParamSpec* spec_of(const ScenarioType& t, const std::string& name) {
  for (const auto& s : t.params)
    if (s.name == name) return &s;
  return nullptr;
}

// The five variants of a type driven by cruise (memoised: several tests read them).
const std::vector<Outcome>& cruise_runs(const std::string& type, const Watch& watch = {}) {
  static std::map<std::string, std::vector<Outcome>> memo;
  auto it = memo.find(type);
  if (it != memo.end()) return it->second;
  std::vector<Outcome> v;
  for (int k = 0; k < 5; ++k) v.push_back(drive(build(type, k), watch));
  return memo.emplace(type, std::move(v)).first->second;
}

int cruise_failures(const std::vector<Outcome>& runs) {
  int n = 0;
  for (const auto& o : runs) n += !o.rec.success();
  return n;
}

void expect_cruise_fails(const std::string& type, const std::vector<Outcome>& runs, int at_least) {
  int fails = cruise_failures(runs);
  std::string statuses;
  for (const auto& o : runs) statuses += " [" + o.rec.status() + "]";
  ::testing::Test::RecordProperty("cruise_failures_" + type, fails);
  std::printf("cruise on %s: fails %d of 5:%s\n", type.c_str(), fails, statuses.c_str());
  std::fflush(stdout);
  EXPECT_GE(fails, at_least) << type << statuses;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Catalogue

TEST(JunctionCatalog, TypesRegisteredWithTheSpecRanges) {
  for (const auto* list : {&kE, &kF, &kH})
    for (const auto& name : *list) {
      const ScenarioType* t = find_scenario_type(name);
      ASSERT_NE(t, nullptr) << name;
      EXPECT_EQ(t->family, list == &kE ? "E" : (list == &kF ? "F" : "H")) << name;
      // length and turn cover the type's five original routes, so b2d220 copies them.
      const ParamSpec* len = spec_of(*t, "length");
      const ParamSpec* turn = spec_of(*t, "turn");
      ASSERT_TRUE(len && turn) << name;
      for (int idx : b2d220_indices_of(name)) {
        const B2dRouteFacts& f = b2d220_route(idx);
        EXPECT_GE(f.length, len->lo) << name << " route " << idx;
        EXPECT_LE(f.length, len->hi) << name << " route " << idx;
        EXPECT_GE(f.turn_deg, turn->lo) << name << " route " << idx;
        EXPECT_LE(f.turn_deg, turn->hi) << name << " route " << idx;
      }
    }
  // Flow parameters: exactly the spec's ranges (section 9).
  struct Want {
    const char* type;
    double v_lo, v_hi, f_lo, f_hi, t_lo, t_hi;
  };
  const Want wants[] = {{"SignalizedJunctionLeftTurn", 9, 11, 15, 24, 25, 28},
                        {"NonSignalizedJunctionLeftTurn", 8, 11, 15, 24, 25, 30},
                        {"SignalizedJunctionRightTurn", 10, 14, 19, 24, 26, 38},
                        {"NonSignalizedJunctionRightTurn", 8, 14, 16, 22, 25, 30},
                        {"SignalizedJunctionLeftTurnEnterFlow", 8, 10, 16, 24, 25, 30},
                        {"NonSignalizedJunctionLeftTurnEnterFlow", 8, 10, 15, 19, 26, 30},
                        {"EnterActorFlow", 12, 19, 17, 30, 30, 39},
                        {"CrossingBicycleFlow", 8, 12, 5, 15, 25, 30}};
  for (const auto& w : wants) {
    const ScenarioType* t = find_scenario_type(w.type);
    ASSERT_NE(t, nullptr);
    const ParamSpec* v = spec_of(*t, "flow_speed");
    const ParamSpec* f = spec_of(*t, "source_dist_interval_from");
    const ParamSpec* to = spec_of(*t, "source_dist_interval_to");
    ASSERT_TRUE(v && f && to) << w.type;
    EXPECT_EQ(v->lo, w.v_lo) << w.type;
    EXPECT_EQ(v->hi, w.v_hi) << w.type;
    EXPECT_EQ(f->lo, w.f_lo) << w.type;
    EXPECT_EQ(f->hi, w.f_hi) << w.type;
    EXPECT_EQ(to->lo, w.t_lo) << w.type;
    EXPECT_EQ(to->hi, w.t_hi) << w.type;
  }
  const ParamSpec* d = spec_of(*find_scenario_type("OppositeVehicleRunningRedLight"), "direction");
  ASSERT_NE(d, nullptr);
  EXPECT_EQ(d->choices, (std::vector<std::string>{"left", "opposite", "right"}));
  d = spec_of(*find_scenario_type("OppositeVehicleTakingPriority"), "direction");
  ASSERT_NE(d, nullptr);
  EXPECT_EQ(d->choices, (std::vector<std::string>{"left", "right"}));
}

TEST(JunctionCatalog, DrawnParametersAreHonouredAndBuildsAreDeterministic) {
  const ScenarioType* t = find_scenario_type("SignalizedJunctionRightTurn");
  ASSERT_NE(t, nullptr);
  ScenarioParams p;
  p.type = t->name;
  p.variant = 3;
  p.seed = 77;
  p.num = {{"flow_speed", 11.5}, {"source_dist_interval_from", 20}, {"source_dist_interval_to", 30},
           {"length", 70}, {"turn", 88}};
  ASSERT_TRUE(check_params(*t, p).is_ok());
  auto a = t->build(p), b = t->build(p);
  ASSERT_TRUE(a.is_ok() && b.is_ok());
  EXPECT_EQ(a->setup.network.content_hash(), b->setup.network.content_hash());
  EXPECT_EQ(a->meta.scenario_type, "SignalizedJunctionRightTurn");
  EXPECT_EQ(a->meta.scenario_name, "SignalizedJunctionRightTurn_3");
  EXPECT_NE(a->description.find("11.5 m/s, gaps U(20, 30)"), std::string::npos) << a->description;
  p.seed = 78;  // another seed, another geometry
  auto c = t->build(p);
  ASSERT_TRUE(c.is_ok());
  EXPECT_NE(a->setup.network.content_hash(), c->setup.network.content_hash());
  // Out-of-range draws are refused by the catalogue's check.
  p.num["flow_speed"] = 15;
  EXPECT_FALSE(check_params(*t, p).is_ok());
}

// Every variant 0-4 of every type builds and loads; its geometry is the spec's: junction entry at
// s = 20-26 m (Vanilla: about 4 m), route length close to the original route's.
TEST(JunctionCatalog, EveryVariantBuildsAndLoadsInSumo) {
  for (const auto* list : {&kE, &kF, &kH})
    for (const auto& name : *list)
      for (int v = 0; v < 5; ++v) {
        RouteDefinition d = build(name, v, 11);
        World w;
        Status st = w.load(d.setup, 1, default_cache_dir());
        ASSERT_TRUE(st.is_ok()) << name << " " << v << ": " << st.message();
        double e = entry_s(w);
        bool vanilla = name.rfind("Vanilla", 0) == 0;
        bool highway_like = name == "EnterActorFlow" && d.setup.route_edges[0] == "Hin";
        // The dense route's first junction point lies within a metre past the entry.
        if (vanilla) {
          EXPECT_NEAR(e, 4.5, 0.7) << name << " " << v;
        } else if (highway_like) {
          EXPECT_GE(e, 19.5) << name << " " << v;
          EXPECT_LE(e, 25.0) << name << " " << v;
        } else {
          EXPECT_GE(e, 19.5) << name << " " << v;
          EXPECT_LE(e, 27.0) << name << " " << v;
        }
        const B2dRouteFacts& f = b2d220_route(b2d220_indices_of(name)[v]);
        EXPECT_NEAR(w.route().length(), f.length, 0.15 * f.length) << name << " " << v << ": " << d.description;
        for (const auto& a : d.setup.scripted) EXPECT_EQ(a.id.rfind("sc_", 0), 0u) << a.id;
        EXPECT_TRUE(d.make_hooks) << name;
        w.close();
      }
}

// The suites' routes of these types (b2d220: all 5 per type; train: 3 of 20 per type) build
// through make_route from the committed suite files and load.
TEST(JunctionCatalog, SuiteRoutesBuildAndLoad) {
  std::vector<std::string> all = kE;
  all.insert(all.end(), kF.begin(), kF.end());
  all.insert(all.end(), kH.begin(), kH.end());
  auto load = [](const std::string& suite, int idx) {
    auto d = make_route(suite, idx, 3);
    ASSERT_TRUE(d.is_ok()) << suite << " " << idx << ": " << d.message();
    World w;
    Status st = w.load(d->setup, 3, default_cache_dir());
    EXPECT_TRUE(st.is_ok()) << suite << " " << idx << " " << d->meta.scenario_name << ": " << st.message();
    w.close();
  };
  std::set<std::string> mine(all.begin(), all.end());
  for (const auto& type : all)
    for (int idx : b2d220_indices_of(type)) load("b2d220", idx);
  auto train = cached_suite("train");
  ASSERT_TRUE(train.is_ok()) << train.message();
  for (const auto& r : (*train)->routes)
    if (mine.count(r.type) && r.variant % 7 == 0) load("train", r.index);
}

// ---------------------------------------------------------------------------------------------
// E: emergency braking at junctions

TEST(JunctionE, OppositeVehicleRunningRedLight) {
  Watch watch = [](const World& w, const jx::ScenarioLog& log, std::map<std::string, double>& m) {
    const ActorState* r = find_actor(w, "sc_runner");
    if (!r) return;
    EXPECT_EQ(r->role, ActorRole::Emergency);
    std::string lane = lane_of("sc_runner");
    if (!lane.empty() && lane[0] == ':') {
      // Inside the junction at 60 km/h while its own approach shows red.
      for (const char* arm : {"Win", "Ein", "Nin"}) {
        const TrafficLightState* l = light(w, std::string("C@") + arm);
        if (l && libsumo::Vehicle::getRoute("sc_runner")[0] == arm && l->color == SignalColor::Red) mark(m, "ran_red");
      }
      if (std::abs(r->speed - 60 / 3.6) < 0.1) mark(m, "at_60");
    }
    if (log.runner_conflict_s >= 0 && (r->box.center - w.route().polyline().at(log.runner_conflict_s)).norm() < 3.0)
      mark(m, "reached_conflict");
  };
  const auto& runs = cruise_runs("OppositeVehicleRunningRedLight", watch);
  int events = 0;
  for (const auto& o : runs) {
    EXPECT_EQ(o.log.ego_light_at_entry, "green") << o.rec.scenario_name;
    bool ok = o.log.runner_started && o.log.runner_in_junction && has(o, "ran_red") && has(o, "at_60") &&
              has(o, "reached_conflict") && o.log.runner_gone;
    events += ok;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("OppositeVehicleRunningRedLight", runs, 3);
}

TEST(JunctionE, OppositeVehicleTakingPriority) {
  Watch watch = [](const World& w, const jx::ScenarioLog& log, std::map<std::string, double>& m) {
    const ActorState* r = find_actor(w, "sc_runner");
    if (!r) return;
    std::string lane = lane_of("sc_runner");
    if (!lane.empty() && lane[0] == ':' && std::abs(r->speed - 60 / 3.6) < 0.1) mark(m, "entered_at_60");
    if (log.runner_conflict_s >= 0 && (r->box.center - w.route().polyline().at(log.runner_conflict_s)).norm() < 3.0)
      mark(m, "reached_conflict");
    if (w.lights().empty()) mark(m, "unsignalised");
  };
  const auto& runs = cruise_runs("OppositeVehicleTakingPriority", watch);
  int events = 0;
  for (const auto& o : runs)
    events += o.log.runner_started && has(o, "entered_at_60") && has(o, "reached_conflict") && has(o, "unsignalised");
  EXPECT_GE(events, 4);
  expect_cruise_fails("OppositeVehicleTakingPriority", runs, 3);
}

TEST(JunctionE, VehicleTurningRouteCyclistCrossesTheExitRoad) {
  const auto& runs = cruise_runs("VehicleTurningRoute", crosser_watch("sc_cyclist"));
  int events = 0;
  for (const auto& o : runs) {
    // It starts once the ego is in the junction (TTA 1.8 s to a point 11 m past the exit).
    bool late_start = has(o, "started_ego_s") && o.marks.at("started_ego_s") >= o.marks.at("entry_s");
    events += late_start && has(o, "crossed_route") && o.log.walkers_started;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("VehicleTurningRoute", runs, 3);
}

TEST(JunctionE, VehicleTurningRoutePedestrianCrossesAndCountsTwice) {
  const auto& runs = cruise_runs("VehicleTurningRoutePedestrian", crosser_watch("sc_walker"));
  int events = 0, doubled = 0;
  for (const auto& o : runs) {
    events += has(o, "crossed_route") && o.log.walkers_started;
    // The scenario's own CollisionTest counts a hit a second time (0.5 x 0.5).
    int peds = count(o.rec, InfractionKind::CollisionPedestrian);
    if (peds == 2) {
      ++doubled;
      EXPECT_NEAR(o.rec.penalty(), 0.25, 1e-9) << o.rec.scenario_name;
    }
  }
  EXPECT_GE(events, 4);
  EXPECT_GE(doubled, 1);
  expect_cruise_fails("VehicleTurningRoutePedestrian", runs, 3);
}

TEST(JunctionE, BlockedIntersectionHasAStoppedCarOnTheExit) {
  Watch watch = [](const World& w, const jx::ScenarioLog& log, std::map<std::string, double>& m) {
    const ActorState* b = find_actor(w, "sc_blocker");
    if (!b) return;
    if (b->speed > 0.01) mark(m, "moved");
    int j = w.route().first_junction_index();
    size_t k = j;
    while (k < w.route().size() && w.route()[k].in_junction) ++k;
    double exit = w.route().cumulative()[std::min(k, w.route().size() - 1)];
    double s = route_s(w, b->box.center);
    if (route_dist(w, b->box.center) < 0.6 && s > exit + 4.0 && s < exit + 12.0) mark(m, "on_exit_lane");
  };
  const auto& runs = cruise_runs("BlockedIntersection", watch);
  int events = 0;
  for (const auto& o : runs) {
    EXPECT_FALSE(has(o, "moved")) << o.rec.scenario_name;
    bool ok = o.log.blocker_present && has(o, "on_exit_lane") && o.log.blocker_gone;
    if (ok) {
      EXPECT_NEAR(o.log.end_time - o.log.blocker_ego_near_time, 10.0, 0.11) << o.rec.scenario_name;
    }
    events += ok;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("BlockedIntersection", runs, 3);
}

TEST(JunctionE, PedestrianCrossingGroupCrossesAtTheEntry) {
  Watch watch = [](const World& w, const jx::ScenarioLog&, std::map<std::string, double>& m) {
    double e = entry_s(w);
    for (int i = 0; i < 3; ++i) {
      const ActorState* a = find_actor(w, "sc_walker_" + std::to_string(i));
      if (!a || a->speed <= 0) continue;
      mark(m, "moving_" + std::to_string(i));
      if (route_dist(w, a->box.center) < 0.8 && std::abs(route_s(w, a->box.center) - e) < 3.0)
        mark(m, "crossed_" + std::to_string(i));
    }
  };
  const auto& runs = cruise_runs("PedestrianCrossing", watch);
  int events = 0;
  for (const auto& o : runs)
    events += has(o, "crossed_0") && has(o, "crossed_1") && has(o, "crossed_2") && o.log.walkers_done;
  EXPECT_GE(events, 4);
  expect_cruise_fails("PedestrianCrossing", runs, 3);
}

// ---------------------------------------------------------------------------------------------
// F: junction flows

namespace {
void check_turn_flow(const std::string& type, const std::string& flow_edge, bool signalized, int min_fail) {
  // The stream's speed is the route's flow_speed (default: the original route's).
  std::vector<Outcome> runs;
  const ScenarioType* t = find_scenario_type(type);
  ASSERT_NE(t, nullptr);
  for (int k = 0; k < 5; ++k) {
    RouteDefinition d = build(type, k);
    Outcome o = drive(d, flow_watch(flow_edge, signalized, 0.0));
    const ParamSpec* f = spec_of(*t, "source_dist_interval_from");
    const ParamSpec* to = spec_of(*t, "source_dist_interval_to");
    expect_gaps_kept(o.log, f->lo, to->hi, d.meta.scenario_name);
    EXPECT_TRUE(has(o, "at_flow_speed")) << d.meta.scenario_name;
    EXPECT_TRUE(o.log.flow_crossed_ego_route) << d.meta.scenario_name;
    EXPECT_GE(o.log.flow_spawned, 2) << d.meta.scenario_name;
    if (signalized) {
      EXPECT_TRUE(has(o, "ego_red_first") && has(o, "flow_green_first")) << d.meta.scenario_name;
    }
    runs.push_back(std::move(o));
  }
  // An ego slow enough to stay in the scenario sees the stream keep spawning with its drawn gaps
  // and, at a signal, B-lights: ego red and stream green for 5 s, then both green.
  RouteDefinition d = build(type, 0);
  d.default_settings["agent.speed"] = "2";
  Outcome slow = drive(d, flow_watch(flow_edge, signalized, 0.0));
  expect_gaps_kept(slow.log, spec_of(*t, "source_dist_interval_from")->lo, spec_of(*t, "source_dist_interval_to")->hi,
                   "slow " + d.meta.scenario_name, 4);
  if (signalized) {
    EXPECT_TRUE(has(slow, "ego_red_first") && has(slow, "flow_green_first"));
    EXPECT_TRUE(has(slow, "ego_green_then") && has(slow, "flow_green_then"));
  }
  expect_cruise_fails(type, runs, min_fail);
}
}  // namespace

TEST(JunctionF, SignalizedJunctionLeftTurnFlowKeepsItsGaps) {
  check_turn_flow("SignalizedJunctionLeftTurn", "Nin", true, 3);
}
TEST(JunctionF, NonSignalizedJunctionLeftTurnFlowKeepsItsGaps) {
  check_turn_flow("NonSignalizedJunctionLeftTurn", "Nin", false, 3);
}
TEST(JunctionF, SignalizedJunctionRightTurnFlowKeepsItsGaps) {
  check_turn_flow("SignalizedJunctionRightTurn", "Win", true, 3);
}
TEST(JunctionF, NonSignalizedJunctionRightTurnFlowKeepsItsGaps) {
  check_turn_flow("NonSignalizedJunctionRightTurn", "Win", false, 3);
}
TEST(JunctionF, SignalizedJunctionLeftTurnEnterFlowKeepsItsGaps) {
  check_turn_flow("SignalizedJunctionLeftTurnEnterFlow", "Nin", true, 3);
}
TEST(JunctionF, NonSignalizedJunctionLeftTurnEnterFlowKeepsItsGaps) {
  check_turn_flow("NonSignalizedJunctionLeftTurnEnterFlow", "Nin", false, 3);
}

TEST(JunctionF, EnterActorFlowIsPrefilledIntoTheJunction) {
  const auto& runs = cruise_runs("EnterActorFlow", flow_watch("", false, -1));
  int events = 0;
  const ScenarioType* t = find_scenario_type("EnterActorFlow");
  for (const auto& o : runs) {
    expect_gaps_kept(o.log, spec_of(*t, "source_dist_interval_from")->lo, spec_of(*t, "source_dist_interval_to")->hi,
                     o.rec.scenario_name);
    EXPECT_GT(o.log.flow_prefilled, 0) << o.rec.scenario_name;
    EXPECT_TRUE(o.log.flow_crossed_ego_route) << o.rec.scenario_name;
    events += has(o, "in_junction") && o.log.flow_spawned > o.log.flow_prefilled;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("EnterActorFlow", runs, 3);
}

TEST(JunctionF, CrossingBicycleFlowRidesTheBikeLaneAcrossTheTurn) {
  const auto& runs = cruise_runs("CrossingBicycleFlow", flow_watch("", false, -1));
  const ScenarioType* t = find_scenario_type("CrossingBicycleFlow");
  int events = 0;
  for (const auto& o : runs) {
    expect_gaps_kept(o.log, spec_of(*t, "source_dist_interval_from")->lo, spec_of(*t, "source_dist_interval_to")->hi,
                     o.rec.scenario_name);
    events += has(o, "bicycle") && has(o, "on_bike_lane") && has(o, "in_junction") && o.log.flow_crossed_ego_route;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("CrossingBicycleFlow", runs, 3);
}

// ---------------------------------------------------------------------------------------------
// H: traffic rules only

TEST(VanillaH, GreenLightIsGreenOnArrivalThenAllRed) {
  Watch watch = [](const World& w, const jx::ScenarioLog& log, std::map<std::string, double>& m) {
    const TrafficLightState* l = light(w, "C@Sin");
    if (l && l->color == SignalColor::Red && w.time() > 3.0) mark(m, "red_later");
  };
  const auto& runs = cruise_runs("VanillaSignalizedTurnEncounterGreenLight");
  for (const auto& o : runs) {
    EXPECT_EQ(o.log.ego_light_at_entry, "green") << o.rec.scenario_name;
    EXPECT_EQ(count(o.rec, InfractionKind::RedLight), 0) << o.rec.scenario_name;
  }
  // Slowly through the junction: 5 s after the ego enters, every light of the junction turns red.
  RouteDefinition d = build("VanillaSignalizedTurnEncounterGreenLight", 0);
  d.default_settings["agent.speed"] = "2.5";
  Outcome slow = drive(d, watch);
  EXPECT_TRUE(has(slow, "red_later"));
  EXPECT_EQ(count(slow.rec, InfractionKind::RedLight), 0);
  expect_cruise_fails("VanillaSignalizedTurnEncounterGreenLight", runs, 0);
}

TEST(VanillaH, RedLightIsRedWhenTheEgoArrives) {
  Watch watch = [](const World& w, const jx::ScenarioLog& log, std::map<std::string, double>& m) {
    const TrafficLightState* l = light(w, "C@Sin");
    if (l && l->color == SignalColor::Green) mark(m, "green_later", w.time());
  };
  const auto& runs = cruise_runs("VanillaSignalizedTurnEncounterRedLight", watch);
  for (const auto& o : runs) {
    EXPECT_EQ(o.log.ego_light_at_entry, "red") << o.rec.scenario_name;
    ASSERT_TRUE(has(o, "green_later")) << o.rec.scenario_name;
    EXPECT_GE(o.marks.at("green_later"), 5.0) << o.rec.scenario_name;
    EXPECT_EQ(count(o.rec, InfractionKind::RedLight), 1) << o.rec.scenario_name;
  }
  expect_cruise_fails("VanillaSignalizedTurnEncounterRedLight", runs, 5);
}

TEST(VanillaH, NonSignalizedTurnHasNoSignalNorStopOnTheEgoApproach) {
  for (int v = 0; v < 5; ++v) {
    RouteDefinition d = build("VanillaNonSignalizedTurn", v);
    World w;
    ASSERT_TRUE(w.load(d.setup, 1, default_cache_dir()).is_ok());
    EXPECT_TRUE(w.lights().empty());
    for (const auto& s : w.stop_signs()) EXPECT_NE(s.lane_id, w.route()[0].lane_id);
    // A right turn: the exit heading is 60-120 degrees clockwise of the entry heading.
    double turn = rad2deg(wrap_angle(std::atan2(w.route().points().back().forward.y(), w.route().points().back().forward.x()) -
                                     std::atan2(w.route()[0].forward.y(), w.route()[0].forward.x())));
    EXPECT_LT(turn, -60.0) << d.description;
    EXPECT_GT(turn, -120.0) << d.description;
    w.close();
  }
}

TEST(VanillaH, StopsignRouteHasAStopSignOnTheEgoApproach) {
  for (int v = 0; v < 5; ++v) {
    RouteDefinition d = build("VanillaNonSignalizedTurnEncounterStopsign", v);
    World w;
    ASSERT_TRUE(w.load(d.setup, 1, default_cache_dir()).is_ok());
    bool found = false;
    for (const auto& s : w.stop_signs()) found |= s.lane_id == w.route()[0].lane_id;
    EXPECT_TRUE(found) << d.description;
    w.close();
  }
  const auto& runs = cruise_runs("VanillaNonSignalizedTurnEncounterStopsign");
  for (const auto& o : runs) EXPECT_EQ(count(o.rec, InfractionKind::StopSign), 1) << o.rec.scenario_name;
  expect_cruise_fails("VanillaNonSignalizedTurnEncounterStopsign", runs, 5);
}

TEST(VanillaH, TJunctionIsAThreeArmJunctionAheadOfTheEgo) {
  for (int v = 0; v < 5; ++v) {
    RouteDefinition d = build("T_Junction", v);
    int arms = 0;
    for (const auto& n : d.setup.network.nodes) arms += n.type == "dead_end";
    EXPECT_EQ(arms, 3) << d.description;
  }
  const auto& runs = cruise_runs("T_Junction");
  for (const auto& o : runs) EXPECT_NE(o.rec.end, RouteEnd::SimulationCrashed) << o.rec.scenario_name;
  expect_cruise_fails("T_Junction", runs, 0);
}


TEST(JunctionSweep, CruiseOverSeeds) {
  const char* seeds = getenv("CVLA_SWEEP");
  if (!seeds) GTEST_SKIP();
  std::vector<std::string> all = kE;
  all.insert(all.end(), kF.begin(), kF.end());
  all.insert(all.end(), kH.begin(), kH.end());
  for (const char* g : {"HighwayCutIn", "HighwayExit", "MergerIntoSlowTraffic", "MergerIntoSlowTrafficV2",
                        "InterurbanActorFlow", "InterurbanAdvancedActorFlow"})
    all.push_back(g);
  if (std::string(seeds) == "b2d") {  // the b2d220 suite's routes of these types
    for (const auto& type : all) {
      int fails = 0;
      std::string line = type + ":";
      for (int idx : b2d220_indices_of(type)) {
        auto d = make_route("b2d220", idx, 0);
        ASSERT_TRUE(d.is_ok()) << d.message();
        Outcome o = drive(*d);
        fails += !o.rec.success();
        line += " " + std::to_string(idx) + "=" + o.rec.status().substr(0, 9) + (o.rec.success() ? "+" : "-");
      }
      std::fprintf(stderr, "%s  => fails %d\n", line.c_str(), fails);
    }
    return;
  }
  int n = atoi(seeds);
  for (const auto& type : all) {
    std::string line = type + ":";
    for (int sd = 0; sd < n; ++sd) {
      int fails = 0;
      for (int v = 0; v < 5; ++v) fails += !drive(build(type, v, sd)).rec.success();
      line += " " + std::to_string(fails);
    }
    std::fprintf(stderr, "%s\n", line.c_str());
  }
}
