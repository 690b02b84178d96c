// Highway and interurban family G (spec 4.G, less ParkingExit and SequentialLaneChange) on the
// M-ON / M-OFF / M-IU templates against real SUMO, Box2D, background traffic and criteria: the
// types are registered with the spec's ranges, every variant builds and loads, each type's key
// event happens, and the `cruise` baseline fails them.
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

const std::vector<std::string> kG = {"HighwayCutIn",           "HighwayExit",         "MergerIntoSlowTraffic",
                                     "MergerIntoSlowTrafficV2", "InterurbanActorFlow", "InterurbanAdvancedActorFlow"};

RouteDefinition build(const std::string& type, int variant, uint64_t seed = 0) {
  return cvla::testing::type_route(type, variant, seed);
}

using cvla::testing::drive;
using cvla::testing::Outcome;
using cvla::testing::Watch;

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

const ParamSpec* spec_of(const ScenarioType& t, const std::string& name) {
  for (const auto& s : t.params)
    if (s.name == name) return &s;
  return nullptr;
}

double entry_s(const World& w) {
  int j = w.route().first_junction_index();
  return j < 0 ? -1 : w.route().cumulative()[j];
}

// Which lanes the stream cars use (marks "lane:<id>"), and whether they ran at the flow speed.
Watch stream_watch() {
  return [](const World& w, const jx::ScenarioLog& log, std::map<std::string, double>& m) {
    for (const auto& a : w.actors()) {
      if (a.id.rfind("sc_flow", 0) != 0) continue;
      std::string lane = lane_of(a.id);
      if (!lane.empty()) mark(m, "lane:" + lane);
      if (!lane.empty() && lane[0] == ':') mark(m, "in_junction");
      if (std::abs(a.speed - log.flow_speed) < 0.05) mark(m, "at_flow_speed");
    }
  };
}

void expect_gaps_kept(const std::string& type, const jx::ScenarioLog& log, const std::string& what) {
  const ScenarioType* t = find_scenario_type(type);
  double lo = spec_of(*t, "source_dist_interval_from")->lo, hi = spec_of(*t, "source_dist_interval_to")->hi;
  ASSERT_GE(log.flow_gaps.size(), 1u) << what;
  for (double g : log.flow_gaps) {
    EXPECT_GE(g, lo - 1e-9) << what;
    EXPECT_LE(g, hi + 1e-9) << what;
  }
  for (size_t k = 0; k < log.flow_spawns.size(); ++k)
    EXPECT_GE(log.flow_spawns[k].driven, log.flow_spawns[k].gap - 1e-6) << what << " spawn " << k + 1;
}

const std::vector<Outcome>& cruise_runs(const std::string& type, const Watch& watch) {
  static std::map<std::string, std::vector<Outcome>> memo;
  auto it = memo.find(type);
  if (it != memo.end()) return it->second;
  std::vector<Outcome> v;
  for (int k = 0; k < 5; ++k) v.push_back(drive(build(type, k), watch));
  return memo.emplace(type, std::move(v)).first->second;
}

void expect_cruise_fails(const std::string& type, const std::vector<Outcome>& runs, int at_least) {
  int fails = 0;
  std::string statuses;
  for (const auto& o : runs) {
    fails += !o.rec.success();
    statuses += " [" + o.rec.status() + "]";
  }
  ::testing::Test::RecordProperty("cruise_failures_" + type, fails);
  std::printf("cruise on %s: fails %d of 5:%s\n", type.c_str(), fails, statuses.c_str());
  std::fflush(stdout);
  EXPECT_GE(fails, at_least) << type << statuses;
}

}  // namespace

TEST(HighwayCatalog, TypesRegisteredWithTheSpecRanges) {
  struct Want {
    const char* type;
    double v_lo, v_hi, f_lo, f_hi, t_lo, t_hi;
  };
  const Want wants[] = {{"HighwayExit", 10, 15, 11, 20, 33, 46},
                        {"MergerIntoSlowTraffic", 9, 10, 14, 16, 33, 42},
                        {"MergerIntoSlowTrafficV2", 10, 10, 11, 14, 30, 34},
                        {"InterurbanActorFlow", 15, 16, 42, 53, 78, 98},
                        {"InterurbanAdvancedActorFlow", 16, 18, 36, 42, 84, 94}};
  for (const auto& w : wants) {
    const ScenarioType* t = find_scenario_type(w.type);
    ASSERT_NE(t, nullptr) << w.type;
    EXPECT_EQ(t->family, "G");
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
  const ParamSpec* d = spec_of(*find_scenario_type("InterurbanAdvancedActorFlow"), "direction");
  ASSERT_NE(d, nullptr);
  EXPECT_EQ(d->choices, std::vector<std::string>{"right"});
  for (const auto& name : kG) {
    const ScenarioType* t = find_scenario_type(name);
    ASSERT_NE(t, nullptr) << name;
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
}

// Every variant builds and loads; the merge / diverge area begins 20-24 m into the route.
TEST(HighwayCatalog, EveryVariantBuildsAndLoadsInSumo) {
  for (const auto& name : kG)
    for (int v = 0; v < 5; ++v) {
      RouteDefinition d = build(name, v, 5);
      World w;
      Status st = w.load(d.setup, 1, default_cache_dir());
      ASSERT_TRUE(st.is_ok()) << name << " " << v << ": " << st.message();
      double e = entry_s(w);
      EXPECT_GE(e, 19.0) << name << " " << v << ": " << d.description;
      EXPECT_LE(e, 25.5) << name << " " << v << ": " << d.description;
      const B2dRouteFacts& f = b2d220_route(b2d220_indices_of(name)[v]);
      EXPECT_NEAR(w.route().length(), f.length, 0.2 * f.length) << name << " " << v << ": " << d.description;
      EXPECT_TRUE(d.make_hooks) << name;
      w.close();
    }
}

// The suites' routes of these types (b2d220: all 5 per type; train: 3 of 20 per type) build
// through make_route from the committed suite files and load.
TEST(HighwayCatalog, SuiteRoutesBuildAndLoad) {
  auto load = [](const std::string& suite, int idx) {
    auto d = make_route(suite, idx, 3);
    ASSERT_TRUE(d.is_ok()) << suite << " " << idx << ": " << d.message();
    World w;
    Status st = w.load(d->setup, 3, default_cache_dir());
    EXPECT_TRUE(st.is_ok()) << suite << " " << idx << " " << d->meta.scenario_name << ": " << st.message();
    w.close();
  };
  std::set<std::string> mine(kG.begin(), kG.end());
  for (const auto& type : kG)
    for (int idx : b2d220_indices_of(type)) load("b2d220", idx);
  auto train = cached_suite("train");
  ASSERT_TRUE(train.is_ok()) << train.message();
  for (const auto& r : (*train)->routes)
    if (mine.count(r.type) && r.variant % 7 == 0) load("train", r.index);
}

TEST(HighwayG, HighwayCutInCarMergesIntoTheEgoLane) {
  Watch watch = [](const World& w, const jx::ScenarioLog& log, std::map<std::string, double>& m) {
    const ActorState* c = nullptr;
    for (const auto& a : w.actors())
      if (a.id == "sc_cutin") c = &a;
    if (!c || !log.cutin_started) return;
    // Ahead of the ego when it cuts in, at 80 % of the ego's speed.
    Vec2 rel = w.ego().pose().to_local(c->box.center);
    mark(m, "ahead_at_start", rel.x());
    if (w.ego().speed > 2 && std::abs(c->speed - 0.8 * w.ego().speed) < 0.5) mark(m, "at_80_percent");
  };
  const auto& runs = cruise_runs("HighwayCutIn", watch);
  int events = 0;
  for (const auto& o : runs) {
    // (It drives on at 80 % of the ego's speed at the start of the cut-in, as Bench2Drive's CutIn
    // does, so the route may end before its 3 s in the ego lane are over.)
    bool ok = o.log.cutin_started && o.log.cutin_in_ego_lane && o.log.cutin_min_lateral < 0.3 &&
              has(o, "ahead_at_start") && o.marks.at("ahead_at_start") > 3.0 && has(o, "at_80_percent");
    events += ok;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("HighwayCutIn", runs, 3);
}

TEST(HighwayG, HighwayExitStreamRunsInTheLaneTheEgoCrosses) {
  const auto& runs = cruise_runs("HighwayExit", stream_watch());
  int events = 0;
  for (const auto& o : runs) {
    expect_gaps_kept("HighwayExit", o.log, o.rec.scenario_name);
    events += o.log.flow_prefilled > 0 && has(o, "lane:Hin_0") && has(o, "lane:Hout_0") && !has(o, "lane:Hin_1") &&
              has(o, "at_flow_speed") && o.log.flow_crossed_ego_route;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("HighwayExit", runs, 3);
}

TEST(HighwayG, MergerIntoSlowTrafficConvergesIntoTheStreamLane) {
  const auto& runs = cruise_runs("MergerIntoSlowTraffic", stream_watch());
  int events = 0;
  for (const auto& o : runs) {
    expect_gaps_kept("MergerIntoSlowTraffic", o.log, o.rec.scenario_name);
    // The stream's lane (Hin_0 -> Hout_0) and the ego's (Rin -> Hout_0) end up as one.
    events += o.log.flow_prefilled > 0 && has(o, "lane:Hin_0") && has(o, "lane:Hout_0") && has(o, "in_junction") &&
              o.log.flow_crossed_ego_route;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("MergerIntoSlowTraffic", runs, 3);
}

TEST(HighwayG, MergerIntoSlowTrafficV2StreamJoinsTheEgoLane) {
  const auto& runs = cruise_runs("MergerIntoSlowTrafficV2", stream_watch());
  int events = 0;
  for (const auto& o : runs) {
    expect_gaps_kept("MergerIntoSlowTrafficV2", o.log, o.rec.scenario_name);
    events += o.log.flow_prefilled > 0 && has(o, "lane:Rin_0") && has(o, "lane:Hout_0") && o.log.flow_crossed_ego_route;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("MergerIntoSlowTrafficV2", runs, 3);
}

TEST(HighwayG, InterurbanActorFlowRunsInTheLaneLeftOfTheEgo) {
  const auto& runs = cruise_runs("InterurbanActorFlow", stream_watch());
  int events = 0;
  for (const auto& o : runs) {
    expect_gaps_kept("InterurbanActorFlow", o.log, o.rec.scenario_name);
    events += o.log.flow_prefilled == 0 && has(o, "lane:Ein_1") && !has(o, "lane:Ein_0") && o.log.flow_crossed_ego_route;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("InterurbanActorFlow", runs, 3);
}

TEST(HighwayG, InterurbanAdvancedActorFlowHasStreamsBothWays) {
  const auto& runs = cruise_runs("InterurbanAdvancedActorFlow", stream_watch());
  int events = 0;
  for (const auto& o : runs) {
    expect_gaps_kept("InterurbanAdvancedActorFlow", o.log, o.rec.scenario_name);
    // Flow 1 in the lane the ego joins, flow 2 the other way.
    events += has(o, "lane:Ein_0") && has(o, "lane:Eout_0") && has(o, "lane:Win_0") && o.log.flow_crossed_ego_route;
  }
  EXPECT_GE(events, 4);
  expect_cruise_fails("InterurbanAdvancedActorFlow", runs, 3);
}
