// The coordinator's local worker processes: `<exe> worker --connect ENDPOINT --name local-N`.
//
// Contract:
// - spawn() forks and execs one; its stdout and stderr are appended to the log file, its stdin
//   is /dev/null, it dies with the coordinator (PR_SET_PDEATHSIG) and it gets the CURVE keys (if
//   any) in CVLA_CURVE_SECRET / CVLA_CURVE_SERVER instead of the coordinator's own CVLA_CURVE_*.
// - reap() never blocks: it collects every child that exited and says how it ended.
// - kill_all() (also the destructor) SIGKILLs and waits for every child still running.
#pragma once
#include <sys/types.h>

#include <map>
#include <string>
#include <vector>

namespace cvla {

class LocalWorkers {
 public:
  struct Config {
    std::string exe, endpoint, log;
    std::string curve_secret, curve_server_public;  // Z85; empty: no CURVE
  };
  struct Exit {
    pid_t pid = 0;
    int slot = 0;
    bool ready = false;  // it had said `ready` (mark_ready)
    std::string how;     // "exit code 1", "signal 9 (Killed)"
  };

  LocalWorkers() = default;
  ~LocalWorkers() { kill_all(); }
  LocalWorkers(const LocalWorkers&) = delete;
  LocalWorkers& operator=(const LocalWorkers&) = delete;

  void configure(Config c) { cfg_ = std::move(c); }
  // false with errno's reason in *why when the fork fails.
  bool spawn(int slot, std::string* why);
  std::vector<Exit> reap();
  // Whether `pid` is a running child; mark_ready also notes that it has said `ready`.
  bool running(pid_t pid) const { return procs_.count(pid) > 0; }
  bool mark_ready(pid_t pid);
  bool empty() const { return procs_.empty(); }
  void kill_all();
  const std::string& log() const { return cfg_.log; }

 private:
  struct Proc {
    int slot = 0;
    bool ready = false;
  };
  Config cfg_;
  std::map<pid_t, Proc> procs_;
};

}  // namespace cvla
