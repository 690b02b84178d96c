#include "results/b2d_metric.h"

#include <cmath>
#include <filesystem>

namespace cvla {

nlohmann::ordered_json b2d_metric_info(const std::vector<MetricFrame>& frames) {
  using oj = nlohmann::ordered_json;
  oj out = oj::object();
  for (size_t i = 0; i < frames.size(); ++i) {
    const MetricFrame& f = frames[i];
    const MotionSample& m = f.motion;
    oj e = oj::object();
    e["acceleration"] = {m.acceleration.x(), m.acceleration.y(), 0.0};
    e["angular_velocity"] = {0.0, 0.0, m.yaw_rate_deg_s};
    e["forward_vector"] = {m.forward.x(), m.forward.y(), 0.0};
    e["right_vector"] = {m.right.x(), m.right.y(), 0.0};
    e["location"] = {f.location.x(), f.location.y(), 0.0};
    e["rotation"] = {0.0, 0.0, f.yaw * 180.0 / M_PI};
    out[std::to_string(i)] = std::move(e);
  }
  return out;
}

std::string b2d_metric_path(const std::string& dir, const std::string& save_name) {
  return (std::filesystem::path(dir) / save_name / "metric_info.json").string();
}

}  // namespace cvla
