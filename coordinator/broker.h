// Inside the coordinator (coordinator.h has the contract): the Broker runs one campaign. Its
// parts live in separate files: planning into the store (plan.h), progress output (progress.h),
// local worker processes (local_workers.h), the wire (protocol/link.h), and here the state of
// jobs and workers, with the messages (coordinator.cc) and dispatch and liveness (dispatch.cc).
#pragma once
#include <chrono>
#include <deque>
#include <map>
#include <memory>
#include <ostream>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "coordinator/coordinator.h"
#include "coordinator/curve.h"
#include "coordinator/local_workers.h"
#include "coordinator/plan.h"
#include "coordinator/progress.h"
#include "protocol/zmq_link.h"
#include "results/store.h"

namespace cvla {

using Clock = std::chrono::steady_clock;

struct JobState : PlannedJob {
  // Running: sent to `worker` and not answered yet (running there or waiting in its queue).
  enum class S { Queued, Running, Done } s = S::Queued;
  int failures = 0;    // attempts that ended without a result
  std::string worker;  // routing id while Running
  // Lost with a worker that held several jobs: which one crashed it is unknown, so it runs alone
  // from now on (nothing queued behind it) and a loss is then charged to it exactly.
  bool solo = false;

  // The job as its attempt `n` is (was) sent.
  proto::Job attempt(int n) const {
    proto::Job j = job;
    j.attempt = n;
    return j;
  }
};

// A peer becomes a WorkerState with its `ready`, never before.
struct WorkerState {
  std::string rid, name, host;
  int64_t pid = 0;
  bool local = false;   // a process this coordinator started (pid is its child)
  bool usable = true;   // false after its job was abandoned, until it sends ready again
  Clock::time_point last_seen;
  // Jobs sent and not answered (indices into jobs_), in the order the worker runs them: the
  // front is running, the rest wait in its queue. It holds at most `slots` (1 unless announced).
  std::deque<int> held;
  int slots = 1;
  Clock::time_point front_started;  // when held.front() started (no earlier than it really did)
  double job_s = -1;                // its recent job length (moving average); -1: none finished yet
};

// Auto prefetch: a worker gets as many jobs as it finishes in this long by its recent job length,
// so short jobs pipeline (no round trip per job) while long ones go one at a time (a queued long
// job would idle another worker at the campaign's end). At most this many in auto mode.
constexpr double kLookaheadS = 0.05;
constexpr int kMaxAutoDepth = 32;
// Results that arrive together are stored in one transaction, at most this many.
constexpr size_t kMaxResultBatch = 512;

// A printable routing id (ours are text; ZeroMQ's automatic ones are binary).
std::string printable(const std::string& rid);

class Broker {
 public:
  Broker(const CampaignSpec& spec, const CoordinatorOptions& opt, const CampaignHooks& hooks);
  ~Broker();
  CampaignOutcome run();

 private:
  CampaignOutcome finish(int code, const std::string& msg);
  void line(const std::string& s) { progress_.line(s); }
  void fatal(int code, const std::string& msg);

  // coordinator.cc: the link and the messages
  Status open_link();
  void send(const std::string& rid, const proto::Message& m) { proto::send(*link_, rid, m); }
  void receive_all();
  void protocol_problem(const std::string& rid, const std::string& why, bool fatal);
  void handle(const std::string& rid, proto::Message& m);
  void on_ready(const std::string& rid, const proto::Message& m);
  void on_result(WorkerState& w, proto::Message&& m);
  void flush_results();
  void on_error(WorkerState& w, const proto::Message& m);
  proto::Message heartbeat() const;
  void loop();
  void stop_workers();

  // dispatch.cc: jobs and workers
  void spawn_local(int slot);
  void reap();
  void adopt(WorkerState& w, const std::string& job_id);
  int adoptable(WorkerState& w, const std::string& job_id);
  bool ours(const WorkerState& w, int idx) const;
  std::vector<int> ours_held(const WorkerState& w) const;
  void reconcile(WorkerState& w, const proto::Message& m);
  void requeue(const std::vector<int>& idxs, bool solo);
  void release(WorkerState& w, int idx, bool finished);
  void mark_done(int idx);
  void fail_attempt(int idx, const std::string& why);
  void worker_dead(const std::string& rid, const std::string& why);
  void worker_left(const std::string& rid);
  void beat();
  int depth(const WorkerState& w) const;
  int take(std::deque<int>& q);
  void dispatch();
  int running_workers() const;

  const CampaignSpec& spec_;
  const CoordinatorOptions& opt_;
  const CampaignHooks& hooks_;
  Progress progress_;
  CampaignOutcome oc_;
  int lock_fd_ = -1;
  std::unique_ptr<Store> store_;
  int64_t campaign_id_ = 0;
  std::vector<int64_t> run_ids_;
  std::vector<JobState> jobs_;
  std::map<std::string, int> index_;
  std::deque<int> queue_;
  std::deque<int> solo_queue_;  // jobs that run alone (JobState::solo), before queue_ on an idle worker
  struct PendingResult {
    std::string rid, worker;
    int idx = 0;
  };
  // Checked results not stored yet (flush_results): who sent each, and what to write.
  std::vector<PendingResult> pending_;
  std::vector<ResultWrite> pending_writes_;
  int remaining_ = 0;
  bool first_sent_ = false;
  std::map<std::string, WorkerState> workers_;
  std::map<std::string, int> warned_;
  LocalWorkers locals_;
  int early_deaths_ = 0;
  bool stopping_ = false;
  zmq::context_t ctx_{1};
  ZapHandler zap_;
  std::unique_ptr<proto::ZmqLink> link_;
  std::string local_ipc_path_, local_endpoint_, server_public_;
  KeyPair local_key_;
  std::vector<std::string> bound_;
};

}  // namespace cvla
