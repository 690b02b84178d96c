#include "engine/agents.h"

#include <fmt/format.h>

#include "engine/cruise_agent.h"
#include "engine/expert/expert_agent.h"

namespace cvla {

std::vector<std::string> agent_names() { return {"cruise", "expert"}; }

Result<std::unique_ptr<Agent>> make_agent(const std::string& name) {
  if (name == "cruise") return std::unique_ptr<Agent>(std::make_unique<CruiseAgent>());
  if (name == "expert") return std::unique_ptr<Agent>(std::make_unique<ExpertAgent>());
  std::string known;
  for (const auto& n : agent_names()) known += (known.empty() ? "" : ", ") + n;
  return Status::error(fmt::format("unknown agent '{}' (known: {})", name, known));
}

}  // namespace cvla
