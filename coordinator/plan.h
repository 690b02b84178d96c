// Planning a campaign into the store, and reading its summary back.
//
// Contract:
// - lock_database() takes an exclusive lock on "<db>.lock" (flock, released by the kernel even on
//   SIGKILL) and returns its descriptor; a second coordinator on the same database gets a
//   one-line error at once.
// - plan_campaign() writes the whole plan (create_campaign + one add_run per variant x seed, each
//   planning its routes) before it returns, so it is in the store before the first job is sent.
//   A campaign name already in the store is refused unless `resume`; with `resume` the stored
//   runs must match the spec (variant, seed, config hash, suite, routes) and only the jobs
//   without a result are returned. Refusals have exit code 2, store errors 1.
// - Every returned job is built once here, from the spec, its variant and seed: kind, suite,
//   route, seed, agent, settings, timeout_s and the id "<run id>:<route>"; attempt 1.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "coordinator/spec.h"
#include "core/status.h"
#include "protocol/job.h"

namespace cvla {

class Store;

Result<int> lock_database(const std::string& db_path);

struct PlannedJob {
  proto::Job job;
  int64_t run_id = 0;
  std::string variant;
};

struct Plan {
  int64_t campaign_id = 0;
  std::vector<int64_t> run_ids;  // one per variant x seed, in expand_runs order
  std::vector<PlannedJob> jobs;  // the jobs to run (without a stored result)
  int already_done = 0;          // jobs with a stored result (resume)
};

// On an error *exit_code is 2 for a refusal, 1 otherwise. `note`: a line worth printing (a --resume of a campaign the store does not have yet).
Result<Plan> plan_campaign(Store& store, const CampaignSpec& spec, const std::string& db_path, bool resume,
                           int* exit_code, const std::function<void(const std::string&)>& note);

}  // namespace cvla
