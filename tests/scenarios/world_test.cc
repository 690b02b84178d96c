// The world against real SUMO and Box2D: network cache, lane map, dense route, ego dynamics,
// traffic reacting to the ego, signals, and failure paths.
#include <gtest/gtest.h>
#include <libsumo/libsumo.h>

#include <filesystem>

#include "engine/cruise_agent.h"
#include "scenarios/templates.h"
#include "sim/route_runner.h"
#include "sim/world.h"

using namespace cvla;
namespace fs = std::filesystem;

namespace {

std::string test_cache() {
  static std::string dir = [] {
    std::string d = (fs::temp_directory_path() / ("cvla-test-cache-" + std::to_string(getpid()))).string();
    fs::create_directories(d);
    return d;
  }();
  return dir;
}

WorldSetup road_setup(double length = 160, int lanes = 1) {
  StraightRoadParams p;
  p.length = length;
  p.lanes_fwd = lanes;
  p.parking = 2.5;
  WorldSetup s;
  s.network = straight_road(p);
  s.route_edges = {"fwd"};
  return s;
}

}  // namespace

TEST(RoadNetwork, CompiledOnceThenServedFromTheCache) {
  NetworkSpec spec = straight_road({});
  auto a = build_network(spec, test_cache());
  ASSERT_TRUE(a.is_ok()) << a.message();
  auto t0 = fs::last_write_time(*a);
  auto b = build_network(spec, test_cache());
  ASSERT_TRUE(b.is_ok());
  EXPECT_EQ(*a, *b);
  EXPECT_EQ(fs::last_write_time(*b), t0);
  StraightRoadParams other;
  other.length = 170;
  auto c = build_network(straight_road(other), test_cache());
  ASSERT_TRUE(c.is_ok());
  EXPECT_NE(*a, *c);  // different content, different hash
}

TEST(RoadNetwork, MalformedSpecsAreRejectedWithAReason) {
  NetworkSpec s = straight_road({});
  s.edges[0].to = "nowhere";
  auto r = build_network(s, test_cache());
  ASSERT_FALSE(r.is_ok());
  EXPECT_NE(r.message().find("edge 'fwd' references an unknown node"), std::string::npos);
  s = straight_road({});
  s.nodes[0].type = "roundabout_of_doom";
  EXPECT_NE(validate(s).message().find("unknown type"), std::string::npos);
  s = straight_road({});
  s.edges[0].driving_lanes = 0;
  EXPECT_FALSE(validate(s).is_ok());
  s = straight_road({});
  s.edges.push_back(s.edges[0]);
  EXPECT_NE(validate(s).message().find("duplicate edge"), std::string::npos);
}

TEST(World, LaneMapAndDenseRouteFromSumo) {
  World w;
  ASSERT_TRUE(w.load(road_setup(), 1, test_cache()).is_ok());
  int sidewalk = 0, parking = 0, driving = 0;
  for (const auto& l : w.lanes().lanes()) {
    sidewalk += l.kind == LaneKind::Sidewalk;
    parking += l.kind == LaneKind::Parking;
    driving += l.kind == LaneKind::Driving && !l.in_junction;
  }
  EXPECT_EQ(sidewalk, 2);  // both directions
  EXPECT_EQ(parking, 1);
  EXPECT_EQ(driving, 2);
  const DenseRoute& r = w.route();
  ASSERT_GT(r.size(), 100u);
  for (size_t i = 1; i + 1 < r.size(); ++i) EXPECT_NEAR((r[i].p - r[i - 1].p).norm(), 1.0, 1e-6);
  EXPECT_EQ(r[0].lane_id, "fwd_2");  // sidewalk 0, parking 1, first driving lane 2
  EXPECT_NEAR(r[0].p.x(), 5.0, 1e-6);
  EXPECT_NEAR(r[0].p.y(), -1.75, 1e-6);
  EXPECT_NEAR(w.ego().position.x(), 5.0, 1e-6);
  EXPECT_EQ(r.first_junction_index(), -1);
}

TEST(World, JunctionRouteIsMarkedAndSignalsAreRead) {
  CrossJunctionParams j;
  WorldSetup s;
  s.network = cross_junction(j);
  s.route_edges = junction_route("S", "W");  // a left turn
  s.start_s = 20;
  s.fixed_tls_states = {{"C", "all:r"}};
  World w;
  ASSERT_TRUE(w.load(s, 0, test_cache()).is_ok());
  int j0 = w.route().first_junction_index();
  ASSERT_GT(j0, 30);
  EXPECT_FALSE(w.route()[j0 - 1].in_junction);
  // Heading turns left by about 90 degrees over the route.
  Vec2 f0 = w.route()[0].forward, f1 = w.route()[w.route().size() - 1].forward;
  EXPECT_NEAR(std::atan2(cross2(f0, f1), f0.dot(f1)), kPi / 2, 0.05);
  ASSERT_FALSE(w.lights().empty());
  for (const auto& l : w.lights()) EXPECT_EQ(l.color, SignalColor::Red);
  bool approach = false;
  for (const auto& l : w.lights()) approach |= l.id == "C@Sin";
  EXPECT_TRUE(approach);
}

TEST(World, EgoDynamicsRespondToControlsAndGrip) {
  auto stopping_distance = [](double wetness) {
    WorldSetup s = road_setup(400);
    s.start_speed = 15.0;
    s.weather.wetness = wetness;
    World w;
    EXPECT_TRUE(w.load(s, 0, test_cache()).is_ok());
    double x0 = w.ego().position.x();
    for (int i = 0; i < 200 && (i == 0 || w.ego().speed > 0.01); ++i) EXPECT_TRUE(w.step({0, 0, 1}).is_ok());
    EXPECT_LT(w.ego().speed, 0.01);
    return w.ego().position.x() - x0;
  };
  double dry = stopping_distance(0), wet = stopping_distance(100);
  EXPECT_GT(dry, 10.0);  // 15 m/s at 8 m/s^2 needs about 14 m
  EXPECT_LT(dry, 20.0);
  EXPECT_GT(wet, dry * 1.2);

  World w;
  ASSERT_TRUE(w.load(road_setup(400), 0, test_cache()).is_ok());
  for (int i = 0; i < 40; ++i) ASSERT_TRUE(w.step({0, 1, 0}).is_ok());
  EXPECT_GT(w.ego().speed, 4.0);  // 2 s of full throttle
  double yaw0 = w.ego().yaw;
  for (int i = 0; i < 20; ++i) ASSERT_TRUE(w.step({0.5, 0.3, 0}).is_ok());
  EXPECT_GT(w.ego().yaw, yaw0 + 0.1);  // positive steer turns left (counter-clockwise)
}

TEST(World, SumoTrafficQueuesBehindTheStandingEgo) {
  WorldSetup s = road_setup(200);
  s.start_s = 80;
  TrafficSpec t;
  t.id = "bg_follower";
  t.edges = {"fwd"};
  t.depart = 0.5;
  t.depart_pos = "0";
  s.traffic.push_back(t);
  World w;
  ASSERT_TRUE(w.load(s, 0, test_cache()).is_ok());
  for (int i = 0; i < 600; ++i) ASSERT_TRUE(w.step({0, 0, 1}).is_ok());
  const ActorState* car = nullptr;
  for (const auto& a : w.actors())
    if (a.id == "bg_follower") car = &a;
  ASSERT_NE(car, nullptr);
  double gap = (w.ego().position.x() - w.ego().half_length) - (car->box.center.x() + car->box.half_length);
  EXPECT_GT(gap, 0.5);  // it stopped behind the ego instead of driving through it
  EXPECT_LT(gap, 6.0);
  EXPECT_LT(car->speed, 0.1);
  EXPECT_TRUE(w.contacts().empty());
}

// A SUMO car whose position jumps (moved by a scenario, re-inserted, teleported) appears at its
// new pose; its body must not sweep through everything between the two poses in one tick.
// (HighwayExit routes 130/140: a flow car moved 224 m back hit the ego on the way and launched
// it to 40 m/s.)
TEST(World, ActorThatJumpsDoesNotSweepThroughTheEgo) {
  WorldSetup s = road_setup(300);
  s.start_s = 150;
  TrafficSpec t;
  t.id = "bg_jumper";
  t.edges = {"fwd"};
  t.depart = 0.0;
  t.depart_pos = "220";
  s.traffic.push_back(t);
  World w;
  ASSERT_TRUE(w.load(s, 0, test_cache()).is_ok());
  auto find = [&]() -> const ActorState* {
    for (const auto& a : w.actors())
      if (a.id == "bg_jumper") return &a;
    return nullptr;
  };
  for (int i = 0; i < 20; ++i) ASSERT_TRUE(w.step({0, 0, 1}).is_ok());
  ASSERT_NE(find(), nullptr);
  const double x_before = find()->box.center.x();
  EXPECT_GT(x_before, w.ego().position.x() + 20);
  const std::string lane = libsumo::Vehicle::getLaneID("bg_jumper");
  libsumo::Vehicle::moveTo("bg_jumper", lane, 40.0);  // far behind the ego, same lane
  bool touched = false;
  double max_speed = 0;
  for (int i = 0; i < 160; ++i) {  // (Box2D moves a body at most 2 m a step: a sweep takes seconds)
    ASSERT_TRUE(w.step({0, 0, 1}).is_ok());
    touched = touched || !w.contacts().empty();
    max_speed = std::max(max_speed, w.ego().speed);
  }
  ASSERT_NE(find(), nullptr);
  EXPECT_LT(find()->box.center.x(), w.ego().position.x() - 20);  // it did jump
  EXPECT_FALSE(touched);
  EXPECT_LT(max_speed, 0.5);
}

TEST(World, SnapshotCarriesFutureBoxesOfScriptedActors) {
  WorldSetup s = road_setup();
  ScriptedActorSpec a;
  a.id = "sc_walker";
  a.path = {Vec2(50, -8), Vec2(50, 2)};
  a.speed = 2.0;
  a.start_time = 0.0;
  s.scripted.push_back(a);
  World w;
  ASSERT_TRUE(w.load(s, 0, test_cache()).is_ok());
  ASSERT_TRUE(w.step({}).is_ok());
  auto snap = w.snapshot(true);
  const ActorState* p = nullptr;
  for (const auto& x : snap.actors)
    if (x.id == "sc_walker") p = &x;
  ASSERT_NE(p, nullptr);
  ASSERT_EQ(p->future.size(), static_cast<size_t>(kFutureSteps));
  EXPECT_NEAR(p->future[3].center.y() - p->box.center.y(), 2.0 * 1.0, 1e-9);  // 1 s at 2 m/s
  EXPECT_NEAR(p->future[9].center.y() - p->box.center.y(), 5.0, 1e-9);
}

namespace {
// Breaks SUMO mid-route: the ego vehicle vanishes from SUMO, so moving it raises an error.
struct BreakSumo : ScenarioHooks {
  Status on_tick(World& w, RouteCriteria&) override {
    if (w.tick() == 50) libsumo::Vehicle::remove("ego");
    return Status::ok();
  }
};
}  // namespace

TEST(World, SumoErrorMidRouteBecomesSimulationCrashed) {
  CruiseAgent agent;
  BreakSumo hooks;
  RunOptions opt;
  opt.agent = "cruise";
  opt.cache_dir = test_cache();
  RouteMeta meta;
  meta.suite = "test";
  RouteRecord r = run_route(road_setup(), meta, agent, &hooks, opt);
  EXPECT_EQ(r.status(), "Failed - Simulation crashed");
  EXPECT_GT(r.route_completion, 0.0);  // the partial completion is kept
  EXPECT_NE(r.agent_stats.value("error", std::string()).find("SUMO error"), std::string::npos);
  // The process goes on: the next route loads fine.
  RouteRecord ok = run_route(road_setup(), meta, agent, nullptr, opt);
  CruiseAgent fresh;
  ok = run_route(road_setup(), meta, fresh, nullptr, opt);
  EXPECT_EQ(ok.status(), "Completed");
}

TEST(World, BadRouteDefinitionBecomesSimulationCrashedRecord) {
  CruiseAgent agent;
  RunOptions opt;
  opt.agent = "cruise";
  opt.cache_dir = test_cache();
  WorldSetup s = road_setup();
  s.route_edges = {"fwd", "back"};  // no turnaround connection
  RouteRecord r = run_route(s, RouteMeta{}, agent, nullptr, opt);
  EXPECT_EQ(r.status(), "Failed - Simulation crashed");
  EXPECT_NE(r.agent_stats.value("error", std::string()).find("does not connect"), std::string::npos);
  s = road_setup();
  s.route_edges = {"ghost"};
  r = run_route(s, RouteMeta{}, agent, nullptr, opt);
  EXPECT_NE(r.agent_stats.value("error", std::string()).find("unknown edge 'ghost'"), std::string::npos);
}
