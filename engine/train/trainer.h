// The CriticVLA trainer: Stage-1 on expert (GT) frames, Stage-2 (the critic) on CriticDrive
// samples. Reads only criticdrive::SampleSource (engine/criticdrive/sample.h); no HDF5 here.
// No libtorch in this header.
//
// Stage-1: input = the frame (front image, speed, target points); target = the expert plan A*;
//   loss = w_route SmoothL1(route) + w_speed SmoothL1(speed); every generator ("s1.") weight trains.
// Stage-2: input = the frame and the sample's rough plan A0 (MGS: Stage-1's, EPAS: perturbed, GT:
//   A*); the critique is teacher-forced; target = A*; loss = w_lang CE(critique tokens) +
//   w_route SmoothL1(A1 route) + w_speed SmoothL1(A1 speed). Only critic ("critic.") weights train
//   (LoRA, delta encoders, text embedding, language head, refinement queries, DeltaAdaptors);
//   Stage-1 weights are frozen and bitwise unchanged. The model comes from --init (a checkpoint).
//   Mix base: MGS + 15 % GT; full: (MGS + GT) and EPAS 1:1 (data_split.h; kinds absent from the
//   data drop out and the shares renormalise: the manifest records the shares used).
// Optimiser: AdamW (weight decay on every trained tensor), one-cycle LR (cosine warm-up over
//   `warmup` of all steps from lr/25 to lr, cosine anneal to lr/25/1e4, as torch's OneCycleLR
//   defaults), gradient-norm clipping. Augmentation (each with probability 0.5, seeded): brightness
//   offset + contrast around the image mean; a shift of the image by a few pixels (edge
//   replicated; labels unchanged). One thread (model::use_one_thread()).
//
// Determinism and resume. Every random choice is a pure function of (seed, epoch, draw): the
// epoch's sample draws (data_split.h) and each sample's augmentation; the model's initial weights
// come from the seed. So the state to carry across a restart is the weights, the AdamW moments and
// step counts, and the scheduler's position (= the global step). At the end of every epoch the
// trainer writes, in this order:
//   DIR/epoch_XX.ckpt   the model (Engine::save; meta: stage, manifest, metrics of that epoch)
//   DIR/last.ckpt       the same model again (the newest)
//   DIR/train_log.jsonl one JSON line for the epoch (appended)
//   DIR/trainer.state   the commit point: "criticvla-trainstate 1", one JSON line (epoch,
//                       global_step, total_steps, the options that fix the result, and the
//                       torch default CPU generator state as a tensor name), then a torch pickle of
//                       {"adamw.<i>.step|exp_avg|exp_avg_sq": ..., "torch_rng": ...} for the i-th
//                       trained tensor in module order.
// --resume reads DIR/trainer.state, loads DIR/epoch_XX.ckpt of that epoch and the AdamW state,
// drops train_log.jsonl lines of later epochs, and continues with epoch XX+1: the weights after
// the last epoch equal an uninterrupted run's bit for bit (tested). An interrupted epoch is redone
// from its start. Options that change the result (stage, seed, lr, batch, epochs, ...) must match
// the state's; a difference is an error naming the option.
#pragma once
#include <cstdint>
#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "engine/criticdrive/sample.h"
#include "engine/model/config.h"

namespace cvla::train {

enum class Stage { Stage1, Stage2 };
enum class Mix { Base, Full };
const char* to_string(Stage s);  // "stage1", "stage2"
const char* to_string(Mix m);    // "base", "full"

struct AugmentOptions {
  bool enabled = true;
  double p_color = 0.5;     // probability of a brightness/contrast change
  double brightness = 0.1;  // offset ~ U(-b, b), pixel values in [-1, 1]
  double contrast = 0.1;    // factor ~ U(1 - c, 1 + c) around the image mean
  double p_shift = 0.5;     // probability of a shift
  int max_shift_x = 3;      // pixels at the model's input size, ~ U{-n..n}
  int max_shift_y = 1;
};

struct TrainOptions {
  Stage stage = Stage::Stage1;
  Mix mix = Mix::Full;         // Stage-2 only
  bool implicit_critic = false;  // Stage-2 only: train the refinement without language (CriticMode::Implicit)
  // Stage-2, language critic: the share of samples whose refinement loss is computed while reading
  // the model's OWN greedy critique (generated with the current weights, no gradient) instead of the
  // annotator's; the language loss always targets the annotator's. At inference the refinement
  // reads generated critiques, so this exposes it to the critic's own mistakes. 0: off (the paper).
  double gen_critique_share = 0.0;
  // Stage-2, language critic: ModelConfig::refine_reads of the trained critic ("all" | "decisions";
  // "" keeps the --init checkpoint's). "decisions": the refinement reads the critique only up to
  // its first number, so it cannot learn to copy the annotator's (expert-derived) numbers.
  std::string refine_reads;
  // Stage-2: ModelConfig::vision_lora_rank of the trained critic (-1 keeps the --init
  // checkpoint's; R > 0 gives it its own view of the image: LoRA on the vision convolutions).
  int vision_lora_rank = -1;
  // Stage-2: ModelConfig::speed_history of the trained critic (-1 keeps the --init checkpoint's;
  // 2: it also reads the ego's speed 0.25 s and 0.5 s ago).
  int speed_history = -1;
  // Stage-2: train only the critic parameters whose names (CriticImpl::named_parameters, e.g.
  // "motion_adaptor.layers.0.weight") start with one of these prefixes; the rest of the critic
  // stays as --init has it, like Stage-1. Empty (default): the whole critic. Why: a new part (the
  // motion adaptor) can be fitted to a trained critic without moving the weights that drive it.
  std::vector<std::string> train_only;
  std::string out_dir;         // checkpoints, log, state
  std::string init;            // Stage-2: the Stage-1 checkpoint to start from (required)
  std::vector<std::string> config;  // Stage-1: ModelConfig overrides "key=value"
  int epochs = 13;             // the paper's 13
  int batch = 16;
  double lr = 1e-3;            // peak LR (the paper's 3e-5 is for a pretrained 1B model; ours starts from scratch)
  double weight_decay = 0.1, beta1 = 0.9, beta2 = 0.999;
  double warmup = 0.05;        // share of all steps spent warming up
  double clip = 0.3;           // gradient-norm clip
  double w_lang = 1.0, w_route = 1.0, w_speed = 1.0;
  double smooth_l1_beta = 1.0;  // model::LossWeights::smooth_l1_beta (route and speed losses)
  uint64_t seed = 1;           // weights (Stage-1), split, draws, augmentation
  double val_fraction = 0.1;   // share of routes held out (data_split.h), unless val_of is set
  // When set, the split to use instead (true = validation), e.g. the one a dataset file records
  // (by route unit: all seeds of a route on one side); `split_name` says what it is in the
  // manifest. A route key with samples on both sides is an error.
  std::function<bool(int64_t)> val_of;
  std::string split_name;
  // Training samples for which `held_out` is true are left out of training (validation is
  // unchanged): cross-fitting, where a model trained without one fold of the routes makes that
  // fold's MGS samples (dataset build --stage1-folds). `held_out_name` goes into the manifest.
  std::function<bool(int64_t)> held_out;
  std::string held_out_name;
  int64_t max_samples = 0;     // use at most this many samples of the stage's kinds (0: all)
  int64_t epoch_samples = 0;   // draws per epoch (0: the number of training samples used)
  int64_t val_max = 2000;      // validate on at most this many samples (evenly spaced)
  AugmentOptions augment;
  bool resume = false;
  int stop_after_epoch = 0;    // > 0: stop after this epoch (a later --resume continues)
  int log_every = 50;          // progress line every N steps (0: none)
  bool tty = false;            // progress as one '\r'-updated line
  // Where the run comes from, written into every checkpoint's manifest as "provenance" (absent when
  // null): the caller's record, e.g. the exact command, the recipe and its digest, the pipeline
  // step (`train ... --provenance`, `models build`). It changes no weight, so --resume does not
  // compare it: a resumed run's checkpoints carry the resuming call's provenance.
  nlohmann::json provenance;
};

struct EpochMetrics {
  int epoch = 0;
  int64_t steps = 0, samples = 0;
  double loss = 0, lang = 0, route = 0, speed = 0;  // training means over the epoch
  nlohmann::json val;  // route_l2, speed_l2 (m), loss, samples; Stage-2: critique_token_acc, a0_*
  double samples_per_s = 0, seconds = 0, lr_end = 0;
  nlohmann::json to_json() const;
};

struct TrainSummary {
  int first_epoch = 1;  // the first epoch this call trained (> 1 after a resume)
  int last_epoch = 0;   // the last completed epoch
  std::vector<EpochMetrics> epochs;  // those this call trained
  std::string last_checkpoint;
  nlohmann::json manifest;
};

// Trains as described above. `data_info` goes into the checkpoints' manifest as "dataset" (path,
// file attributes: whatever the caller knows); the trainer adds sample counts, the split and the
// mix. `progress` (may be null) gets the progress lines and one line per epoch.
Result<TrainSummary> run_training(const TrainOptions& options, const criticdrive::SampleSource& data,
                                  const nlohmann::json& data_info, std::ostream* progress);

// The one-cycle learning rate at `step` of `total` steps (0-based), peak `lr`.
double one_cycle_lr(int64_t step, int64_t total, double lr, double warmup);

// End-to-end trainer throughput (batch assembly from TrainSamples + augmentation + forward +
// backward + clip + AdamW) on synthetic samples for `bench engine`: samples/s, median of `steps`
// after 2 warm-up steps; images at the config's input size.
Result<double> measure_trainer_samples_per_s(Stage stage, const model::ModelConfig& config, int batch, int steps,
                                             uint64_t seed = 1);

}  // namespace cvla::train
