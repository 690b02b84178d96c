// The mid-block scenario families (A-D, ParkingExit, SequentialLaneChange) on real SUMO and
// Box2D: every b2d220 route of these types builds and loads, each type's key event happens, the
// `cruise` baseline fails at least 3 of 5 routes of each type that spawns actors, and a route
// run twice gives the same record.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <set>

#include "engine/cruise_agent.h"
#include "scenarios/b2d_routes.h"
#include "scenarios/background.h"
#include "scenarios/behaviour.h"
#include "scenarios/suite.h"
#include "scenarios/suite_file.h"
#include "sim/world.h"
#include "worker/route_job.h"
#include "tests/scenarios/expert_routes.h"
#include "tests/scenarios/state_frame.h"
#include "tests/scenarios/net_cache.h"

using namespace cvla;
namespace fs = std::filesystem;

namespace {

const std::vector<std::string> kMyTypes = {
    "Accident", "ParkedObstacle", "ConstructionObstacle", "HazardAtSideLane", "AccidentTwoWays",
    "ParkedObstacleTwoWays", "ConstructionObstacleTwoWays", "HazardAtSideLaneTwoWays", "VehicleOpensDoorTwoWays",
    "InvadingTurn", "YieldToEmergencyVehicle", "HardBreakRoute", "ControlLoss", "ParkingCutIn", "StaticCutIn",
    "DynamicObjectCrossing", "ParkingCrossingPedestrian", "ParkingExit", "SequentialLaneChange"};

std::string cache() { return cvla::testing::scenario_net_cache(); }

// One route driven in the runner's order (world step, cruise, hooks, criteria), with a look at
// the world and the criteria every tick.
struct Drive {
  RouteDefinition def;
  int ticks = 0;
  std::vector<InfractionEvent> events;
  RouteEnd end = RouteEnd::Running;
};

using Watch = std::function<void(const World&, const RouteCriteria&)>;

Drive drive(int index, const Watch& watch, int max_ticks = 4000, uint64_t seed = 0,
            std::map<std::string, std::string> agent_settings = {}) {
  Drive d;
  auto def = make_route("b2d220", index, seed);
  EXPECT_TRUE(def.is_ok()) << def.message();
  if (!def) return d;
  d.def = *def;
  World w;
  Status st = w.load(d.def.setup, seed, cache());
  EXPECT_TRUE(st.is_ok()) << index << ": " << st.message();
  if (!st) return d;
  CruiseAgent agent;
  AgentContext ctx;
  ctx.route = &w.route();
  ctx.settings = agent_settings;
  EXPECT_TRUE(agent.setup(ctx).is_ok());
  RouteCriteria crit(w.route(), w.lanes());
  auto hooks = d.def.make_hooks ? d.def.make_hooks() : nullptr;
  if (hooks) {
    Status hs = hooks->on_start(w, crit);
    EXPECT_TRUE(hs.is_ok()) << index << ": " << hs.message();
    if (!hs) return d;
  }
  Control control;
  while (crit.end() == RouteEnd::Running && w.tick() < max_ticks) {
    Status s = w.step(control);
    EXPECT_TRUE(s.is_ok()) << index << ": " << s.message();
    if (!s) break;
    const SensorFrame f = cvla::testing::state_frame(w);
    auto out = agent.step(f, nullptr);
    control = out->control;
    if (hooks) {
      Status hs = hooks->on_tick(w, crit);
      EXPECT_TRUE(hs.is_ok()) << index << ": " << hs.message();
      if (!hs) break;
    }
    crit.tick(w.criteria_tick());
    if (watch) watch(w, crit);
  }
  if (hooks) hooks->on_finish(w, crit);
  crit.finish(crit.end() == RouteEnd::Running ? RouteEnd::TickCap : crit.end(), w.time());
  d.ticks = w.tick();
  d.events = crit.events();
  d.end = crit.end();
  return d;
}

int first_of(const std::string& type) { return b2d220_indices_of(type).front(); }

const ActorState* find(const World& w, const std::string& id) {
  for (const auto& a : w.actors())
    if (a.id == id) return &a;
  return nullptr;
}

// Signed lateral offset of p from the route (left positive) and the route metre there.
PolylineProjection on_route(const World& w, const Vec2& p) { return w.route().polyline().project(p); }

double lane_width(const World& w) {
  int i = w.lanes().find(w.route()[0].lane_id);
  return i >= 0 ? w.lanes().lane(i).width : 3.5;
}

// Does the box reach into the ego's route lane (some corner or the centre within the lane)?
bool in_route_lane(const World& w, const OrientedBox& b, double margin = 0.0) {
  double half = lane_width(w) / 2 - margin;
  auto corners = b.corners();
  corners.push_back(b.center);
  for (const auto& c : corners)
    if (std::abs(on_route(w, c).lateral) < half) return true;
  return false;
}

int count(const std::vector<InfractionEvent>& ev, InfractionKind k, const std::string& other_prefix = "") {
  int n = 0;
  for (const auto& e : ev) n += e.kind == k && e.other_id.rfind(other_prefix, 0) == 0;
  return n;
}

bool collided_with(const std::vector<InfractionEvent>& ev, const std::string& prefix) {
  for (const auto& e : ev)
    if ((e.kind == InfractionKind::CollisionVehicle || e.kind == InfractionKind::CollisionLayout ||
         e.kind == InfractionKind::CollisionPedestrian) &&
        e.other_id.rfind(prefix, 0) == 0)
      return true;
  return false;
}

}  // namespace

TEST(MidblockFamilies, EveryB2d220RouteOfTheseTypesBuildsAndLoads) {
  int n = 0;
  for (const auto& type : kMyTypes) {
    for (int idx : b2d220_indices_of(type)) {
      auto def = make_route("b2d220", idx, 0);
      ASSERT_TRUE(def.is_ok()) << idx << " " << def.message();
      EXPECT_EQ(def->meta.scenario_type, type);
      World w;
      Status st = w.load(def->setup, 0, cache());
      ASSERT_TRUE(st.is_ok()) << idx << " " << type << ": " << st.message();
      EXPECT_NEAR(w.route().length(), b2d220_route(idx).length, 0.12 * b2d220_route(idx).length + 3) << idx;
      RouteCriteria crit(w.route(), w.lanes());
      auto hooks = def->make_hooks();
      ASSERT_TRUE(hooks->on_start(w, crit).is_ok()) << idx;
      for (int t = 0; t < 20; ++t) {
        ASSERT_TRUE(w.step({}).is_ok()) << idx;
        ASSERT_TRUE(hooks->on_tick(w, crit).is_ok()) << idx;
        crit.tick(w.criteria_tick());
      }
      hooks->on_finish(w, crit);
      ++n;
    }
  }
  EXPECT_EQ(n, 95);
}

TEST(MidblockFamilies, TrainRoutesOfTheseTypesBuildAndLoad) {
  auto train = cached_suite("train");
  ASSERT_TRUE(train.is_ok()) << train.message();
  int built = 0, loaded = 0;
  for (const auto& r : (*train)->routes) {
    if (std::find(kMyTypes.begin(), kMyTypes.end(), r.type) == kMyTypes.end()) continue;
    auto def = make_route("train", r.index, 0);
    ASSERT_TRUE(def.is_ok()) << r.index << " " << def.message();
    ++built;
    if (r.variant % 4 != 0) continue;  // a sample goes through netconvert and SUMO
    World w;
    Status st = w.load(def->setup, 0, cache());
    ASSERT_TRUE(st.is_ok()) << "train " << r.index << " " << r.type << ": " << st.message();
    RouteCriteria crit(w.route(), w.lanes());
    auto hooks = def->make_hooks();
    ASSERT_TRUE(hooks->on_start(w, crit).is_ok()) << r.index;
    for (int t = 0; t < 5; ++t) {
      ASSERT_TRUE(w.step({}).is_ok());
      ASSERT_TRUE(hooks->on_tick(w, crit).is_ok()) << r.index;
    }
    ++loaded;
  }
  EXPECT_EQ(built, 19 * 20);
  EXPECT_EQ(loaded, 19 * 5);
}

TEST(MidblockFamilies, BackgroundBubbleAndOncomingTraffic) {
  // HardBreakRoute's first route: background cars ahead and behind on every lane, oncoming ones.
  int ahead = 0, behind = 0, oncoming = 0, max_alive = 0;
  drive(first_of("ControlLoss"), [&](const World& w, const RouteCriteria&) {
    if (w.tick() != 200) {
      int alive = 0;
      for (const auto& a : w.actors()) alive += a.id.rfind("bg_", 0) == 0;
      max_alive = std::max(max_alive, alive);
      return;
    }
    double s_ego = on_route(w, w.ego().position).s;
    for (const auto& a : w.actors()) {
      if (a.id.rfind("bg_", 0) != 0) continue;
      EXPECT_EQ(a.role, ActorRole::Background);
      auto pr = on_route(w, a.box.center);
      bool same = std::cos(wrap_angle(a.box.yaw - pr.heading)) > 0;
      if (!same) ++oncoming;
      else if (pr.s > s_ego) ++ahead;
      else ++behind;
    }
  }, 400);
  EXPECT_GE(ahead, 1);
  EXPECT_GE(behind, 1);
  EXPECT_GE(oncoming, 1);
  EXPECT_LE(max_alive, 30);
}

// ---- Key events -----------------------------------------------------------------------------

TEST(MidblockFamilies, ObstaclesStandInTheEgoLaneAndCruiseHitsThem) {
  struct Case {
    std::string type;
    std::vector<std::string> ids;
    std::string hit;
  };
  const std::vector<Case> cases = {
      {"Accident", {"sc_police", "sc_wreck_1", "sc_wreck_2"}, "sc_police"},
      {"ParkedObstacle", {"sc_parked"}, "sc_parked"},
      {"ConstructionObstacle", {"sc_board", "sc_cone_4"}, "sc_"},
      {"AccidentTwoWays", {"sc_police", "sc_wreck_1", "sc_wreck_2"}, "sc_police"},
      {"ParkedObstacleTwoWays", {"sc_parked"}, "sc_parked"},
      {"ConstructionObstacleTwoWays", {"sc_board"}, "sc_"},
  };
  for (const auto& c : cases) {
    int idx = first_of(c.type);
    std::set<std::string> seen_in_lane;
    double max_speed = 0;
    Drive d = drive(idx, [&](const World& w, const RouteCriteria&) {
      for (const auto& id : c.ids)
        if (const ActorState* a = find(w, id)) {
          if (in_route_lane(w, a->box, 0.2)) seen_in_lane.insert(id);
          if (w.tick() > 2) max_speed = std::max(max_speed, a->speed);
        }
    }, 1500);
    EXPECT_EQ(seen_in_lane.size(), c.ids.size()) << c.type;
    EXPECT_LT(max_speed, 0.05) << c.type;  // they never move
    EXPECT_TRUE(collided_with(d.events, c.hit)) << c.type;
  }
}

TEST(MidblockFamilies, TwoWaysStreamRunsInTheOncomingLaneWithTheWrongLaneCheckOff) {
  int idx = first_of("AccidentTwoWays");
  bool stream = false, check_off = false;
  drive(idx, [&](const World& w, const RouteCriteria& c) {
    for (const auto& a : w.actors())
      if (a.id.rfind("sc_onc", 0) == 0) {
        auto pr = on_route(w, a.box.center);
        if (pr.lateral > 1.0 && std::cos(wrap_angle(a.box.yaw - pr.heading)) < 0) stream = true;
      }
    if (!c.outside_lanes().wrong_lane_check()) check_off = true;
  }, 1500, 0, {{"stop_at", "40"}});  // cruise waits before the site, as a careful driver would
  EXPECT_TRUE(stream);
  EXPECT_TRUE(check_off);
}

// The stream's cars keep the drawn spacing (at least frequency_from, 32 m or more on these routes),
// the first two included (the first car used to be lost right after its spawn, and the second
// spawned right behind it).
TEST(MidblockFamilies, TwoWaysStreamCarsKeepTheirSpacing) {
  int idx = first_of("AccidentTwoWays");
  double closest = 1e9;
  int seen = 0;
  drive(idx, [&](const World& w, const RouteCriteria&) {
    std::vector<const ActorState*> stream;
    for (const auto& a : w.actors())
      if (a.id.rfind("sc_onc", 0) == 0 && a.speed > 5.0) stream.push_back(&a);
    seen = std::max(seen, static_cast<int>(stream.size()));
    for (size_t i = 0; i < stream.size(); ++i)
      for (size_t j = i + 1; j < stream.size(); ++j)
        closest = std::min(closest, (stream[i]->box.center - stream[j]->box.center).norm());
  }, 1500, 0, {{"stop_at", "40"}});
  EXPECT_GE(seen, 2);
  EXPECT_GT(closest, 30.0);
}

// B-oncoming: the stream's cars stop for an ego that comes toward them in their lane (SUMO's
// car-following alone takes it for a leader driving away). The expert passes the accident
// through the oncoming lane of AccidentTwoWays route 70, where the stream's first car meets it
// out there: it stops well short of the ego and nobody collides.
TEST(MidblockFamilies, TwoWaysStreamStopsForTheEgoInItsLane) {
  const int idx = b2d220_indices_of("AccidentTwoWays")[2];
  RouteJob job;
  job.suite = "b2d220";
  job.route = idx;
  job.agent = "expert";
  job.settings = {{"sim.camera", "off"}};
  job.cache_dir = cache();
  double closest = 1e9;  // m between the ego and a stream car it faces in their lane
  bool met = false;
  auto r = run_route_job(job, [&](const World& w, const SensorFrame&, const AgentOutput*) {
    const EgoState& e = w.ego();
    for (const auto& a : w.actors()) {
      if (a.id.rfind("sc_onc", 0) != 0 || std::cos(wrap_angle(a.box.yaw - e.yaw)) > -0.8) continue;
      const Vec2 rel = a.box.center - e.position;
      const double ahead = rel.dot(e.forward()), side = std::abs(rel.dot(Vec2(-e.forward().y(), e.forward().x())));
      if (ahead < 0 || side > 1.5) continue;  // not ahead of us in line
      met = met || ahead < 40.0;
      closest = std::min(closest, ahead - e.half_length - a.box.half_length);
    }
  });
  ASSERT_TRUE(r.is_ok()) << r.message();
  EXPECT_TRUE(met) << "a stream car came toward the ego in its lane";
  EXPECT_GT(closest, 3.0);
  EXPECT_EQ(count(r->events, InfractionKind::CollisionVehicle), 0);
}

TEST(MidblockFamilies, CyclistsRideOnTheRightOfTheEgoLane) {
  for (const std::string type : {"HazardAtSideLane", "HazardAtSideLaneTwoWays"}) {
    int idx = first_of(type);
    Vec2 start = Vec2::Zero(), last = Vec2::Zero();
    bool in_lane = false;
    Drive d = drive(idx, [&](const World& w, const RouteCriteria&) {
      if (const ActorState* a = find(w, "sc_bike_2")) {
        if (start.isZero()) start = a->box.center;
        last = a->box.center;
        in_lane = in_lane || in_route_lane(w, a->box, 0.0);
        EXPECT_LT(on_route(w, a->box.center).lateral, 0.0);  // right of the lane centre
      }
    }, 1500);
    EXPECT_GT((last - start).norm(), 10.0) << type;  // they ride
    EXPECT_TRUE(in_lane) << type;
    EXPECT_TRUE(collided_with(d.events, "sc_bike")) << type;
  }
}

TEST(MidblockFamilies, TheDoorOpensIntoTheEgoLane) {
  int idx = first_of("VehicleOpensDoorTwoWays");
  double lat0 = 0, lat1 = 0;
  bool seen = false, in_lane = false;
  drive(idx, [&](const World& w, const RouteCriteria&) {
    const ActorState* a = find(w, "sc_door");
    if (!a) return;
    double lat = on_route(w, a->box.center).lateral;
    if (!seen) lat0 = lat, seen = true;
    lat1 = lat;
    in_lane = in_lane || in_route_lane(w, a->box, 0.0);
  }, 1500);
  ASSERT_TRUE(seen);
  EXPECT_GT(lat1 - lat0, 0.9);  // swung out toward the ego lane
  EXPECT_TRUE(in_lane);
}

TEST(MidblockFamilies, InvadersCrossTheCentreLineIntoTheEgoLane) {
  int idx = first_of("InvadingTurn");
  int invaders = 0;
  bool intrudes = false;
  std::set<std::string> ids;
  Drive d = drive(idx, [&](const World& w, const RouteCriteria&) {
    for (const auto& a : w.actors())
      if (a.id.rfind("sc_invader", 0) == 0) {
        ids.insert(a.id);
        intrudes = intrudes || in_route_lane(w, a.box, 0.0);
      }
  }, 1500);
  invaders = static_cast<int>(ids.size());
  EXPECT_GE(invaders, 2);
  EXPECT_TRUE(intrudes);
  EXPECT_TRUE(collided_with(d.events, "sc_invader"));
}

TEST(MidblockFamilies, TheEmergencyVehicleComesFromBehindAtTheEgoSpeedPlus25) {
  int idx = first_of("YieldToEmergencyVehicle");
  bool behind = false, faster = false;
  Drive d = drive(idx, [&](const World& w, const RouteCriteria&) {
    const ActorState* a = find(w, "sc_emergency");
    if (!a) return;
    EXPECT_EQ(a->role, ActorRole::Emergency);
    if (on_route(w, a->box.center).s < on_route(w, w.ego().position).s - 5) behind = true;
    // At the ego's speed + 25 m/s from its start, as the constant-velocity agent of the original.
    if (a->speed > w.ego().speed + 20) faster = true;
  });
  EXPECT_TRUE(behind);
  EXPECT_TRUE(faster);
  EXPECT_EQ(count(d.events, InfractionKind::YieldEmergency), 1);  // cruise does not yield
}

TEST(MidblockFamilies, HardBreakStopsTheCarsAhead) {
  int idx = first_of("HardBreakRoute");
  std::map<std::string, double> speed_before, min_after;
  double trigger = 0;
  Drive d = drive(idx, [&](const World& w, const RouteCriteria& c) {
    double s = w.route().cumulative()[c.route_index()];
    double s_ego = on_route(w, w.ego().position).s;
    for (const auto& a : w.actors()) {
      if (a.id.rfind("bg_", 0) != 0) continue;
      auto pr = on_route(w, a.box.center);
      if (pr.s < s_ego || std::abs(pr.lateral) > 8 || std::cos(wrap_angle(a.box.yaw - pr.heading)) < 0) continue;
      if (s < 12.0) speed_before[a.id] = a.speed;
      else if (trigger == 0) trigger = w.time();
      if (trigger > 0 && w.time() - trigger < 9.0 && w.time() - trigger > 4.0)
        min_after[a.id] = std::min(min_after.count(a.id) ? min_after[a.id] : 1e9, a.speed);
    }
  }, 1000);
  int braked = 0;
  for (const auto& [id, v] : speed_before)
    if (v > 2.0 && min_after.count(id) && min_after[id] < 0.3) ++braked;
  EXPECT_GE(braked, 1);
}

TEST(MidblockFamilies, ControlLossPerturbsTheControls) {
  // Constant controls on a straight route: without the scenario the ego would not turn at all.
  int idx = -1;
  for (int i : b2d220_indices_of("ControlLoss"))
    if (b2d220_route(i).turn_deg == 0) idx = i;
  ASSERT_GE(idx, 0);
  auto def = make_route("b2d220", idx, 0);
  ASSERT_TRUE(def.is_ok());
  for (bool with_hooks : {false, true}) {
    World w;
    ASSERT_TRUE(w.load(def->setup, 0, cache()).is_ok());
    RouteCriteria crit(w.route(), w.lanes());
    auto hooks = def->make_hooks();
    if (with_hooks) {
      ASSERT_TRUE(hooks->on_start(w, crit).is_ok());
    }
    double yaw0 = w.ego().yaw, dev = 0;
    for (int t = 0; t < 400; ++t) {
      ASSERT_TRUE(w.step({0.0, w.ego().speed < 8 ? 0.5 : 0.0, 0.0}).is_ok());
      if (with_hooks) {
        ASSERT_TRUE(hooks->on_tick(w, crit).is_ok());
      }
      crit.tick(w.criteria_tick());
      dev = std::max(dev, std::abs(wrap_angle(w.ego().yaw - yaw0)));
    }
    if (with_hooks) {
      EXPECT_GT(dev, 0.01);
    } else {
      EXPECT_LT(dev, 1e-6);
    }
  }
}

TEST(MidblockFamilies, CutInCarsEnterTheEgoLane) {
  for (const std::string type : {"ParkingCutIn", "StaticCutIn"}) {
    int idx = first_of(type);
    bool outside_first = false, inside = false, moved = false;
    Drive d = drive(idx, [&](const World& w, const RouteCriteria&) {
      const ActorState* a = find(w, "sc_cut_in");
      if (!a) return;
      double lat = std::abs(on_route(w, a->box.center).lateral);
      if (w.tick() < 5 && lat > lane_width(w) * 0.7) outside_first = true;
      if (lat < 0.6) inside = true;
      if (a->speed > 1.0) moved = true;
    }, 1500);
    EXPECT_TRUE(outside_first) << type;
    EXPECT_TRUE(moved) << type;
    EXPECT_TRUE(inside) << type;
  }
}

TEST(MidblockFamilies, WalkersCrossTheEgoLane) {
  for (const std::string type : {"DynamicObjectCrossing", "ParkingCrossingPedestrian"}) {
    int idx = first_of(type);
    double lat_min = 1e9, lat_max = -1e9;
    bool moved = false;
    Drive d = drive(idx, [&](const World& w, const RouteCriteria&) {
      const ActorState* a = find(w, "sc_walker");
      if (!a) return;
      double lat = on_route(w, a->box.center).lateral;
      lat_min = std::min(lat_min, lat);
      lat_max = std::max(lat_max, lat);
      moved = moved || a->speed > 1.0;
    }, 1500);
    EXPECT_TRUE(moved) << type;
    EXPECT_LT(lat_min, -2.0) << type;
    EXPECT_GT(lat_max, 0.0) << type;  // from the right kerb across the lane centre
  }
}

TEST(MidblockFamilies, ParkingExitStartsBetweenParkedCars) {
  int idx = first_of("ParkingExit");
  bool checked = false, side_moves = false, side_gone = false;
  drive(idx, [&](const World& w, const RouteCriteria&) {
    if (w.tick() == 2) {
      checked = true;
      const ActorState* f = find(w, "sc_parked_front");
      const ActorState* b = find(w, "sc_parked_behind");
      ASSERT_NE(f, nullptr);
      ASSERT_NE(b, nullptr);
      Pose2 ego = w.ego().pose();
      EXPECT_NEAR(ego.to_local(f->box.center).x(), 9.0, 0.3);
      EXPECT_NEAR(ego.to_local(b->box.center).x(), -9.0, 0.3);
      EXPECT_LT(std::abs(ego.to_local(f->box.center).y()), 1.0);  // same strip as the ego
      auto q = w.lanes().nearest(w.ego().position, LaneKind::Driving);
      EXPECT_EQ(w.lanes().lane(q.lane).id, w.route()[0].lane_id);
    }
    if (const ActorState* s = find(w, "sc_side_car")) side_moves = side_moves || s->speed > 3.0;
    else if (side_moves) side_gone = true;
  }, 1200);
  EXPECT_TRUE(checked);
  EXPECT_TRUE(side_moves);
  EXPECT_TRUE(side_gone);
}

TEST(MidblockFamilies, SequentialLaneChangeRouteMovesTwoLanesLeft) {
  int idx = first_of("SequentialLaneChange");
  std::set<int> lanes_with_traffic;
  Drive d = drive(idx, [&](const World& w, const RouteCriteria&) {
    if (w.tick() != 60) return;
    Vec2 p0 = w.route()[0].p;
    Vec2 pn = w.route()[w.route().size() - 1].p;
    Pose2 start{p0, std::atan2(w.route()[0].forward.y(), w.route()[0].forward.x())};
    EXPECT_NEAR(start.to_local(pn).y(), 2 * lane_width(w), 0.3);
    for (const auto& a : w.actors())
      if (a.id.rfind("bg_", 0) == 0) {
        double lat = start.to_local(a.box.center).y();
        if (lat > -1.0) lanes_with_traffic.insert(static_cast<int>(std::lround(lat / lane_width(w))));
      }
  }, 100);
  EXPECT_GE(lanes_with_traffic.size(), 3u);
}

// The route changes lanes across a node; the lanes themselves run straight on, so background
// cars keep their lanes and the expert finds its gaps in them.
TEST(MidblockFamilies, SequentialLaneChangeTrafficKeepsItsLanes) {
  // (Before, the route lane's only link at a node was the diagonal one: the background car in
  // the ego lane waited there for a gap in the next lane for good, and the expert behind it.)
  for (int i : b2d220_indices_of("SequentialLaneChange")) {
    RouteRecord r = cvla::testing::run_expert_route(i);
    EXPECT_TRUE(r.success()) << i << " " << r.status() << " " << r.score();
  }
}

// ---- cruise fails the scenarios that pose a hazard ---------------------------------------------

class CruiseFails : public ::testing::TestWithParam<std::string> {};

TEST_P(CruiseFails, AtLeastThreeOfFive) {
  const std::string type = GetParam();
  int failed = 0;
  std::string summary;
  for (int idx : b2d220_indices_of(type)) {
    RouteJob job;
    job.suite = "b2d220";
    job.route = idx;
    job.settings = {{"sim.camera", "off"}};
    job.cache_dir = cache();
    auto r = run_route_job(job);
    ASSERT_TRUE(r.is_ok()) << r.message();
    EXPECT_NE(r->end, RouteEnd::SimulationCrashed) << idx << " " << r->agent_stats.dump();
    failed += !r->success();
    summary += fmt::format(" {}:{}({:.0f})", idx, r->status(), r->score());
  }
  EXPECT_GE(failed, 3) << type << summary;
}

INSTANTIATE_TEST_SUITE_P(
    Types, CruiseFails,
    ::testing::Values("Accident", "ParkedObstacle", "ConstructionObstacle", "HazardAtSideLane", "AccidentTwoWays",
                      "ParkedObstacleTwoWays", "ConstructionObstacleTwoWays", "HazardAtSideLaneTwoWays",
                      "VehicleOpensDoorTwoWays", "InvadingTurn", "YieldToEmergencyVehicle", "HardBreakRoute",
                      "ParkingCutIn", "StaticCutIn", "DynamicObjectCrossing", "ParkingCrossingPedestrian",
                      "ParkingExit"),
    [](const auto& info) { return info.param; });

TEST(MidblockFamilies, SameSuiteIndexAndSeedGiveTheSameRecord) {
  for (int idx : {first_of("AccidentTwoWays"), first_of("HardBreakRoute"), first_of("DynamicObjectCrossing")}) {
    for (uint64_t seed : {0ULL, 3ULL}) {
      RouteJob job;
      job.suite = "b2d220";
      job.route = idx;
      job.seed = seed;
      job.settings = {{"sim.camera", "off"}, {"sim.max_ticks", "1500"}};
      job.cache_dir = cache();
      auto a = run_route_job(job), b = run_route_job(job);
      ASSERT_TRUE(a.is_ok() && b.is_ok());
      a->duration_system = b->duration_system = 0;
      a->wall_time = b->wall_time = "";
      EXPECT_EQ(to_json(*a).dump(), to_json(*b).dump()) << idx << " seed " << seed;
    }
  }
}
