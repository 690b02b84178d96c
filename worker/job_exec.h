// Runs one job of the campaign protocol in this process and reports its outcome.
//
// Contract:
// - kind "route": run_route_job() with the job's suite, route, seed, agent, settings and attempt;
//   the outcome is the route record JSON (sim/route_record.h to_json) and its keyframe log.
// - kind "noop": no simulation; the job's record (route_job.h job_record) with route completion
//   100, status Perfect (orchestration benchmarks and tests). Fault hooks apply. Bad input
//   (unknown suite, route, agent or sim.* setting) is error class "bad_input"; any other kind is
//   "unknown_kind".
// - One simulation at a time per process (libsumo); jobs run one after another.
//
// FAULT-INJECTION HOOKS (tests only; never set them in a real campaign). Job settings read and
// removed here before the route runs, so they never reach the simulator or the config hash:
//   sim.crash_worker=1           std::abort() the whole worker process before running the route
//   sim.crash_worker_route=K     ...only for route K
//   sim.crash_worker_attempts=A  ...only while the job's attempt <= A (later attempts run normally)
//   sim.hang_worker=1            sleep forever instead of running (exercises the job time limit)
//   sim.sleep_s=S                sleep S seconds, then run normally (a job of known length, for
//                                tests of queued jobs and time limits; never inline in the worker)
// Faults of the wire itself (a message lost or sent twice) are a faulty Link in the tests
// (tests/protocol/faulty_link.h), not job settings.
#pragma once
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "protocol/job.h"

namespace cvla {

struct JobOutcome {
  bool ok = false;
  nlohmann::json record;    // ok: the route record
  nlohmann::json frames;    // ok: the keyframe log (worker/keyframes.h)
  std::string error_class;  // !ok: bad_input | unknown_kind | crash
  std::string text;         // !ok: one line
  double wall_s = 0;
};

struct FaultHooks {
  bool crash = false;   // abort before running
  bool hang = false;    // sleep forever
  double sleep_s = 0;   // sleep this long first
};

// The hooks that apply to this job (route and attempt filters evaluated).
FaultHooks fault_hooks(const proto::Job& job);
// The job's settings without the hook keys.
std::map<std::string, std::string> without_fault_hooks(const std::map<std::string, std::string>& settings);

// Runs the job (crash/hang hooks act here). `cache_dir` empty: the default network cache.
JobOutcome execute_job(const proto::Job& job, const std::string& cache_dir = "");

}  // namespace cvla
