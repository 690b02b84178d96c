#include "worker/job_exec.h"

#include <fmt/format.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <thread>

#include "worker/keyframes.h"
#include "worker/route_job.h"

namespace cvla {

namespace {

bool is_hook_key(const std::string& k) {
  return k.rfind("sim.crash_worker", 0) == 0 || k == "sim.hang_worker" || k == "sim.sleep_s";
}

bool truthy(const std::map<std::string, std::string>& s, const char* key) {
  auto it = s.find(key);
  return it != s.end() && (it->second == "1" || it->second == "true" || it->second == "on");
}

}  // namespace

FaultHooks fault_hooks(const proto::Job& job) {
  FaultHooks h;
  const auto& s = job.settings;
  h.crash = truthy(s, "sim.crash_worker");
  if (auto it = s.find("sim.crash_worker_route"); h.crash && it != s.end())
    h.crash = std::atoi(it->second.c_str()) == job.route;
  if (auto it = s.find("sim.crash_worker_attempts"); h.crash && it != s.end())
    h.crash = job.attempt <= std::atoi(it->second.c_str());
  h.hang = truthy(s, "sim.hang_worker");
  if (auto it = s.find("sim.sleep_s"); it != s.end()) h.sleep_s = std::max(0.0, std::atof(it->second.c_str()));
  return h;
}

std::map<std::string, std::string> without_fault_hooks(const std::map<std::string, std::string>& settings) {
  std::map<std::string, std::string> out;
  for (const auto& [k, v] : settings)
    if (!is_hook_key(k)) out[k] = v;
  return out;
}

JobOutcome execute_job(const proto::Job& job, const std::string& cache_dir) {
  auto t0 = std::chrono::steady_clock::now();
  JobOutcome o;
  if (job.kind != "route" && job.kind != "noop") {
    o.error_class = "unknown_kind";
    o.text = fmt::format("unknown job kind '{}' (this worker runs: route, noop)", job.kind);
    return o;
  }
  FaultHooks h = fault_hooks(job);
  if (h.crash) {
    std::fprintf(stderr, "worker: fault hook sim.crash_worker: aborting on job %s attempt %d\n", job.id.c_str(),
                 job.attempt);
    std::fflush(stderr);
    struct rlimit no_core {0, 0};
    setrlimit(RLIMIT_CORE, &no_core);  // a deliberate crash needs no core file
    std::abort();
  }
  if (h.hang) {
    std::fprintf(stderr, "worker: fault hook sim.hang_worker: hanging on job %s\n", job.id.c_str());
    std::fflush(stderr);
    for (;;) std::this_thread::sleep_for(std::chrono::hours(1));
  }
  if (h.sleep_s > 0) std::this_thread::sleep_for(std::chrono::duration<double>(h.sleep_s));
  if (job.kind == "noop") {  // the job's identity in an empty record: no simulation at all
    RouteRecord r = job_record(job);
    r.end = RouteEnd::Completed;
    r.route_completion = 100;
    o.ok = true;
    o.record = nlohmann::json::parse(to_json(r).dump());
    o.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return o;
  }
  RouteJob rj(job, cache_dir);
  rj.settings = without_fault_hooks(job.settings);
  KeyframeLog keyframes;
  auto rec = run_route_job(rj, [&](const World& w, const SensorFrame& f, const AgentOutput* out) {
    keyframes.on_tick(w, f, out);
  });
  o.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!rec) {
    o.error_class = "bad_input";
    o.text = rec.message();
    return o;
  }
  o.ok = true;
  o.record = nlohmann::json::parse(to_json(*rec).dump());
  o.frames = keyframes.to_json();
  return o;
}

}  // namespace cvla
