// A built CriticDrive dataset: the frames of many shards (shard.h) stored once, and a table of
// annotated samples that reference them (GT, MGS and EPAS of ../shared/spec/criticdrive.md), split
// into train / validation by route. Built by build_dataset (`criticvla dataset build`), read by the
// trainer through open_dataset (engine/criticdrive/sample.h's SampleSource).
//
// File layout (HDF5; docs/criticdrive_format.md has the full table), R routes, F frames, S samples,
// U distinct critique texts:
//   /            attributes: format = "criticdrive-dataset", version = 1, code_version,
//                project_version, mix ("base" | "full" | "gt+epas"), seed, suites and
//                collection_seeds (comma lists over the shards), epas_per_frame,
//                val_fraction, stage1 (checkpoint or ""), image_height, image_width, shards,
//                routes, frames, actors, samples, gt, mgs, epas, train_samples, val_samples,
//                weights (the bucket rule as text)
//   /routes/key            string [R]   "<suite>/<route>/seed<seed>[/<variant>]" (TrainSample::route_key)
//   /routes/unit           string [R]   "<suite>/<route>": the split unit (all seeds of a route together)
//   /routes/split          uint8  [R]   0 train, 1 validation
//   /routes/scenario_type  string [R]
//   /routes/source         string [R]   the shard file it came from
//   /frames/*, /actors/*                the shard columns (shard.h), F rows, plus
//   /frames/route          int32  [F]   row of /routes
//   /frames/junction       uint8  [F]   the ego, or the expert route within kJunctionAhead m, in a junction lane
//   /frames/stopping       uint8  [F]   the expert brakes to a stop: v_10 < kStopSpeed, speed >= kStopFromSpeed
//   /samples/frame         int32  [S]   row of /frames
//   /samples/kind          uint8  [S]   0 gt, 1 mgs, 2 epas
//   /samples/perturbation  uint8  [S]   0 none, 1 increase_speed, 2 reduce_speed,
//                                       3 forced_lane_change, 4 forced_collision
//   /samples/rough_route   float32 [S,20,2], /samples/rough_speed float32 [S,10,2]   A0, ego frame
//   /samples/critique      int32  [S]   row of /critiques/text
//   /samples/risks         uint8  [S,6] collision, speed, direction, pedestrian, stop_sign, traffic_light
//   /samples/context       uint8  [S,3] complex, adverse, rule_violation
//   /samples/q             float32 [S]  Q(A0)
//   /samples/weight        float32 [S]  sampling weight (hard buckets > 1, see below)
//   /samples/split         uint8  [S]   the split of the sample's route
//   /critiques/text        string [U]   canonical critique texts, each stored once
//
// Mixes (the sample table is the assembled set; MGS = the Stage-1 model's plan on a frame):
//   base     all MGS + GT frames drawn so that GT is kBaseGtShare of the samples (paper: Base).
//   full     the Base set (MGS + GT) and EPAS drawn 1:1 with it (paper: Full).
//   gt+epas  (ours, before a Stage-1 checkpoint exists) every frame's GT sample and all its
//            --epas-per-frame EPAS samples, nothing drawn away: GT is 1 / (1 + epas_per_frame) of the
//            samples; a trainer that wants another ratio balances by SampleSource::kind().
// Draws are exact (selection sampling: exactly k of n), seeded by BuildOptions::seed.
//
// Weights (ours): weight = 1 + sum of the extra of every bucket the sample falls in:
//   any of the six risks triggered +1.0, frame at a junction +0.5, expert braking to a stop +0.5,
//   frame within kRecoveryWindow s after a control perturbation +0.5.
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/scene.h"
#include "core/status.h"
#include "engine/criticdrive/sample.h"
#include "engine/dataset/shard.h"

namespace cvla::dataset {

constexpr const char* kDatasetFormat = "criticdrive-dataset";
constexpr int kDatasetVersion = 1;

enum class Mix { Base, Full, GtEpas };
const char* to_string(Mix m);  // "base", "full", "gt+epas"
bool parse_mix(const std::string& s, Mix* out);

// (paper) Base CriticDrive: GT is 15 % of the samples.
constexpr double kBaseGtShare = 0.15;
// (ours) the hard buckets and their extra weight.
constexpr double kExtraRisk = 1.0, kExtraJunction = 0.5, kExtraStopping = 0.5, kExtraRecovery = 0.5;
constexpr double kRecoveryWindow = 3.0;  // s after a control perturbation ended
constexpr double kStopSpeed = 0.5;       // m/s: the expert's v_10 below this ...
constexpr double kStopFromSpeed = 1.0;   // m/s: ... while the ego is at least this fast = stopping
constexpr int kJunctionAhead = 10;       // m (route points) of the expert route checked for a junction
constexpr int kJunctionAheadStep = 5;    // every 5th point

// Perturbation codes of /samples/perturbation.
constexpr int kPerturbationCodes = 5;
const char* perturbation_name(int code);  // "", "increase_speed", "reduce_speed", "forced_lane_change", "forced_collision"
// TrainSample::perturbation for a code (sample.h's names): "", "velocity_scaling", "lane_deviation", "collision".
const char* sample_perturbation(int code);

enum class Split : uint8_t { Train = 0, Val = 1 };

// The Stage-1 model's plan on a stored frame (MGS); built in the app, where libtorch is.
using Stage1Fn = std::function<Result<Plan>(const FrameRecord& frame)>;

struct BuildOptions {
  std::vector<std::string> inputs;  // shard files and folders of shards (*.h5, not recursive)
  std::string out;
  Mix mix = Mix::GtEpas;
  int epas_per_frame = 10;
  double val_fraction = 0.1;
  uint64_t seed = 0;
  Stage1Fn stage1;          // required for base and full
  std::string stage1_name;  // recorded in the file
  // Cross-fitted MGS: when not empty (N >= 2 models), a frame of a *training* route unit u gets its
  // MGS sample from stage1_folds[fold_of(u, N)], a model trained without that fold, so the critic
  // learns from Stage-1's held-out errors instead of its (smaller) errors on routes it was fitted
  // to; validation frames keep `stage1` (the deployed model, which never saw them).
  std::vector<Stage1Fn> stage1_folds;
  std::vector<std::string> stage1_fold_names;  // recorded in the file
  std::function<void(const std::string& line)> progress;  // after each shard; may be empty
};

struct BuildSummary {
  int64_t shards = 0, empty_shards = 0, routes = 0, frames = 0;
  int64_t samples = 0, gt = 0, mgs = 0, epas = 0, train_samples = 0, val_samples = 0;
  int64_t train_routes = 0, val_routes = 0;
  double seconds = 0;
};

// The shard files named by `inputs` (folders: their *.h5 in name order); an input that is neither
// is an error naming it, and so is finding none.
Result<std::vector<std::string>> list_shards(const std::vector<std::string>& inputs);

// Reads every shard, annotates GT / MGS / EPAS samples and writes `opt.out` atomically. Bad options
// and unreadable shards are one-line errors (naming the option or the file).
Result<BuildSummary> build_dataset(const BuildOptions& opt);

// The split of a route unit ("<suite>/<route>") for a seed and validation fraction: a fixed hash,
// so a unit keeps its split when shards are added.
Split split_of(const std::string& unit, uint64_t seed, double val_fraction);

// The cross-fitting fold (0 .. folds-1) of a route unit: a fixed hash of the unit alone, so a
// Stage-1 run (`train stage1 --fold K/N`) and `dataset build --stage1-folds` agree on it.
int fold_of(const std::string& unit, int folds);

// A built dataset, open for reading. The sample and frame indexes are in memory; images are read
// on demand (a small cache of recent frames). read() may be called from any thread: every HDF5 call
// is serialised on one process-wide lock (Debian's HDF5 is not thread-safe), so concurrent callers
// wait for each other.
class DatasetFile : public criticdrive::SampleSource {
 public:
  struct Info {
    std::string path, mix, code_version, stage1, weights, suites, collection_seeds;
    uint64_t seed = 0;
    int epas_per_frame = 0;
    double val_fraction = 0;
    int image_height = 0, image_width = 0;
    int64_t shards = 0, routes = 0, frames = 0, samples = 0;
  };
  static Result<std::unique_ptr<DatasetFile>> open(const std::string& path);
  ~DatasetFile() override;

  // SampleSource
  int64_t size() const override { return static_cast<int64_t>(frame_.size()); }
  Status read(int64_t i, criticdrive::TrainSample* out) const override;
  const std::string& route_key(int64_t i) const override { return route_keys_[frame_route_[frame_[i]]]; }
  double weight(int64_t i) const override { return weight_[i]; }
  criticdrive::SampleKind kind(int64_t i) const override { return static_cast<criticdrive::SampleKind>(kind_[i]); }

  // More per-sample facts (cheap).
  const Info& info() const { return info_; }
  Split split(int64_t i) const { return static_cast<Split>(split_[i]); }
  int perturbation(int64_t i) const { return perturbation_[i]; }
  std::array<bool, 6> risks(int64_t i) const;
  std::array<bool, 3> context(int64_t i) const;  // complex, adverse, rule_violation
  double q(int64_t i) const { return q_[i]; }
  int64_t frame_of(int64_t i) const { return frame_[i]; }
  const std::string& critique(int64_t i) const { return critiques_[critique_[i]]; }
  Plan rough(int64_t i) const;
  // Routes and frames.
  int64_t routes() const { return static_cast<int64_t>(route_keys_.size()); }
  const std::string& route_key_at(int64_t r) const { return route_keys_[r]; }
  const std::string& route_unit_at(int64_t r) const { return route_units_[r]; }
  const std::string& scenario_type_at(int64_t r) const { return scenario_types_[r]; }
  Split route_split(int64_t r) const { return static_cast<Split>(route_split_[r]); }
  int64_t frames() const { return static_cast<int64_t>(frame_route_.size()); }
  int32_t frame_route(int64_t f) const { return frame_route_[f]; }
  // The ego's speed 0.25 s and 0.5 s before frame f (TrainSample::past_speed): the route's frames
  // 5 and 10 ticks earlier, which are the rows just before it; unknown (0) where there is none.
  void past_speeds(int64_t f, std::array<double, 2>* speed, std::array<bool, 2>* known) const;
  bool frame_junction(int64_t f) const { return junction_[f] != 0; }
  bool frame_stopping(int64_t f) const { return stopping_[f] != 0; }
  // A whole frame (image, scene with actors); scene.lanes is null (built datasets keep no map).
  Status read_frame(int64_t f, FrameRecord* out) const;

 private:
  DatasetFile();
  struct Impl;
  std::unique_ptr<Impl> impl_;
  Info info_;
  std::vector<std::string> route_keys_, route_units_, scenario_types_, critiques_;
  std::vector<uint8_t> route_split_;
  std::vector<int32_t> frame_route_, frame_step_;
  std::vector<uint8_t> junction_, stopping_;
  std::vector<float> frame_speed_, frame_targets_, expert_route_, expert_speed_;
  std::vector<int32_t> frame_, critique_;
  std::vector<uint8_t> kind_, perturbation_, risks_, context_, split_;
  std::vector<float> rough_route_, rough_speed_, q_, weight_;
};

// Every sample of a built dataset file.
Result<std::unique_ptr<criticdrive::SampleSource>> open_dataset(const std::string& path);
// The samples of one split (by route, as recorded in the file).
Result<std::unique_ptr<criticdrive::SampleSource>> open_dataset_split(const std::string& path, Split split);

}  // namespace cvla::dataset
