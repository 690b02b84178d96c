#include "coordinator/progress.h"

#include <fmt/format.h>

#include <cmath>
#include <ostream>

#include "results/figures.h"

namespace cvla {

namespace {

std::string fmt_duration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  int t = static_cast<int>(std::lround(s));
  if (t >= 3600) return fmt::format("{}h{:02d}m", t / 3600, (t / 60) % 60);
  if (t >= 60) return fmt::format("{}m{:02d}s", t / 60, t % 60);
  return fmt::format("{}s", t);
}

}  // namespace

void Progress::start(int planned) {
  planned_ = planned;
  t0_ = std::chrono::steady_clock::now();
  started_ = true;
  if (bar_ && planned_ > 0) redraw();
}

void Progress::stop() {
  if (bar_shown_) out_ << "\n";
  bar_shown_ = false;
  stopped_ = true;
}

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
}

void Progress::line(const std::string& s) {
  if (bar_shown_) out_ << "\r\033[K";
  out_ << s << "\n";
  bar_shown_ = false;
  redraw();
  out_ << std::flush;
}

// The live bar: [#####-----] done/planned, failed, running, running DS / SR, ETA.
void Progress::redraw() {
  if (!bar_ || !started_ || stopped_) return;
  int total = std::max(planned_, 1), width = 24;
  int fill = static_cast<int>(width * double(finished_) / total + 1e-9);
  double eta = finished_ > 0 ? elapsed_s() / finished_ * (planned_ - finished_) : NAN;
  out_ << "\r\033[K" << '[' << std::string(fill, '#') << std::string(width - fill, '-') << "] "
       << fmt::format("{}/{} done · {} failed · {} running · DS {} · SR {} · eta {}", finished_, planned_,
                      failed_routes_, running_ ? running_() : 0,
                      finished_ ? fmt::format("{:.2f}", ds_sum_ / finished_) : "-",
                      finished_ ? fmt::format("{:.1f}%", 100.0 * successes_ / finished_) : "-", fmt_duration(eta))
       << std::flush;
  bar_shown_ = true;
}

void Progress::finished(const proto::Job& job, const std::string& variant, const nlohmann::json& record,
                        const std::string& worker, int attempt) {
  ++finished_;
  double ds = 0;
  if (record.contains("scores") && record["scores"].is_object() && record["scores"].contains("score_composed") &&
      record["scores"]["score_composed"].is_number())
    ds = record["scores"]["score_composed"].get<double>();
  ds_sum_ += ds;
  std::string status = record.value("status", std::string("?"));
  if (status.rfind("Failed", 0) == 0) ++failed_routes_;
  if (bar_)  // only the bar shows it, and reading the figures costs (no-op jobs: per job)
    if (auto f = route_figures(record); f && f->success) ++successes_;
  if (quiet_) return;
  if (bar_) {
    redraw();
    return;
  }
  double eta = elapsed_s() / finished_ * (planned_ - finished_);
  line(fmt::format("[{}/{}] {} seed {} route {:3d}: {:<36} DS {:6.2f}  ({}{}, eta {})", finished_, planned_, variant,
                   job.seed, job.route, status, ds, worker, attempt > 1 ? fmt::format(", attempt {}", attempt) : "",
                   fmt_duration(eta)));
}

}  // namespace cvla
