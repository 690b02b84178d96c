// Subcommand registration for the one `criticvla` binary. Each command reports errors as one
// line on stderr and a non-zero exit code.
#pragma once
#include <CLI/CLI.hpp>
#include <map>
#include <string>
#include <vector>

#include "core/status.h"

namespace cvla::app {

// Exit codes: 0 ok, 1 the job ran but failed, 2 bad input.
constexpr int kExitOk = 0, kExitFailed = 1, kExitBadInput = 2;

// The command's body sets this; main returns it.
int& exit_code();

void add_route_commands(CLI::App& app);
void add_scenario_commands(CLI::App& app);
void add_suite_commands(CLI::App& app);
void add_bench_commands(CLI::App& app);
void add_bench_engine_command(CLI::App& app);  // bench engine (after add_bench_commands)
void add_campaign_commands(CLI::App& app);  // campaign run|plan|slurm|k8s
void add_worker_commands(CLI::App& app);    // worker --connect
void add_keys_commands(CLI::App& app);      // keys --out
void add_results_commands(CLI::App& app);   // results, export b2d, import b2d
void add_annotate_commands(CLI::App& app);  // annotate; bench annotate (after add_bench_commands)
void add_bench_annotate_command(CLI::App& bench);  // bench annotate, from add_annotate_commands
void add_report_commands(CLI::App& app);    // report, nightly compare
void add_dataset_commands(CLI::App& app);   // dataset build|stats|show (CriticDrive)
void add_train_commands(CLI::App& app);     // train stage1|stage2|init (and polish)
void add_train_polish_command(CLI::App& train);  // train polish, from add_train_commands
void add_eval_commands(CLI::App& app);      // eval open-loop
void add_analyze_commands(CLI::App& app);   // analyze theorem
void add_agents_commands(CLI::App& app);    // agents [show NAME]
void add_models_commands(CLI::App& app);    // models build|show (pipeline/build.h)

// Parses repeated --set key=value; keys must start with one of `prefixes`.
Result<std::map<std::string, std::string>> parse_settings(const std::vector<std::string>& items,
                                                          const std::vector<std::string>& prefixes);
// Prints "criticvla: <message>" to stderr and sets the exit code.
void fail(int code, const std::string& message);

}  // namespace cvla::app
