// criticvla worker: one campaign worker process (worker/worker_client.h) that runs the jobs a
// coordinator sends, one at a time (a few may wait in its queue), in this process (worker/job_exec.h).
#include <iostream>

#include "apps/commands.h"
#include "worker/job_exec.h"
#include "worker/worker_client.h"

namespace cvla::app {

void add_worker_commands(CLI::App& app) {
  auto* w = app.add_subcommand("worker", "Run campaign jobs for a coordinator (criticvla campaign run)");
  auto o = std::make_shared<WorkerOptions>();
  w->add_option("--connect", o->connect, "The coordinator's endpoint, e.g. tcp://head:5555 or ipc:///tmp/x.ipc")
      ->required();
  w->add_option("--name", o->name, "Name the coordinator shows (default <host>-<pid>)");
  w->add_option("--curve-secret", o->curve_secret_file, "CURVE: this worker's secret key file (criticvla keys)");
  w->add_option("--curve-server", o->curve_server_file, "CURVE: the coordinator's public key file");
  w->add_option("--idle-exit", o->idle_exit_s, "Exit after this many seconds without a coordinator (0: never)")
      ->check(CLI::Range(0.0, 1e9));
  w->add_option("--max-jobs", o->max_jobs, "Exit after this many jobs (0: no limit)")->check(CLI::Range(0, 1000000000));
  w->add_option("--slots", o->slots,
                "Jobs this worker may hold at once, running + queued (default 32; 1: no prefetch). They still run "
                "one at a time; the coordinator decides how many to send")
      ->check(CLI::Range(1, proto::kMaxSlots));
  w->callback([o] {
    std::string error;
    int code = run_worker(*o, [](const proto::Job& job) { return execute_job(job); }, &error);
    if (code != 0) {
      if (!error.empty()) return fail(code, error);
      exit_code() = code;
    }
  });
}

}  // namespace cvla::app
