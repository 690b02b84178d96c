// criticvla suite run: every route of a suite x seeds, one process per route (libsumo allows one
// simulation per process), N at a time; records land as files, the run can be resumed, and a
// Bench2Drive checkpoint JSON per seed plus a summary are written at the end.
#include <fmt/format.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <deque>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <thread>

#include "apps/commands.h"
#include "engine/agents.h"
#include "scenarios/suite.h"
#include "sim/route_record.h"
#include "worker/world_settings.h"

namespace cvla::app {
namespace fs = std::filesystem;

namespace {

struct Task {
  int route;
  uint64_t seed;
  int attempt = 1;
  std::string out;
};

std::vector<uint64_t> parse_seeds(const std::string& s, Status* st) {
  std::vector<uint64_t> out;
  size_t pos = 0;
  while (pos <= s.size()) {
    size_t comma = s.find(',', pos);
    std::string item = s.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
    char* end = nullptr;
    unsigned long long v = std::strtoull(item.c_str(), &end, 10);
    if (item.empty() || *end) {
      *st = Status::error(fmt::format("--seeds '{}': '{}' is not a non-negative integer", s, item));
      return {};
    }
    out.push_back(v);
    if (comma == std::string::npos) break;
    pos = comma + 1;
  }
  return out;
}

Result<RouteRecord> load_record(const std::string& path) {
  std::ifstream f(path);
  if (!f) return Status::error(path + ": missing");
  try {
    return record_from_json(nlohmann::json::parse(f));
  } catch (const std::exception& e) {
    return Status::error(fmt::format("{}: {}", path, e.what()));
  }
}

pid_t spawn_route(const std::string& self, const std::string& suite, const std::string& agent, const Task& t,
                  const std::vector<std::string>& sets, const std::string& log) {
  std::vector<std::string> args = {self, "route", "run", "--suite", suite, "--route", std::to_string(t.route),
                                   "--seed", std::to_string(t.seed), "--agent", agent, "--attempt",
                                   std::to_string(t.attempt), "--out", t.out};
  for (const auto& s : sets) args.insert(args.end(), {"--set", s});
  pid_t pid = fork();
  if (pid == 0) {
    FILE* f = std::freopen(log.c_str(), "a", stdout);
    if (f) dup2(fileno(stdout), 2);
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  return pid;
}

}  // namespace

void add_suite_commands(CLI::App& app) {
  auto* suite = app.add_subcommand("suite", "Run whole suites on local worker processes");
  suite->require_subcommand(1);
  auto* run = suite->add_subcommand("run", "Drive every route of a suite for each seed; resumable");
  struct Opts {
    std::string suite, agent = "cruise", seeds = "0", out;
    int workers = 0, retries = 3, timeout = 900;
    std::vector<std::string> sets;
  };
  auto o = std::make_shared<Opts>();
  run->add_option("--suite", o->suite, "Suite name")->required();
  run->add_option("--agent", o->agent, "Agent name");
  run->add_option("--seeds", o->seeds, "Comma-separated seeds, e.g. 0,1,2");
  run->add_option("--workers", o->workers, "Worker processes (default: one per core)")->check(CLI::Range(0, 256));
  run->add_option("--retries", o->retries, "Attempts for a route whose process crashes")->check(CLI::Range(1, 10));
  run->add_option("--timeout", o->timeout, "Wall-clock seconds per route before it is killed")->check(CLI::Range(10, 86400));
  run->add_option("--set", o->sets, "key=value passed to every route (agent.*, sim.*)");
  run->add_option("--out", o->out, "Output folder (records/, b2d/, summary.txt)")->required();
  run->callback([o] {
    auto sets = parse_settings(o->sets, {"agent.", "sim."});
    if (!sets) return fail(kExitBadInput, sets.message());
    Status st;
    auto seeds = parse_seeds(o->seeds, &st);
    if (!st) return fail(kExitBadInput, st.message());
    int n = -1;
    for (const auto& s : list_suites())
      if (s.name == o->suite) n = s.size;
    if (n < 0) return fail(kExitBadInput, fmt::format("unknown suite '{}'", o->suite));
    if (auto a = make_agent(o->agent); !a) return fail(kExitBadInput, a.message());
    auto checked = check_settings(o->agent, *sets);
    if (!checked) return fail(kExitBadInput, "--set " + checked.message());
    *sets = checked->given;
    std::error_code ec;
    fs::create_directories(fs::path(o->out) / "records", ec);
    fs::create_directories(fs::path(o->out) / "logs", ec);
    fs::create_directories(fs::path(o->out) / "b2d", ec);
    if (ec) return fail(kExitBadInput, fmt::format("--out {}: {}", o->out, ec.message()));
    int workers = o->workers > 0 ? o->workers : std::max(1u, std::thread::hardware_concurrency());
    std::string self = fs::read_symlink("/proc/self/exe", ec).string();

    std::deque<Task> queue;
    int skipped = 0;
    for (uint64_t seed : seeds)
      for (int i = 0; i < n; ++i) {
        Task t{i, seed, 1, (fs::path(o->out) / "records" / fmt::format("{}_{:03d}_seed{}.json", o->suite, i, seed)).string()};
        if (load_record(t.out)) {  // resume: a parseable record is a finished route
          ++skipped;
          continue;
        }
        queue.push_back(t);
      }
    std::cout << fmt::format("suite {}: {} routes x {} seeds, {} already done, {} workers\n", o->suite, n,
                             seeds.size(), skipped, workers);
    struct Running {
      Task task;
      std::chrono::steady_clock::time_point start;
    };
    std::map<pid_t, Running> running;
    int done = 0, total = static_cast<int>(queue.size());
    auto t0 = std::chrono::steady_clock::now();
    while (!queue.empty() || !running.empty()) {
      while (!queue.empty() && static_cast<int>(running.size()) < workers) {
        Task t = queue.front();
        queue.pop_front();
        std::string log = (fs::path(o->out) / "logs" / fmt::format("{}_{:03d}_seed{}.log", o->suite, t.route, t.seed)).string();
        pid_t pid = spawn_route(self, o->suite, o->agent, t, o->sets, log);
        if (pid < 0) return fail(kExitFailed, "cannot fork a worker process");
        running[pid] = {t, std::chrono::steady_clock::now()};
      }
      int status = 0;
      pid_t pid = waitpid(-1, &status, WNOHANG);
      if (pid == 0) {
        for (auto& [p, r] : running)  // per-route wall-clock limit
          if (std::chrono::steady_clock::now() - r.start > std::chrono::seconds(o->timeout)) kill(p, SIGKILL);
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        continue;
      }
      if (pid < 0) break;
      auto it = running.find(pid);
      if (it == running.end()) continue;
      Task t = it->second.task;
      running.erase(it);
      bool exited_ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
      auto rec = load_record(t.out);
      if (exited_ok && rec) {
        ++done;
        std::cout << fmt::format("[{}/{}] route {:3d} seed {}: {:<36} DS {:6.2f}\n", done, total, t.route, t.seed,
                                 rec->status(), rec->score())
                  << std::flush;
      } else if (WIFEXITED(status) && WEXITSTATUS(status) == kExitBadInput) {
        // Bad input is not a crash: retrying cannot help.
        return fail(kExitBadInput, fmt::format("route {} seed {}: bad input (see {}/logs)", t.route, t.seed, o->out));
      } else if (t.attempt < o->retries) {
        ++t.attempt;
        queue.push_back(t);
      } else {
        // The route keeps crashing: record it as Bench2Drive does and go on.
        RouteRecord r;
        auto def = make_route(o->suite, t.route, t.seed);
        if (def) {
          r.suite = def->meta.suite;
          r.route_index = t.route;
          r.scenario_type = def->meta.scenario_type;
          r.scenario_name = def->meta.scenario_name;
          r.weather_id = def->meta.weather_id;
        }
        r.seed = t.seed;
        r.agent = o->agent;
        r.attempt = t.attempt;
        r.end = RouteEnd::SimulationCrashed;
        std::ofstream f(t.out + ".tmp");
        f << to_json(r).dump(2) << "\n";
        f.close();
        fs::rename(t.out + ".tmp", t.out, ec);
        ++done;
        std::cout << fmt::format("[{}/{}] route {:3d} seed {}: crashed {} times, recorded as {}\n", done, total, t.route,
                                 t.seed, t.attempt, r.status());
      }
    }
    double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    // Per seed: a Bench2Drive checkpoint file and the summary line.
    std::ofstream summary(fs::path(o->out) / "summary.txt", std::ios::trunc);
    std::string head = fmt::format("suite {} agent {}  ({} routes per seed, {:.1f} s wall for this invocation)\n",
                                   o->suite, o->agent, n, wall);
    std::cout << head;
    summary << head;
    for (uint64_t seed : seeds) {
      nlohmann::ordered_json records = nlohmann::ordered_json::array();
      double ds = 0;
      int success = 0, present = 0;
      for (int i = 0; i < n; ++i) {
        auto rec = load_record((fs::path(o->out) / "records" / fmt::format("{}_{:03d}_seed{}.json", o->suite, i, seed)).string());
        if (!rec) continue;
        ++present;
        ds += rec->score();
        success += rec->success();
        records.push_back(to_b2d_json(*rec, i));
      }
      nlohmann::ordered_json ck;
      ck["_checkpoint"]["global_record"] = nlohmann::ordered_json::object();
      ck["_checkpoint"]["progress"] = {present, n};
      ck["_checkpoint"]["records"] = records;
      ck["entry_status"] = present == n ? "Finished" : "Started";
      ck["eligible"] = present == n;
      ck["sensors"] = {"carla_camera", "carla_speedometer", "carla_gnss", "carla_imu"};
      std::ofstream f(fs::path(o->out) / "b2d" / fmt::format("{}_seed{}.json", o->suite, seed), std::ios::trunc);
      f << ck.dump(4) << "\n";
      std::string line = fmt::format("seed {}: DS {:.2f}  SR {:.2f} %  ({} of {} routes{})\n", seed, ds / n,
                                     100.0 * success / n, present, n, present == n ? "" : ", INCOMPLETE");
      std::cout << line;
      summary << line;
    }
    std::cout << fmt::format("records: {}/records  Bench2Drive checkpoints: {}/b2d  summary: {}/summary.txt\n", o->out,
                             o->out, o->out);
  });
}

}  // namespace cvla::app
