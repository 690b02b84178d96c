// The worker process's side of the campaign protocol (protocol/protocol.h) over a Link (a DEALER
// connected to the coordinator's ROUTER, protocol/zmq_link.h); jobs run one at a time on a job
// thread (one simulation per process) while the main thread keeps heartbeating.
//
// Contract:
// - Sends `ready` on start and again whenever the coordinator has been silent for dead_beats
//   heartbeats (so a restarted coordinator learns it, including the job it is still running);
//   heartbeats every heartbeat_s (the coordinator's values, once it has sent them). A non-fatal
//   error of class protocol (the coordinator does not know it) makes it send `ready` again.
// - A result is kept and re-sent (every dead_beats beats) until the coordinator acks it, so a
//   result survives a coordinator restart; the coordinator stores duplicates once.
// - A job running longer than its timeout_s: the worker reports error class "timeout" and exits
//   with code 4 (the job thread cannot be cancelled; a launcher starts a fresh worker).
// - Prefetch: `ready` announces `slots`, the jobs it may hold at once (running + queued); jobs
//   that arrive while one runs wait in a queue and run one at a time in arrival order. Each job's
//   time limit counts from when it starts running. `ready` also names the queued jobs, so a
//   restarted coordinator can adopt them. A job that arrives while `slots` are held is answered
//   with error class "busy". `stop`, a fatal error or a time limit abandon the queued jobs too
//   (the coordinator re-queues what it has no result for).
// - `stop` from the coordinator: exit 0. A fatal `error` (protocol version, refused): exit 2.
//   CURVE authentication refused by the coordinator: exit 3 with a one-line reason.
// - idle_exit_s > 0: exit 0 after that long without hearing from any coordinator.
// - CURVE: the worker's secret key file (its public key is derived) and the coordinator's public
//   key file; the environment variables CVLA_CURVE_SECRET / CVLA_CURVE_SERVER (Z85 text) are used
//   when the files are not given (how a coordinator hands keys to its local workers).
#pragma once
#include <functional>
#include <iosfwd>
#include <memory>
#include <string>

#include "core/status.h"
#include "protocol/zmq_link.h"
#include "worker/job_exec.h"

namespace cvla {

struct WorkerOptions {
  std::string connect;  // e.g. tcp://127.0.0.1:5555, ipc:///tmp/x.ipc
  std::string name;     // shown by the coordinator; default "<host>-<pid>"
  std::string curve_secret_file, curve_server_file;
  double idle_exit_s = 0;
  int max_jobs = 0;           // exit 0 after this many jobs (0 = no limit)
  // Jobs held at once (running + queued); 1 = no prefetch. With max_jobs, at most max_jobs.
  int slots = kDefaultSlots;
  static constexpr int kDefaultSlots = 32;
  std::ostream* log = nullptr;  // one line per event (default std::cerr)
};

using JobRunner = std::function<JobOutcome(const proto::Job&)>;

// The worker's end of the wire, connecting to opt.connect with the CURVE keys of the contract.
// Errors are one line (setup errors: exit code 2).
Result<std::unique_ptr<proto::ZmqLink>> connect_worker(const WorkerOptions& opt);
// Serves the coordinator at the other end of `link` until the contract says to leave; returns
// the process exit code, with `*error` set for a non-zero one. `link` is closed on the way out.
// It never leaves a job thread behind: leaving while one runs ends the process (std::_Exit).
int serve_worker(proto::Link& link, const WorkerOptions& opt, const JobRunner& runner, std::string* error);
// connect_worker, then serve_worker; setup errors are 2 with `*error` set.
int run_worker(const WorkerOptions& opt, const JobRunner& runner, std::string* error);

}  // namespace cvla
