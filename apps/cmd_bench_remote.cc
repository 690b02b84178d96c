// criticvla bench remote: what talking to a policy server costs.
//   1. Round trips per step on loopback against a trivial Python policy (criticvla_client
//      .bench_policy: a constant control, no work), with 64x128 and 256x512 images: the whole
//      step (encode, send, Python decode + encode, receive, decode) is the overhead beyond the
//      policy's own time.
//   2. A smoke campaign's wall time with the example rule policy served (control actions, no
//      camera) against the in-process `cruise` agent (the same control law class: pure pursuit +
//      a speed loop), same routes, one worker.
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <numeric>
#include <thread>

#include "apps/commands.h"
#include "engine/remote/round_trip.h"

namespace cvla::app {

namespace {
namespace fs = std::filesystem;

std::string source_dir() {
  std::string f = __FILE__;
  const std::string tail = "apps/cmd_bench_remote.cc";
  return f.size() > tail.size() ? f.substr(0, f.size() - tail.size()) : "./";
}

// A policy server child process, killed with its object.
class ServerProc {
 public:
  ServerProc(const std::string& python, std::vector<std::string> args, const std::string& log) {
    args.insert(args.begin(), python);
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid_ = fork();
    if (pid_ == 0) {
      int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (fd >= 0) dup2(fd, 1), dup2(fd, 2);
      execvp(argv[0], argv.data());
      _exit(127);
    }
  }
  ~ServerProc() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  ServerProc(const ServerProc&) = delete;
  ServerProc& operator=(const ServerProc&) = delete;
  // True once the port accepts connections.
  bool wait_listening(int port, double timeout_s) {
    auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < end) {
      if (remote::loopback_listening(port)) return true;
      if (waitpid(pid_, nullptr, WNOHANG) == pid_) {
        pid_ = -1;
        return false;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }

 private:
  pid_t pid_ = -1;
};

std::string self_exe() {
  std::error_code ec;
  auto p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("criticvla") : p.string();
}

struct Opts {
  int steps = 1000, warmup = 50, routes = 4;
  std::string python = fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  bool campaign = true;
};

double percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5))];
}

void run(const Opts& o) {
  const std::string src = source_dir();
  setenv("PYTHONPATH", (src + "python").c_str(), 1);
  const std::string dir = (fs::temp_directory_path() / fmt::format("cvla-bench-remote-{}", getpid())).string();
  fs::create_directories(dir);
  std::cout << fmt::format("bench remote: loopback round trips, trivial Python policy ({} timed steps after {} warm-up)\n",
                           o.steps, o.warmup);
  for (const char* size : {"64x128", "256x512"}) {
    const int port = remote::free_loopback_port();
    ServerProc srv(o.python,
                   {"-m", "criticvla_client", "serve", "criticvla_client.bench_policy:ConstantPolicy", "--port",
                    std::to_string(port), "--arg", std::string("image=") + size},
                   dir + "/server_" + size + ".log");
    if (!srv.wait_listening(port, 60)) return fail(kExitFailed, fmt::format("the bench server did not start (see {})", dir));
    auto r = remote::time_round_trips(fmt::format("ws://127.0.0.1:{}", port), o.warmup, o.steps);
    if (!r) return fail(kExitFailed, r.message());
    const double mean = std::accumulate(r->ms.begin(), r->ms.end(), 0.0) / r->ms.size();
    std::cout << fmt::format("  image {:>7}: observation {:>7} bytes  mean {:.3f} ms  p50 {:.3f}  p90 {:.3f}  p99 {:.3f} ms per step\n",
                             size, r->observation_bytes, mean, percentile(r->ms, 0.5), percentile(r->ms, 0.9),
                             percentile(r->ms, 0.99));
  }
  if (!o.campaign) return;
  const int port = remote::free_loopback_port();
  ServerProc srv(o.python,
                 {"-m", "criticvla_client", "serve", src + "examples/remote/rule_policy.py:RulePolicy", "--port",
                  std::to_string(port)},
                 dir + "/server_rule.log");
  if (!srv.wait_listening(port, 60)) return fail(kExitFailed, fmt::format("the rule-policy server did not start (see {})", dir));
  std::string routes;
  for (int i = 0; i < o.routes; ++i) routes += (i ? ", " : "") + std::to_string(2 * i);  // the clean twins
  std::cout << fmt::format("  smoke campaign, routes [{}], 1 worker, camera off:\n", routes);
  for (const std::string agent : {"cruise", "remote"}) {
    const std::string spec = dir + "/" + agent + ".toml", db = dir + "/" + agent + ".db";
    std::ofstream(spec) << fmt::format(
        "name = \"bench_{}\"\nsuite = \"smoke\"\nroutes = [{}]\nseeds = [0]\nagent = \"{}\"\n[settings]\n"
        "\"sim.camera\" = \"off\"\n{}",
        agent, routes, agent, agent == "remote" ? fmt::format("\"agent.url\" = \"ws://127.0.0.1:{}\"\n", port) : "");
    const auto t0 = std::chrono::steady_clock::now();
    const std::string cmd = fmt::format("'{}' campaign run '{}' --db '{}' --workers 1 --progress quiet >'{}/{}.log' 2>&1",
                                        self_exe(), spec, db, dir, agent);
    const int rc = std::system(cmd.c_str());
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (rc != 0) return fail(kExitFailed, fmt::format("campaign with {} failed (see {}/{}.log)", agent, dir, agent));
    std::cout << fmt::format("    {:<7} {:.2f} s wall{}\n", agent, s,
                             agent == "remote" ? " (rule_policy served on loopback)" : " (in process)");
  }
  std::error_code ec;
  fs::remove_all(dir, ec);
}

}  // namespace

void add_bench_remote_command(CLI::App& app) {
  auto* bench = app.get_subcommand("bench");
  auto* cmd = bench->add_subcommand("remote", "Policy-server round trip per step (64x128, 256x512) and a smoke "
                                              "campaign's wall time, remote vs in process");
  auto o = std::make_shared<Opts>();
  cmd->add_option("--steps", o->steps, "Timed round trips per image size")->check(CLI::Range(10, 1000000));
  cmd->add_option("--warmup", o->warmup, "Untimed round trips first")->check(CLI::Range(0, 100000));
  cmd->add_option("--routes", o->routes, "Smoke routes in the campaign comparison")->check(CLI::Range(1, 13));
  cmd->add_option("--python", o->python, "Python 3 with websockets, msgpack, numpy (default: Debian's)");
  cmd->add_flag("!--no-campaign", o->campaign, "Skip the campaign comparison");
  cmd->callback([o] { run(*o); });
}

}  // namespace cvla::app
