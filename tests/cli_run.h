// Runs the criticvla binary under test (CVLA_BINARY) with shell-quoted arguments and captures its
// exit code, stdout and stderr; optional text on stdin. Shared by the tests that start the binary,
// with run_cmd (any shell command, stderr merged into the output) and slurp (a whole file).
#pragma once
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

namespace cvla::testing {

struct CliRun {
  int code = -1;  // exit status; -1 when the process did not exit normally
  std::string out, err;
};

inline CliRun run_cli(const std::string& args, const std::string& stdin_text = "") {
  namespace fs = std::filesystem;
  static int n = 0;
  std::string base = (fs::temp_directory_path() / ("cvla-cli-" + std::to_string(getpid()) + "-" + std::to_string(n++))).string();
  std::string in = base + ".in", err = base + ".err";
  {
    std::ofstream f(in);
    f << stdin_text;
  }
  std::string cmd = std::string(CVLA_BINARY) + " " + args + " <" + in + " 2>" + err;
  CliRun r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  size_t k;
  while ((k = fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, k);
  int st = pclose(p);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  std::ifstream f(err);
  r.err.assign(std::istreambuf_iterator<char>(f), {});
  fs::remove(in);
  fs::remove(err);
  return r;
}

struct Ran {
  int rc = -1;  // exit status; -1 when the process did not exit normally
  std::string out;  // stdout and stderr
};

inline Ran run_cmd(const std::string& cmd) {
  Ran r;
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return r;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, n);
  int st = pclose(p);
  r.rc = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

// The whole file ("" when it cannot be read).
inline std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

}  // namespace cvla::testing
