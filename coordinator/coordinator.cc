#include "coordinator/coordinator.h"

#include <fmt/format.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <iostream>
#include <set>

#include "coordinator/broker.h"
#include "protocol/zmq_skin.h"

namespace cvla {

namespace {

volatile sig_atomic_t g_interrupted = 0;
void on_signal(int) { g_interrupted = 1; }

}  // namespace

std::string printable(const std::string& rid) {
  bool text = !rid.empty();
  for (unsigned char c : rid) text = text && c >= 0x20 && c < 0x7f;
  if (text) return rid.substr(0, 80);
  std::string hex;
  for (unsigned char c : rid.substr(0, 16)) hex += fmt::format("{:02x}", c);
  return "0x" + hex;
}

Broker::Broker(const CampaignSpec& spec, const CoordinatorOptions& opt, const CampaignHooks& hooks)
    : spec_(spec),
      opt_(opt),
      hooks_(hooks),
      progress_(opt.out ? *opt.out : std::cout, opt.bar, opt.quiet, [this] { return running_workers(); }) {}

Broker::~Broker() {
  locals_.kill_all();
  link_.reset();
  zap_.stop();
  if (!local_ipc_path_.empty()) unlink(local_ipc_path_.c_str());
  if (lock_fd_ >= 0) close(lock_fd_);
}

CampaignOutcome Broker::run() {
  auto lock = lock_database(opt_.db_path);
  if (!lock) return finish(1, lock.message());
  lock_fd_ = *lock;
  StoreOptions so;
  so.sync_full = opt_.sync_full;
  auto store = Store::open(opt_.db_path, Store::Mode::ReadWrite, so);
  if (!store) return finish(1, fmt::format("--db {}: {}", opt_.db_path, store.message()));
  store_ = std::move(*store);
  // The link (options, keys, binds) before the plan, so a bad start leaves the store untouched.
  if (Status st = open_link(); !st) return finish(2, st.message());
  // Local workers start loading while the plan is written (a process start is ~0.4 s; a plan of
  // tens of thousands of jobs takes as long), so the first job goes out as soon as it is planned.
  // A refused plan kills them again (the destructor).
  for (int i = 0; i < opt_.local_workers; ++i) spawn_local(i);
  int plan_exit = 1;
  auto plan = plan_campaign(*store_, spec_, opt_.db_path, opt_.resume, &plan_exit, [this](const std::string& s) { line(s); });
  if (!plan) return finish(plan_exit, plan.message());
  campaign_id_ = oc_.campaign_id = plan->campaign_id;
  run_ids_ = plan->run_ids;
  oc_.already_done = plan->already_done;
  for (auto& pj : plan->jobs) {
    JobState js;
    static_cast<PlannedJob&>(js) = std::move(pj);
    index_[js.job.id] = static_cast<int>(jobs_.size());
    queue_.push_back(static_cast<int>(jobs_.size()));
    jobs_.push_back(std::move(js));
  }
  oc_.planned_jobs = remaining_ = static_cast<int>(jobs_.size());
  if (remaining_ == 0) locals_.kill_all();  // nothing to do: they have not joined yet
  line(fmt::format("campaign {}: {} variant{} x {} seed{} = {} runs, {} jobs ({} already done), suite {}, "
                   "{} local worker{}, db {}",
                   spec_.name, spec_.variants.size(), spec_.variants.size() == 1 ? "" : "s", spec_.seeds.size(),
                   spec_.seeds.size() == 1 ? "" : "s", run_ids_.size(), oc_.planned_jobs + oc_.already_done,
                   oc_.already_done, spec_.suite, opt_.local_workers, opt_.local_workers == 1 ? "" : "s",
                   opt_.db_path));
  for (const auto& ep : bound_) line("listening on " + ep);
  struct sigaction sa {}, old_int{}, old_term{};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, &old_int);
  sigaction(SIGTERM, &sa, &old_term);
  g_interrupted = 0;
  progress_.start(oc_.planned_jobs);
  if (remaining_ > 0) loop();
  oc_.loop_s = progress_.elapsed_s();
  progress_.stop();
  sigaction(SIGINT, &old_int, nullptr);
  sigaction(SIGTERM, &old_term, nullptr);
  stop_workers();
  if (oc_.exit_code != 0) return oc_;
  if (remaining_ > 0) return finish(1, "campaign ended with jobs left");
  if (Status st = store_->finish_campaign(campaign_id_); !st) return finish(1, "store: " + st.message());
  line(fmt::format("done: {} jobs stored in {:.1f} s; {} stored as crashed after {} attempts; {} retries; "
                   "{} worker deaths; {} duplicate results ignored",
                   oc_.stored, progress_.elapsed_s(), oc_.failed_jobs, spec_.retries, oc_.retries, oc_.worker_deaths,
                   oc_.duplicates));
  auto sum = campaign_summary(*store_, campaign_id_);
  if (!sum) return finish(1, "summary: " + sum.message());
  (opt_.out ? *opt_.out : std::cout) << *sum << std::flush;
  line(fmt::format("results: {} (campaign '{}', id {})", opt_.db_path, spec_.name, campaign_id_));
  return oc_;
}

CampaignOutcome Broker::finish(int code, const std::string& msg) {
  oc_.exit_code = code;
  oc_.message = msg;
  return oc_;
}

void Broker::fatal(int code, const std::string& msg) {
  if (oc_.exit_code == 0) finish(code, msg);
}

// --- the link --------------------------------------------------------------------------------
Status Broker::open_link() {
  if (opt_.local_workers == 0 && opt_.binds.empty())
    return Status::error("no workers: give --workers N (N > 0) or --bind ENDPOINT for remote workers");
  bool curve = !opt_.curve_secret_file.empty();
  if (curve != !opt_.curve_allowed_dir.empty()) return Status::error("--curve-secret and --curve-allowed go together");
  proto::ZmqLink::Options lo;
  lo.router = true;
  if (curve) {
    auto sec = zmqx::read_key_file(opt_.curve_secret_file);
    if (!sec) return Status::error("--curve-secret " + sec.message());
    auto pub = zmqx::public_from_secret(*sec);
    if (!pub) return Status::error("--curve-secret " + opt_.curve_secret_file + ": " + pub.message());
    lo.curve_secret = *sec;
    server_public_ = *pub;
    auto allowed = load_allowed_keys(opt_.curve_allowed_dir);
    if (!allowed) return allowed.status();
    std::set<std::string> keys = *allowed;
    if (opt_.local_workers > 0) {  // local workers get a key of their own, valid for this run only
      auto kp = make_keypair();
      if (!kp) return kp.status();
      local_key_ = *kp;
      keys.insert(kp->public_z85);
    }
    if (Status st = zap_.start(ctx_, keys); !st) return st;
  }
  auto link = proto::ZmqLink::open(&ctx_, lo);
  if (!link) return link.status();
  link_ = std::move(*link);
  if (opt_.local_workers > 0) {
    local_ipc_path_ =
        fmt::format("/tmp/criticvla-{}-{}.ipc", getpid(), Clock::now().time_since_epoch().count() % 1000000007);
    local_endpoint_ = "ipc://" + local_ipc_path_;
    if (auto b = link_->bind(local_endpoint_); !b)
      return Status::error(fmt::format("local endpoint {}: {}", local_endpoint_, b.message()));
    locals_.configure({opt_.worker_exe, local_endpoint_,
                       opt_.worker_log.empty() ? opt_.db_path + ".workers.log" : opt_.worker_log,
                       local_key_.secret_z85, local_key_.secret_z85.empty() ? "" : server_public_});
  }
  for (const auto& ep : opt_.binds) {
    auto b = link_->bind(ep);
    if (!b) return Status::error(fmt::format("--bind {}: {}", ep, b.message()));
    bound_.push_back(*b);
  }
  return Status::ok();
}

// --- messages --------------------------------------------------------------------------------
void Broker::receive_all() {
  for (int n = 0; n < 1000; ++n) {
    auto p = link_->receive();
    if (!p) break;
    if (!p->error.empty()) {
      protocol_problem(p->peer, p->error, false);
      continue;
    }
    auto m = proto::decode(p->body);
    if (!m) {
      bool version = m.message().rfind("protocol version", 0) == 0;
      protocol_problem(p->peer, m.message(), version);
      continue;
    }
    // Results are stored in batches; anything else that may change a job's state (an error, a
    // ready, a worker leaving) sees every result that arrived before it stored first.
    if (m->type != proto::Type::Result && m->type != proto::Type::Heartbeat) flush_results();
    handle(p->peer, *m);
  }
  flush_results();
}

// A message we cannot use: tell the sender; a fatal problem (version) also drops the worker.
void Broker::protocol_problem(const std::string& rid, const std::string& why, bool fatal) {
  if (fatal) flush_results();  // what it sent before is stored before its jobs go back
  send(rid, proto::make_error("", "protocol", why, fatal));
  int& n = warned_[rid];
  if (n++ < 3) line(fmt::format("refused a message from {}: {}{}", printable(rid), why, fatal ? " (peer dropped)" : ""));
  if (fatal && workers_.count(rid)) worker_dead(rid, "speaks another protocol version");
}

void Broker::handle(const std::string& rid, proto::Message& m) {
  if (m.type == proto::Type::Ready) return on_ready(rid, m);
  auto it = workers_.find(rid);
  if (it == workers_.end()) {  // a peer is a worker only after its `ready`: no job before it
    protocol_problem(rid, fmt::format("'{}' from a peer that has not sent 'ready'; send 'ready' first",
                                      proto::to_string(m.type)),
                     false);
    return;
  }
  WorkerState& w = it->second;
  w.last_seen = Clock::now();
  switch (m.type) {
    case proto::Type::Heartbeat:
      adopt(w, m.job_id);
      return;
    case proto::Type::Result:
      on_result(w, std::move(m));
      return;
    case proto::Type::Error:
      on_error(w, m);
      return;
    case proto::Type::Stop:  // a worker leaving on its own (--max-jobs, --idle-exit, Ctrl-C)
      worker_left(rid);
      return;
    case proto::Type::Ready:
    case proto::Type::Job:
    case proto::Type::Ack:
      protocol_problem(rid, std::string("a worker does not send '") + proto::to_string(m.type) + "'", false);
      return;
  }
}

void Broker::on_ready(const std::string& rid, const proto::Message& m) {
  if (std::find(m.kinds.begin(), m.kinds.end(), spec_.kind) == m.kinds.end()) {
    protocol_problem(rid, "this campaign needs workers of kind '" + spec_.kind + "'", true);
    return;
  }
  auto [it, fresh] = workers_.try_emplace(rid);
  WorkerState& w = it->second;
  w.rid = rid;
  w.last_seen = Clock::now();
  w.name = m.worker.empty() ? printable(rid) : m.worker.substr(0, 80);
  w.host = m.host;
  w.pid = m.pid;
  w.usable = true;
  w.slots = m.slots > 0 ? m.slots : 1;  // a worker from before prefetch: one at a time
  if (m.host == proto::host_name() && w.name.rfind("local-", 0) == 0 && locals_.mark_ready(static_cast<pid_t>(m.pid))) {
    w.local = true;
    early_deaths_ = 0;
  }
  if (fresh && !opt_.quiet)
    line(fmt::format("worker {} joined (host {}, pid {}{}{})", w.name, w.host, w.pid, w.local ? ", local" : "",
                     w.slots > 1 ? fmt::format(", {} slots", w.slots) : ""));
  reconcile(w, m);
  send(rid, heartbeat());
}

proto::Message Broker::heartbeat() const {
  proto::Message hb = proto::make(proto::Type::Heartbeat);
  hb.heartbeat_s = spec_.heartbeat_s;
  hb.dead_beats = spec_.dead_after_beats;
  return hb;
}
bool is_retried_status(const std::string& status) {
  return status == "Failed - Agent crashed" || status == "Failed - Simulation crashed" ||
         status == "Failed - Agent couldn't be set up";
}

void Broker::on_result(WorkerState& w, proto::Message&& m) {
  const std::string rid = w.rid;
  auto it = index_.find(m.job_id);
  proto::Message ack = proto::make(proto::Type::Ack);
  ack.job_id = m.job_id;
  if (it == index_.end()) {
    int64_t run = 0;
    int route = 0;
    // A job of this campaign planned done before this coordinator started: stored already.
    bool ours = proto::parse_job_id(m.job_id, &run, &route) &&
                std::find(run_ids_.begin(), run_ids_.end(), run) != run_ids_.end();
    if (ours) ++oc_.duplicates;
    line(fmt::format("{} result for job {} from {} ignored", ours ? "duplicate" : "unknown", m.job_id, w.name));
    send(rid, ack);
    return;
  }
  int idx = it->second;
  JobState& j = jobs_[idx];
  release(w, idx, true);
  if (j.s == JobState::S::Done) {
    ++oc_.duplicates;
    line(fmt::format("duplicate result for job {} from {}: already stored, ignored", j.job.id, w.name));
    send(rid, ack);
    return;
  }
  proto::Job dispatched = j.attempt(j.failures + 1);
  if (hooks_.check_record) {
    if (Status st = hooks_.check_record(dispatched, m.record); !st) {
      send(rid, ack);  // the worker need not resend it
      std::string why = "bad record from " + w.name + ": " + st.message();
      if (j.s == JobState::S::Running && j.worker == rid) fail_attempt(idx, why);
      else line(fmt::format("job {}: {} (ignored)", j.job.id, why));
      return;
    }
  }
  // A crash (the agent's process or server, the simulation) is retried like a lost worker: the
  // route runs again, up to `retries` attempts; the last attempt's record is stored as it is.
  if (const std::string status = m.record.value("status", std::string()); is_retried_status(status) &&
      j.failures + 1 < spec_.retries && j.s == JobState::S::Running && j.worker == rid) {
    send(rid, ack);
    std::string why = status;
    if (m.record.contains("criticvla") && m.record["criticvla"].is_object())
      if (auto st = m.record["criticvla"].value("agent_stats", nlohmann::json::object()); st.is_object())
        if (auto e = st.value("error", std::string()); !e.empty()) why += " (" + e.substr(0, 200) + ")";
    fail_attempt(idx, why);
    return;
  }
  int attempt = dispatched.attempt;
  if (m.record.contains("criticvla") && m.record["criticvla"].is_object() &&
      m.record["criticvla"].contains("attempt") && m.record["criticvla"]["attempt"].is_number_integer())
    attempt = m.record["criticvla"]["attempt"].get<int>();
  // Stored with the others that arrived together (flush_results), then acknowledged.
  pending_.push_back(PendingResult{rid, w.name, idx});
  pending_writes_.push_back(ResultWrite{j.run_id, j.job.route, std::move(m.record), attempt,
                                        m.frames.is_object() ? std::move(m.frames) : nlohmann::json()});
  if (pending_.size() >= kMaxResultBatch) flush_results();
}

// Writes the pending results in one transaction, then acks each: an ack still means "durably
// stored", and a batch costs one commit (one fsync under --sync full) instead of one per result.
void Broker::flush_results() {
  if (pending_.empty()) return;
  std::vector<PendingResult> batch;
  std::vector<ResultWrite> writes;
  batch.swap(pending_);
  writes.swap(pending_writes_);
  auto stored = store_->put_result_batch(writes);
  if (!stored) {  // no ack: the workers keep the results and send them again
    fatal(1, "store: " + stored.message());
    return;
  }
  for (size_t i = 0; i < batch.size(); ++i) {
    const PendingResult& p = batch[i];
    proto::Message ack = proto::make(proto::Type::Ack);
    ack.job_id = jobs_[p.idx].job.id;
    send(p.rid, ack);
    if (jobs_[p.idx].s == JobState::S::Done || !(*stored)[i]) {
      mark_done(p.idx);
      ++oc_.duplicates;
      line(fmt::format("duplicate result for job {} from {}: the store already had it", jobs_[p.idx].job.id,
                       p.worker));
      continue;
    }
    mark_done(p.idx);
    ++oc_.stored;
    progress_.finished(jobs_[p.idx].job, jobs_[p.idx].variant, writes[i].record, p.worker, writes[i].attempt);
  }
}

void Broker::on_error(WorkerState& w, const proto::Message& m) {
  const std::string rid = w.rid;
  auto it = index_.find(m.job_id);
  int idx = it == index_.end() ? -1 : it->second;
  bool on_its_job = idx >= 0 && jobs_[idx].s == JobState::S::Running && jobs_[idx].worker == rid;
  if (idx >= 0) release(w, idx, false);
  if (m.error_class == "bad_input" && on_its_job) {
    const JobState& j = jobs_[idx];
    fatal(2, fmt::format("job {} (variant {}, seed {}, route {}): bad input: {}", j.job.id, j.variant, j.job.seed,
                         j.job.route, m.text));
    return;
  }
  if (on_its_job) {
    if (m.error_class == "busy") {
      requeue({idx}, false);
    } else {
      fail_attempt(idx, fmt::format("{} on {}: {}", m.error_class, w.name, m.text));
    }
  } else if (m.job_id.empty()) {
    line(fmt::format("worker {} reports {}: {}", w.name, m.error_class, m.text));
  }
  if (m.fatal) {  // it leaves: the job it named is handled above; the rest it held go back
    std::vector<int> left = ours_held(w);
    if (left.size() == 1 && !on_its_job) fail_attempt(left[0], "worker " + w.name + " gave up");
    else requeue(left, false);
    workers_.erase(rid);
  }
}


// --- the loop --------------------------------------------------------------------------------
void Broker::loop() {
  auto next_beat = Clock::now();
  while (remaining_ > 0 && oc_.exit_code == 0) {
    if (g_interrupted) {
      int running = 0, queued = 0;
      for (const auto& [rid, w] : workers_) {
        int n = static_cast<int>(ours_held(w).size());
        running += n > 0;
        queued += std::max(0, n - 1);
      }
      line(fmt::format("interrupted: {} of {} jobs stored, {} running jobs abandoned{}; run again with --resume to "
                       "finish",
                       oc_.planned_jobs - remaining_, oc_.planned_jobs, running,
                       queued ? fmt::format(" ({} more queued on workers)", queued) : ""));
      fatal(130, "interrupted");
      break;
    }
    int wait_ms = static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(next_beat - Clock::now()).count());
    link_->wait(std::clamp(wait_ms, 0, 50), -1);
    receive_all();
    reap();
    if (Clock::now() >= next_beat) {
      beat();
      progress_.redraw();  // running count and ETA move between results too
      next_beat = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(spec_.heartbeat_s));
    }
    for (const auto& r : zap_.drain_refusals()) line(r);
    dispatch();
  }
}

// Stop handshake: every known worker gets `stop` and answers `stop` as it leaves. The link stays
// open until all have answered (or local ones exited) or 3 s pass, because libzmq may drop a
// message queued just before zmq_close even with a linger period (libzmq#1264).
void Broker::stop_workers() {
  stopping_ = true;
  if (!link_) return;
  proto::Message stop = proto::make(proto::Type::Stop);
  stop.text = oc_.exit_code == 0 ? "campaign finished" : "campaign stopped";
  std::set<std::string> pending;
  for (const auto& [rid, w] : workers_)
    if (w.usable) {
      send(rid, stop);
      pending.insert(rid);
    }
  auto deadline = Clock::now() + std::chrono::seconds(3);
  while ((!locals_.empty() || !pending.empty()) && Clock::now() < deadline) {
    link_->wait(20, -1);
    for (int n = 0; n < 1000; ++n) {  // late results are dropped (resume reruns them)
      auto p = link_->receive();
      if (!p) break;
      if (!p->error.empty()) continue;
      auto m = proto::decode(p->body);
      if (m && m->type == proto::Type::Stop) pending.erase(p->peer);
      else if (pending.count(p->peer) || !workers_.count(p->peer)) send(p->peer, stop);
    }
    for (const auto& e : locals_.reap())
      for (auto it = pending.begin(); it != pending.end();)  // an exited local worker has left
        it = workers_.at(*it).pid == e.pid && workers_.at(*it).local ? pending.erase(it) : std::next(it);
  }
  locals_.kill_all();
  link_->close(200);
  for (const auto& r : zap_.drain_refusals()) line(r);
}

CampaignOutcome run_campaign(const CampaignSpec& spec, const CoordinatorOptions& opt, const CampaignHooks& hooks) {
  Broker b(spec, opt, hooks);
  return b.run();
}

}  // namespace cvla
