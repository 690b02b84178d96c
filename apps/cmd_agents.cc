// criticvla agents [show NAME [--json]]: the agents this binary knows and their declared settings
// (core/settings.h). `show world` lists the world's sim.* settings.
#include <fmt/format.h>

#include <cmath>
#include <iostream>

#include "apps/commands.h"
#include "engine/agents.h"
#include "worker/world_settings.h"

namespace cvla::app {

namespace {

// One line per setting: key, type and range or choices, default, doc.
void print_schema(const SettingsSchema& s) {
  for (const auto& d : s.defs()) {
    std::string type = to_string(d.type);
    if (d.type == SettingType::Choice) {
      type.clear();
      for (const auto& c : d.choices) type += (type.empty() ? "" : "|") + c;
    } else if (d.type == SettingType::Integer || d.type == SettingType::Number) {
      auto bound = [&](double v) {
        if (std::isinf(v)) return std::string(v < 0 ? "-inf" : "inf");
        return d.type == SettingType::Integer ? fmt::format("{}", static_cast<int64_t>(v)) : fmt::format("{}", v);
      };
      type += fmt::format(" [{}, {}]", bound(d.min), bound(d.max));
    }
    std::cout << fmt::format("  {:<28} {:<32} default {:<12} {}\n", s.prefix() + d.name, type,
                             d.default_value ? *d.default_value : "(unset)", d.doc);
  }
}

}  // namespace

void add_agents_commands(CLI::App& app) {
  auto* agents = app.add_subcommand("agents", "The agents (--agent NAME) and their settings");
  agents->callback([agents] {
    if (!agents->get_subcommands().empty()) return;
    for (const auto& name : agent_names()) {
      auto a = make_agent(name);
      if (!a) return fail(kExitFailed, a.message());
      std::cout << fmt::format("{:<12} {} settings\n", name, (*a)->settings_schema().defs().size());
    }
    std::cout << fmt::format("{:<12} {} settings (sim.*: `criticvla agents show world`)\n", "world",
                             world_settings_schema().defs().size());
  });
  auto* show = agents->add_subcommand("show", "Every setting of one agent (or `world`): type, default, doc");
  struct Opts {
    std::string name;
    bool json = false;
  };
  auto o = std::make_shared<Opts>();
  show->add_option("NAME", o->name, "Agent name, or `world` for the sim.* settings")->required();
  show->add_flag("--json", o->json, "JSON: [{key, type, default, min, max, choices, doc}]");
  show->callback([o] {
    const SettingsSchema* schema = nullptr;
    std::unique_ptr<Agent> agent;
    if (o->name == "world") {
      schema = &world_settings_schema();
    } else {
      auto a = make_agent(o->name);
      if (!a) return fail(kExitBadInput, a.message());
      agent = std::move(*a);
      schema = &agent->settings_schema();
    }
    if (o->json) {
      std::cout << nlohmann::json{{"name", o->name}, {"settings", schema->to_json()}}.dump(2) << "\n";
      return;
    }
    std::cout << fmt::format("{}: {} settings (--set KEY=VALUE, or [settings] in a campaign spec)\n", o->name,
                             schema->defs().size());
    print_schema(*schema);
  });
}

}  // namespace cvla::app
