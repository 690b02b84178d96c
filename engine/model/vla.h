// The compact CriticVLA as a libtorch module (include only where tensors are needed: the model's
// own TU, its tests, the trainer). The agent and apps use engine/model/engine.h instead.
//
// Sequences (one causal pre-norm transformer, shared by both stages; every token carries its own
// learned slot embedding, so there is no global position table):
//   Stage-1:  [visual tokens | state tokens (targets, speed) | stage-1 prompt | trajectory queries]
//             query outputs -> route head / speed head (Linear-SiLU-Linear) -> cumulative deltas
//             summed into 20 route points and 10 speed points (A0).
//   Stage-2:  [visual | state | <critic> | A0 route tokens (20) | A0 speed tokens (10) |
//              BOS critique... EOS | refinement queries (20 route + 10 speed)]
//             with LoRA (W + alpha/r * B A) on every backbone linear layer; the language head
//             (final norm + linear) reads the critique positions; the refinement query outputs go
//             through the DeltaAdaptors as deltas added to A0 (A1 = A0 + dA).
//   Implicit: the same without the critique ([... | <implicit> | A0 tokens | refinement queries]).
// Visual and state tokens come from Stage-1's frozen encoders in both stages, so a critic step
// reuses them; with ModelConfig::vision_lora_rank > 0 the critic computes its own visual tokens
// (LoRA on the convolutions, critic_context). Stage-1 weights live under "s1.", the critic's under
// "critic.".
#pragma once
#include <torch/torch.h>

#include <optional>
#include <vector>

#include "engine/model/config.h"
#include "engine/model/engine.h"
#include "engine/model/lean/inputs.h"
#include "engine/model/lean/lean.h"
#include "engine/model/tokenizer.h"

namespace cvla::model {

using torch::Tensor;

// An MLP of Linear layers with one activation between them (none after the last).
enum class Act { ReLU, SiLU };
struct MlpImpl : torch::nn::Module {
  MlpImpl(const std::vector<int64_t>& widths, Act act);
  Tensor forward(Tensor x);
  std::vector<torch::nn::Linear> layers;
  Act act;
};
TORCH_MODULE(Mlp);

// One pre-norm block's weights.
struct BlockImpl : torch::nn::Module {
  BlockImpl(int64_t d, int64_t d_ff);
  Tensor ln1_w, ln1_b, qkv_w, qkv_b, out_w, out_b, ln2_w, ln2_b, fc1_w, fc1_b, fc2_w, fc2_b;
};
TORCH_MODULE(Block);

// LoRA for one block: A (rank x in), B (out x rank; zero at init) for qkv, out, fc1, fc2.
struct BlockLoraImpl : torch::nn::Module {
  BlockLoraImpl(int64_t d, int64_t d_ff, int64_t rank);
  Tensor qkv_A, qkv_B, out_A, out_B, fc1_A, fc1_B, fc2_A, fc2_B;
};
TORCH_MODULE(BlockLora);

// The weights one backbone pass uses (the block's own, or merged with LoRA).
struct LayerWeights {
  Tensor ln1_w, ln1_b, qkv_w, qkv_b, out_w, out_b, ln2_w, ln2_b, fc1_w, fc1_b, fc2_w, fc2_b;
};

// Per-layer key/value cache, [B, heads, capacity, d_head]; `len` positions are filled.
struct KVCache {
  std::vector<Tensor> k, v;
  int64_t len = 0;
  void init(const ModelConfig& c, int64_t batch, int64_t capacity);
};

struct Stage1Impl : torch::nn::Module {
  explicit Stage1Impl(const ModelConfig& c);
  std::vector<torch::nn::Conv2d> convs;
  Tensor vis_pos;     // [visual tokens, d]
  Mlp state_adaptor;  // the waypoint input adaptor: 3 -> h -> h -> d, ReLU
  Tensor state_type;  // [state tokens, d]
  Tensor prompt;      // [1, d]
  Tensor queries;     // [route_queries + speed_queries, d]
  std::vector<Block> blocks;
  Tensor lnf_w, lnf_b;
  Mlp route_head, speed_head;  // d -> head_hidden -> 2*points_per_query, SiLU
};
TORCH_MODULE(Stage1);

struct CriticImpl : torch::nn::Module {
  explicit CriticImpl(const ModelConfig& c);
  std::vector<BlockLora> lora;
  Tensor tok_emb;   // [vocab, d]
  Tensor text_pos;  // [max_text_tokens + 2, d] (BOS .. EOS)
  Mlp route_enc, speed_enc;  // delta waypoint / speed encoders: 2 -> e1 -> e2 -> d, ReLU
  Tensor a0_pos;             // [30, d]: slot of each A0 point
  Tensor refine_queries;     // [30, d]: 20 route + 10 speed
  Mlp route_delta, speed_delta;  // DeltaAdaptor: d -> 2h -> h -> 2, SiLU (last layer zero)
  Tensor lm_w, lm_b;             // language head [vocab, d], [vocab]
  // ModelConfig::vision_lora_rank > 0: per convolution, A [rank, cin*k*k] and B [cout, rank]
  // (zero at init); the critic's kernel is W + kVisionLoraScale (B A) reshaped.
  static constexpr double kVisionLoraScale = 2.0;  // alpha / r with alpha = 2 r
  std::vector<Tensor> conv_A, conv_B;
  // ModelConfig::speed_history > 0: the motion adaptor (4 -> state_hidden -> state_hidden -> d,
  // ReLU, last layer zero at init) whose output is added to the critic's speed state token.
  Mlp motion_adaptor{nullptr};
  // ModelConfig::polish_targets > 0: the polish adaptor, corrections of A1 in metres: the route
  // MLP (80 + frame -> polish_hidden -> polish_hidden -> 40) and the speed MLP (40 + frame -> ...
  // -> 20), ReLU, last layers zero at init.
  Mlp polish_route{nullptr}, polish_speed{nullptr};
};
TORCH_MODULE(Critic);

// Batched inputs (training and tests); the engine builds the single-frame case itself.
struct FrameBatch {
  Tensor image;    // [B, 3, H, W] float, normalised to [-1, 1], BGR, model size
  Tensor targets;  // [B, n_targets, 2] ego frame, metres
  Tensor speed;    // [B] m/s
  Tensor motion;   // [B, 4]: motion_features of each frame
  Tensor polish;   // [B, polish_frame_inputs]: polish_features of each frame (undefined without a polish adaptor)
};
// put_targets, polish_features, motion_features: engine/model/lean/inputs.h (shared with the lean path).
struct PlanBatch {
  Tensor route;  // [B, 20, 2]
  Tensor speed;  // [B, 10, 2]
};
struct TextBatch {
  Tensor ids;  // [B, L] int64: BOS t1 .. tn EOS PAD..
  Tensor len;  // [B] int64: n + 2
};

struct CriticForward {
  Tensor logits;  // [B, L, vocab] at the text positions (undefined in implicit mode)
  PlanBatch refined;
  PlanBatch delta;
};

struct LossWeights {
  double lang = 1.0, route = 1.0, speed = 1.0;
  // SmoothL1's beta (m): quadratic for errors below it, linear above. 1 (torch's default) makes
  // every error of a few decimetres quadratic, so centimetre errors get almost no gradient.
  double smooth_l1_beta = 1.0;
};
struct Losses {
  Tensor total, lang, route, speed;
};

class CriticVLAImpl : public torch::nn::Module {
 public:
  explicit CriticVLAImpl(const ModelConfig& c);
  const ModelConfig& config() const { return cfg_; }
  // The one config field that changes no weight shape (Engine::Impl::set_refine_reads).
  void set_refine_reads(const std::string& r) { cfg_.refine_reads = r; }
  bool critic_has_own_vision() const { return cfg_.vision_lora_rank > 0; }

  // Visual + state tokens [B, Nv + Ns, d] (Stage-1 encoders).
  Tensor encode_context(const FrameBatch& in);
  // The context the critic reads: `stage1_ctx` itself, or with vision_lora_rank > 0 its own
  // visual tokens (the convolutions with LoRA) beside Stage-1's state tokens; with
  // speed_history > 0 the motion adaptor's output of in.motion is added to the speed state token
  // (the last). Differentiable in the critic's conv LoRA and motion adaptor.
  Tensor critic_context(const FrameBatch& in, const Tensor& stage1_ctx);
  // A0 from the context.
  PlanBatch stage1(const Tensor& ctx, bool with_lora = false);
  // Teacher-forced critic (language) or implicit critic; `text` ignored for Implicit.
  CriticForward critic(const Tensor& ctx, const PlanBatch& a0, const TextBatch* text, CriticMode mode);

  // Backbone over x [B, T, d] (before the final norm). With `cache`, x follows cache->len cached
  // positions and is appended to it. `mask`: additive, broadcastable to [B, H, T, cached + T].
  Tensor backbone(const std::vector<LayerWeights>& w, Tensor x, KVCache* cache, const Tensor& mask);
  std::vector<LayerWeights> base_weights();
  std::vector<LayerWeights> lora_weights();  // W + (alpha/r) B A, differentiable
  Tensor final_norm(const Tensor& h);
  Tensor lm_logits(const Tensor& h);  // final norm + language head
  // The critic's sequence before the critique: [context | <critic> or <implicit> | A0 tokens].
  Tensor critic_prefix(const Tensor& ctx, const PlanBatch& a0, CriticMode mode);
  // A0 tokens [B, 30, d] from a plan batch.
  Tensor a0_tokens(const PlanBatch& a0);
  // Embedding of text ids at text positions [offset, offset + n).
  Tensor text_embed(const Tensor& ids, int64_t offset);
  PlanBatch refine_from(const Tensor& query_hidden, const PlanBatch& a0);  // [B,30,d] hidden
  // The polish adaptor (ModelConfig::polish_targets > 0): A1 + polish([A1, A0, frame]), with
  // `frame` [B or 1, polish_frame_inputs] (FrameBatch::polish). Differentiable in the adaptor.
  PlanBatch polish(const PlanBatch& a0, const PlanBatch& a1, const Tensor& frame);
  // What a critic step hands on under EngineSettings::polish: a1 itself (Off, or no adaptor), the
  // polished plan (On), or a1 with only its route or only its speed points polished.
  PlanBatch polish_as(PolishMode mode, const PlanBatch& a0, const PlanBatch& a1, const Tensor& frame);

  Stage1 s1{nullptr};
  Critic critic_{nullptr};

 private:
  ModelConfig cfg_;
};
TORCH_MODULE(CriticVLA);

// Causal additive mask [n, past + n]: query i sees keys 0 .. past + i.
Tensor causal_mask(int64_t n, int64_t past = 0);

// How many text positions (ids: BOS .. EOS) the refinement queries see: all of them, or with
// refine_reads = "decisions" those before the first digit.
int64_t refine_visible_text(const std::vector<int>& ids, const ModelConfig& c);

// Losses of the paper: SmoothL1 on route and speed, cross-entropy on the critique tokens.
Losses stage1_loss(const PlanBatch& pred, const PlanBatch& gt, const LossWeights& w = {});
Losses critic_loss(const CriticForward& out, const TextBatch* text, const PlanBatch& gt,
                   const LossWeights& w = {});

// Conversions from the plain types.
// The front image as [1, 3, H, W] in [-1, 1] (BGR), area-resized to the model size (a direct box
// filter for integer factors; `generic` forces the tensor path used otherwise).
Result<Tensor> image_tensor(const Image& img, const ModelConfig& c, bool generic = false);
Result<FrameBatch> make_frame_batch(const std::vector<const SensorFrame*>& frames, const ModelConfig& c);
PlanBatch make_plan_batch(const std::vector<Plan>& plans);
Plan plan_from(const PlanBatch& b, int64_t index);
// RouteMerge::Flagged's test: the critique's direction risk is True.
bool critique_flags_direction(const std::string& critique);
// SpeedMerge::Slower: `refined` with, per batch row, the speed points of `input`
// where the refined ones' desired speed (plan_desired_speed's points and gap) is above input's.
PlanBatch keep_slower_speed(const PlanBatch& input, PlanBatch refined);
// Encodes critiques (BOS .. EOS, padded to the longest); a text over max_text_tokens is an error.
Result<TextBatch> make_text_batch(const std::vector<std::string>& texts, const ModelConfig& c);

// What the language critic produced at each decision (for tests and debugging).
struct DecodeTrace {
  std::vector<int> ids;              // BOS .. EOS
  std::vector<int> decision_pos;     // index into ids of each decided token
  std::vector<Tensor> logits;        // [vocab] logits that decided ids[decision_pos[i]]
};

struct Engine::Impl {
  explicit Impl(const ModelConfig& c);
  ModelConfig cfg;
  CriticVLA model;
  // Switches ModelConfig::refine_reads of a loaded model (a Stage-2 training option); error for a
  // value other than all / decisions.
  Status set_refine_reads(const std::string& r);
  // Gives a loaded model's critic its own view (ModelConfig::vision_lora_rank = rank, a Stage-2
  // training option): a model of that config with every existing tensor copied and the new conv
  // LoRA at B = 0, so its outputs are unchanged; its A come from torch's default seed (the global
  // RNG is left alone). Error when the model already has another rank.
  Status set_vision_lora_rank(int rank);
  // Gives a loaded model's critic the ego's recent motion (ModelConfig::speed_history = n, a
  // Stage-2 training option): every existing tensor copied, the new motion adaptor's last layer
  // at zero (outputs unchanged), its other layers drawn at torch's default seed. Error when the
  // model already has another value.
  Status set_speed_history(int n);
  // Gives a loaded model a polish adaptor reading k target points (ModelConfig::polish_targets,
  // fitted by `train polish`): every existing tensor copied, the adaptor's last layer at zero
  // (outputs unchanged), its other layers drawn at torch's default seed. Error when the model
  // already has one reading another number.
  Status set_polish_targets(int k);
  // Removes a polish adaptor (fitted to this critic: one trained further needs a new fit); the
  // model then steps as with EngineSettings::polish = Off. Nothing to do without one.
  Status drop_polish();
  // One critic step on a single frame's context: A0 -> (critique, A1). With a polish adaptor and
  // EngineSettings::polish, A1 is polished before the merges; `polish_frame` is then required
  // (the frame's FrameBatch::polish).
  PlanBatch critic_step(const Tensor& ctx, const PlanBatch& a0, const EngineSettings& s,
                        std::string* critique, bool* well_formed, int* steps, int* tokens,
                        DecodeTrace* trace = nullptr, const Tensor& polish_frame = Tensor());
  // EngineSettings::expect_beams. A decision prefix of a critique: ids BOS .. the last token
  // before its first number (all the refinement reads with refine_reads = "decisions"), and its
  // log-probability under the critic: the sum over its decisions of log-softmax over the grammar's
  // choices there (template tokens are forced, so they add nothing).
  struct DecisionBeam {
    std::vector<int> ids;
    double logp = 0;
  };
  // The `beams` most probable decision prefixes (beam search, width `beams`), most probable first;
  // ties keep the grammar's token order, so one beam is the greedy critique's decisions. `cache`
  // holds the critic prefix (context, <critic>, A0 tokens) in its first `prefix_len` positions and
  // room for the text and the queries after it; it is left with len = prefix_len.
  std::vector<DecisionBeam> decision_beams(KVCache& cache, int64_t prefix_len, int beams, int max_text);
  // The refinement of A0 reading each beam's prefix, averaged with weights softmax(logp).
  PlanBatch expected_refinement(KVCache& cache, int64_t prefix_len, const PlanBatch& a0,
                                const std::vector<DecisionBeam>& beams);
  // The backbone over equal-length `rows` of text ids (BOS ..) after the critic prefix cached in
  // every row of `beams_cache` (batch >= rows), with the refinement queries after them when asked;
  // hidden states [rows, n, d]. The cache's len is not changed.
  Tensor run_after_prefix(KVCache& beams_cache, int64_t prefix_len, const std::vector<const std::vector<int>*>& rows,
                          bool with_queries);
  // Single-frame context tensor [1, N, d] and the frame batch it came from.
  Result<FrameBatch> frame_input(const SensorFrame& f) const;
  const std::vector<LayerWeights>& merged_weights();  // cached until any weight changes
  // The lean backend (Engine::prepare): built for the weights and config whose key it records.
  std::unique_ptr<lean::Model> lean;
  int64_t lean_key = -1;
  // The checkpoint file this engine was loaded from and the weights key then ("" once the
  // config changed: the file no longer describes the model).
  std::string source_path;
  int64_t source_key = -1;
  // Every parameter's and buffer's identity and version: changes with any in-place update or
  // replacement of a weight.
  int64_t all_weights_key();
  // The lean model of the current weights, from the tensors in memory.
  Result<std::unique_ptr<lean::Model>> lean_from_memory();

 private:
  // Replaces the model by one of `grown_config` (which only adds critic weights) with every
  // existing tensor copied; `what` names the change in an error.
  Status grow(const ModelConfig& grown_config, const char* what);
  std::vector<LayerWeights> merged_;
  int64_t merged_key_ = -1;
  int64_t weights_key();
};

}  // namespace cvla::model
