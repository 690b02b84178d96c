// One route job: suite + index + seed + agent + settings -> the route record. This is what a
// worker process runs; `criticvla route run` runs exactly one. A RouteJob is the job's identity
// (protocol/job.h) plus where this process caches its networks.
#pragma once
#include <map>
#include <string>

#include "core/status.h"
#include "protocol/job.h"
#include "sim/route_record.h"
#include "sim/route_runner.h"

namespace cvla {

// settings: --set overrides of the route's own settings. id, kind and timeout_s are not read.
struct RouteJob : proto::Job {
  RouteJob() { agent = "cruise"; }
  explicit RouteJob(const proto::Job& job, std::string cache = "") : proto::Job(job), cache_dir(std::move(cache)) {}
  std::string cache_dir;  // empty: default_cache_dir()
};

// The record of a job that ran no route (a noop job, a job that failed every attempt): the job's
// identity (suite, route, seed, agent, attempt) and nothing measured.
RouteRecord job_record(const proto::Job& job);

// Bad input (unknown suite, route, agent, sim setting) is an error Status; anything that goes
// wrong once the route runs is a record with a Failed status.
// sim.collect.* settings (engine/dataset/collector.h) make the job a CriticDrive collection: the
// expert's frames go to one shard <sim.collect.dir>/<suite>_r<route>_s<seed>[_<variant>].h5,
// written atomically after the route; agent_stats gets collect_frames, collect_perturbations and
// collect_file, and a shard that cannot be written makes the record "Failed - Simulation crashed".
Result<RouteRecord> run_route_job(const RouteJob& job,
                                  const std::function<void(const World&, const SensorFrame&, const AgentOutput*)>& on_tick = {});

}  // namespace cvla
