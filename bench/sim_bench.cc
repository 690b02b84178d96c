#include "bench/sim_bench.h"

#include <fmt/format.h>
#include <opencv2/core.hpp>

#include <algorithm>
#include <chrono>

#include "engine/cruise_agent.h"
#include "scenarios/templates.h"
#include "sim/criteria.h"
#include "sim/road_network.h"
#include "sim/route_runner.h"
#include "sim/sensors.h"
#include "sim/world.h"

namespace cvla {

namespace {

using Clock = std::chrono::steady_clock;

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}
double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  size_t k = std::min(v.size() - 1, static_cast<size_t>(q * v.size()));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[k];
}

// A 1.1 km two-by-two-lane road with flows both ways: about 30 vehicles in the world, long
// enough for 2000 ticks at 8 m/s.
WorldSetup bench_setup() {
  StraightRoadParams p;
  p.length = 1100;
  p.lanes_fwd = 2;
  p.lanes_back = 2;
  p.parking = 2.5;
  WorldSetup s;
  s.network = straight_road(p);
  s.route_edges = {"fwd"};
  s.start_s = 150;
  s.end_margin = 20;
  s.start_speed = 8;
  for (int lane = 0; lane < 2; ++lane) {
    TrafficSpec b;
    b.id = fmt::format("bg_back{}", lane);
    b.edges = {"back"};
    b.end = 400;
    b.period = 6.0;
    b.depart_lane = std::to_string(1 + lane);
    s.traffic.push_back(b);
    TrafficSpec f = b;
    f.id = fmt::format("bg_fwd{}", lane);
    f.edges = {"fwd"};
    f.depart_lane = std::to_string(2 + lane);
    f.period = 6.0;
    s.traffic.push_back(f);
  }
  s.weather.precipitation = 60;
  return s;
}

}  // namespace

std::string SimBenchResult::to_text() const {
  return fmt::format(
      "bench sim: {} ticks, {:.1f} vehicles on average (median us per tick)\n"
      "  sumo step+ego    {:8.1f}\n  actor sync       {:8.1f}\n  box2d            {:8.1f}\n"
      "  sensors (camera) {:8.1f}\n  criteria         {:8.1f}\n  agent (cruise)   {:8.1f}\n"
      "  whole tick       {:8.1f}   (p90 {:.1f})\n  simulated/wall   {:8.1f}x real time\n",
      ticks, mean_vehicles, sumo, world_sync, box2d, sensors, criteria, agent, total, total_p90, realtime_factor);
}

Result<SimBenchResult> run_sim_bench(const SimBenchOptions& opt) {
  cv::setNumThreads(1);
  WorldSetup setup = bench_setup();
  World world;
  if (Status st = world.load(setup, opt.seed, opt.cache_dir.empty() ? default_cache_dir() : opt.cache_dir); !st)
    return st;
  // Warm-up: let the flows fill the road before measuring.
  CruiseAgent agent;
  AgentContext ctx;
  ctx.route = &world.route();
  ctx.settings["speed"] = "8";
  if (Status st = agent.setup(ctx); !st) return st;
  RouteCriteria criteria(world.route(), world.lanes());
  SensorRenderer renderer{SensorConfig{}};
  renderer.set_map(&world.lanes());
  std::vector<double> sumo, sync, box, sens, crit, ag, total;
  double vehicles = 0;
  Control control;
  auto wall0 = Clock::now();
  int measured = 0;
  for (int i = 0; i < opt.ticks; ++i) {
    auto t0 = Clock::now();
    if (Status st = world.step(control); !st) return st;
    auto t1 = Clock::now();
    SensorFrame f;
    f.time = world.time();
    f.speed = world.ego().speed;
    f.gnss = world.ego().position;
    f.compass = world.ego().yaw;
    f.target_points = target_points(world.route(), criteria.route_index(), world.ego().pose());
    if (opt.camera) renderer.render_camera(world.snapshot(false), renderer.config().front, &f.front);
    auto t2 = Clock::now();
    auto out = agent.step(f, nullptr);
    if (!out) return out.status();
    control = out->control;
    auto t3 = Clock::now();
    criteria.tick(world.criteria_tick());
    auto t4 = Clock::now();
    auto us = [](Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::micro>(b - a).count(); };
    sumo.push_back(world.timings().sumo_us);
    sync.push_back(world.timings().sync_us);
    box.push_back(world.timings().box2d_us);
    sens.push_back(us(t1, t2));
    ag.push_back(us(t2, t3));
    crit.push_back(us(t3, t4));
    total.push_back(us(t0, t4));
    int nveh = 0;
    for (const auto& a : world.actors()) nveh += a.kind == ActorKind::Vehicle;
    vehicles += nveh;
    ++measured;
    if (criteria.end() != RouteEnd::Running) break;
  }
  double wall = std::chrono::duration<double>(Clock::now() - wall0).count();
  SimBenchResult r;
  r.ticks = measured;
  r.mean_vehicles = measured ? vehicles / measured : 0;
  r.sumo = median(sumo);
  r.world_sync = median(sync);
  r.box2d = median(box);
  r.sensors = median(sens);
  r.criteria = median(crit);
  r.agent = median(ag);
  r.total = median(total);
  r.total_p90 = percentile(total, 0.9);
  r.realtime_factor = wall > 0 ? measured * kTickSeconds / wall : 0;
  world.close();
  return r;
}

}  // namespace cvla
