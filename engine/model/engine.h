// The CriticVLA engine as the agent, the apps and the trainer see it: create or load a model,
// run one frame, save a checkpoint. No libtorch in this header (the implementation is in
// engine/model/vla.cc; the torch-level module is in engine/model/vla.h).
//
// Checkpoint file format ("criticvla-checkpoint 1"):
//   line 1: the magic "criticvla-checkpoint 1"
//   line 2: one line of JSON: {"config": ModelConfig::to_json(), "stage": "stage1"|"stage2"|...,
//           "manifest": <what the weights were trained on, free-form JSON from the trainer>,
//           "metrics": <validation numbers, free-form JSON>, "code_version": "...",
//           "tensors": [{"name": "...", "shape": [...]}, ...], "payload_bytes": N}
//   then:   N bytes: torch::pickle_save of a Dict[str, Tensor] with every parameter and buffer
//           under its module path (the same zip/pickle format torch.save writes).
// `head -2 file` shows what a checkpoint is. Loading checks the magic, the config (against the
// caller's expected config when given: first differing field in the message), then every tensor
// name and shape; all errors are one line naming the file.
#pragma once
#include <cstdint>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "core/scene.h"
#include "core/status.h"
#include "engine/model/config.h"

namespace cvla::model {

struct CheckpointMeta {
  std::string stage = "stage1";
  nlohmann::json manifest = nlohmann::json::object();
  nlohmann::json metrics = nlohmann::json::object();
  // A Stage-2 checkpoint whose critic was trained without language (train stage2 --critic
  // implicit): it only runs implicitly, and a language checkpoint only with language.
  bool implicit_critic() const {
    return stage == "stage2" &&
           manifest.value("train_options", nlohmann::json::object()).value("critic", "") == "implicit";
  }
};

struct ParameterCounts {
  int64_t stage1 = 0;  // the generator: vision, adaptor, backbone, Stage-1 queries and heads
  int64_t critic = 0;  // LoRA, delta encoders, text embedding, LM head, refinement queries, adaptors
  int64_t lora = 0;    // of which LoRA (the backbone's, and the convolutions' with vision_lora_rank > 0)
  int64_t total() const { return stage1 + critic; }
};

class Engine {
 public:
  struct Impl;  // defined in engine/model/vla.h
  // A freshly initialised model (deterministic for a seed).
  static Result<Engine> create(ModelConfig config, uint64_t seed);
  // Loads a checkpoint; with `expected`, a different architecture is an error.
  static Result<Engine> load(const std::string& path, const ModelConfig* expected = nullptr,
                             CheckpointMeta* meta_out = nullptr);
  Status save(const std::string& path, const CheckpointMeta& meta) const;

  // One frame: Stage-1, then (settings.mode) the critic k times, on settings.backend.
  // Deterministic per backend; one thread.
  Result<EngineOutput> infer(const SensorFrame& frame, const EngineSettings& settings);
  // The same with the critic starting from `a0` instead of Stage-1's A0 (output.rough is still
  // Stage-1's): a dataset sample's rough plan, for `eval agree`.
  Result<EngineOutput> infer_from(const SensorFrame& frame, const Plan& a0, const EngineSettings& settings);
  // Readies `backend` for infer: for Lean, builds the lean model from this engine's weights (read
  // from the checkpoint file itself when the engine was loaded from one and its weights and config
  // are unchanged since). infer calls it when needed; call it at agent setup to refuse, with one
  // line naming the tensor, a model the lean path cannot run before a route starts.
  Status prepare(Backend backend);

  const ModelConfig& config() const;
  ParameterCounts parameter_counts() const;
  Impl& impl() { return *impl_; }
  const Impl& impl() const { return *impl_; }

  Engine(Engine&&) noexcept;
  Engine& operator=(Engine&&) noexcept;
  ~Engine();

 private:
  explicit Engine(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// One thread for libtorch (intra- and inter-op) and for OpenBLAS (whatever the environment said);
// idempotent. Engine::infer calls it.
void use_one_thread();
// Measured single-precision torch::mm rate on this machine (GFLOP/s), n x k @ k x m, median of reps.
double measure_matmul_gflops(int n = 6400, int k = 128, int m = 512, int reps = 20);

// Training throughput probe for `bench engine`: samples/s of forward + backward + AdamW for a
// batch of synthetic samples, Stage-1 (all generator weights) or Stage-2 (critic weights only,
// teacher-forced critique of `text_tokens`). Median over `steps` after 2 warm-up steps.
double measure_train_samples_per_s(Engine& engine, bool stage2, int batch, int steps);

}  // namespace cvla::model
