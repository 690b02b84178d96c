#include "engine/model/lean/inputs.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <string>

#include "core/hash.h"

namespace cvla::model {

void put_targets(const std::vector<Vec2>& pts, int n, float* out) {
  for (int i = 0; i < n; ++i) {
    if (pts.empty()) {
      out[2 * i] = out[2 * i + 1] = 0.f;
      continue;
    }
    const Vec2& p = pts[std::min<size_t>(static_cast<size_t>(i), pts.size() - 1)];
    out[2 * i] = static_cast<float>(p.x());
    out[2 * i + 1] = static_cast<float>(p.y());
  }
}

std::array<float, 4> motion_features(double speed, const std::array<double, 2>& past, const std::array<bool, 2>& known) {
  const bool k0 = known[0], k1 = known[0] && known[1];
  return {k0 ? static_cast<float>(speed - past[0]) : 0.f, k1 ? static_cast<float>(past[0] - past[1]) : 0.f,
          k0 ? 1.f : 0.f, k1 ? 1.f : 0.f};
}

void put_polish_features(const SensorFrame& f, const ModelConfig& c, float* out) {
  const int k = c.polish_targets;
  put_targets(f.target_points, k, out);
  for (int i = 0; i < 2 * k; ++i) out[i] *= static_cast<float>(c.target_scale);
  out[2 * k] = static_cast<float>(f.speed * c.speed_scale);
  auto m = motion_features(f.speed, f.past_speed, f.past_speed_known);
  std::copy(m.begin(), m.end(), out + 2 * k + 1);
}

std::vector<float> polish_features(const SensorFrame& f, const ModelConfig& c) {
  std::vector<float> out(static_cast<size_t>(polish_frame_inputs(c)));
  put_polish_features(f, c, out.data());
  return out;
}

Plan noisy_plan(const Plan& a0, const EngineSettings& s, int64_t step) {
  std::mt19937_64 rng(derive_seed(s.noise_seed ^ splitmix64(static_cast<uint64_t>(step)), "a0-noise"));
  auto gauss = [&] {  // Box-Muller on the standard-defined mt19937_64 stream
    double u1 = (static_cast<double>(rng() >> 11) + 0.5) * 0x1.0p-53;
    double u2 = static_cast<double>(rng() >> 11) * 0x1.0p-53;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
  };
  Plan p = a0;
  for (auto& v : p.route) v += s.noise_sigma * Vec2(gauss(), gauss());
  for (auto& v : p.speed) v += s.noise_sigma * Vec2(gauss(), gauss());
  return p;
}

namespace lean {

Status image_hwc(const Image& img, const ModelConfig& c, float* out) {
  if (img.empty() || img.width <= 0 || img.height <= 0) return Status::error("front image is empty");
  if (img.channels != 3) return Status::error("front image has " + std::to_string(img.channels) + " channels, expected 3 (BGR)");
  if (img.data.size() != static_cast<size_t>(img.width) * img.height * 3)
    return Status::error("front image data size does not match its width x height x 3");
  const int H = c.image_height, W = c.image_width;
  const uint8_t* src = img.data.data();
  if (img.height % H == 0 && img.width % W == 0) {
    // The same sums in the same order as image_tensor's fast path (rows, then columns).
    const int fy = img.height / H, fx = img.width / W;
    const float scale = 1.0f / (127.5f * static_cast<float>(fy * fx));
    for (int y = 0; y < H; ++y) {
      float* o = out + static_cast<size_t>(y) * W * 3;
      std::fill(o, o + 3 * W, 0.0f);
      for (int r = 0; r < fy; ++r) {
        const uint8_t* p = src + static_cast<size_t>(y * fy + r) * img.width * 3;
        for (int x = 0; x < W; ++x)
          for (int k = 0; k < fx; ++k, p += 3) {
            o[3 * x] += p[0];
            o[3 * x + 1] += p[1];
            o[3 * x + 2] += p[2];
          }
      }
      for (int i = 0; i < 3 * W; ++i) o[i] = o[i] * scale - 1.0f;
    }
    return Status::ok();
  }
  // torch's adaptive_avg_pool2d: window [floor(i * in / out), ceil((i + 1) * in / out)).
  for (int y = 0; y < H; ++y) {
    const int y0 = (y * img.height) / H, y1 = ((y + 1) * img.height + H - 1) / H;
    for (int x = 0; x < W; ++x) {
      const int x0 = (x * img.width) / W, x1 = ((x + 1) * img.width + W - 1) / W;
      for (int ch = 0; ch < 3; ++ch) {
        float sum = 0;
        for (int yy = y0; yy < y1; ++yy)
          for (int xx = x0; xx < x1; ++xx) sum += src[(static_cast<size_t>(yy) * img.width + xx) * 3 + ch];
        const float avg = sum / static_cast<float>((y1 - y0) * (x1 - x0));
        out[(static_cast<size_t>(y) * W + x) * 3 + ch] = avg * (1.0f / 127.5f) - 1.0f;
      }
    }
  }
  return Status::ok();
}

}  // namespace lean
}  // namespace cvla::model
