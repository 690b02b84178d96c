#include "coordinator/coordinator.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <ctime>
#include <deque>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <set>

#include "coordinator/curve.h"
#include "coordinator/spec.h"
#include "coordinator/zmq_skin.h"
#include "core/version.h"
#include "results/figures.h"
#include "results/scoring.h"
#include "results/store.h"

namespace cvla {
namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;

volatile sig_atomic_t g_interrupted = 0;
void on_signal(int) { g_interrupted = 1; }

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

std::string iso_utc_now() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string hostname() {
  char buf[256] = {0};
  if (gethostname(buf, sizeof buf - 1) != 0) return "unknown";
  return buf;
}

std::string describe_exit(int status) {
  if (WIFEXITED(status)) return fmt::format("exit code {}", WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return fmt::format("signal {} ({})", WTERMSIG(status), strsignal(WTERMSIG(status)));
  return "stopped";
}

std::string fmt_duration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  int t = static_cast<int>(std::lround(s));
  if (t >= 3600) return fmt::format("{}h{:02d}m", t / 3600, (t / 60) % 60);
  if (t >= 60) return fmt::format("{}m{:02d}s", t / 60, t % 60);
  return fmt::format("{}s", t);
}

// A printable routing id (ours are text; ZeroMQ's automatic ones are binary).
std::string printable(const std::string& rid) {
  bool text = !rid.empty();
  for (unsigned char c : rid) text = text && c >= 0x20 && c < 0x7f;
  if (text) return rid.substr(0, 80);
  std::string hex;
  for (unsigned char c : rid.substr(0, 16)) hex += fmt::format("{:02x}", c);
  return "0x" + hex;
}

struct JobState {
  proto::Job job;  // id, kind, suite, route, seed, agent, settings, timeout_s (attempt set at dispatch)
  int64_t run_id = 0;
  std::string variant;
  // Running: sent to `worker` and not answered yet (running there or waiting in its queue).
  enum class S { Queued, Running, Done } s = S::Queued;
  int failures = 0;    // attempts that ended without a result
  std::string worker;  // routing id while Running
  // Lost with a worker that held several jobs: which one crashed it is unknown, so it runs alone
  // from now on (nothing queued behind it) and a loss is then charged to it exactly.
  bool solo = false;
};

struct WorkerState {
  std::string rid, name, host;
  int64_t pid = 0;
  bool local = false;   // a process this coordinator started (pid is its child)
  bool usable = true;   // false after its job was abandoned, until it sends ready again
  bool announced = false;  // its `ready` has been seen (and "joined" printed)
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

struct LocalProc {
  int slot = 0;
  bool ready = false;
};

class Coordinator {
 public:
  Coordinator(const CampaignSpec& spec, const CoordinatorOptions& opt, const CampaignHooks& hooks)
      : spec_(spec), opt_(opt), hooks_(hooks), out_(opt.out ? *opt.out : std::cout) {}

  ~Coordinator() {
    kill_local_workers();
    router_.reset();
    zap_.stop();
    if (!local_ipc_path_.empty()) unlink(local_ipc_path_.c_str());
    if (lock_fd_ >= 0) close(lock_fd_);
  }

  CampaignOutcome run() {
    if (Status st = lock(); !st) return finish(1, st.message());
    StoreOptions so;
    so.sync_full = opt_.sync_full;
    auto store = Store::open(opt_.db_path, Store::Mode::ReadWrite, so);
    if (!store) return finish(1, fmt::format("--db {}: {}", opt_.db_path, store.message()));
    store_ = std::move(*store);
    // Sockets (options, keys, binds) before the plan, so a bad start leaves the store untouched.
    if (Status st = open_sockets(); !st) return finish(2, st.message());
    // Local workers start loading while the plan is written (a process start is ~0.4 s; a plan of
    // tens of thousands of jobs takes as long), so the first job goes out as soon as it is planned.
    // A refused plan kills them again (the destructor).
    for (int i = 0; i < opt_.local_workers; ++i) spawn_local(i);
    if (Status st = plan(); !st) return finish(plan_exit_, st.message());
    if (remaining_ == 0) kill_local_workers();  // nothing to do: they have not joined yet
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
    t0_ = Clock::now();
    t0_set_ = true;
    if (opt_.bar && remaining_ > 0) draw_bar();
    if (remaining_ > 0) loop();
    oc_.loop_s = seconds_since(t0_);
    if (bar_shown_) {
      out_ << "\n";
      bar_shown_ = false;
    }
    sigaction(SIGINT, &old_int, nullptr);
    sigaction(SIGTERM, &old_term, nullptr);
    stop_workers();
    if (oc_.exit_code != 0) return oc_;
    if (remaining_ > 0) return finish(1, "campaign ended with jobs left");
    if (Status st = store_->finish_campaign(campaign_id_); !st) return finish(1, "store: " + st.message());
    line(fmt::format("done: {} jobs stored in {:.1f} s; {} stored as crashed after {} attempts; {} retries; "
                     "{} worker deaths; {} duplicate results ignored",
                     oc_.stored, seconds_since(t0_), oc_.failed_jobs, spec_.retries, oc_.retries, oc_.worker_deaths,
                     oc_.duplicates));
    auto sum = campaign_summary(*store_, campaign_id_);
    if (!sum) return finish(1, "summary: " + sum.message());
    out_ << *sum << std::flush;
    line(fmt::format("results: {} (campaign '{}', id {})", opt_.db_path, spec_.name, campaign_id_));
    return oc_;
  }

 private:
  CampaignOutcome finish(int code, const std::string& msg) {
    oc_.exit_code = code;
    oc_.message = msg;
    return oc_;
  }

  void line(const std::string& s) {
    if (bar_shown_) out_ << "\r\033[K";
    out_ << s << "\n";
    bar_shown_ = false;
    if (opt_.bar && !stopping_ && t0_set_) draw_bar();
    out_ << std::flush;
  }

  // The live bar: [#####-----] done/planned, failed, running, running DS / SR, ETA.
  void draw_bar() {
    int running = 0;
    for (const auto& [rid, w] : workers_) running += !w.held.empty();
    int total = std::max(oc_.planned_jobs, 1), width = 24;
    int fill = static_cast<int>(width * double(finished_) / total + 1e-9);
    double el = seconds_since(t0_);
    double eta = finished_ > 0 ? el / finished_ * (oc_.planned_jobs - finished_) : NAN;
    out_ << "\r\033[K" << '[' << std::string(fill, '#') << std::string(width - fill, '-') << "] "
         << fmt::format("{}/{} done · {} failed · {} running · DS {} · SR {} · eta {}", finished_, oc_.planned_jobs,
                        failed_routes_, running, finished_ ? fmt::format("{:.2f}", ds_sum_ / finished_) : "-",
                        finished_ ? fmt::format("{:.1f}%", 100.0 * successes_ / finished_) : "-", fmt_duration(eta))
         << std::flush;
    bar_shown_ = true;
  }

  // --- one coordinator per database --------------------------------------------------------
  Status lock() {
    std::string path = opt_.db_path + ".lock";
    lock_fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (lock_fd_ < 0) return Status::error(fmt::format("--db {}: cannot create {}: {}", opt_.db_path, path, strerror(errno)));
    if (flock(lock_fd_, LOCK_EX | LOCK_NB) != 0)
      return Status::error(fmt::format("--db {}: another coordinator is using this database (lock {} is held)",
                                       opt_.db_path, path));
    return Status::ok();
  }

  // --- planning ---------------------------------------------------------------------------------
  Status plan() {
    auto existing = store_->find_campaign(spec_.name);
    if (!existing) return Status::error("store: " + existing.message());
    auto runs = expand_runs(spec_);
    std::set<std::pair<int64_t, int>> done;
    if (existing->has_value()) {
      if (!opt_.resume) {
        plan_exit_ = 2;
        return Status::error(fmt::format("campaign '{}' is already in {} (started {}); pass --resume to finish it "
                                         "or give the spec another name",
                                         spec_.name, opt_.db_path, (*existing)->started));
      }
      campaign_id_ = (*existing)->id;
      auto stored = store_->runs(campaign_id_);
      if (!stored) return Status::error("store: " + stored.message());
      std::map<std::pair<std::string, uint64_t>, const RunInfo*> by_key;
      for (const auto& r : *stored) by_key[{r.variant, r.seed}] = &r;
      std::set<int64_t> matched;
      for (const auto& pr : runs) {
        const Variant& v = spec_.variants[pr.variant];
        auto it = by_key.find({v.name, pr.seed});
        if (it == by_key.end()) {  // planned, but the earlier coordinator died before recording it
          auto id = add_run(v, pr.seed);
          if (!id) return id.status();
          run_ids_.push_back(*id);
          continue;
        }
        const RunInfo& r = *it->second;
        if (r.config_hash != v.config_hash() || r.routes != spec_.routes || r.suite != spec_.suite) {
          plan_exit_ = 2;
          std::string what = r.config_hash != v.config_hash() ? config_difference(r.variant_config, v.config())
                             : r.suite != spec_.suite ? fmt::format("suite {} then, {} now", r.suite, spec_.suite)
                                                      : std::string("another route list");
          if (what.empty()) what = fmt::format("config hash {} then, {} now", r.config_hash, v.config_hash());
          return Status::error(fmt::format("--resume: run '{}' seed {} of campaign '{}' in {} was planned with "
                                           "another configuration or route list ({}); give the spec another name or use another --db",
                                           v.name, pr.seed, spec_.name, opt_.db_path, what));
        }
        matched.insert(r.id);
        run_ids_.push_back(r.id);
      }
      for (const auto& r : *stored)
        if (!matched.count(r.id)) {
          plan_exit_ = 2;
          return Status::error(fmt::format("--resume: campaign '{}' in {} has run '{}' seed {} that the spec does "
                                           "not plan; give the spec another name",
                                           spec_.name, opt_.db_path, r.variant, r.seed));
        }
      auto jobs = store_->jobs(campaign_id_);
      if (!jobs) return Status::error("store: " + jobs.message());
      for (const auto& j : *jobs)
        if (j.done) done.insert({j.run_id, j.route_index});
    } else {
      if (opt_.resume) line(fmt::format("--resume: campaign '{}' is new in {}; planning it", spec_.name, opt_.db_path));
      CampaignInfo c;
      c.name = spec_.name;
      c.spec_text = spec_.text;
      c.code_version = git_version();
      c.host = hostname();
      c.tags = spec_.tags;
      c.started = iso_utc_now();
      auto id = store_->create_campaign(c);
      if (!id) return Status::error("store: " + id.message());
      campaign_id_ = *id;
      for (const auto& pr : runs) {
        auto rid = add_run(spec_.variants[pr.variant], pr.seed);
        if (!rid) return rid.status();
        run_ids_.push_back(*rid);
      }
    }
    oc_.campaign_id = campaign_id_;
    for (size_t i = 0; i < runs.size(); ++i) {
      const Variant& v = spec_.variants[runs[i].variant];
      for (int route : spec_.routes) {
        if (done.count({run_ids_[i], route})) {
          ++oc_.already_done;
          continue;
        }
        JobState js;
        js.run_id = run_ids_[i];
        js.variant = v.name;
        js.job.id = proto::job_id(run_ids_[i], route);
        js.job.kind = spec_.kind;
        js.job.suite = spec_.suite;
        js.job.route = route;
        js.job.seed = runs[i].seed;
        js.job.agent = v.agent;
        js.job.settings = v.settings;
        js.job.timeout_s = spec_.job_timeout_s;
        index_[js.job.id] = static_cast<int>(jobs_.size());
        queue_.push_back(static_cast<int>(jobs_.size()));
        jobs_.push_back(std::move(js));
      }
    }
    oc_.planned_jobs = static_cast<int>(jobs_.size());
    remaining_ = oc_.planned_jobs;
    return Status::ok();
  }

  Result<int64_t> add_run(const Variant& v, uint64_t seed) {
    RunInfo r;
    r.campaign_id = campaign_id_;
    r.variant = v.name;
    r.variant_config = v.config();
    r.config_hash = v.config_hash();
    r.seed = seed;
    r.suite = spec_.suite;
    r.routes = spec_.routes;
    auto id = store_->add_run(r);
    if (!id) return Status::error("store: " + id.message());
    return *id;
  }

  // --- sockets ------------------------------------------------------------------------------------
  Status open_sockets() {
    if (opt_.local_workers == 0 && opt_.binds.empty())
      return Status::error("no workers: give --workers N (N > 0) or --bind ENDPOINT for remote workers");
    bool curve = !opt_.curve_secret_file.empty();
    if (curve != !opt_.curve_allowed_dir.empty())
      return Status::error("--curve-secret and --curve-allowed go together");
    std::string server_secret;
    if (curve) {
      auto sec = zmqx::read_key_file(opt_.curve_secret_file);
      if (!sec) return Status::error("--curve-secret " + sec.message());
      auto pub = zmqx::public_from_secret(*sec);
      if (!pub) return Status::error("--curve-secret " + opt_.curve_secret_file + ": " + pub.message());
      server_secret = *sec;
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
    try {
      router_ = std::make_unique<zmq::socket_t>(ctx_, zmq::socket_type::router);
      router_->set(zmq::sockopt::linger, 0);
      router_->set(zmq::sockopt::router_mandatory, 1);
      router_->set(zmq::sockopt::router_handover, 1);
      router_->set(zmq::sockopt::maxmsgsize, static_cast<int64_t>(proto::kMaxBodyBytes + 4096));
      router_->set(zmq::sockopt::sndhwm, 10000);
      router_->set(zmq::sockopt::rcvhwm, 10000);
      if (curve) {
        router_->set(zmq::sockopt::curve_server, 1);
        router_->set(zmq::sockopt::curve_secretkey, server_secret);
        router_->set(zmq::sockopt::zap_domain, "criticvla");
      }
    } catch (const zmq::error_t& e) {
      return Status::error(std::string("zmq: ") + e.what());
    }
    if (opt_.local_workers > 0) {
      local_ipc_path_ = fmt::format("/tmp/criticvla-{}-{}.ipc", getpid(),
                                    Clock::now().time_since_epoch().count() % 1000000007);
      local_endpoint_ = "ipc://" + local_ipc_path_;
      try {
        router_->bind(local_endpoint_);
      } catch (const zmq::error_t& e) {
        return Status::error(fmt::format("local endpoint {}: {}", local_endpoint_, e.what()));
      }
    }
    for (const auto& ep : opt_.binds) {
      try {
        router_->bind(ep);
        bound_.push_back(router_->get(zmq::sockopt::last_endpoint));
      } catch (const zmq::error_t& e) {
        return Status::error(fmt::format("--bind {}: {}", ep, e.what()));
      }
    }
    return Status::ok();
  }

  // --- local worker processes -------------------------------------------------------------------
  void spawn_local(int slot) {
    std::string log = opt_.worker_log.empty() ? opt_.db_path + ".workers.log" : opt_.worker_log;
    std::vector<std::string> args = {opt_.worker_exe, "worker", "--connect", local_endpoint_, "--name",
                                     fmt::format("local-{}", slot)};
    std::vector<std::string> env;
    for (char** e = environ; *e; ++e) {
      if (std::strncmp(*e, "CVLA_CURVE_", 11) == 0) continue;
      env.emplace_back(*e);
    }
    if (!local_key_.secret_z85.empty()) {
      env.push_back("CVLA_CURVE_SECRET=" + local_key_.secret_z85);
      env.push_back("CVLA_CURVE_SERVER=" + server_public_);
    }
    std::vector<char*> argv, envp;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    for (auto& e : env) envp.push_back(e.data());
    envp.push_back(nullptr);
    pid_t parent = getpid();
    pid_t pid = fork();
    if (pid == 0) {  // async-signal-safe calls only until exec
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (getppid() != parent) _exit(127);
      int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (fd >= 0) {
        dup2(fd, 1);
        dup2(fd, 2);
      }
      int nul = ::open("/dev/null", O_RDONLY);
      if (nul >= 0) dup2(nul, 0);
      execve(argv[0], argv.data(), envp.data());
      _exit(127);
    }
    if (pid < 0) {
      line(fmt::format("cannot start a local worker: {}", strerror(errno)));
      return;
    }
    procs_[pid] = LocalProc{slot, false};
  }

  void reap() {
    int status = 0;
    pid_t pid;
    while ((pid = waitpid(-1, &status, WNOHANG)) > 0) {
      auto it = procs_.find(pid);
      if (it == procs_.end()) continue;
      LocalProc p = it->second;
      procs_.erase(it);
      std::string rid;
      for (auto& [r, w] : workers_)
        if (w.local && w.pid == pid) rid = r;
      std::string why = "process " + std::to_string(pid) + " died: " + describe_exit(status);
      if (!rid.empty()) worker_dead(rid, why);
      else if (!stopping_) line(fmt::format("local worker {} ({}) {}", p.slot, pid, why.substr(why.find("died"))));
      early_deaths_ = p.ready ? 0 : early_deaths_ + 1;
      if (stopping_ || remaining_ == 0) continue;
      if (early_deaths_ >= 5) {
        oc_.exit_code = 1;
        oc_.message = fmt::format("local workers exit before connecting ({} in a row); see {}", early_deaths_,
                                  opt_.worker_log.empty() ? opt_.db_path + ".workers.log" : opt_.worker_log);
        return;
      }
      spawn_local(p.slot);
    }
  }

  void kill_local_workers() {
    for (auto& [pid, p] : procs_) kill(pid, SIGKILL);
    for (auto& [pid, p] : procs_) waitpid(pid, nullptr, 0);
    procs_.clear();
  }

  // --- messages -----------------------------------------------------------------------------------
  void send(const std::string& rid, const proto::Message& m) { zmqx::send_frames(*router_, {rid, proto::encode(m)}); }

  void receive_all() {
    for (int n = 0; n < 1000; ++n) {
      auto r = zmqx::try_recv(*router_);
      if (r.code != zmqx::Io::Ok) break;
      if (r.frames.size() != 2) {
        if (!r.frames.empty()) protocol_problem(r.frames[0], "malformed message: expected one body frame", false);
        continue;
      }
      const std::string& rid = r.frames[0];
      auto m = proto::decode(r.frames[1]);
      if (!m) {
        bool version = m.message().rfind("protocol version", 0) == 0;
        protocol_problem(rid, m.message(), version);
        continue;
      }
      // Results are stored in batches; anything else that may change a job's state (an error, a
      // ready, a worker leaving) sees every result that arrived before it stored first.
      if (m->type != proto::Type::Result && m->type != proto::Type::Heartbeat) flush_results();
      handle(rid, *m);
    }
    flush_results();
  }

  // A message we cannot use: tell the sender; a fatal problem (version) also drops the worker.
  void protocol_problem(const std::string& rid, const std::string& why, bool fatal) {
    if (fatal) flush_results();  // what it sent before is stored before its jobs go back
    send(rid, proto::make_error("", "protocol", why, fatal));
    int& n = warned_[rid];
    if (n++ < 3) line(fmt::format("refused a message from {}: {}{}", printable(rid), why, fatal ? " (peer dropped)" : ""));
    if (fatal && workers_.count(rid)) worker_dead(rid, "speaks another protocol version");
  }

  WorkerState& touch(const std::string& rid) {
    auto it = workers_.find(rid);
    if (it == workers_.end()) {
      WorkerState w;
      w.rid = rid;
      w.name = printable(rid);
      it = workers_.emplace(rid, w).first;
    }
    it->second.last_seen = Clock::now();
    return it->second;
  }

  // A worker that reports it is running `job_id` (after a coordinator restart, say) keeps it.
  void adopt(WorkerState& w, const std::string& job_id) {
    if (job_id.empty() || !w.held.empty()) return;
    int idx = adoptable(w, job_id);
    if (idx < 0) return;
    w.held.push_back(idx);
    w.front_started = Clock::now();
  }

  // Marks a queued job as held by `w` (it reported holding it); its index, or -1.
  int adoptable(WorkerState& w, const std::string& job_id) {
    auto it = index_.find(job_id);
    if (it == index_.end()) return -1;
    JobState& j = jobs_[it->second];
    if (j.s != JobState::S::Queued) return -1;
    j.s = JobState::S::Running;
    j.worker = w.rid;
    line(fmt::format("worker {} carries on with job {}", w.name, job_id));
    return it->second;
  }

  bool ours(const WorkerState& w, int idx) const {
    return jobs_[idx].s == JobState::S::Running && jobs_[idx].worker == w.rid;
  }

  // `ready` names what the worker holds (running job_id, then queued): our list follows it; jobs
  // we sent that it does not name are lost (never arrived, or their result is on its way).
  void reconcile(WorkerState& w, const proto::Message& m) {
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
  void requeue(const std::vector<int>& idxs, bool solo) {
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
  std::vector<int> ours_held(const WorkerState& w) const {
    std::vector<int> out;
    for (int idx : w.held)
      if (ours(w, idx)) out.push_back(idx);
    return out;
  }

  void handle(const std::string& rid, proto::Message& m) {
    switch (m.type) {
      case proto::Type::Ready: {
        if (std::find(m.kinds.begin(), m.kinds.end(), spec_.kind) == m.kinds.end()) {
          protocol_problem(rid, "this campaign needs workers of kind '" + spec_.kind + "'", true);
          return;
        }
        WorkerState& w = touch(rid);
        bool known = w.announced;
        w.announced = true;
        w.name = m.worker.empty() ? printable(rid) : m.worker.substr(0, 80);
        w.host = m.host;
        w.pid = m.pid;
        w.usable = true;
        w.slots = m.slots > 0 ? m.slots : 1;  // a worker from before prefetch: one at a time
        auto p = procs_.find(static_cast<pid_t>(m.pid));
        if (p != procs_.end() && m.host == hostname() && w.name.rfind("local-", 0) == 0) {
          w.local = true;
          p->second.ready = true;
          early_deaths_ = 0;
        }
        if (!known && !opt_.quiet)
          line(fmt::format("worker {} joined (host {}, pid {}{}{})", w.name, w.host, w.pid, w.local ? ", local" : "",
                           w.slots > 1 ? fmt::format(", {} slots", w.slots) : ""));
        reconcile(w, m);
        send(rid, heartbeat());
        return;
      }
      case proto::Type::Heartbeat: {
        WorkerState& w = touch(rid);
        adopt(w, m.job_id);
        return;
      }
      case proto::Type::Result:
        on_result(rid, std::move(m));
        return;
      case proto::Type::Error:
        on_error(rid, m);
        return;
      case proto::Type::Stop:  // a worker leaving on its own (--max-jobs, --idle-exit, Ctrl-C)
        worker_left(rid);
        return;
      case proto::Type::Job:
      case proto::Type::Ack:
        protocol_problem(rid, std::string("a worker does not send '") + proto::to_string(m.type) + "'", false);
        return;
    }
  }

  proto::Message heartbeat() const {
    proto::Message hb = proto::make(proto::Type::Heartbeat);
    hb.heartbeat_s = spec_.heartbeat_s;
    hb.dead_beats = spec_.dead_after_beats;
    return hb;
  }

  // Takes job `idx` out of w's held list; when it was the running one, the next starts now.
  void release(WorkerState& w, int idx, bool finished) {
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

  void on_result(const std::string& rid, proto::Message&& m) {
    WorkerState& w = touch(rid);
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
    proto::Job dispatched = j.job;
    dispatched.attempt = j.failures + 1;
    if (hooks_.check_record) {
      if (Status st = hooks_.check_record(dispatched, m.record); !st) {
        send(rid, ack);  // the worker need not resend it
        std::string why = "bad record from " + w.name + ": " + st.message();
        if (j.s == JobState::S::Running && j.worker == rid) fail_attempt(idx, why);
        else line(fmt::format("job {}: {} (ignored)", j.job.id, why));
        return;
      }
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
  void flush_results() {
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
      progress(p.idx, writes[i].record, p.worker, writes[i].attempt);
    }
  }

  void on_error(const std::string& rid, const proto::Message& m) {
    WorkerState& w = touch(rid);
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

  void fatal(int code, const std::string& msg) {
    if (oc_.exit_code == 0) {
      oc_.exit_code = code;
      oc_.message = msg;
    }
  }

  void mark_done(int idx) {
    JobState& j = jobs_[idx];
    if (j.s == JobState::S::Done) return;
    j.s = JobState::S::Done;
    j.worker.clear();
    --remaining_;
  }

  // One attempt of a job ended without a result.
  void fail_attempt(int idx, const std::string& why) {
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
    proto::Job job = j.job;
    job.attempt = j.failures;
    nlohmann::json record = hooks_.failed_record ? hooks_.failed_record(job, j.failures, why) : nlohmann::json::object();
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
    progress(idx, record, "-", j.failures);
  }

  void progress(int idx, const nlohmann::json& record, const std::string& worker, int attempt) {
    ++finished_;
    const JobState& j = jobs_[idx];
    double ds = 0;
    if (record.contains("scores") && record["scores"].is_object() && record["scores"].contains("score_composed") &&
        record["scores"]["score_composed"].is_number())
      ds = record["scores"]["score_composed"].get<double>();
    ds_sum_ += ds;
    std::string status = record.value("status", std::string("?"));
    if (status.rfind("Failed", 0) == 0) ++failed_routes_;
    if (opt_.bar)  // only the bar shows it, and reading the figures costs (no-op jobs: per job)
      if (auto f = route_figures(record); f && f->success) ++successes_;
    if (opt_.quiet) return;
    if (opt_.bar) {
      draw_bar();
      return;
    }
    double el = seconds_since(t0_);
    double eta = finished_ > 0 ? el / finished_ * (oc_.planned_jobs - finished_) : NAN;
    line(fmt::format("[{}/{}] {} seed {} route {:3d}: {:<36} DS {:6.2f}  ({}{}, eta {})", finished_, oc_.planned_jobs,
                     j.variant, j.job.seed, j.job.route, record.value("status", std::string("?")), ds, worker,
                     attempt > 1 ? fmt::format(", attempt {}", attempt) : "", fmt_duration(eta)));
  }

  void worker_dead(const std::string& rid, const std::string& why) {
    auto it = workers_.find(rid);
    if (it == workers_.end()) return;
    WorkerState w = it->second;
    workers_.erase(it);
    ++oc_.worker_deaths;
    if (!stopping_) line(fmt::format("worker {} lost: {}", w.name, why));
    if (w.local && procs_.count(static_cast<pid_t>(w.pid))) kill(static_cast<pid_t>(w.pid), SIGKILL);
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
  void worker_left(const std::string& rid) {
    auto it = workers_.find(rid);
    if (it == workers_.end()) return;
    WorkerState w = it->second;
    workers_.erase(it);
    if (!opt_.quiet) line(fmt::format("worker {} left", w.name));
    requeue(ours_held(w), false);
  }

  // --- the loop -----------------------------------------------------------------------------------
  void beat() {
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
  int depth(const WorkerState& w) const {
    int cap = std::max(1, w.slots);
    if (opt_.prefetch > 0) return std::min(cap, opt_.prefetch);
    if (w.job_s < 0) return 1;  // how long its jobs take is not known yet
    double fit = kLookaheadS / std::max(w.job_s, 1e-6);
    return std::clamp(1 + static_cast<int>(std::min(fit, 1e6)), 1, std::min(cap, kMaxAutoDepth));
  }

  // The next job of `q` still queued (entries of jobs dispatched since are skipped); -1 if none.
  int take(std::deque<int>& q) {
    while (!q.empty()) {
      int c = q.front();
      q.pop_front();
      if (jobs_[c].s == JobState::S::Queued) return c;
    }
    return -1;
  }

  // Tops every worker up to its depth, one job per worker per pass, so a short queue spreads evenly.
  // A solo job goes only to a worker holding nothing, and nothing is queued behind it.
  void dispatch() {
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
        m.job = j.job;
        m.job.attempt = j.failures + 1;
        m.heartbeat_s = spec_.heartbeat_s;
        m.dead_beats = spec_.dead_after_beats;
        auto r = zmqx::send_frames(*router_, {rid, proto::encode(m)});
        if (r.code != zmqx::Io::Ok) {
          (from_solo ? solo_queue_ : queue_).push_front(idx);
          continue;
        }
        j.s = JobState::S::Running;
        j.worker = rid;
        if (!first_sent_) {
          first_sent_ = true;
          oc_.start_s = seconds_since(t0_);
        }
        if (w.held.empty()) w.front_started = Clock::now();
        w.held.push_back(idx);
        progress = true;
      }
    }
  }

  void loop() {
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
      wait_ms = std::clamp(wait_ms, 0, 50);
      auto readable = zmqx::wait_readable({router_.get()}, wait_ms);
      if (readable[0]) receive_all();
      reap();
      if (Clock::now() >= next_beat) {
        beat();
        if (opt_.bar) draw_bar();  // running count and ETA move between results too
        next_beat = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(spec_.heartbeat_s));
      }
      for (const auto& r : zap_.drain_refusals()) line(r);
      dispatch();
    }
  }

  // Stop handshake: every known worker gets `stop` and answers `stop` as it leaves. The socket
  // stays open until all have answered (or local ones exited) or 3 s pass, because libzmq may drop
  // a message queued just before zmq_close even with a linger period (libzmq#1264).
  void stop_workers() {
    stopping_ = true;
    if (!router_) return;
    proto::Message stop = proto::make(proto::Type::Stop);
    stop.text = oc_.exit_code == 0 ? "campaign finished" : "campaign stopped";
    std::set<std::string> pending;
    for (const auto& [rid, w] : workers_)
      if (w.usable) {
        send(rid, stop);
        pending.insert(rid);
      }
    auto deadline = Clock::now() + std::chrono::seconds(3);
    while ((!procs_.empty() || !pending.empty()) && Clock::now() < deadline) {
      if (zmqx::wait_readable({router_.get()}, 20)[0]) {
        for (int n = 0; n < 1000; ++n) {  // late results are dropped (resume reruns them)
          auto r = zmqx::try_recv(*router_);
          if (r.code != zmqx::Io::Ok) break;
          if (r.frames.size() != 2) continue;
          auto m = proto::decode(r.frames[1]);
          if (m && m->type == proto::Type::Stop) pending.erase(r.frames[0]);
          else if (pending.count(r.frames[0]) || !workers_.count(r.frames[0])) send(r.frames[0], stop);
        }
      }
      int status;
      pid_t pid;
      while ((pid = waitpid(-1, &status, WNOHANG)) > 0) {
        auto p = procs_.find(pid);
        if (p == procs_.end()) continue;
        for (auto it = pending.begin(); it != pending.end();)  // an exited local worker has left
          it = workers_.at(*it).pid == pid && workers_.at(*it).local ? pending.erase(it) : std::next(it);
        procs_.erase(p);
      }
    }
    kill_local_workers();
    router_->set(zmq::sockopt::linger, 200);
    router_.reset();
    for (const auto& r : zap_.drain_refusals()) line(r);
  }

  const CampaignSpec& spec_;
  const CoordinatorOptions& opt_;
  const CampaignHooks& hooks_;
  std::ostream& out_;
  CampaignOutcome oc_;
  int plan_exit_ = 1;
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
  int remaining_ = 0, finished_ = 0;
  int failed_routes_ = 0, successes_ = 0;  // of the finished jobs, for the bar
  double ds_sum_ = 0;
  bool bar_shown_ = false, t0_set_ = false, first_sent_ = false;
  std::map<std::string, WorkerState> workers_;
  std::map<std::string, int> warned_;
  std::map<pid_t, LocalProc> procs_;
  int early_deaths_ = 0;
  bool stopping_ = false;
  zmq::context_t ctx_{1};
  ZapHandler zap_;
  std::unique_ptr<zmq::socket_t> router_;
  std::string local_ipc_path_, local_endpoint_, server_public_;
  KeyPair local_key_;
  std::vector<std::string> bound_;
  Clock::time_point t0_ = Clock::now();
};

}  // namespace

CampaignOutcome run_campaign(const CampaignSpec& spec, const CoordinatorOptions& opt, const CampaignHooks& hooks) {
  Coordinator c(spec, opt, hooks);
  return c.run();
}

Result<std::string> campaign_summary(Store& store, int64_t campaign_id) {
  auto runs = store.runs(campaign_id);
  if (!runs) return runs.status();
  std::vector<RunEntry> entries;
  for (const auto& r : *runs) {
    auto e = score_stored_run(store, r.id);
    if (!e) return e.status();
    entries.push_back(std::move(*e));
  }
  auto sums = summarize_variants(entries);
  size_t w = 7;
  for (const auto& v : sums) w = std::max(w, v.variant.size());
  std::string out = "summary (DS: mean over planned routes of score_composed; SR: share of successful routes; mean ± std "
                    "over seeds)\n";
  out += fmt::format("  {:<{}}  seeds  routes  {:<17}  {}\n", "variant", w, "DS mean ± std", "SR mean ± std");
  for (const auto& v : sums) {
    SeedStat ds = v.figure("driving_score"), sr = v.figure("success_rate");
    int routes = 0;
    for (const auto& e : entries)
      if (e.variant == v.variant) routes = e.score.planned;
    std::string ds_s = fmt::format("{:6.2f} ± {:.2f}", ds.mean, ds.std);
    std::string sr_s = fmt::format("{:6.2f} ± {:.2f} %", 100 * sr.mean, 100 * sr.std);
    out += fmt::format("  {:<{}}  {:5d}  {:6d}  {:<17}  {}{}\n", v.variant, w, v.seeds.size(), routes, ds_s, sr_s,
                       v.incomplete_runs ? fmt::format("  ({} incomplete runs)", v.incomplete_runs) : "");
  }
  return out;
}

}  // namespace cvla
