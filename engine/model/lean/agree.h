// `criticvla eval agree`: both backends on the same samples. For each sample, the frame's
// Stage-1 A0 and the critic's steps from it, then the critic's steps from the sample's own rough
// plan (GT, MGS or EPAS), on Backend::Torch and Backend::Lean; counts identical critiques and
// takes the largest distance between the backends' plans (any point of A0 or of a refined plan).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "engine/criticdrive/sample.h"
#include "engine/model/engine.h"

namespace cvla::model::lean {

struct AgreeReport {
  int64_t samples = 0;
  int64_t critiques = 0, identical = 0;  // critiques compared (0 for Stage-1 or implicit) / equal
  double max_plan_diff = 0;              // m: the largest point distance, torch vs lean
  double max_rough_diff = 0;             // m: of which Stage-1's A0
  int64_t worst_sample = -1;             // where max_plan_diff was
  std::vector<std::string> differing;    // the first few differing critiques, one line each
  double torch_ms = 0, lean_ms = 0;      // wall time of each backend over all samples
  std::string to_text() const;
  nlohmann::json to_json() const;
};

// settings.backend is ignored (both run); settings.mode chooses the critic (None: Stage-1 only).
Result<AgreeReport> agreement(Engine& engine, const criticdrive::SampleSource& data, const std::vector<int64_t>& indices,
                              const EngineSettings& settings);

}  // namespace cvla::model::lean
