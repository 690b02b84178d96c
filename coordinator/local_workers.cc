#include "coordinator/local_workers.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace cvla {

namespace {

std::string describe_exit(int status) {
  if (WIFEXITED(status)) return fmt::format("exit code {}", WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return fmt::format("signal {} ({})", WTERMSIG(status), strsignal(WTERMSIG(status)));
  return "stopped";
}

}  // namespace

bool LocalWorkers::spawn(int slot, std::string* why) {
  std::vector<std::string> args = {cfg_.exe, "worker", "--connect", cfg_.endpoint, "--name", fmt::format("local-{}", slot)};
  std::vector<std::string> env;
  for (char** e = environ; *e; ++e) {
    if (std::strncmp(*e, "CVLA_CURVE_", 11) == 0) continue;
    env.emplace_back(*e);
  }
  if (!cfg_.curve_secret.empty()) {
    env.push_back("CVLA_CURVE_SECRET=" + cfg_.curve_secret);
    env.push_back("CVLA_CURVE_SERVER=" + cfg_.curve_server_public);
  }
  std::vector<char*> argv, envp;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  for (auto& e : env) envp.push_back(e.data());
  envp.push_back(nullptr);
  const char* log = cfg_.log.c_str();
  pid_t parent = getpid();
  pid_t pid = fork();
  if (pid == 0) {  // async-signal-safe calls only until exec
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (getppid() != parent) _exit(127);
    int fd = ::open(log, O_WRONLY | O_CREAT | O_APPEND, 0644);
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
    *why = strerror(errno);
    return false;
  }
  procs_[pid] = Proc{slot, false};
  return true;
}

std::vector<LocalWorkers::Exit> LocalWorkers::reap() {
  std::vector<Exit> out;
  int status = 0;
  pid_t pid;
  while ((pid = waitpid(-1, &status, WNOHANG)) > 0) {
    auto it = procs_.find(pid);
    if (it == procs_.end()) continue;
    out.push_back(Exit{pid, it->second.slot, it->second.ready, describe_exit(status)});
    procs_.erase(it);
  }
  return out;
}

bool LocalWorkers::mark_ready(pid_t pid) {
  auto it = procs_.find(pid);
  if (it == procs_.end()) return false;
  it->second.ready = true;
  return true;
}

void LocalWorkers::kill_all() {
  for (auto& [pid, p] : procs_) kill(pid, SIGKILL);
  for (auto& [pid, p] : procs_) waitpid(pid, nullptr, 0);
  procs_.clear();
}

}  // namespace cvla
