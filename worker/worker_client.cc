#include "worker/worker_client.h"

#include <fmt/format.h>
#include <sys/eventfd.h>
#include <unistd.h>
#include <zmq.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <iostream>
#include <map>
#include <memory>
#include <random>
#include <thread>

#include "protocol/zmq_skin.h"

namespace cvla {

namespace {

using Clock = std::chrono::steady_clock;

double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

struct Running {
  proto::Job job;
  std::thread thread;
  std::shared_ptr<std::atomic<bool>> done;
  std::shared_ptr<JobOutcome> outcome;
  Clock::time_point started;
};

std::string worker_name(const WorkerOptions& opt) {
  return opt.name.empty() ? fmt::format("{}-{}", proto::host_name(), getpid()) : opt.name;
}

void say(const WorkerOptions& opt, const std::string& s) {
  std::ostream& log = opt.log ? *opt.log : std::cerr;
  log << "worker " << worker_name(opt) << ": " << s << "\n" << std::flush;
}

}  // namespace

Result<std::unique_ptr<proto::ZmqLink>> connect_worker(const WorkerOptions& opt) {
  // CURVE keys: files first, then the environment (local workers of a CURVE coordinator).
  proto::ZmqLink::Options lo;
  if (!opt.curve_secret_file.empty() || !opt.curve_server_file.empty()) {
    if (opt.curve_secret_file.empty() || opt.curve_server_file.empty())
      return Status::error("--curve-secret and --curve-server go together");
    auto s = zmqx::read_key_file(opt.curve_secret_file);
    if (!s) return Status::error("--curve-secret " + s.message());
    auto p = zmqx::read_key_file(opt.curve_server_file);
    if (!p) return Status::error("--curve-server " + p.message());
    lo.curve_secret = *s;
    lo.curve_server_public = *p;
  } else if (const char* s = std::getenv("CVLA_CURVE_SECRET")) {
    const char* p = std::getenv("CVLA_CURVE_SERVER");
    lo.curve_secret = s;
    lo.curve_server_public = p ? p : "";
    if (!zmqx::valid_z85_key(lo.curve_secret) || !zmqx::valid_z85_key(lo.curve_server_public))
      return Status::error("CVLA_CURVE_SECRET / CVLA_CURVE_SERVER: not Z85 CURVE keys");
  }
  if (!lo.curve_secret.empty())
    if (auto p = zmqx::public_from_secret(lo.curve_secret); !p) return Status::error("--curve-secret: " + p.message());
  std::mt19937_64 rng(std::random_device{}() ^ static_cast<uint64_t>(getpid()));
  lo.routing_id = fmt::format("{}#{}#{:08x}", worker_name(opt).substr(0, 100), getpid(), rng() & 0xffffffffu);
  lo.note = [&opt](const std::string& s) { say(opt, s); };
  auto link = proto::ZmqLink::open(nullptr, lo);
  if (!link) return Status::error(fmt::format("--connect {}: {}", opt.connect, link.message()));
  if (Status st = (*link)->connect(opt.connect); !st)
    return Status::error(fmt::format("--connect {}: {}", opt.connect, st.message()));
  say(opt, fmt::format("connecting to {}{}", opt.connect, lo.curve_secret.empty() ? "" : " (CURVE)"));
  return std::move(*link);
}

int run_worker(const WorkerOptions& opt, const JobRunner& runner, std::string* error) {
  auto link = connect_worker(opt);
  if (!link) {
    *error = link.message();
    return 2;
  }
  return serve_worker(**link, opt, runner, error);
}

int serve_worker(proto::Link& link, const WorkerOptions& opt, const JobRunner& runner, std::string* error) {
  std::ostream& log = opt.log ? *opt.log : std::cerr;
  const std::string host = proto::host_name();
  const std::string name = worker_name(opt);
  auto say = [&](const std::string& s) { cvla::say(opt, s); };

  double beat = 1.0;
  int dead_beats = 5;
  auto last_heard = Clock::now(), last_beat = Clock::now() - std::chrono::hours(1);
  auto last_ready = Clock::now() - std::chrono::hours(1);
  bool heard = false, silent = false, need_ready = true;
  std::unique_ptr<Running> run;
  std::deque<proto::Job> waiting;  // prefetched jobs behind `run`, in arrival order
  const int slots = std::clamp(opt.max_jobs > 0 ? std::min(opt.slots, opt.max_jobs) : opt.slots, 1, proto::kMaxSlots);
  struct Unacked {
    std::string body;
    Clock::time_point sent;
  };
  std::map<std::string, Unacked> unacked;  // job id -> encoded result, last sent
  int jobs_done = 0;
  // The job thread signals its end here, so a finished job is reported at once, not at the next
  // poll timeout (which mattered for short jobs: up to 20 ms each).
  int wake = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  struct WakeCloser {
    int fd;
    ~WakeCloser() {
      if (fd >= 0) close(fd);
    }
  } wake_closer{wake};

  auto send = [&](const proto::Message& m) { return proto::send(link, "", m) == proto::Io::Ok; };
  auto send_body = [&](const std::string& body) { return link.send("", body) == proto::Io::Ok; };
  // Leaves at once, even with a job thread still running (it cannot be joined).
  auto leave = [&](int code) {
    log << std::flush;
    link.close(200);  // what is queued (stop reply, timeout error) has 200 ms to go out
    if (run) std::_Exit(code);
    return code;
  };

  while (true) {
    if (need_ready && since(last_ready) >= (heard ? std::min(beat, 0.2) : 0.02)) {
      proto::Message r = proto::make(proto::Type::Ready);
      r.worker = name;
      r.host = host;
      r.pid = getpid();
      r.kinds = {"route", "noop"};
      r.job_id = run ? run->job.id : "";
      r.slots = slots;
      for (const auto& q : waiting) r.queued.push_back(q.id);
      last_ready = Clock::now();
      if (send(r)) {
        need_ready = false;
        for (auto& [id, u] : unacked) {  // results the coordinator may lack
          send_body(u.body);
          u.sent = Clock::now();
        }
      }
    }
    if (link.wait(20, wake)) {
      uint64_t n;
      if (read(wake, &n, sizeof n) < 0) {
      }  // drained; the finished job is picked up below
    }
    if (Status st = link.broken(); !st) {
      *error = st.message();
      say(*error);
      return leave(3);
    }
    for (int n = 0; n < 100; ++n) {
      auto r = link.receive();
      if (!r) break;
      heard = true;
      last_heard = Clock::now();
      if (silent) {
        say("coordinator is back");
        silent = false;
      }
      if (!r->error.empty()) {
        say("malformed message from the coordinator ignored");
        continue;
      }
      auto m = proto::decode(r->body);
      if (!m) {
        say("message from the coordinator refused: " + m.message());
        if (m.message().rfind("protocol version", 0) == 0) {
          send(proto::make_error("", "protocol", m.message(), true));
          *error = "coordinator " + m.message();
          return leave(2);
        }
        continue;
      }
      if (m->heartbeat_s > 0) beat = m->heartbeat_s;
      if (m->dead_beats > 0) dead_beats = m->dead_beats;
      switch (m->type) {
        case proto::Type::Job: {
          size_t held = waiting.size() + (run ? 1 : 0);
          if (held >= static_cast<size_t>(slots)) {
            send(proto::make_error(m->job.id, "busy",
                                   fmt::format("already holding {} job{} (slots {})", held, held == 1 ? "" : "s", slots),
                                   false));
            break;
          }
          waiting.push_back(m->job);
          break;
        }
        case proto::Type::Ack:
          unacked.erase(m->job_id);
          break;
        case proto::Type::Stop:
          say("stop: " + (m->text.empty() ? std::string("campaign over") : m->text));
          send(proto::make(proto::Type::Stop));  // tells the coordinator the stop arrived
          return leave(0);
        case proto::Type::Error:
          say(fmt::format("coordinator error ({}): {}", m->error_class, m->text));
          if (m->fatal) {
            *error = "coordinator: " + m->text;
            return leave(2);
          }
          // A coordinator that does not know us (restarted, or it lost us) takes nothing from
          // us before our `ready`: announce again, with what we hold and what it lacks.
          if (m->error_class == "protocol") need_ready = true;
          break;
        case proto::Type::Heartbeat:
          break;
        default:
          say(std::string("unexpected '") + proto::to_string(m->type) + "' from the coordinator ignored");
      }
    }
    // Finish the running job, start the next queued one; no-op jobs run inline, several per pass.
    while (true) {
      if (run && run->done->load()) {
        if (run->thread.joinable()) run->thread.join();
        JobOutcome o = std::move(*run->outcome);
        const proto::Job job = run->job;
        run.reset();
        ++jobs_done;
        if (o.ok) {
          std::string status = o.record.value("status", std::string("?"));
          double ds = o.record.contains("scores") ? o.record["scores"].value("score_composed", 0.0) : 0.0;
          proto::Message res = proto::make(proto::Type::Result);
          res.job_id = job.id;
          res.record = std::move(o.record);
          res.frames = std::move(o.frames);
          std::string body = proto::encode(res);
          unacked[job.id] = Unacked{body, Clock::now()};
          send_body(body);
          say(fmt::format("job {} -> {} DS {:.2f} in {:.2f} s", job.id, status, ds, o.wall_s));
        } else {
          send(proto::make_error(job.id, o.error_class, o.text, false));
          say(fmt::format("job {} -> error {}: {}", job.id, o.error_class, o.text));
        }
      }
      if (run || waiting.empty() || (opt.max_jobs > 0 && jobs_done >= opt.max_jobs)) break;
      run = std::make_unique<Running>();
      run->job = waiting.front();
      waiting.pop_front();
      run->done = std::make_shared<std::atomic<bool>>(false);
      run->outcome = std::make_shared<JobOutcome>();
      run->started = Clock::now();  // the time limit counts from here, not from arrival
      const proto::Job& job = run->job;
      say(fmt::format("job {} ({} {} route {} seed {} attempt {}){}", job.id, job.kind, job.suite, job.route, job.seed,
                      job.attempt, waiting.empty() ? "" : fmt::format(", {} queued behind it", waiting.size())));
      auto done = run->done;
      auto out = run->outcome;
      FaultHooks hooks = fault_hooks(job);
      if (job.kind == "noop" && !hooks.hang && hooks.sleep_s <= 0) {  // no simulation: inline, no thread
        *out = runner(job);
        done->store(true);
        continue;
      }
      run->thread = std::thread([done, out, job, &runner, wake] {
        *out = runner(job);
        done->store(true);
        uint64_t one = 1;
        if (wake >= 0 && write(wake, &one, sizeof one) < 0) {
        }  // the poll timeout picks the job up anyway
      });
      break;
    }
    if (run && run->job.timeout_s > 0 && since(run->started) > run->job.timeout_s) {
      std::string why = fmt::format("job {} ran past its {} s limit", run->job.id, run->job.timeout_s);
      send(proto::make_error(run->job.id, "timeout", why, true));
      say(why + "; exiting");
      return leave(4);
    }
    if (opt.max_jobs > 0 && jobs_done >= opt.max_jobs && !run && unacked.empty()) {
      say(fmt::format("{} jobs done (--max-jobs); exiting", jobs_done));
      send(proto::make(proto::Type::Stop));
      return leave(0);
    }
    if (!need_ready && since(last_beat) >= beat) {  // after `ready`, so the coordinator knows us first
      proto::Message hb = proto::make(proto::Type::Heartbeat);
      hb.job_id = run ? run->job.id : "";
      send(hb);
      last_beat = Clock::now();
      for (auto& [id, u] : unacked)  // no ack for a while: send it again (stored once)
        if (since(u.sent) >= beat * dead_beats) {
          send_body(u.body);
          u.sent = Clock::now();
        }
    }
    double quiet = since(last_heard);
    if (quiet > beat * dead_beats && since(last_ready) > beat * dead_beats) {
      if (!silent && heard) say(fmt::format("coordinator silent for {} heartbeats; waiting for it", dead_beats));
      silent = true;
      need_ready = true;  // a restarted coordinator needs to learn about us
    }
    if (opt.idle_exit_s > 0 && !run && quiet > opt.idle_exit_s) {
      say(fmt::format("no coordinator for {} s (--idle-exit); exiting", opt.idle_exit_s));
      return leave(0);
    }
  }
}

}  // namespace cvla
