// The campaign coordinator: plans a campaign into the store, then shards its jobs over worker
// processes through one ZeroMQ ROUTER socket (protocol: protocol/protocol.h, over a Link: protocol/link.h).
//
// Contract:
// - Planning: the whole plan (create_campaign + one add_run per variant x seed, each planning its
//   routes) is in the store before the first job is sent. A campaign name already in the store is
//   refused unless `resume`; with `resume` the stored runs must match the spec (variant, seed,
//   config hash, routes) and only jobs without a result are queued again.
// - One coordinator per database: an exclusive lock on "<db>.lock" (flock, released by the kernel
//   even on SIGKILL); a second coordinator fails at once with a one-line error.
// - Durability: a result is written before its ack is sent: the results that arrive together
//   (one read of the socket, at most 512) are written in ONE transaction (Store::put_result_batch)
//   and then acknowledged; a result for a job that already has one is acknowledged and not stored
//   again; a result that fails the record check counts as a failed attempt.
// - Prefetch: a worker that announces `slots` may hold several jobs (protocol/protocol.h); it is sent up to
//   min(slots, opt.prefetch) of them, or with opt.prefetch = 0 (auto) as many as it finishes in
//   about 50 ms by its recent job length (one until its first result; long jobs go one at a
//   time, so the campaign's end is not held up by a job queued behind a long one).
// - Liveness: heartbeats every spec.heartbeat_s both ways; a worker silent for
//   spec.dead_after_beats beats is dead and every job it held is re-queued; a job running longer
//   than spec.job_timeout_s (counted from when it started, after the worker's previous job: time
//   in a worker's queue does not count) is abandoned (a local worker is killed) and re-queued,
//   the jobs queued behind it with no attempt counted. A loss of a worker that held one job is one
//   failed attempt of that job; a loss of a worker that held several counts none (its last result
//   may have been lost with it, so which job was running is uncertain) and they run alone from
//   then on, one per worker with nothing queued behind, so a job that keeps crashing its worker is
//   charged exactly. A job with spec.retries failed attempts is stored with the record of
//   hooks.failed_record ("Failed - Simulation crashed") and the campaign goes on.
// - Crash records: a result whose status is "Failed - Agent crashed", "Failed - Simulation
//   crashed" or "Failed - Agent couldn't be set up" (a policy server that died or was not up, a
//   simulator crash) is acknowledged and counts as a failed attempt while attempts remain; the
//   last attempt's record is stored as it is (is_retried_status).
// - Local workers: `local_workers` processes of `worker_exe worker --connect ...` are started,
//   die with the coordinator (PR_SET_PDEATHSIG), are replaced when they die while jobs remain,
//   and are stopped (stop message, then SIGKILL after a grace period) at the end.
// - Bad input reported by a worker (error class bad_input, e.g. an unknown sim.* setting) stops
//   the campaign with exit code 2: retrying cannot help. Finished results stay.
// - SIGINT / SIGTERM stop cleanly: finished results stay, running and queued jobs are abandoned
//   (they run again on --resume), exit code 130.
// - Malformed messages and messages of another protocol version never stop the coordinator; the
//   sender gets an error message (fatal for a version mismatch) and is not given jobs.
// - A peer is a worker only after its `ready`: any other message from a peer it does not know is
//   answered with a protocol error, never with a job.
// The parts: plan.h (planning into the store), broker.h (dispatch and liveness), local_workers.h,
// progress.h; the wire is protocol/.
#pragma once
#include <functional>
#include <iosfwd>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "protocol/protocol.h"
#include "coordinator/spec.h"
#include "core/status.h"

namespace cvla {

// The record statuses that are retried as failed attempts (see Crash records above).
bool is_retried_status(const std::string& status);

class Store;

// What the coordinator needs from the simulator side, injected by the app.
struct CampaignHooks {
  // The record stored for a job that failed every attempt: status "Failed - Simulation crashed",
  // RC 0, all infraction lists empty, identity from the job.
  std::function<nlohmann::json(const proto::Job& job, int attempts, const std::string& why)> failed_record;
  // Checks a result's record before it is stored (parses, and is the job's suite/route/seed).
  std::function<Status(const proto::Job& job, const nlohmann::json& record)> check_record;
};

struct CoordinatorOptions {
  std::string db_path;
  std::vector<std::string> binds;  // extra endpoints (--bind); local workers use an ipc endpoint
  int local_workers = 0;
  std::string worker_exe;         // the criticvla binary for local workers
  std::string worker_log;         // local workers' stdout+stderr (appended); "" = <db>.workers.log
  bool resume = false;
  std::string curve_secret_file;  // CURVE server secret key file; empty = no CURVE
  std::string curve_allowed_dir;  // folder of allowed worker *.pub keys
  bool quiet = false;             // no line per job; only start, problems and the summary
  // synchronous=FULL: an acknowledged result survives power loss too (fsync per commit); false:
  // NORMAL, it survives any process crash (results/store.h StoreOptions).
  bool sync_full = true;
  // Jobs a worker may hold at once (running + queued), at most what it announces; 0 = auto.
  int prefetch = 0;
  // A live one-line bar (redrawn with \r; for a terminal) instead of a line per job: done, failed,
  // running, ETA and the running DS / SR. Other lines (workers joining, problems) print above it.
  bool bar = false;
  std::ostream* out = nullptr;    // progress and summary (default std::cout)
};

struct CampaignOutcome {
  int exit_code = 0;  // 0 done, 1 failed, 2 bad input, 130 interrupted
  int64_t campaign_id = 0;
  int planned_jobs = 0, already_done = 0, stored = 0, failed_jobs = 0, duplicates = 0;
  int worker_deaths = 0, retries = 0;
  double loop_s = 0;    // seconds from starting the workers to the last stored job
  double start_s = 0;   // of loop_s, seconds until the first job was sent (workers starting)
  std::string message;  // one line when exit_code != 0
};

// Runs the campaign to the end (or to the first fatal problem) and prints progress, then the
// per-variant summary from the stored records.
CampaignOutcome run_campaign(const CampaignSpec& spec, const CoordinatorOptions& opt, const CampaignHooks& hooks);

// The per-variant summary of a stored campaign: DS mean ± std and SR mean ± std over seeds.
Result<std::string> campaign_summary(Store& store, int64_t campaign_id);

}  // namespace cvla
