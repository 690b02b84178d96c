// Drives one route end to end in Bench2Drive's tick order and returns its record:
// world step -> tick cap -> agent (at its own rate) -> control -> scenario behaviours -> criteria.
#pragma once
#include <functional>
#include <map>
#include <memory>
#include <string>

#include "core/agent.h"
#include "sim/criteria.h"
#include "sim/route_record.h"
#include "sim/sensors.h"
#include "sim/world.h"

namespace cvla {

constexpr int kMaxTicks = 4000;  // Bench2Drive's hard cap: the 4001st tick aborts (TickRuntime)

// Scenario behaviours hook into the loop after the agent has acted and before the criteria tick.
class ScenarioHooks {
 public:
  virtual ~ScenarioHooks() = default;
  virtual Status on_start(World& world, RouteCriteria& criteria) { return Status::ok(); }
  virtual Status on_tick(World& world, RouteCriteria& criteria) = 0;
  // Called once when the route ends, before the criteria are finished.
  virtual void on_finish(World& world, RouteCriteria& criteria) {}
};

// Identity of the route in its suite.
struct RouteMeta {
  std::string suite;
  int index = 0;
  std::string scenario_type;
  std::string scenario_name;
  std::string town = "Procedural";
  std::string weather_id;
};

struct RunOptions {
  uint64_t seed = 0;
  std::string agent;
  std::map<std::string, std::string> settings;  // every --set key=value, for the config hash
  int max_ticks = kMaxTicks;
  SensorConfig sensors;
  bool render_camera = true;  // a camera frame every agent step
  std::string cache_dir;
  int attempt = 1;
  // Observer of every tick (for keyframe logging, benchmarks); may be empty.
  std::function<void(const World&, const SensorFrame&, const AgentOutput*)> on_tick;
};

// Hash of the agent name and every setting, in key order: equal configs, equal hashes.
std::string config_hash(const std::string& agent, const std::map<std::string, std::string>& settings);

// Never throws: any failure becomes a record with the matching status
// ("Failed - Simulation crashed", "Failed - Agent crashed", "Failed - Agent couldn't be set up").
RouteRecord run_route(const WorldSetup& setup, const RouteMeta& meta, Agent& agent, ScenarioHooks* hooks,
                      const RunOptions& opt);

// Target points for the sensor frame: route points about 5, 15, 30 and 50 m ahead, ego frame.
std::vector<Vec2> target_points(const DenseRoute& route, int route_index, const Pose2& ego);

}  // namespace cvla
