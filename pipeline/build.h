// `criticvla models build`: runs a recipe (pipeline/recipe.h) end to end into one folder OUT.
//
// Steps, in order (a step starts when the steps it reads are done; --jobs N runs up to N
// processes at once, a collection counting as its N workers):
//   collect.NAME    `campaign run OUT/collect/NAME.toml --db OUT/collect/NAME.db --workers N
//                   --resume --quiet`: the recipe's spec with its seeds and settings, and
//                   sim.collect.dir = OUT/frames/NAME                          -> OUT/frames/NAME/
//   dataset.stage1  `dataset build --frames ... --mix gt+epas` (Stage-1 reads its GT frames)
//                                                           -> OUT/data/criticdrive_gt_epas.h5
//   train.stage1    `train stage1 --data that --out OUT/train/stage1 ...`  -> .../last.ckpt
//   dataset.stage2  `dataset build --frames ... --stage1 OUT/train/stage1/last.ckpt --mix full`
//                   (GT, MGS and EPAS; the Base runs draw MGS + 15 % GT from the same file)
//                                                              -> OUT/data/criticdrive_full.h5
//   dev             the development split: the route units both dataset files hold out (their
//                   /routes/split, dataset::split_of with [dataset] seed and val_fraction); refused
//                   unless both files agree and the routes are of one suite that is not an
//                   evaluation suite (core44, b2d220)      -> OUT/dev/dev_routes.json, dev.toml
//                   (dev.toml: a closed-loop campaign of Stage-1 and the default model on them)
//   train.NAME      `train stage2 --data OUT/data/criticdrive_full.h5 --init the Stage-1 ...`
//                   per [stage2.NAME], side by side with --jobs 2  -> OUT/train/NAME/last.ckpt
//   ship            copies into OUT/models/: stage1.ckpt, SHIP.ckpt per run, the kept epochs
//                   (critic_epochs/epoch_XX.ckpt for the default run, SHIP_epochs/ for others),
//                   and SHIPPED.json (each file's source and digest, the recipe's digest)
// Each training gets `--provenance OUT/steps/ID.provenance.json` (the recipe's name, path and
// digest, the build folder, the step, the dev split), so every checkpoint records them.
//
// Records and resume. OUT/build.json names the recipe's digest; a build of another recipe into
// OUT is refused (a new OUT is the way), and so is any build into an OUT that has one without
// --resume. OUT/recipe.toml is a copy. Per step OUT/steps/ID.json: its identity (the argv less
// the --workers count, or the in-process step's description), its inputs' and outputs' digests
// (file_digest; a folder: the digest of its files' names and digests), status running | done |
// failed, and every invocation (argv, start, seconds, exit code); its output goes to
// OUT/logs/ID.log. With --resume a step is
//   skipped   when its record is done, its identity and inputs' digests are as recorded and its
//             outputs are there with the recorded digests;
//   continued when its record is running or failed with the same identity and inputs: a training
//             whose folder has a trainer.state gets `--resume` (the trainer continues at the last
//             finished epoch, bit-identical, engine/train/trainer.h); a collection resumes through
//             its store; a dataset build starts again (it writes its file atomically);
//   redone    otherwise: what it wrote before is moved aside to PATH.stale-K first.
// The steps' processes die with the build (PR_SET_PDEATHSIG), so a SIGKILL at any point leaves a
// state --resume continues from. One build per OUT at a time (flock on OUT/.lock).
//
// Progress: a line per step when it starts and ends with the estimated CPU time of what is left,
// and every `progress_every_s` the last line of each running step's log. Estimates come from the
// measured rates of models/MODEL_CARD.md and docs/criticdrive_format.md (pipeline/build.cc).
#pragma once
#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

#include "core/status.h"
#include "pipeline/recipe.h"

namespace cvla::pipeline {

struct BuildOptions {
  std::string recipe;  // the recipe file
  std::string out;     // OUT
  std::string exe;     // the criticvla binary the steps run
  bool resume = false;
  bool dry_run = false;
  int jobs = 1;
  double progress_every_s = 60;
};

// What the app knows that this module does not link: the campaign specs' parser.
struct BuildHooks {
  // Checks a derived collection spec (TOML text, named `file`) as `campaign run` would and returns
  // its job count; null: not checked, the estimate assumes the paper's 1760 jobs.
  std::function<Result<int>(const std::string& spec_text, const std::string& file)> count_jobs;
};

enum class StepKind { Exec, Dev, Ship };

struct Step {
  std::string id;    // collect.NAME, dataset.stage1, train.stage1, dataset.stage2, dev, train.NAME, ship
  std::string what;  // one line
  StepKind kind = StepKind::Exec;
  std::vector<std::string> argv;      // Exec: the command (argv[0] = BuildOptions::exe)
  std::vector<std::string> inputs;    // files and folders it reads (digested)
  std::vector<std::string> outputs;   // files and folders it makes (digested)
  std::vector<std::string> scratch;   // also written, not digested (a store, a training folder)
  std::vector<std::string> after;     // ids of the steps it needs
  std::string train_dir;              // training steps: the trainer's --out
  int slots = 1;                      // processes it runs at once
  double estimate_s = 0;              // CPU seconds (see the header comment)
  // Files the build writes before the step runs (derived spec, provenance): path -> content.
  std::vector<std::pair<std::string, std::string>> writes;
};

// The steps of `recipe` for OUT = opt.out (absolute paths), in run order. Checks what the recipe
// parser cannot: the collection specs (readable, through hooks.count_jobs), distinct spec names.
Result<std::vector<Step>> plan_build(const Recipe& recipe, const BuildOptions& opt, const BuildHooks& hooks);

// Runs (or with dry_run prints) the build; progress lines to `out`. One-line errors;
// `*input_error` (may be null) is set when the error came before any step ran (the recipe, a
// spec, the folder: another recipe's, a build without --resume, locked).
Status run_build(const BuildOptions& opt, const BuildHooks& hooks, std::ostream& out, bool* input_error = nullptr);

// A folder's digest: "dir:fnv1a64:" over its regular files' names and file_digests, in name
// order, *.tmp left out; a file's is file_digest's. Error when it does not exist.
Result<std::string> path_digest(const std::string& path);

}  // namespace cvla::pipeline
