// The one identity of a job: what a coordinator plans, the wire carries (protocol.h), a worker
// runs (worker/route_job.h RouteJob is a Job plus where to cache networks) and a record names.
//
// Contract:
// - Same (kind, suite, route, seed, agent, settings) -> the same record, bit for bit, on any
//   worker (design.md). `id`, `attempt` and `timeout_s` say which try of which planned job it
//   is; they never change what the job computes.
// - Job ids are "<run id>:<route index>": stable across coordinator restarts on the same store,
//   so a result from a worker that outlived a coordinator can still be matched. A job outside a
//   campaign (`criticvla route run`) has the id "".
#pragma once
#include <cstdint>
#include <map>
#include <string>

namespace cvla::proto {

struct Job {
  std::string id;              // "<run id>:<route index>"; "" outside a campaign
  std::string kind = "route";  // what to run: "route" (one route evaluation) or "noop"
  std::string suite;
  int route = 0;
  uint64_t seed = 0;
  std::string agent;
  std::map<std::string, std::string> settings;  // agent.* / sim.* keys, as `--set`
  int attempt = 1;
  double timeout_s = 0;  // wall-clock limit of the job on the worker; 0 = none

  bool operator==(const Job& o) const {
    return id == o.id && kind == o.kind && suite == o.suite && route == o.route && seed == o.seed &&
           agent == o.agent && settings == o.settings && attempt == o.attempt && timeout_s == o.timeout_s;
  }
};

// "<run id>:<route index>".
std::string job_id(int64_t run_id, int route);
// Splits a job id; false when `id` is not one (nothing written then).
bool parse_job_id(const std::string& id, int64_t* run_id, int* route);

}  // namespace cvla::proto
