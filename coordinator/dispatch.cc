#include <fmt/format.h>
#include <signal.h>

#include <algorithm>

#include "coordinator/broker.h"

namespace cvla {

// --- local worker processes ------------------------------------------------------------------
void Broker::spawn_local(int slot) {
  std::string why;
  if (!locals_.spawn(slot, &why)) line(fmt::format("cannot start a local worker: {}", why));
}

void Broker::reap() {
  for (const auto& e : locals_.reap()) {
    std::string rid;
    for (auto& [r, w] : workers_)
      if (w.local && w.pid == e.pid) rid = r;
    if (!rid.empty()) worker_dead(rid, fmt::format("process {} died: {}", e.pid, e.how));
    else if (!stopping_) line(fmt::format("local worker {} ({}) died: {}", e.slot, e.pid, e.how));
    early_deaths_ = e.ready ? 0 : early_deaths_ + 1;
    if (stopping_ || remaining_ == 0) continue;
    if (early_deaths_ >= 5) {
      fatal(1, fmt::format("local workers exit before connecting ({} in a row); see {}", early_deaths_, locals_.log()));
      return;
    }
    spawn_local(e.slot);
  }
}

int Broker::running_workers() const {
  int running = 0;
  for (const auto& [rid, w] : workers_) running += !w.held.empty();
  return running;
}

// --- jobs held by workers --------------------------------------------------------------------
// A worker that reports it is running `job_id` (after a coordinator restart, say) keeps it.
void Broker::adopt(WorkerState& w, const std::string& job_id) {
  if (job_id.empty() || !w.held.empty()) return;
  int idx = adoptable(w, job_id);
  if (idx < 0) return;
  w.held.push_back(idx);
  w.front_started = Clock::now();
}

// Marks a queued job as held by `w` (it reported holding it); its index, or -1.
int Broker::adoptable(WorkerState& w, const std::string& job_id) {
  auto it = index_.find(job_id);
  if (it == index_.end()) return -1;
  JobState& j = jobs_[it->second];
  if (j.s != JobState::S::Queued) return -1;
  j.s = JobState::S::Running;
  j.worker = w.rid;
  line(fmt::format("worker {} carries on with job {}", w.name, job_id));
  return it->second;
}

bool Broker::ours(const WorkerState& w, int idx) const {
  return jobs_[idx].s == JobState::S::Running && jobs_[idx].worker == w.rid;
}

// `ready` names what the worker holds (running job_id, then queued): our list follows it; jobs
// we sent that it does not name are lost (never arrived, or their result is on its way).
void Broker::reconcile(WorkerState& w, const proto::Message& m) {
  std::vector<std::string> named;
  if (!m.job_id.empty()) named.push_back(m.job_id);
  named.insert(named.end(), m.queued.begin(), m.queued.end());
  std::vector<int> missing;
  for (int idx : w.held)
    if (ours(w, idx) && std::find(named.begin(), named.end(), jobs_[idx].job.id) == named.end()) missing.push_back(idx);
  int old_front = w.held.empty() ? -1 : w.held.front();
  bool single = w.held.size() == 1;
  // Every job it names takes one of its slots, even one stored meanwhile or running elsewhere
  // (not ours: never charged, and dropped when its result comes), so we never send into "busy".
  std::deque<int> held;
  for (const auto& id : named) {
    auto it = index_.find(id);
    if (it == index_.end() || std::find(held.begin(), held.end(), it->second) != held.end()) continue;
    adoptable(w, id);  // a queued job it holds is its own again
    held.push_back(it->second);
  }
  w.held = held;
  if (w.held.empty() || w.held.front() != old_front) w.front_started = Clock::now();
  if (missing.empty()) return;
  if (single) {  // one job at a time, as before prefetch: its loss is one failed attempt
    fail_attempt(missing[0], fmt::format("worker {} restarted without it", w.name));
    return;
  }
  line(fmt::format("worker {} no longer holds {} job{} sent to it; re-queued", w.name, missing.size(),
                   missing.size() == 1 ? "" : "s"));
  requeue(missing, false);
}

// Jobs back at the head of the queue in their order, without counting a failed attempt.
void Broker::requeue(const std::vector<int>& idxs, bool solo) {
  for (auto it = idxs.rbegin(); it != idxs.rend(); ++it) {
    JobState& j = jobs_[*it];
    if (j.s != JobState::S::Running) continue;
    j.s = JobState::S::Queued;
    j.worker.clear();
    j.solo = j.solo || solo;
    (j.solo ? solo_queue_ : queue_).push_front(*it);
  }
}

// The jobs `w` holds that are still ours (not answered by another worker meanwhile).
std::vector<int> Broker::ours_held(const WorkerState& w) const {
  std::vector<int> out;
  for (int idx : w.held)
    if (ours(w, idx)) out.push_back(idx);
  return out;
}

// Takes job `idx` out of w's held list; when it was the running one, the next starts now.
void Broker::release(WorkerState& w, int idx, bool finished) {
  auto it = std::find(w.held.begin(), w.held.end(), idx);
  if (it == w.held.end()) return;
  bool front = it == w.held.begin();
  w.held.erase(it);
  if (!front) return;
  auto now = Clock::now();
  if (finished) {
    double d = std::chrono::duration<double>(now - w.front_started).count();
    w.job_s = w.job_s < 0 ? d : 0.7 * w.job_s + 0.3 * d;
  }
  w.front_started = now;
}

void Broker::mark_done(int idx) {
  JobState& j = jobs_[idx];
  if (j.s == JobState::S::Done) return;
  j.s = JobState::S::Done;
  j.worker.clear();
  --remaining_;
}

// One attempt of a job ended without a result.
void Broker::fail_attempt(int idx, const std::string& why) {
  JobState& j = jobs_[idx];
  if (j.s == JobState::S::Done) return;
  ++j.failures;
  j.s = JobState::S::Queued;
  j.worker.clear();
  if (j.failures < spec_.retries) {
    ++oc_.retries;
    (j.solo ? solo_queue_ : queue_).push_back(idx);
    line(fmt::format("job {} (variant {}, seed {}, route {}) attempt {} failed: {}; re-queued (attempt {} of {})",
                     j.job.id, j.variant, j.job.seed, j.job.route, j.failures, why, j.failures + 1, spec_.retries));
    return;
  }
  nlohmann::json record = hooks_.failed_record ? hooks_.failed_record(j.attempt(j.failures), j.failures, why) : nlohmann::json::object();
  auto stored = store_->put_result(j.run_id, j.job.route, record, j.failures);
  if (!stored) {
    fatal(1, "store: " + stored.message());
    return;
  }
  mark_done(idx);
  ++oc_.failed_jobs;
  if (*stored) ++oc_.stored;
  line(fmt::format("job {} failed {} times (last: {}); stored as '{}'", j.job.id, j.failures, why,
                   record.value("status", std::string("?"))));
  progress_.finished(j.job, j.variant, record, "-", j.failures);
}

void Broker::worker_dead(const std::string& rid, const std::string& why) {
  auto it = workers_.find(rid);
  if (it == workers_.end()) return;
  WorkerState w = it->second;
  workers_.erase(it);
  ++oc_.worker_deaths;
  if (!stopping_) line(fmt::format("worker {} lost: {}", w.name, why));
  if (w.local && locals_.running(static_cast<pid_t>(w.pid))) kill(static_cast<pid_t>(w.pid), SIGKILL);
  if (stopping_) return;
  std::vector<int> lost = ours_held(w);
  if (lost.size() == 1) {  // it was running this one: the loss is one failed attempt
    fail_attempt(lost[0], "worker " + w.name + " " + why);
  } else if (lost.size() > 1) {
    // The front job was probably running, but its result may have been sent and lost with the
    // process while the next one crashed it: charge none, and run each alone so that the next
    // loss is charged exactly. Nothing is lost or run twice to completion; each is re-queued.
    line(fmt::format("worker {} held {} jobs ({} queued behind the running one): all re-queued, each to run alone",
                     w.name, lost.size(), lost.size() - 1));
    requeue(lost, true);
  }
}

// A worker that says it is leaving (--max-jobs) is no death; a job it still held goes back.
void Broker::worker_left(const std::string& rid) {
  auto it = workers_.find(rid);
  if (it == workers_.end()) return;
  WorkerState w = it->second;
  workers_.erase(it);
  if (!opt_.quiet) line(fmt::format("worker {} left", w.name));
  requeue(ours_held(w), false);
}

// --- liveness and dispatch -------------------------------------------------------------------
void Broker::beat() {
  auto now = Clock::now();
  double dead_after = spec_.heartbeat_s * spec_.dead_after_beats;
  std::vector<std::string> dead;
  for (auto& [rid, w] : workers_) {
    if (std::chrono::duration<double>(now - w.last_seen).count() > dead_after) {
      dead.push_back(rid);
      continue;
    }
    send(rid, heartbeat());
  }
  for (const auto& rid : dead)
    worker_dead(rid, fmt::format("silent for {} heartbeats", spec_.dead_after_beats));
  // Wall-clock limit of each worker's running job, from when it started there (a job waiting in
  // a worker's queue is not timed). The worker enforces it too and exits; this catches the rest.
  std::vector<std::string> late;
  for (const auto& [rid, w] : workers_)
    if (!w.held.empty() &&
        std::chrono::duration<double>(now - w.front_started).count() > spec_.job_timeout_s + 2 * spec_.heartbeat_s)
      late.push_back(rid);
  for (const auto& rid : late) {
    WorkerState& w = workers_.at(rid);
    int front = w.held.front();
    bool charge = ours(w, front);
    w.held.pop_front();
    std::vector<int> behind = ours_held(w);
    w.held.clear();
    w.usable = false;
    if (w.local) kill(static_cast<pid_t>(w.pid), SIGKILL);
    requeue(behind, false);
    if (charge) fail_attempt(front, fmt::format("timed out after {} s", spec_.job_timeout_s));
  }
}

// How many jobs `w` may hold now.
int Broker::depth(const WorkerState& w) const {
  int cap = std::max(1, w.slots);
  if (opt_.prefetch > 0) return std::min(cap, opt_.prefetch);
  if (w.job_s < 0) return 1;  // how long its jobs take is not known yet
  double fit = kLookaheadS / std::max(w.job_s, 1e-6);
  return std::clamp(1 + static_cast<int>(std::min(fit, 1e6)), 1, std::min(cap, kMaxAutoDepth));
}

// The next job of `q` still queued (entries of jobs dispatched since are skipped); -1 if none.
int Broker::take(std::deque<int>& q) {
  while (!q.empty()) {
    int c = q.front();
    q.pop_front();
    if (jobs_[c].s == JobState::S::Queued) return c;
  }
  return -1;
}

// Tops every worker up to its depth, one job per worker per pass, so a short queue spreads evenly.
// A solo job goes only to a worker holding nothing, and nothing is queued behind it.
void Broker::dispatch() {
  for (bool progress = true; progress;) {
    progress = false;
    for (auto& [rid, w] : workers_) {
      if (!w.usable || static_cast<int>(w.held.size()) >= depth(w)) continue;
      bool behind_solo = false;
      for (int h : w.held) behind_solo = behind_solo || (ours(w, h) && jobs_[h].solo);
      if (behind_solo) continue;
      bool from_solo = false;
      int idx = -1;
      if (w.held.empty()) {
        idx = take(solo_queue_);
        from_solo = idx >= 0;
      }
      if (idx < 0) idx = take(queue_);
      if (idx < 0) {
        if (solo_queue_.empty()) return;
        continue;
      }
      JobState& j = jobs_[idx];
      proto::Message m = proto::make(proto::Type::Job);
      m.job = j.attempt(j.failures + 1);
      m.heartbeat_s = spec_.heartbeat_s;
      m.dead_beats = spec_.dead_after_beats;
      if (proto::send(*link_, rid, m) != proto::Io::Ok) {
        (from_solo ? solo_queue_ : queue_).push_front(idx);
        continue;
      }
      j.s = JobState::S::Running;
      j.worker = rid;
      if (!first_sent_) {
        first_sent_ = true;
        oc_.start_s = progress_.elapsed_s();
      }
      if (w.held.empty()) w.front_started = Clock::now();
      w.held.push_back(idx);
      progress = true;
    }
  }
}

}  // namespace cvla
