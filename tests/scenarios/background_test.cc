// The background traffic manager on real SUMO: the road-mode bubble, oncoming sources, the
// junction mode's entry sources and exit seeding, and the scenario hooks (B-cap, oncoming off,
// hard brake, closed lanes).
#include <gtest/gtest.h>

#include <filesystem>
#include <functional>
#include <map>
#include <set>

#include "engine/cruise_agent.h"
#include "scenarios/background.h"
#include "scenarios/templates.h"
#include "sim/world.h"
#include "tests/scenarios/state_frame.h"
#include "tests/scenarios/net_cache.h"

using namespace cvla;
namespace fs = std::filesystem;

namespace {

std::string cache() { return cvla::testing::scenario_net_cache(); }

struct Seen {
  std::string id;
  Vec2 first = Vec2::Zero();
  double first_ego_distance = 0;
};

// Drives cruise (at `speed`) with only the background manager for `ticks`; `each` sees every tick.
void run(const WorldSetup& s, BackgroundConfig cfg, int ticks,
         const std::function<void(World&, BackgroundTraffic&, RouteCriteria&)>& each, double speed = 8.0,
         uint64_t seed = 1) {
  World w;
  Status st = w.load(s, seed, cache());
  ASSERT_TRUE(st.is_ok()) << st.message();
  BackgroundTraffic bg(cfg, seed);
  RouteCriteria crit(w.route(), w.lanes());
  ASSERT_TRUE(bg.on_start(w, crit).is_ok());
  CruiseAgent agent;
  AgentContext ctx;
  ctx.route = &w.route();
  ctx.settings["speed"] = std::to_string(speed);
  ASSERT_TRUE(agent.setup(ctx).is_ok());
  Control c;
  for (int t = 0; t < ticks && crit.end() == RouteEnd::Running; ++t) {
    ASSERT_TRUE(w.step(c).is_ok());
    const SensorFrame f = cvla::testing::state_frame(w);
    c = agent.step(f, nullptr)->control;
    ASSERT_TRUE(bg.on_tick(w, crit).is_ok());
    crit.tick(w.criteria_tick());
    each(w, bg, crit);
  }
}

WorldSetup two_lane_road() {
  MidblockRoadParams p;
  p.route_length = 380;
  p.lanes_fwd = 2;
  p.lanes_back = 1;
  auto r = MidblockRoad::make(p);
  EXPECT_TRUE(r.is_ok()) << r.message();
  WorldSetup s;
  r->apply(s);
  return s;
}

bool is_bg(const ActorState& a) { return a.id.rfind("bg_", 0) == 0; }

}  // namespace

TEST(Background, RoadBubbleKeepsCarsAroundTheEgoAndNeverSpawnsNextToIt) {
  WorldSetup s = two_lane_road();
  std::map<std::string, Seen> seen;
  int max_fwd_ahead = 0;
  std::set<std::string> oncoming;
  run(s, BackgroundConfig{}, 600, [&](World& w, BackgroundTraffic&, RouteCriteria&) {
    Pose2 ego = w.ego().pose();
    std::map<std::string, int> ahead_per_lane;
    for (const auto& a : w.actors()) {
      if (!is_bg(a)) continue;
      EXPECT_EQ(a.role, ActorRole::Background);
      if (!seen.count(a.id)) seen[a.id] = {a.id, a.box.center, (a.box.center - w.ego().position).norm()};
      Vec2 rel = ego.to_local(a.box.center);
      bool same_dir = std::cos(wrap_angle(a.box.yaw - ego.yaw)) > 0;
      if (!same_dir) oncoming.insert(a.id);
      else if (rel.x() > 0) ++ahead_per_lane[rel.y() > 1.75 ? "left" : "right"];
    }
    for (const auto& [lane, n] : ahead_per_lane) max_fwd_ahead = std::max(max_fwd_ahead, n);
  });
  ASSERT_GE(seen.size(), 6u);
  for (const auto& [id, s] : seen) EXPECT_GE(s.first_ego_distance, 19.0) << id;  // 20 m spawn-free zone (seen a step later)
  EXPECT_LE(max_fwd_ahead, 3);  // 2 per lane, the front-most removed beyond that
  EXPECT_GE(oncoming.size(), 3u);  // one every ~40 m as the ego drives 240 m
}

TEST(Background, SpeedCapOncomingOffAndHardBrake) {
  WorldSetup s = two_lane_road();
  double max_after_cap = 0, min_front_when_stopped = 1e9;
  int oncoming_spawned_after_off = 0;
  std::set<std::string> before_off;
  run(s, BackgroundConfig{}, 900, [&](World& w, BackgroundTraffic& bg, RouteCriteria&) {
    int t = w.tick();
    if (t == 100) bg.set_speed_cap(20);  // km/h
    if (t == 300) bg.set_speed_cap(0);
    if (t == 400) {
      bg.set_oncoming(false);
      for (const auto& a : w.actors())
        if (is_bg(a)) before_off.insert(a.id);
    }
    if (t == 500) bg.stop_front(true);
    Pose2 ego = w.ego().pose();
    for (const auto& a : w.actors()) {
      if (!is_bg(a)) continue;
      bool same_dir = std::cos(wrap_angle(a.box.yaw - ego.yaw)) > 0;
      if (t > 200 && t < 300) max_after_cap = std::max(max_after_cap, a.speed);
      if (t > 400 && !same_dir && !before_off.count(a.id)) ++oncoming_spawned_after_off;
      if (t > 620 && t < 700 && same_dir && ego.to_local(a.box.center).x() > 8)
        min_front_when_stopped = std::min(min_front_when_stopped, -a.speed);
    }
  }, 6.0);
  EXPECT_LT(max_after_cap, 20 / 3.6 + 0.3);
  EXPECT_EQ(oncoming_spawned_after_off, 0);
  EXPECT_GT(min_front_when_stopped, -0.2);  // every car ahead stands (speed < 0.2)
}

TEST(Background, ClosedLaneGetsNoCarsAndBSpaceClearsTheEgoLane) {
  WorldSetup s = two_lane_road();
  int in_right_ahead = 0, in_left = 0;
  BackgroundConfig cfg;
  // The left lane closed from the start; the ego (right lane) asks for 60 m of space.
  cfg.closed_lanes = {"fwd_2"};
  run(s, cfg, 60, [&](World& w, BackgroundTraffic& bg, RouteCriteria&) {
    Pose2 ego = w.ego().pose();
    for (const auto& a : w.actors()) {
      if (!is_bg(a)) continue;
      Vec2 rel = ego.to_local(a.box.center);
      if (std::cos(wrap_angle(a.box.yaw - ego.yaw)) < 0) continue;
      if (rel.y() > 1.75) ++in_left;
      else if (rel.x() > 0 && rel.x() < 60) ++in_right_ahead;
    }
  });
  EXPECT_EQ(in_left, 0);
  EXPECT_GT(in_right_ahead, 0);  // without B-space there are cars ahead in the ego lane
  int after_space = 0;
  run(s, BackgroundConfig{}, 60, [&](World& w, BackgroundTraffic& bg, RouteCriteria&) {
    if (w.tick() == 1) bg.clear_lane_ahead(60);
    if (w.tick() < 5) return;
    Pose2 ego = w.ego().pose();
    for (const auto& a : w.actors()) {
      if (!is_bg(a)) continue;
      Vec2 rel = ego.to_local(a.box.center);
      if (std::cos(wrap_angle(a.box.yaw - ego.yaw)) < 0) continue;
      if (std::abs(rel.y()) < 1.0 && rel.x() > 0 && rel.x() < 55) ++after_space;
    }
  });
  EXPECT_EQ(after_space, 0);
}

TEST(Background, JunctionModeRunsEntrySourcesAndSeedsTheExit) {
  CrossJunctionParams j;
  j.control = "traffic_light";
  WorldSetup s;
  s.network = cross_junction(j);
  s.route_edges = junction_route("S", "N");
  s.start_s = 5;
  s.end_margin = 20;
  std::set<std::string> entry_edges, exit_cars;
  bool junction_mode = false;
  BackgroundConfig cfg;
  cfg.junction_active_p = 1.0;
  run(s, cfg, 500, [&](World& w, BackgroundTraffic& bg, RouteCriteria&) {
    junction_mode = junction_mode || bg.junction_mode();
    for (const auto& a : w.actors()) {
      if (!is_bg(a)) continue;
      auto q = w.lanes().nearest(a.box.center, LaneKind::Driving);
      if (!q.found()) continue;
      const std::string& e = w.lanes().lane(q.lane).edge_id;
      if (e == "Win" || e == "Ein" || e == "Nin") entry_edges.insert(e);
      if (e == "Nout" && bg.junction_mode()) exit_cars.insert(a.id);
    }
  }, 6.0);
  EXPECT_TRUE(junction_mode);
  EXPECT_GE(entry_edges.size(), 2u);  // sources on the non-route entries
  EXPECT_GE(exit_cars.size(), 1u);    // the exit road has traffic
}
