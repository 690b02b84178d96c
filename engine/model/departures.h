// How a checkpoint's (or an agent variant's) method differs from the CriticVLA paper's: Stage-1
// plus the explicit language critic whose refinement reads the whole generated critique, trained
// as the paper's appendix says, nothing else. `criticvla models show` prints the list; the lead's
// agent variants and reports reuse it. No libtorch here.
//
// One departure is one line "SETTING=VALUE (paper: VALUE)"; the list is empty for the paper's
// method. The rules:
//   Architecture (ModelConfig): every method option that ModelConfig::to_json writes only away
//     from its default (refine_reads, polish_targets, speed_history, vision_lora_rank, and any
//     added later the same way, e.g. route_context) is a departure when present: the default is
//     the paper's, and to_json leaves it out there. The architecture's sizes (d_model, ...) are
//     our compact model's scale, not departures.
//   Training (CheckpointMeta::manifest["train_options"], the trainer's, engine/train/trainer.h):
//     the paper's optimiser (AdamW weight decay 0.1, betas 0.9 / 0.999, one-cycle warm-up 0.05,
//     gradient clip 0.3), 13 epochs, loss weights 1 / 1 / 1, SmoothL1 beta 1, the annotator's
//     critique read by the refinement in training (gen_critique_share 0), the whole critic
//     trained (no train_only), no held-out fold (cross-fitting). The learning rate, batch, draws
//     per epoch and seeds are the recipe's scale choices (a 1B pretrained model's 3e-5 and
//     480,000-sample epochs do not carry over to a small model trained from scratch), not
//     departures.
//   Data (manifest["dataset"]["attributes"]): 10 EPAS perturbations per frame.
//   A Stage-2 checkpoint's Stage-1 (manifest["init"]["manifest"]["train_options"]): the training
//     rules above, each line prefixed "stage1.".
//   A checkpoint that is not trained (stage "init") departs by definition.
// Paper ablations (Table 2's Base CriticDrive and implicit-critic rows, the epoch ablation's
// epochs < 13) are the paper's own rows, not departures: paper_ablations() names them.
#pragma once
#include <string>
#include <vector>

#include "engine/model/config.h"
#include "engine/model/engine.h"

namespace cvla::model {

std::vector<std::string> departures(const ModelConfig& config, const CheckpointMeta& meta);

// Which of the paper's ablation rows this checkpoint is, e.g. "mix=base (Table 2: Base
// CriticDrive)", "critic=implicit (Table 2: implicit critic)", "epoch=5 of 13 (the epoch
// ablation)"; empty for the method's own row (Stage-1, or Stage-2 Full after its last epoch).
std::vector<std::string> paper_ablations(const CheckpointMeta& meta);

// Inference settings away from the paper's (EngineSettings' defaults are the paper's): gate,
// risk_margin, action_margin, speed_merge, route_merge, expect_beams. The ablation knobs the paper
// varies itself (refine steps, noise sigma, Stage-1 only) are not departures.
std::vector<std::string> settings_departures(const EngineSettings& settings);

}  // namespace cvla::model
