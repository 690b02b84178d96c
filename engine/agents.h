// The agent registry: names usable as `--agent NAME`.
//
// Built in (cvla_engine): `cruise`, `expert`. Modules that cvla_engine cannot depend on (the
// libtorch model agents in engine/model) add theirs at program start with register_agent();
// the `criticvla` binary does so in main() (cvla::model::register_model_agents()), before any
// command runs, so `route run`, `campaign` catalogues and `worker` processes (the same binary,
// exec'd by the coordinator) all see them.
#pragma once
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/agent.h"

namespace cvla {

using AgentFactory = std::function<std::unique_ptr<Agent>()>;

// Built-in names first, then registered ones in registration order.
std::vector<std::string> agent_names();
// One-line error naming the agent when it is unknown.
Result<std::unique_ptr<Agent>> make_agent(const std::string& name);
// Adds (or, for a name registered before, replaces) an agent. A built-in name or an empty factory
// is an error. Thread-safe; meant for start-up.
Status register_agent(const std::string& name, AgentFactory factory);

}  // namespace cvla
