#include "engine/agents.h"

#include <fmt/format.h>

#include <mutex>
#include <utility>

#include "engine/cruise_agent.h"
#include "engine/expert/expert_agent.h"

namespace cvla {

namespace {

const std::vector<std::string>& builtin_names() {
  static const std::vector<std::string> names = {"cruise", "expert"};
  return names;
}

struct Registry {
  std::mutex mu;
  std::vector<std::pair<std::string, AgentFactory>> entries;
};

Registry& registry() {
  static Registry r;
  return r;
}

}  // namespace

std::vector<std::string> agent_names() {
  std::vector<std::string> out = builtin_names();
  auto& r = registry();
  std::lock_guard<std::mutex> lock(r.mu);
  for (const auto& e : r.entries) out.push_back(e.first);
  return out;
}

Status register_agent(const std::string& name, AgentFactory factory) {
  if (name.empty()) return Status::error("register_agent: empty agent name");
  if (!factory) return Status::error(fmt::format("register_agent '{}': no factory", name));
  for (const auto& b : builtin_names())
    if (b == name) return Status::error(fmt::format("register_agent '{}': a built-in agent has that name", name));
  auto& r = registry();
  std::lock_guard<std::mutex> lock(r.mu);
  for (auto& e : r.entries)
    if (e.first == name) {
      e.second = std::move(factory);
      return Status::ok();
    }
  r.entries.emplace_back(name, std::move(factory));
  return Status::ok();
}

Result<std::unique_ptr<Agent>> make_agent(const std::string& name) {
  if (name == "cruise") return std::unique_ptr<Agent>(std::make_unique<CruiseAgent>());
  if (name == "expert") return std::unique_ptr<Agent>(std::make_unique<ExpertAgent>());
  AgentFactory factory;
  {
    auto& r = registry();
    std::lock_guard<std::mutex> lock(r.mu);
    for (const auto& e : r.entries)
      if (e.first == name) factory = e.second;
  }
  if (factory) {
    auto a = factory();
    if (!a) return Status::error(fmt::format("agent '{}': its factory returned nothing", name));
    return a;
  }
  std::string known;
  for (const auto& n : agent_names()) known += (known.empty() ? "" : ", ") + n;
  return Status::error(fmt::format("unknown agent '{}' (known: {})", name, known));
}

}  // namespace cvla
