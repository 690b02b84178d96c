// Test helpers: start real `criticvla` processes with their output in a file, wait for text in
// it, find their children, read a campaign back from the store, and compare records.
#pragma once
#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "results/store.h"

namespace cvla::testing {

inline std::string read_text(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

inline void write_text(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::trunc);
  f << text;
}

inline std::string temp_dir(const std::string& tag) {
  std::string tmpl = "/tmp/cvla-coord-" + tag + "-XXXXXX";
  std::vector<char> buf(tmpl.begin(), tmpl.end());
  buf.push_back('\0');
  char* d = mkdtemp(buf.data());
  return d ? std::string(d) : std::string("/tmp");
}

// A child process running `args` with stdout+stderr appended to `out`.
class Proc {
 public:
  Proc() = default;
  Proc(const std::vector<std::string>& args, std::string out) : out_(std::move(out)) {
    std::vector<std::string> a = args;
    std::vector<char*> argv;
    for (auto& s : a) argv.push_back(s.data());
    argv.push_back(nullptr);
    pid_ = fork();
    if (pid_ == 0) {
      int fd = ::open(out_.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (fd >= 0) {
        dup2(fd, 1);
        dup2(fd, 2);
      }
      setpgid(0, 0);
      execv(argv[0], argv.data());
      _exit(127);
    }
  }
  ~Proc() {
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  Proc(const Proc&) = delete;
  Proc& operator=(const Proc&) = delete;
  Proc(Proc&& o) noexcept { *this = std::move(o); }
  Proc& operator=(Proc&& o) noexcept {
    std::swap(pid_, o.pid_);
    std::swap(out_, o.out_);
    std::swap(exited_, o.exited_);
    std::swap(status_, o.status_);
    return *this;
  }

  pid_t pid() const { return pid_; }
  std::string output() const { return read_text(out_); }
  void kill(int sig) const { ::kill(pid_, sig); }

  // The exit code (128 + signal for a signal), or -1 if it is still running after timeout_s.
  int wait(double timeout_s) {
    auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (!exited_) {
      pid_t r = waitpid(pid_, &status_, WNOHANG);
      if (r == pid_) {
        exited_ = true;
        break;
      }
      if (std::chrono::steady_clock::now() > end) return -1;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    if (WIFEXITED(status_)) return WEXITSTATUS(status_);
    if (WIFSIGNALED(status_)) return 128 + WTERMSIG(status_);
    return -2;
  }
  bool running() {
    if (exited_) return false;
    return wait(0) == -1;
  }
  // Waits until the output contains `needle` `count` times (false on timeout or exit).
  bool wait_for(const std::string& needle, double timeout_s, int count = 1) {
    auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < end) {
      std::string o = output();
      int n = 0;
      for (size_t p = o.find(needle); p != std::string::npos; p = o.find(needle, p + 1)) ++n;
      if (n >= count) return true;
      if (!running()) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }

 private:
  pid_t pid_ = -1;
  std::string out_;
  bool exited_ = false;
  int status_ = 0;
};

// Direct children of `parent` (from /proc).
inline std::vector<pid_t> children_of(pid_t parent) {
  std::vector<pid_t> out;
  DIR* d = opendir("/proc");
  if (!d) return out;
  while (dirent* e = readdir(d)) {
    pid_t pid = static_cast<pid_t>(std::atoi(e->d_name));
    if (pid <= 0) continue;
    std::string stat = read_text("/proc/" + std::string(e->d_name) + "/stat");
    auto rp = stat.rfind(')');
    if (rp == std::string::npos) continue;
    std::istringstream ss(stat.substr(rp + 2));
    char state;
    pid_t ppid = 0;
    ss >> state >> ppid;
    if (ppid == parent && state != 'Z') out.push_back(pid);
  }
  closedir(d);
  return out;
}

// "listening on tcp://127.0.0.1:PORT" -> that endpoint.
inline std::string bound_endpoint(const std::string& out) {
  auto p = out.find("listening on ");
  if (p == std::string::npos) return "";
  auto e = out.find('\n', p);
  return out.substr(p + 13, e == std::string::npos ? std::string::npos : e - p - 13);
}

// Every stored result of a campaign: key "variant|seed|route" -> records (normally one).
struct StoredCampaign {
  bool found = false, finished = false;
  int planned = 0, done = 0;
  std::map<std::string, std::vector<nlohmann::json>> results;
};

inline StoredCampaign read_campaign(const std::string& db, const std::string& name) {
  StoredCampaign s;
  auto store = Store::open(db, Store::Mode::ReadOnly);
  if (!store) return s;
  auto c = (*store)->find_campaign(name);
  if (!c || !c->has_value()) return s;
  s.found = true;
  s.finished = !(*c)->finished.empty();
  auto jobs = (*store)->jobs((*c)->id);
  if (jobs)
    for (const auto& j : *jobs) {
      ++s.planned;
      s.done += j.done;
    }
  auto runs = (*store)->runs((*c)->id);
  if (!runs) return s;
  for (const auto& r : *runs) {
    auto res = (*store)->results(r.id);
    if (!res) continue;
    for (const auto& x : *res)
      s.results[r.variant + "|" + std::to_string(r.seed) + "|" + std::to_string(x.route_index)].push_back(x.record);
  }
  return s;
}

// A record without the fields that differ between two runs of the same job.
inline nlohmann::json stable(nlohmann::json r) {
  r.erase("save_name");
  if (r.contains("meta")) r["meta"].erase("duration_system");
  if (r.contains("criticvla")) {
    r["criticvla"].erase("wall_time");
    r["criticvla"].erase("attempt");
  }
  return r;
}

}  // namespace cvla::testing
