// What the model reads of a frame and how A0 is perturbed, with no libtorch: shared by the libtorch
// reference (engine/model/vla.cc) and the lean path (engine/model/lean/lean.cc), so both backends
// read a frame the same way by construction.
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "core/scene.h"
#include "core/status.h"
#include "engine/model/config.h"

namespace cvla::model {

// The first n target points of `pts` (nearest first) as x, y pairs into out[0 .. 2n): the last
// point repeated where there are fewer, zeros when there are none.
void put_targets(const std::vector<Vec2>& pts, int n, float* out);
// What the polish adaptor reads of a frame (ModelConfig::polish_targets = K): the first K target
// points times target_scale, the speed times speed_scale, then the frame's motion_features.
std::vector<float> polish_features(const SensorFrame& f, const ModelConfig& c);
// Same into out[0 .. polish_frame_inputs(c)) (no allocation).
void put_polish_features(const SensorFrame& f, const ModelConfig& c, float* out);
// What a speed_history critic reads of the ego's motion: v - v(-0.25 s) and v(-0.25 s) - v(-0.5 s)
// in m/s (0 where a past speed is unknown), then 1/0 for each difference being known.
std::array<float, 4> motion_features(double speed, const std::array<double, 2>& past, const std::array<bool, 2>& known);
// A0 with EngineSettings::noise_sigma of Gaussian noise on every coordinate, drawn from a stream
// derived from noise_seed and the frame's step (the same numbers on every backend and machine).
Plan noisy_plan(const Plan& a0, const EngineSettings& s, int64_t step);

namespace lean {
// The front image as the model reads it: area-resized to image_height x image_width, scaled to
// [-1, 1], BGR, channel-fastest (HWC: out[(y * W + x) * 3 + c]). Integer factors take a direct box
// filter (as image_tensor's fast path), others torch's adaptive average pooling rule.
Status image_hwc(const Image& img, const ModelConfig& c, float* out);
}  // namespace lean

}  // namespace cvla::model
