// Synthetic CriticDrive training samples, for tests, `bench engine` and `--data synthetic:N`:
// the expert and rough plans and the critique come from the real annotator on
// criticdrive::synthetic_frame (random path, speed, participants); the image is faint noise plus
// a pattern that encodes the expert plan (a bright column where the path ends, a band whose height
// follows the speed), so a model can learn from it. Deterministic in the seed. No torch.
#pragma once
#include <cstdint>
#include <vector>

#include "engine/criticdrive/sample.h"

namespace cvla::train {

struct SyntheticSpec {
  int samples = 48;
  int routes = 8;               // route keys "synthetic/<r>", samples dealt round-robin
  int width = 128, height = 64;  // image size (the default model input)
  uint64_t seed = 1;
  // Kinds cycle GT, MGS, EPAS (GT samples: rough = expert, the critique of expert vs expert).
  bool all_kinds = true;        // false: GT only
  double hard_weight = 1.0;     // weight of samples whose critique flags any risk (others 1)
};

std::vector<criticdrive::TrainSample> synthetic_samples(const SyntheticSpec& spec);

}  // namespace cvla::train
