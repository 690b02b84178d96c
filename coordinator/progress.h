// What a running campaign prints: a line per event, a line per finished job, or a live one-line
// bar (redrawn with \r, for a terminal) with the other lines printed above it.
//
// Contract:
// - line() prints one line; with the bar on it goes above the bar, which is drawn again after it.
// - finished() counts a stored job (its DS, whether it failed, whether it succeeded) and prints
//   its line (`[done/planned] variant seed route: status DS (worker, eta)`), or redraws the bar,
//   or prints nothing when quiet.
// - The bar is drawn only between start() and stop(); stop() ends its line.
#pragma once
#include <chrono>
#include <functional>
#include <iosfwd>
#include <nlohmann/json.hpp>
#include <string>

#include "protocol/job.h"

namespace cvla {

class Progress {
 public:
  // running(): how many workers are running a job now (for the bar).
  Progress(std::ostream& out, bool bar, bool quiet, std::function<int()> running)
      : out_(out), bar_(bar), quiet_(quiet), running_(std::move(running)) {}

  void start(int planned);
  void stop();
  void line(const std::string& s);
  void redraw();
  void finished(const proto::Job& job, const std::string& variant, const nlohmann::json& record,
                const std::string& worker, int attempt);
  // Seconds since start().
  double elapsed_s() const;

 private:
  std::ostream& out_;
  const bool bar_, quiet_;
  std::function<int()> running_;
  std::chrono::steady_clock::time_point t0_ = std::chrono::steady_clock::now();
  bool started_ = false, stopped_ = false, bar_shown_ = false;
  int planned_ = 0, finished_ = 0, failed_routes_ = 0, successes_ = 0;
  double ds_sum_ = 0;
};

}  // namespace cvla
