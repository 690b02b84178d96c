// The compact CriticVLA's architecture (ModelConfig), the per-call inference settings
// (EngineSettings) and what one inference returns (EngineOutput). No libtorch here, so the agent,
// the apps and the trainer's options can use these without paying libtorch's compile cost.
#pragma once
#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/scene.h"
#include "core/status.h"

namespace cvla::model {

// Everything that fixes the shapes of the weights. Stored in every checkpoint; a checkpoint loads
// only into the same ModelConfig (compared field by field, the first difference is the message).
// The target points a sensor frame carries (SensorFrame::target_points: 5, 15, 30, 50 m ahead):
// the most the polish adaptor reads (ModelConfig::polish_targets).
constexpr int kMaxPolishTargets = 4;

struct ModelConfig {
  // Vision encoder: the front image is area-resized to image_height x image_width, then a stack of
  // stride-s convolutions (ReLU between) whose last layer outputs d_model channels; every cell of
  // the final grid is a visual token.
  int image_height = 64, image_width = 128;
  std::vector<int> conv_channels = {24, 48};  // hidden layers; one more layer maps to d_model
  std::vector<int> conv_kernels = {5, 3, 3};  // one per layer (conv_channels.size() + 1)
  std::vector<int> conv_strides = {4, 2, 2};
  // The causal transformer ("the LLM"): pre-norm blocks, GELU feed-forward.
  int d_model = 64, n_heads = 4, n_layers = 2, d_ff = 128;
  // Waypoint input adaptor (3-layer ReLU MLP): one state token per target point, one for speed.
  int n_targets = 2, state_hidden = 64;
  // Stage-1 trajectory queries; each route query yields 20/route_queries points (cumulative
  // deltas), each speed query 10/speed_queries points.
  int route_queries = 10, speed_queries = 5, head_hidden = 64;
  // Stage-2 critic: LoRA on every backbone linear layer, the delta waypoint/speed encoders
  // (2 -> enc_hidden1 -> enc_hidden2 -> d), the DeltaAdaptor (d -> 2h -> h -> 2, SiLU).
  int lora_rank = 8;
  double lora_alpha = 16.0;
  int enc_hidden1 = 256, enc_hidden2 = 512, adaptor_hidden = 256;
  int max_text_tokens = 48;  // critique tokens between BOS and EOS
  // What of the critique the refinement queries attend to. "all" (the paper): every critique
  // token. "decisions": the critique up to its first number (the six risk decisions and the
  // longitudinal action: reduce / increase / maintain), nothing from the first digit on. The
  // annotator's numbers come from the expert's plan, so a refinement trained reading them copies
  // them, and at inference it copies the critic's own guesses. Changes no weight shapes (a Stage-2
  // option: `train stage2 --refine-reads`); absent in a checkpoint's config = "all".
  std::string refine_reads = "all";
  // The critic's own view of the image. 0 (the paper's reading of "reuse the frozen Stage-1"):
  // the critic reads Stage-1's visual tokens. R > 0: LoRA of rank R (alpha = 2R) on every
  // convolution of the vision encoder too, so the critic computes its own visual tokens, trained
  // by its language and refinement losses (Stage-1's weights stay frozen; B = 0 at the start, so
  // the critic first sees exactly Stage-1's tokens). Adds weights (a Stage-2 option: `train
  // stage2 --vision-lora-rank`); absent in a checkpoint's config = 0.
  int vision_lora_rank = 0;
  // The critic's view of the ego's recent motion. 0 (the paper): it reads what Stage-1 reads, one
  // frame. 2: the ego's speed 0.25 s and 0.5 s ago (SensorFrame::past_speed) as well, through a
  // 3-layer ReLU MLP (4 -> state_hidden -> state_hidden -> d: the two speed changes and whether
  // each is known) added to the critic's copy of the speed state token; its last layer starts at
  // zero, so the critic first reads exactly what it read without. Why: on the model's own plans
  // the annotator's reduce / increase is the sign of Stage-1's speed residual, which one frame
  // barely shows (the critic's decision agrees with it on 65 % of MGS samples) and the ego's
  // acceleration does (correlation 0.39 on training MGS samples). Stage-1 does not read it. Adds
  // weights (a Stage-2 option: `train stage2 --speed-history`); absent in a checkpoint's config = 0.
  int speed_history = 0;
  // The polish adaptor, the last part of a critic step. 0 (the paper): none. K > 0: two 3-layer
  // ReLU MLPs, one for the route and one for the speed points, each reading that part of the step's
  // refined plan A1 and of its input plan A0, the ego's speed, its two recent speed changes
  // (motion_features) and the first K target points (5, 15, 30, 50 m ahead); their outputs
  // (metres) are added to A1. Its last layer starts at zero, so
  // a grown model steps exactly as without it. It is fitted after Stage-2, on the critic's own
  // greedy refinements of training samples (`train polish`), and never reads the critique text.
  // Why: the refinement is trained reading the annotator's critique and runs on its own, and on
  // the model's own plans it moves them further from the expert (held-out MGS route / speed L2
  // 0.279 / 0.637 -> 0.285 / 0.783 m); polished they are 0.253 / 0.491 (the shipped fit). Stage-1
  // reads two target points and no motion. Fitted on expert-driven frames only, the speed part
  // drives into vehicles in closed loop; the shipped model's is fitted on frames of the critic's
  // own drive as well (models/MODEL_CARD.md). Adds weights; absent in a checkpoint's config = 0.
  int polish_targets = 0;
  // Input scales (inputs are multiplied by these).
  double target_scale = 0.05, speed_scale = 0.1, plan_scale = 0.1;
  // The tokenizer's vocabulary (size and version) the language head was built for.
  int vocab_size = 0;          // 0: take the current tokenizer's
  std::string tokenizer = "";  // "": take the current tokenizer's

  // Fills vocab_size/tokenizer when unset and checks the combination; one-line error.
  Status finalize();
  int vis_h() const;
  int vis_w() const;
  int visual_tokens() const { return vis_h() * vis_w(); }
  int state_tokens() const { return n_targets + 1; }

  nlohmann::json to_json() const;
  static Result<ModelConfig> from_json(const nlohmann::json& j);
  // Applies "key=value" overrides (keys as in to_json; lists as 24,48). Unknown key -> error.
  Status set(const std::string& key, const std::string& value);
  // "" when equal, else "d_model 96 vs 64" for the first differing field (this vs other).
  std::string diff(const ModelConfig& other) const;
};

// Analytic FLOPs (2 x multiply-adds of the matrix products and convolutions) of one inference.
struct FlopsEstimate {
  double vision = 0;  // the convolution stack
  double stage1 = 0;  // the whole Stage-1 pass, vision included
  double critic = 0;  // one language critic step with `text_tokens` critique tokens (+ critic_vision)
  double implicit_critic = 0;  // one implicit critic step
  double critic_vision = 0;    // the critic's own vision pass (vision_lora_rank > 0), in both critic figures
  int text_tokens = 0;
};
FlopsEstimate estimate_flops(const ModelConfig& c, int text_tokens);

// The polish adaptor's widths (ModelConfig::polish_targets = K > 0): the route MLP reads A1's and
// A0's route (2 x 40 values) and the frame's polish_features (2K + 5), the speed MLP A1's and A0's
// speed points (2 x 20) and the same; 2 state_hidden hidden each.
inline int polish_frame_inputs(const ModelConfig& c) { return 2 * c.polish_targets + 5; }
inline int polish_hidden(const ModelConfig& c) { return 2 * c.state_hidden; }

enum class CriticMode { None, Language, Implicit };
enum class SpeedMerge { Refined, Slower, Input };
enum class RouteMerge { Refined, Flagged, Input };
enum class PolishMode { On, Off, Route, Speed };
// Which implementation runs a frame: Torch (libtorch, the reference, and the trainer's) or Lean
// (plain C++ and Eigen, engine/model/lean/lean.h: the same maths to float rounding, several times
// faster per frame).
enum class Backend { Lean, Torch };
const char* to_string(Backend b);

// EngineSettings::expect_beams' upper bound: above the 192 decision prefixes the critique
// template has (2^6 risks x 3 longitudinal actions), so the whole distribution can be taken.
inline constexpr int kMaxExpectBeams = 256;
const char* to_string(CriticMode m);

struct EngineSettings {
  CriticMode mode = CriticMode::Language;  // None = Stage-1 only
  int refine_steps = 1;                    // A_k = C(A_(k-1)), k steps
  double noise_sigma = 0.0;                // Gaussian noise (m) added to A0 before the critic
  uint64_t noise_seed = 0;                 // noise stream: derived from this and the frame's step
  bool constrained = true;  // template tokens forced, decisions masked to the grammar's choices
  bool kv_cache = true;     // false: recompute the whole sequence for every token (for tests)
  int max_text_tokens = 0;  // 0: the config's
  // Refine only what the critic criticises: when the generated critique flags none of the six
  // risks, A1 = A0 (the refinement queries are not run). Off by default (the paper always refines).
  bool gate_on_risk = false;
  // Calibration of the six risk decisions: "True" is chosen only when its logit exceeds "False"'s
  // by this margin (0: plain greedy). A margin makes the critic flag a risk only when it is sure.
  double risk_margin = 0.0;
  // Calibration of the longitudinal decision: " reduce speed from " or " increase speed from " is
  // chosen only when its logit exceeds " maintain speed at "'s by this margin (0: plain greedy).
  // Why: on the model's own plans the annotator's reduce / increase is the sign of Stage-1's
  // speed residual, which the critic mostly cannot see, and a wrong one moves a good plan far.
  double action_margin = 0.0;
  // Which speed points each refinement step hands on (agent.speed_merge). Refined (default, the
  // paper): the refinement's. Slower: the refined ones only when their desired speed (the
  // controller's, plan_desired_speed) is at most the step's input's, the input's otherwise; why: in
  // closed loop the critic's worst mistakes are un-braking Stage-1's brakes for a pedestrian or a
  // car. Input: always the input's (the critic refines the route only; an ablation).
  SpeedMerge speed_merge = SpeedMerge::Refined;
  // Which route points each refinement step hands on (agent.route_merge). Refined (default, the
  // paper): the refinement's. Flagged: the refined ones only when the step's critique flags a
  // direction risk (`critique_flags_direction`), the input's otherwise; why: on plans it finds no
  // lateral fault in, the refinement's route moves are noise in open loop (it moves even the
  // expert's own route by 5 to 9 cm). Input: always the input's (the critic refines the speed only;
  // an ablation).
  RouteMerge route_merge = RouteMerge::Refined;
  // Expected refinement over the critic's own uncertainty: with K > 0, the refinement is run on
  // each of the K most probable decision prefixes of the critique (beam search over the six risks
  // and reduce / increase / maintain, template tokens forced, probabilities renormalised over the
  // grammar's choices at each decision) and A1 is their probability-weighted mean. The critique
  // text is still the greedy one. 0 (default, the paper): refine on the greedy critique. Needs a
  // model whose refinement reads the decisions only (refine_reads = "decisions"); K = 1 is the
  // greedy refinement. Why: under an L2 loss the best single plan for an uncertain decision is the
  // mean of the plans for its outcomes, and a wrong hard "reduce speed" moves a good plan far.
  int expect_beams = 0;
  // Whether a critic step ends with the model's polish adaptor (agent.polish; a model without one,
  // ModelConfig::polish_targets = 0, has nothing to apply): on (both parts), off, or only its route
  // or only its speed part (the ablations). Off by default: the paper has no polish adaptor.
  PolishMode polish = PolishMode::Off;
  // Which implementation runs the frame (backend=lean|torch): lean (engine/model/lean, plain C++ and
  // Eigen) by default, as it agrees with torch (tests/model/lean_test.cc, `eval agree`); torch stays
  // the reference. Lean does not run expect_beams.
  Backend backend = Backend::Lean;

  // From agent/campaign settings: mode=stage1|critic|implicit, steps=K (0: Stage-1 only), noise=SIGMA,
  // noise_seed=N, decode=constrained|free, kv_cache=true|false, max_text=N, gate=off|risk,
  // risk_margin=M, action_margin=M, speed_merge=refined|slower|input, route_merge=refined|flagged|input, expect_beams=K,
  // polish=on|off|route|speed, backend=lean|torch.
  // Unknown keys are left alone (the agent has its own); bad values -> one-line error.
  static Result<EngineSettings> from_map(const std::map<std::string, std::string>& kv);
  // The combinations a model cannot run, as a one-line error: expect_beams with a refinement that
  // reads the whole critique, or together with risk_margin or action_margin (the beams score the
  // raw decisions); route_merge=flagged with an implicit critic (it writes no critique).
  Status check_for(const ModelConfig& c) const;
};

struct EngineOutput {
  Plan rough;                       // A0 (Stage-1), before any noise
  std::vector<Plan> refined;        // A1..Ak (empty for Stage-1 only)
  std::vector<std::string> critiques;  // one per refinement step ("" in implicit mode)
  std::vector<bool> well_formed;       // per critique
  int decode_steps = 0;     // backbone calls made while generating text (all steps)
  int text_tokens = 0;      // critique tokens generated (all steps, BOS/EOS excluded)
  double stage1_ms = 0, critic_ms = 0;
  const Plan& plan() const { return refined.empty() ? rough : refined.back(); }
  std::string critique() const { return critiques.empty() ? std::string() : critiques.back(); }
};

}  // namespace cvla::model
