// Bench2Drive's per-route metric_info.json (spec 5.5), the input of
// tools/efficiency_smoothness_benchmark.py, from our per-step motion samples.
//
// Contract:
// - One entry per agent step, keyed "0", "1", ... in step order (the leaderboard's reference
//   agents record one per run_step call, i.e. every 0.05 s tick; our agents step every tick too),
//   each {"acceleration", "angular_velocity", "forward_vector", "right_vector", "location",
//   "rotation"} with three numbers: acceleration [ax, ay, 0] (m/s^2, world frame), angular
//   velocity [0, 0, yaw rate in deg/s] (CARLA's unit, which the tool reads literally), the xy unit
//   forward and right vectors with z = 0, location [x, y, 0] (m) and rotation [roll 0, pitch 0,
//   yaw in degrees]. Our world is flat, so every z part is 0.
// - Numbers are written as the shortest text that reads back as the same double, so the tool
//   sees exactly the samples our comfort was computed from.
// - b2d_metric_path(): DIR/<save_name>/metric_info.json, where the tool looks for it.
#pragma once
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/comfort.h"
#include "core/geometry.h"

namespace cvla {

struct MetricFrame {
  MotionSample motion;
  Vec2 location = Vec2::Zero();
  double yaw = 0;  // rad
};

nlohmann::ordered_json b2d_metric_info(const std::vector<MetricFrame>& frames);
std::string b2d_metric_path(const std::string& dir, const std::string& save_name);

}  // namespace cvla
