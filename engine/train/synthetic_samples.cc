#include "engine/train/synthetic_samples.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "core/hash.h"
#include "engine/criticdrive/critic.h"
#include "engine/criticdrive/synthetic.h"

namespace cvla::train {

std::vector<criticdrive::TrainSample> synthetic_samples(const SyntheticSpec& spec) {
  using criticdrive::SampleKind;
  std::vector<criticdrive::TrainSample> out;
  std::mt19937_64 rng(derive_seed(spec.seed, "synthetic-samples"));
  const int W = spec.width, H = spec.height;
  for (int i = 0; i < spec.samples; ++i) {
    auto in = criticdrive::synthetic_frame(derive_seed(spec.seed, "frame") + static_cast<uint64_t>(i), 6);
    criticdrive::TrainSample s;
    s.kind = spec.all_kinds ? static_cast<SampleKind>(i % 3) : SampleKind::GT;
    s.route_key = fmt::format("synthetic/{}", i % std::max(1, spec.routes));
    s.step = i / std::max(1, spec.routes);
    s.speed = in.ego_speed;
    if (s.step > 0) {  // some motion history, so a speed_history critic has something to read
      const double accel = 0.3 * ((i % 3) - 1);  // m/s per 0.25 s: braking, steady or speeding up
      for (size_t k = 0; k < 2; ++k) {
        s.past_speed_known[k] = true;
        s.past_speed[k] = std::max(0.0, in.ego_speed - accel * static_cast<double>(k + 1));
      }
    }
    s.target_points = {in.expert.route[9], in.expert.route[19]};
    s.expert = in.expert;
    if (s.kind == SampleKind::GT) in.rough = in.expert;
    if (s.kind == SampleKind::EPAS) s.perturbation = "velocity_scaling";
    s.rough = in.rough;
    auto c = criticdrive::annotate(in);
    s.critique = c.text;
    bool any = std::any_of(c.risks.begin(), c.risks.end(), [](bool b) { return b; });
    s.weight = any ? spec.hard_weight : 1.0;
    s.image.width = W, s.image.height = H, s.image.channels = 3;
    s.image.data.resize(static_cast<size_t>(W * H * 3));
    for (auto& b : s.image.data) b = static_cast<uint8_t>(40 + (rng() % 40));
    const int col = std::clamp(static_cast<int>(W / 2 - in.expert.route[19].y() * W / 40.0), 0, W - 1);
    const int band = std::clamp(static_cast<int>(H - 1 - in.ego_speed / 14.0 * (H - 4)), 0, H - 4);
    for (int y = 0; y < H; ++y)
      for (int x = std::max(0, col - 2); x <= std::min(W - 1, col + 2); ++x)
        s.image.data[static_cast<size_t>((y * W + x) * 3 + 1)] = 250;
    for (int y = band; y < band + 4; ++y)
      for (int x = 0; x < W; ++x) s.image.data[static_cast<size_t>((y * W + x) * 3 + 2)] = 230;
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace cvla::train
