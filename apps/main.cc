// criticvla: closed-loop driving benchmarks for critic-centric driving models.
#include <cstdio>
#include <cstdlib>

#include "apps/commands.h"
#include "core/version.h"
#include "engine/model/model_agent.h"
#include "engine/remote/remote_agent.h"

namespace cvla::app {

void add_bench_remote_command(CLI::App& app);  // apps/cmd_bench_remote.cc: bench remote

int& exit_code() {
  static int code = kExitOk;
  return code;
}

void fail(int code, const std::string& message) {
  std::fprintf(stderr, "criticvla: %s\n", message.c_str());
  exit_code() = code;
}

Result<std::map<std::string, std::string>> parse_settings(const std::vector<std::string>& items,
                                                          const std::vector<std::string>& prefixes) {
  std::map<std::string, std::string> out;
  for (const auto& it : items) {
    auto eq = it.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == it.size())
      return Status::error("--set '" + it + "': expected key=value");
    std::string key = it.substr(0, eq);
    bool ok = false;
    for (const auto& p : prefixes) ok = ok || key.rfind(p, 0) == 0;
    if (!ok) {
      std::string known;
      for (const auto& p : prefixes) known += (known.empty() ? "" : ", ") + p + "*";
      return Status::error("--set '" + it + "': unknown key (expected " + known + ")");
    }
    out[key] = it.substr(eq + 1);
  }
  return out;
}

}  // namespace cvla::app

int main(int argc, char** argv) {
  // One thread per worker process: determinism and two processes per two cores.
  setenv("OPENBLAS_NUM_THREADS", "1", 0);
  setenv("OMP_NUM_THREADS", "1", 0);
  if (!std::getenv("SUMO_HOME")) setenv("SUMO_HOME", "/usr/share/sumo", 1);
  cvla::model::register_model_agents();  // `stage1`, `criticvla` (libtorch agents; also in workers)
  cvla::remote::register_remote_agent();  // `remote`: a policy server's client (docs/remote_policy.md)
  CLI::App app{"criticvla: closed-loop driving benchmarks for critic-centric driving models"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string(cvla::version()) + " (" + cvla::git_version() + ")");
  cvla::app::add_route_commands(app);
  cvla::app::add_scenario_commands(app);
  cvla::app::add_suite_commands(app);
  cvla::app::add_bench_commands(app);
  cvla::app::add_bench_engine_command(app);
  cvla::app::add_bench_remote_command(app);
  cvla::app::add_campaign_commands(app);
  cvla::app::add_worker_commands(app);
  cvla::app::add_keys_commands(app);
  cvla::app::add_results_commands(app);
  cvla::app::add_annotate_commands(app);
  cvla::app::add_report_commands(app);
  cvla::app::add_dataset_commands(app);
  cvla::app::add_train_commands(app);
  cvla::app::add_eval_commands(app);
  cvla::app::add_analyze_commands(app);
  cvla::app::add_agents_commands(app);
  cvla::app::add_models_commands(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::fprintf(stderr, "criticvla: %s\n", e.what());
    return cvla::app::kExitBadInput;
  }
  return cvla::app::exit_code();
}
