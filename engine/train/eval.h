// Open-loop evaluation of a checkpoint on CriticDrive samples (`criticvla eval open-loop`).
// No libtorch in this header.
//
// Per sample (its frame, its rough plan A0 and the expert plan A*):
//   stage1   the model's own Stage-1 plan on the frame vs A*;
//   input    the sample's A0 vs A* (what the critic was given; 0 for GT samples);
//   refined  one critic step (language mode, greedy, constrained unless settings say otherwise)
//            from the sample's A0 vs A*;
//   oracle   (language critic only) the refinement reading the annotator's critique instead of
//            its own (teacher-forced, as in training) vs A*: what a perfect critique would give,
//            so refined - oracle is the cost of the critic's own mistakes (with a polish adaptor
//            the oracle is polished too, as the step is);
//   baseline a plan that needs no model: straight ahead (route points at 1..20 m) at the current
//            speed (speed points at v * 0.25 k) vs A*, for scale.
// Errors are L2 distances in metres averaged over the 20 route / 10 speed points, then over the
// samples, reported for GT, MGS and EPAS samples separately and all together. The generated
// critique's six risk decisions (parsed from its text, critique_parse.h) are compared with the
// annotator's (the sample's critique): per-risk precision and recall. Also the share of generated
// critiques that are well formed (engine/model/tokenizer.h). A checkpoint without a trained critic
// (stage "stage1") gets the Stage-1 numbers only.
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "engine/criticdrive/sample.h"
#include "engine/model/config.h"
#include "engine/model/engine.h"

namespace cvla::train {

struct L2Error {
  double route = 0, speed = 0;  // means (m)
};

struct KindEval {
  int64_t n = 0;
  L2Error stage1, input, refined, baseline, oracle;
};

struct RiskCounts {
  int64_t tp = 0, fp = 0, fn = 0, tn = 0;
  double precision() const { return tp + fp ? static_cast<double>(tp) / static_cast<double>(tp + fp) : 0.0; }
  double recall() const { return tp + fn ? static_cast<double>(tp) / static_cast<double>(tp + fn) : 0.0; }
};

struct OpenLoopReport {
  std::string model_path, model_stage, data, split;
  int64_t samples = 0, routes = 0;
  bool critic = false;                 // refinement and critique sections present
  bool implicit = false;               // the implicit critic: refinement without language (no critique section)
  std::array<KindEval, 4> kinds;       // gt, mgs, epas, all
  std::array<RiskCounts, 6> risks;     // collision, speed, direction, pedestrian, stop_sign, traffic_light
  int64_t critiques = 0, well_formed = 0, parsed = 0;  // generated; parsed = risk line readable
  int expect_beams = 0;  // EngineSettings::expect_beams the refinement ran with (0: the greedy critique)
  double seconds = 0;
  nlohmann::json to_json() const;
  std::string to_text() const;
};

// One evaluated sample, for callers that keep per-sample results (`eval open-loop --dump`).
// Plans are in the ego frame of the sample's step; refined and oracle are set only with a critic
// (oracle and critique only with a language critic).
struct SampleEval {
  int64_t index = 0;
  std::string route_key;
  int64_t step = 0;
  criticdrive::SampleKind kind = criticdrive::SampleKind::GT;
  Plan expert, stage1, input, refined, oracle;
  std::string critique;            // generated (greedy)
  std::string annotator_critique;  // the sample's
};
using SampleSink = std::function<void(const SampleEval&)>;

// The sensor frame a sample stands for (image, speed, target points, past speeds), as the model
// agent would hand it to the engine.
SensorFrame sensor_frame_of(const criticdrive::TrainSample& s);

// Evaluates `indices` of `data` (ascending). `settings`: decoding options of the critic step and
// its mode: Implicit runs the implicit critic (no critique is generated or scored), any other
// mode the language critic; noise is not applied. `sink`, when set, receives every sample's
// plans in index order.
Result<OpenLoopReport> evaluate_open_loop(model::Engine& engine, const criticdrive::SampleSource& data,
                                          const std::vector<int64_t>& indices, bool critic,
                                          const model::EngineSettings& settings, const SampleSink& sink = {});

}  // namespace cvla::train
