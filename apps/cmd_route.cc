// criticvla route run: drive one route and print its record.
#include <fmt/format.h>

#include <filesystem>
#include <fstream>
#include <iostream>

#include "apps/commands.h"
#include "engine/model/model_agent.h"
#include "sim/sensors.h"
#include "worker/route_job.h"
#include "worker/world_settings.h"

namespace cvla::app {

void add_route_commands(CLI::App& app) {
  auto* route = app.add_subcommand("route", "Run single routes");
  route->require_subcommand(1);
  auto* run = route->add_subcommand("run", "Drive one route (suite + index + seed) and print its record");
  struct Opts {
    std::string suite, agent = "cruise", out, frames;
    int index = 0;
    uint64_t seed = 0;
    int attempt = 1;
    std::vector<std::string> sets;
    bool json = false;
  };
  auto o = std::make_shared<Opts>();
  run->add_option("--suite", o->suite, "Suite name (see `criticvla scenarios suites`)")->required();
  run->add_option("--route", o->index, "Route index in the suite")->required();
  run->add_option("--agent", o->agent, "Agent name (cruise)");
  run->add_option("--seed", o->seed, "Seed of the route (traffic, agent)");
  run->add_option("--set", o->sets, "key=value override: agent.* (agent settings) or sim.* (sensors, tick cap)");
  run->add_option("--attempt", o->attempt, "Attempt number recorded in the record")->check(CLI::Range(1, 100));
  run->add_option("--out", o->out, "Also write the JSON record to this file (atomically)");
  run->add_option("--frames", o->frames, "Write the front camera and a bird's-eye view every 10 agent steps here");
  run->add_flag("--json", o->json, "Print the record as JSON (Bench2Drive layout plus criticvla fields)");
  run->callback([o] {
    auto sets = parse_settings(o->sets, {"agent.", "sim."});
    if (!sets) return fail(kExitBadInput, sets.message());
    auto checked = check_settings(o->agent, *sets);
    if (!checked) return fail(kExitBadInput, "--set " + checked.message());
    *sets = checked->given;
    RouteJob job;
    job.suite = o->suite;
    job.route = o->index;
    job.seed = o->seed;
    job.agent = o->agent;
    job.settings = *sets;
    // Pinned as a campaign pins it, so the record's config hash is the one a campaign job of the
    // same settings files. A pin that fails means setup fails too: setup then says why, in its words.
    (void)model::pin_model(job.agent, &job.settings);
    job.attempt = o->attempt;
    std::function<void(const World&, const SensorFrame&, const AgentOutput*)> on_tick;
    std::shared_ptr<SensorRenderer> bev;
    if (!o->frames.empty()) {
      std::error_code ec;
      std::filesystem::create_directories(o->frames, ec);
      if (ec) return fail(kExitBadInput, fmt::format("--frames {}: {}", o->frames, ec.message()));
      bev = std::make_shared<SensorRenderer>(SensorConfig{});
      std::string dir = o->frames;
      on_tick = [bev, dir](const World& w, const SensorFrame& f, const AgentOutput* out) {
        if (!out || f.step % 10 != 0) return;
        bev->set_map(&w.lanes());
        Image img;
        bev->render_bev(w.snapshot(false), &img);
        SensorRenderer::write_png(img, fmt::format("{}/bev_{:05d}.png", dir, f.step));
        if (!f.front.empty()) SensorRenderer::write_png(f.front, fmt::format("{}/front_{:05d}.png", dir, f.step));
      };
    }
    auto rec = run_route_job(job, on_tick);
    if (!rec) return fail(kExitBadInput, rec.message());
    std::string text = to_json(*rec).dump(2);
    if (!o->out.empty()) {
      std::string tmp = o->out + ".tmp";
      std::ofstream f(tmp, std::ios::trunc);
      f << text << "\n";
      f.close();
      if (!f || std::rename(tmp.c_str(), o->out.c_str()) != 0)
        return fail(kExitFailed, fmt::format("--out {}: cannot write", o->out));
    }
    if (o->json) {
      std::cout << text << std::endl;
    } else {
      std::cout << fmt::format("{} route {} seed {} agent {}: {}  RC {:.2f}  penalty {:.4f}  DS {:.2f}  ({:.1f} s game, {:.2f} s wall)\n",
                               rec->suite, rec->route_index, rec->seed, rec->agent, rec->status(), rec->route_completion,
                               rec->penalty(), rec->score(), rec->duration_game, rec->duration_system);
      for (const auto& e : rec->events)
        if (e.kind != InfractionKind::MinSpeed) std::cout << "  " << json_key(e.kind) << ": " << e.message << "\n";
    }
    if (rec->end == RouteEnd::AgentSetupFailed) {
      std::string why = rec->agent_stats.value("error", std::string("agent setup failed"));
      fail(kExitBadInput, fmt::format("agent '{}' couldn't be set up: {}", o->agent, why));
    }
  });
}

}  // namespace cvla::app
