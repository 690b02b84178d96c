// The model recipe (models/recipe.toml): every choice of the pipeline that makes the shipped
// checkpoints, read and checked in one place. `criticvla models build` (pipeline/build.h) runs it.
//
// Layout (every key below is required unless marked optional; an unknown key, a wrong type or a
// bad value is ONE line "FILE:LINE: KEY: reason", LINE where the parser knows it):
//   format = "criticvla-recipe 1"
//   name = "paper"                     # the recipe's name, printed and recorded
//   description = "..."                # optional
//   [[collect]]                        # one or more collection campaigns, run in file order
//   spec = "campaigns/collect_train.toml"   # a campaign spec (relative paths: from the current
//                                      #   directory, the repository root, as campaign specs are)
//   seeds = [0, 1]                     # replaces the spec's seeds
//   settings = { "sim.max_ticks" = 300 }    # optional: replace / add [settings] of the spec;
//                                      #   sim.collect.dir is refused here: the build sets it to
//                                      #   the run's own folder OUT/frames/<spec name>
//   [dataset]                          # `dataset build` of both files
//   epas_per_frame = 10                # 1..100
//   val_fraction = 0.1                 # (0, 0.5]: the share of route units held out (the dev split)
//   seed = 0                           # the split, the draws and the perturbations
//   [dev]                              # the development split: what selection may read
//   name = "dev"
//   description = "..."                # optional
//   seeds = [0, 1, 2]                  # the closed-loop dev campaign's seeds (OUT/dev/dev.toml)
//   [stage1]                           # `train stage1`
//   epochs, batch, lr, seed, epoch_samples (0: every training GT frame), val_max, log_every
//   config = ["d_model=32", ...]       # optional: ModelConfig overrides (tests: a tiny model)
//   [stage2.NAME]                      # one `train stage2` run per table, in file order
//   mix = "full" | "base"
//   critic = "language" | "implicit"
//   refine_reads = "all" | "decisions" # language critic only (the paper: all)
//   epochs, batch, lr, seed, epoch_samples (> 0), val_max, log_every
//   keep_epochs = [0, 5, 9, 13]        # optional: epoch checkpoints shipped (each in 0..epochs)
//   ship = "default"                   # the file name it ships as: OUT/models/<ship>.ckpt
// Exactly one stage2 run ships as "default"; ship names are unique.
//
// The recipe's digest is file_digest() of the file (core/hash.h): every checkpoint built from it
// records it, so the shipped files of one build share one digest.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/status.h"

namespace cvla::pipeline {

constexpr const char* kRecipeFormat = "criticvla-recipe 1";

struct CollectEntry {
  std::string spec;                            // the campaign spec's path, as written
  std::vector<uint64_t> seeds;
  std::map<std::string, std::string> settings;  // overrides of the spec's [settings]
};

struct DatasetOptions {
  int epas_per_frame = 10;
  double val_fraction = 0.1;
  uint64_t seed = 0;
};

struct DevSplit {
  std::string name, description;
  std::vector<uint64_t> seeds;
};

struct TrainRun {
  std::string name;  // "stage1" or the [stage2.NAME] table's name
  bool stage2 = false;
  std::string mix = "full", critic = "language", refine_reads;  // stage2 only ("" for implicit)
  int epochs = 13, batch = 16;
  double lr = 1e-3;
  uint64_t seed = 1;
  int64_t epoch_samples = 0, val_max = 2000;
  int log_every = 250;
  std::vector<std::string> config;  // stage1 only
  std::vector<int> keep_epochs;     // stage2 only
  std::string ship;                 // stage2 only
};

struct Recipe {
  std::string file;    // where it was read from
  std::string digest;  // file_digest of it
  std::string name, description;
  std::vector<CollectEntry> collect;
  DatasetOptions dataset;
  DevSplit dev;
  TrainRun stage1;
  std::vector<TrainRun> stage2;  // file order
};

// Parses and checks a recipe; `file` names it in messages. `digest` stays empty.
Result<Recipe> parse_recipe(const std::string& toml_text, const std::string& file);
// Reads, parses and digests a recipe file.
Result<Recipe> load_recipe(const std::string& path);

}  // namespace cvla::pipeline
