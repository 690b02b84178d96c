#include "sim/route_runner.h"

#include <fmt/format.h>

#include <chrono>

#include "core/comfort.h"
#include "core/hash.h"
#include "core/version.h"
#include "sim/motion_sample.h"

namespace cvla {

std::string config_hash(const std::string& agent, const std::map<std::string, std::string>& settings) {
  std::string canon = "agent=" + agent + "\n";
  for (const auto& [k, v] : settings) canon += k + "=" + v + "\n";
  return hex64(fnv1a64(canon));
}

std::vector<Vec2> target_points(const DenseRoute& route, int route_index, const Pose2& ego) {
  std::vector<Vec2> out;
  if (route.empty()) return out;
  const auto& cum = route.cumulative();
  size_t i = std::clamp<size_t>(route_index, 0, route.size() - 1);
  for (double ahead : {5.0, 15.0, 30.0, 50.0}) {
    double s = std::min(cum[i] + ahead, route.length());
    size_t j = std::lower_bound(cum.begin(), cum.end(), s) - cum.begin();
    j = std::min(j, route.size() - 1);
    out.push_back(ego.to_local(route[j].p));
  }
  return out;
}

MotionSample motion_sample(const EgoState& e) {
  MotionSample m;
  m.acceleration = e.acceleration;
  m.forward = e.forward();
  m.right = Vec2(std::sin(e.yaw), -std::cos(e.yaw));
  // Bench2Drive's metric_info stores CARLA's angular velocity in deg/s; the comfort tool reads it so.
  m.yaw_rate_deg_s = rad2deg(e.yaw_rate);
  return m;
}

RouteRecord run_route(const WorldSetup& setup, const RouteMeta& meta, Agent& agent, ScenarioHooks* hooks,
                      const RunOptions& opt) {
  auto wall0 = std::chrono::steady_clock::now();
  auto wall = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count(); };
  World world;
  RouteRecord rec;
  rec.suite = meta.suite;
  rec.route_index = meta.index;
  rec.scenario_type = meta.scenario_type;
  rec.scenario_name = meta.scenario_name;
  rec.town = meta.town;
  rec.weather_id = meta.weather_id;
  rec.seed = opt.seed;
  rec.agent = opt.agent;
  rec.config_hash = config_hash(opt.agent, opt.settings);
  rec.attempt = opt.attempt;
  rec.code_version = git_version();
  rec.wall_time = wall_time_now();
  auto fail_early = [&](RouteEnd end, const std::string& why) {
    rec.end = end;
    rec.agent_stats["error"] = why;
    rec.duration_system = wall();
    return rec;
  };

  Status st;
  try {
    st = world.load(setup, opt.seed, opt.cache_dir);
  } catch (const std::exception& e) {
    st = Status::error(fmt::format("world load: {}", e.what()));
  }
  if (!st) return fail_early(RouteEnd::SimulationCrashed, st.message());
  rec.route_length = world.route().length();
  rec.route_points = static_cast<int>(world.route().size());
  int fj = world.route().first_junction_index();
  rec.first_junction_point = fj < 0 ? -1 : fj + 1;

  AgentContext ctx;
  ctx.route = &world.route();
  ctx.seed = derive_seed(opt.seed, "agent");
  ctx.route_seed = opt.seed;
  ctx.suite = meta.suite;
  ctx.route_index = meta.index;
  ctx.scenario_type = meta.scenario_type;
  for (const auto& [k, v] : opt.settings)
    if (k.rfind("agent.", 0) == 0) ctx.settings[k.substr(6)] = v;
  Status ast;
  try {
    ast = agent.setup(ctx);
  } catch (const std::exception& e) {
    ast = Status::error(e.what());
  }
  if (!ast) return fail_early(RouteEnd::AgentSetupFailed, ast.message());

  RouteCriteria criteria(world.route(), world.lanes());
  SensorRenderer renderer(opt.sensors);
  renderer.set_map(&world.lanes());
  if (hooks) {
    Status hs = hooks->on_start(world, criteria);
    if (!hs) return fail_early(RouteEnd::SimulationCrashed, hs.message());
  }

  Control control;
  std::vector<MotionSample> samples;
  samples.reserve(opt.max_ticks);
  RouteEnd end = RouteEnd::Running;
  int agent_steps = 0;
  const int interval = std::max(1, agent.tick_interval());
  std::string error;
  while (end == RouteEnd::Running) {
    Status s = world.step(control);
    if (!s) {
      end = RouteEnd::SimulationCrashed;
      error = s.message();
      break;
    }
    if (world.tick() > opt.max_ticks) {
      end = RouteEnd::TickCap;
      break;
    }
    SensorFrame frame;
    const AgentOutput* out_ptr = nullptr;
    AgentOutput out;
    if ((world.tick() - 1) % interval == 0) {
      const EgoState& e = world.ego();
      frame.time = world.time();
      frame.step = agent_steps;
      frame.speed = e.speed;
      frame.gnss = e.position;
      frame.compass = e.yaw;
      frame.target_points = target_points(world.route(), criteria.route_index(), e.pose());
      PrivilegedSnapshot snap = world.snapshot(agent.wants_privileged());
      snap.route_index = criteria.route_index();
      if (opt.render_camera) {
        renderer.render_camera(snap, opt.sensors.front, &frame.front);
        if (opt.sensors.rear_enabled) renderer.render_camera(snap, opt.sensors.rear, &frame.rear);
      }
      Result<AgentOutput> r = Status::error("agent did not run");
      try {
        r = agent.step(frame, agent.wants_privileged() ? &snap : nullptr);
      } catch (const std::exception& ex) {
        r = Status::error(ex.what());
      }
      if (!r) {
        end = RouteEnd::AgentCrashed;
        error = r.message();
        break;
      }
      out = std::move(r).value();
      control = out.control;
      out_ptr = &out;
      ++agent_steps;
      samples.push_back(motion_sample(e));
    }
    if (hooks) {
      Status hs = hooks->on_tick(world, criteria);
      if (!hs) {
        end = RouteEnd::SimulationCrashed;
        error = hs.message();
        break;
      }
    }
    criteria.tick(world.criteria_tick());
    if (opt.on_tick) opt.on_tick(world, frame, out_ptr);
    end = criteria.end();
  }
  if (hooks) hooks->on_finish(world, criteria);
  criteria.finish(end, world.time());
  rec = make_record(criteria, rec);
  rec.end = end;
  rec.ticks = std::min(world.tick(), opt.max_ticks);
  rec.duration_game = world.time();
  rec.comfort = comfort_route_score(samples);
  const nlohmann::json agent_counts = agent.stats();  // (items() of a temporary would dangle)
  for (const auto& [k, v] : agent_counts.items()) rec.agent_stats[k] = v;
  rec.agent_stats["agent_steps"] = agent_steps;
  if (!error.empty()) rec.agent_stats["error"] = error;
  rec.duration_system = wall();
  world.close();
  return rec;
}

}  // namespace cvla
