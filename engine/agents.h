// The agent registry: names usable as `--agent NAME`.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "core/agent.h"

namespace cvla {

std::vector<std::string> agent_names();
// One-line error naming the agent when it is unknown.
Result<std::unique_ptr<Agent>> make_agent(const std::string& name);

}  // namespace cvla
