// The lean inference path: the whole CriticVLA engine (vision encoder, waypoint adaptor, Stage-1
// queries and heads, the transformer with LoRA merged into its weights, KV cache, constrained
// greedy decoding, delta encoders, refinement queries, DeltaAdaptor, implicit critic, vision LoRA,
// motion and polish adaptors) in plain C++ and Eigen, no libtorch.
//
// Contract:
// - The same maths as the libtorch reference (engine/model/vla.cc), op for op, in float32; results
//   agree with it to float rounding (tests/model/lean_test.cc: tokens identical, logits and plans
//   within 1e-4), not bit for bit. Deterministic for a build and a machine.
// - Weights come from a checkpoint (engine/model/engine.h's format, read by lean/checkpoint.h) or
//   from a tensor map; every tensor the config implies must be there with its shape, and every
//   tensor there must be one of them, else the build fails with one line naming the tensor.
// - Every buffer is allocated when the model is built; a frame allocates only what it returns
//   (the EngineOutput, the critique text) and the grammar's small choice lists.
// - One thread; a Model is not safe to use from two threads at once (its buffers are shared by
//   calls), and is cheap enough to have one per agent.
// - Always decodes with the KV cache (EngineSettings::kv_cache only chooses the reference's path;
//   both give the same critique). EngineSettings::expect_beams > 0 is not run here: an error.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "core/scene.h"
#include "core/status.h"
#include "engine/model/config.h"
#include "engine/model/engine.h"
#include "engine/model/lean/checkpoint.h"

namespace cvla::model::lean {

// What one critic step produced beside its plan (agreement tests, debugging).
struct StepTrace {
  std::vector<int> ids;                    // BOS .. EOS (empty for the implicit critic)
  std::vector<int> decision_pos;           // index into ids of each decided token
  std::vector<std::vector<float>> logits;  // the [vocab] logits that decided ids[decision_pos[i]]
  Plan refined;                            // A0 + the DeltaAdaptor's deltas, before polish and merges
  bool refined_valid = false;              // false when the risk gate kept A0
};

struct StepResult {
  Plan plan;
  std::string critique;  // "" for the implicit critic
  bool well_formed = true;
  int backbone_calls = 0, text_tokens = 0;
};

class Model {
 public:
  // Reads and checks a checkpoint; one-line error "checkpoint PATH: ..." naming the tensor.
  static Result<std::unique_ptr<Model>> load(const std::string& path, CheckpointMeta* meta = nullptr);
  // From tensors under their module paths (s1.*, critic.*); `config` must be finalized.
  static Result<std::unique_ptr<Model>> build(const ModelConfig& config, const TensorMap& tensors);
  ~Model();
  Model(const Model&) = delete;
  Model& operator=(const Model&) = delete;

  const ModelConfig& config() const;

  // One frame, as Engine::infer: Stage-1, then settings.mode's critic refine_steps times. With
  // `start`, the critic starts from it instead of Stage-1's A0 (output.rough is still Stage-1's).
  Result<EngineOutput> infer(const SensorFrame& f, const EngineSettings& s, const Plan* start = nullptr);

  // The pieces, for the agreement tests. encode(): Stage-1's context and A0 and, unless
  // `critic` is false, the critic's context.
  Status encode(const SensorFrame& f, bool critic = true);
  // d x tokens, column-major (one column per token: visual, then state), valid until encode().
  const float* stage1_context() const;
  const float* critic_context() const;
  int context_tokens() const;
  const Plan& a0() const;
  // One critic step from `a0` on the last encode()'s critic context (settings.mode Language or
  // Implicit; settings checked by the caller, as infer does).
  StepResult critic_step(const Plan& a0, const EngineSettings& s, StepTrace* trace = nullptr);

 private:
  struct Impl;
  explicit Model(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace cvla::model::lean
