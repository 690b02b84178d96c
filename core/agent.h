// The agent interface: a sensor frame (and, for privileged agents, the snapshot) in,
// a control (and optionally the plan and critique behind it) out.
#pragma once
#include <map>
#include <nlohmann/json.hpp>
#include <memory>
#include <optional>
#include <string>

#include "core/route.h"
#include "core/scene.h"
#include "core/settings.h"
#include "core/status.h"

namespace cvla {

struct AgentContext {
  const DenseRoute* route = nullptr;            // the global plan, world frame
  // agent.* keys of --set / the job, prefix removed, as raw text: the agent reads them once,
  // through its settings_schema() (SettingsDecl::read), into its own settings struct.
  std::map<std::string, std::string> settings;
  uint64_t seed = 0;       // the agent's own stream (derived from the route's seed)
  uint64_t route_seed = 0;  // the route's seed as the job gives it
  // Which route this is (what a remote policy server is told; agents must not drive by it).
  std::string suite, scenario_type;
  int route_index = -1;
};

struct AgentOutput {
  Control control;
  std::optional<Plan> plan;          // the refined (or only) plan, ego frame
  std::optional<Plan> rough_plan;    // Stage-1 plan before critique, when there is one
  std::string critique;              // language critique, empty when none
};

class Agent {
 public:
  virtual ~Agent() = default;
  virtual std::string name() const = 0;
  // Called once before the first step; a failure ends the route as "Agent couldn't be set up".
  virtual Status setup(const AgentContext& ctx) = 0;
  // `priv` is non-null only when wants_privileged() is true.
  virtual Result<AgentOutput> step(const SensorFrame& frame, const PrivilegedSnapshot* priv) = 0;
  virtual bool wants_privileged() const { return false; }
  // Every agent.* setting this agent accepts (prefix "agent."), declared once; campaign planning
  // and `criticvla agents show` read it, setup() reads its settings through it. The reference
  // stays valid for the program's life (agents keep their schema in a function-local static).
  virtual const SettingsSchema& settings_schema() const;
  // Steps between two calls at 20 Hz ticks (2 = 10 Hz); the last control is held in between.
  virtual int tick_interval() const { return 1; }
  // What the agent counted over the route (e.g. critiques written, risks flagged), merged into the
  // record's agent_stats at the end. Counts only, no timings: a record stays deterministic.
  virtual nlohmann::json stats() const { return nlohmann::json::object(); }
};

}  // namespace cvla
