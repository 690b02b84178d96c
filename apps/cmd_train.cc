// criticvla train stage1|stage2|init: train the CriticVLA engine (engine/train/trainer.h) on a
// CriticDrive file, or write a freshly initialised checkpoint.
//
// --data FILE.h5 opens the dataset through engine/dataset/dataset_file.h (open_dataset);
// --data synthetic:N trains on N synthetic samples (engine/train/synthetic_samples.h) for smoke
// tests without a dataset.
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <functional>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "apps/commands.h"
#include "apps/train_data.h"
#include "core/hash.h"
#include "core/version.h"
#include "engine/model/engine.h"
#include "engine/train/data_split.h"
#include "engine/train/synthetic_samples.h"
#include "engine/train/trainer.h"

#if __has_include("engine/dataset/dataset_file.h")
#include "engine/dataset/dataset_file.h"
#define CVLA_HAVE_DATASET 1
#endif

namespace cvla::app {

namespace fs = std::filesystem;

Result<std::unique_ptr<criticdrive::SampleSource>> open_train_data(const std::string& spec, nlohmann::json* info,
                                                                   std::function<bool(int64_t)>* val_of,
                                                                   std::function<int(int64_t, int)>* fold_of) {  // apps/train_data.h
  nlohmann::json& i = *info;
  if (spec.rfind("synthetic:", 0) == 0) {
    train::SyntheticSpec ss;
    try {
      size_t used = 0;
      ss.samples = std::stoi(spec.substr(10), &used);
      if (used != spec.size() - 10 || ss.samples < 1) throw std::invalid_argument("n");
    } catch (const std::exception&) {
      return Status::error("--data " + spec + ": expected synthetic:N with N >= 1");
    }
    ss.routes = std::max(2, ss.samples / 6);
    i = {{"path", spec}, {"synthetic", {{"samples", ss.samples}, {"routes", ss.routes}, {"seed", ss.seed}}}};
    return std::unique_ptr<criticdrive::SampleSource>(
        std::make_unique<criticdrive::MemorySampleSource>(train::synthetic_samples(ss)));
  }
  std::error_code ec;
  if (!fs::is_regular_file(spec, ec)) return Status::error("--data " + spec + ": no such file");
  auto abs = fs::absolute(spec, ec);
  i = {{"path", ec ? spec : abs.string()}, {"bytes", static_cast<int64_t>(fs::file_size(spec, ec))}};
  struct stat st{};
  if (::stat(spec.c_str(), &st) == 0) i["mtime_unix_s"] = static_cast<int64_t>(st.st_mtime);
#ifdef CVLA_HAVE_DATASET
  auto f = dataset::DatasetFile::open(spec);
  if (!f) return Status::error("--data " + spec + ": " + f.message());
  const auto& a = (*f)->info();
  i["attributes"] = {{"mix", a.mix},
                     {"code_version", a.code_version},
                     {"stage1", a.stage1},
                     {"weights", a.weights},
                     {"seed", a.seed},
                     {"epas_per_frame", a.epas_per_frame},
                     {"val_fraction", a.val_fraction},
                     {"image_height", a.image_height},
                     {"image_width", a.image_width},
                     {"shards", a.shards},
                     {"routes", a.routes},
                     {"frames", a.frames},
                     {"samples", a.samples}};
  const dataset::DatasetFile* raw = f->get();
  if (val_of) *val_of = [raw](int64_t k) { return raw->split(k) == dataset::Split::Val; };
  if (fold_of) {
    *fold_of = [raw](int64_t k, int folds) {
      return dataset::fold_of(raw->route_unit_at(raw->frame_route(raw->frame_of(k))), folds);
    };
  }
  return std::unique_ptr<criticdrive::SampleSource>(std::move(*f));
#else
  return Status::error("--data " + spec + ": this build has no CriticDrive file reader (engine/dataset/dataset_file.h)"
                       "; use --data synthetic:N");
#endif
}

namespace {

struct TrainCli {
  train::TrainOptions opt;
  std::string data, mix = "full", critic = "language", fold, provenance;
  bool no_augment = false, resplit = false;
};

void add_common(CLI::App* c, TrainCli& o) {
  auto& t = o.opt;
  c->add_option("--data", o.data, "CriticDrive file (.h5), or synthetic:N for N synthetic samples")->required();
  c->add_option("--out", t.out_dir, "Output directory: epoch_XX.ckpt, last.ckpt, train_log.jsonl, trainer.state")
      ->required();
  c->add_option("--epochs", t.epochs, "Epochs (default 13, the paper's)")->check(CLI::Range(1, 10000));
  c->add_option("--batch", t.batch, "Batch size (default 16)")->check(CLI::Range(1, 4096));
  c->add_option("--lr", t.lr, "Peak learning rate of the one-cycle schedule (default 1e-3)")
      ->check(CLI::Range(1e-9, 1.0));
  c->add_option("--weight-decay", t.weight_decay, "AdamW weight decay (default 0.1)")->check(CLI::Range(0.0, 10.0));
  c->add_option("--warmup", t.warmup, "Share of steps spent warming up (default 0.05)")->check(CLI::Range(0.0, 0.99));
  c->add_option("--clip", t.clip, "Gradient-norm clip (default 0.3)")->check(CLI::Range(1e-6, 1e6));
  c->add_option("--w-route", t.w_route, "Loss weight of SmoothL1(route) (default 1)")->check(CLI::Range(0.0, 1e6));
  c->add_option("--w-speed", t.w_speed, "Loss weight of SmoothL1(speed) (default 1)")->check(CLI::Range(0.0, 1e6));
  c->add_option("--smooth-l1-beta", t.smooth_l1_beta,
                "SmoothL1's beta in m for route and speed: quadratic below, linear above (default 1, torch's)")
      ->check(CLI::Range(1e-4, 100.0));
  c->add_option("--seed", t.seed, "Seed: initial weights, split, sampling, augmentation (default 1)");
  c->add_option("--val-fraction", t.val_fraction,
                 "Share of routes held out (default 0.1; a dataset file's own split is used unless --resplit)")
      ->check(CLI::Range(0.0, 0.95));
  c->add_flag("--resplit", o.resplit, "Ignore a dataset file's split: hold out routes by key hash (--seed, --val-fraction)");
  c->add_option("--max-samples", t.max_samples, "Use at most this many samples of the stage's kinds (0: all)")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  c->add_option("--epoch-samples", t.epoch_samples, "Weighted draws per epoch (0: the number of training samples)")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  c->add_option("--val-max", t.val_max, "Validate on at most this many samples per epoch (default 2000)")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  c->add_option("--fold", o.fold,
                 "K/N: leave the training routes of cross-fitting fold K of N out of training (dataset files only; "
                 "for `dataset build --stage1-folds`)");
  c->add_flag("--no-augment", o.no_augment, "No image augmentation");
  c->add_flag("--resume", t.resume, "Continue the run in --out from its last completed epoch");
  c->add_option("--stop-after-epoch", t.stop_after_epoch, "Stop after this epoch (continue later with --resume)")
      ->check(CLI::Range(1, 10000));
  c->add_option("--log-every", t.log_every, "Progress line every N steps (0: none; default 50)")
      ->check(CLI::Range(0, 1000000));
  c->add_option("--provenance", o.provenance,
                "A JSON object (or a file holding one) recorded in every checkpoint's manifest under \"provenance\", "
                "beside the exact command, the code version and the data's digest (models build passes the recipe "
                "and its step)");
}

// The exact command line of this process (argv, from /proc/self/cmdline).
nlohmann::json command_line() {
  std::ifstream f("/proc/self/cmdline", std::ios::binary);
  std::string all((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  nlohmann::json argv = nlohmann::json::array();
  size_t at = 0;
  while (at < all.size()) {
    size_t end = all.find('\0', at);
    if (end == std::string::npos) end = all.size();
    argv.push_back(all.substr(at, end - at));
    at = end + 1;
  }
  return argv;
}

// --provenance: inline JSON (starts with '{') or a file holding a JSON object.
Result<nlohmann::json> read_provenance(const std::string& arg) {
  std::string text = arg;
  if (arg.find_first_not_of(" \t") == std::string::npos || arg[arg.find_first_not_of(" \t")] != '{') {
    std::ifstream f(arg);
    if (!f) return Status::error("--provenance " + arg + ": neither a JSON object nor a readable file");
    text.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  }
  try {
    nlohmann::json j = nlohmann::json::parse(text);
    if (!j.is_object()) return Status::error("--provenance " + arg + ": expected a JSON object");
    return j;
  } catch (const std::exception& e) {
    std::string m = e.what();
    return Status::error("--provenance " + arg + ": not valid JSON (" + m.substr(0, m.find('\n')) + ")");
  }
}

}  // namespace

std::vector<int64_t> checkpoint_split(const criticdrive::SampleSource& data, const std::function<bool(int64_t)>& val_of,
                                      const nlohmann::json& manifest, const std::string& which, double val_fraction,
                                      int64_t seed, std::string* described) {
  const nlohmann::json split = manifest.value("split", nlohmann::json::object());
  const double fraction = val_fraction >= 0 ? val_fraction : split.value("val_fraction", 0.1);
  const uint64_t s = seed >= 0 ? static_cast<uint64_t>(seed) : split.value("seed", uint64_t{1});
  // A dataset file's own split unless the checkpoint was trained on another one (or overridden).
  const bool use_file = val_of && val_fraction < 0 && seed < 0 &&
                        (split.empty() || split.value("by", std::string()).rfind("dataset file", 0) == 0);
  std::vector<int64_t> idx;
  if (which == "all") {
    for (int64_t i = 0; i < data.size(); ++i) idx.push_back(i);
    *described = "all";
  } else if (use_file) {
    for (int64_t i = 0; i < data.size(); ++i)
      if (val_of(i) == (which == "val")) idx.push_back(i);
    *described = which + " (the dataset file's split)";
  } else {
    auto r = train::split_by_route(data, fraction, s);
    idx = which == "val" ? r.val : r.train;
    *described = fmt::format("{} (routes by key, seed {}, fraction {})", which, s, fraction);
  }
  return idx;
}

namespace {

void run_train(TrainCli& o) {
  o.opt.augment.enabled = !o.no_augment;
  o.opt.tty = ::isatty(::fileno(stderr)) != 0;
  if (o.opt.stage == train::Stage::Stage2) {
    if (o.mix != "base" && o.mix != "full") return fail(kExitBadInput, "--mix: expected base or full, got '" + o.mix + "'");
    o.opt.mix = o.mix == "base" ? train::Mix::Base : train::Mix::Full;
    if (o.critic != "language" && o.critic != "implicit")
      return fail(kExitBadInput, "--critic: expected language or implicit, got '" + o.critic + "'");
    o.opt.implicit_critic = o.critic == "implicit";
    const std::string& reads = o.opt.refine_reads;
    if (!reads.empty() && reads != "all" && reads != "decisions")
      return fail(kExitBadInput, "--refine-reads: expected all or decisions, got '" + reads + "'");
    if (!reads.empty() && o.opt.implicit_critic)
      return fail(kExitBadInput, "--refine-reads needs stage2 with the language critic");
    if (o.opt.speed_history != -1 && o.opt.speed_history != 0 && o.opt.speed_history != 2)
      return fail(kExitBadInput, fmt::format("--speed-history: expected 0 or 2, got {}", o.opt.speed_history));
    std::error_code ec;
    if (!fs::is_regular_file(o.opt.init, ec)) return fail(kExitBadInput, "--init " + o.opt.init + ": no such file");
  }
  nlohmann::json info;
  std::function<bool(int64_t)> file_split;
  std::function<int(int64_t, int)> file_fold;
  int fold_k = -1, fold_n = 0;
  if (!o.fold.empty()) {
    char tail = 0;
    if (std::sscanf(o.fold.c_str(), "%d/%d%c", &fold_k, &fold_n, &tail) != 2 || fold_n < 2 || fold_k < 0 ||
        fold_k >= fold_n)
      return fail(kExitBadInput, "--fold " + o.fold + ": expected K/N with N >= 2 and 0 <= K < N");
  }
  nlohmann::json prov = nlohmann::json::object();
  if (!o.provenance.empty()) {
    auto p = read_provenance(o.provenance);
    if (!p) return fail(kExitBadInput, p.message());
    prov = std::move(*p);
  }
  auto src = open_train_data(o.data, &info, &file_split, &file_fold);
  if (!src) return fail(kExitBadInput, src.message());
  if (o.data.rfind("synthetic:", 0) != 0) {  // the data's content digest (core/hash.h)
    auto d = file_digest(o.data);
    if (!d) return fail(kExitBadInput, "--data " + d.message());
    info["digest"] = *d;
  }
  prov["command"] = command_line();
  prov["code_version"] = std::string(version()) + " (" + git_version() + ")";
  o.opt.provenance = std::move(prov);
  if (fold_n > 0) {
    if (!file_fold) return fail(kExitBadInput, "--fold: needs a dataset file as --data (" + o.data + " is not one)");
    o.opt.held_out = [file_fold, fold_k, fold_n](int64_t i) { return file_fold(i, fold_n) == fold_k; };
    o.opt.held_out_name = fmt::format("fold {}/{} (dataset::fold_of of the route unit)", fold_k, fold_n);
  }
  if (file_split && !o.resplit) {
    o.opt.val_of = file_split;
    o.opt.split_name = "dataset file (/samples/split, by route unit)";
  }
  auto r = train::run_training(o.opt, **src, info, &std::cerr);
  if (!r) return fail(kExitFailed, r.message());
  if (r->epochs.empty()) {
    std::cout << fmt::format("{}: nothing to do, {} already has all {} epochs ({})\n", train::to_string(o.opt.stage),
                             o.opt.out_dir, o.opt.epochs, r->last_checkpoint);
    return;
  }
  const auto& last = r->epochs.back();
  std::cout << fmt::format("{}: epochs {}..{} done; last checkpoint {}; val {}\n", train::to_string(o.opt.stage),
                           r->first_epoch, r->last_epoch, r->last_checkpoint, last.val.dump());
}

}  // namespace

void add_train_commands(CLI::App& app) {
  auto* tr = app.add_subcommand("train", "Train the CriticVLA engine (Stage-1, Stage-2) or write a fresh checkpoint");
  tr->require_subcommand(1);

  auto o1 = std::make_shared<TrainCli>();
  o1->opt.stage = train::Stage::Stage1;
  auto* s1 = tr->add_subcommand("stage1", "Stage-1 on the expert (GT) frames: SmoothL1 on route and speed points");
  add_common(s1, *o1);
  s1->add_option("--config", o1->opt.config, "Architecture override key=value (repeatable), e.g. d_model=96");
  s1->callback([o1] { run_train(*o1); });

  auto o2 = std::make_shared<TrainCli>();
  o2->opt.stage = train::Stage::Stage2;
  auto* s2 = tr->add_subcommand("stage2", "Stage-2 (critic weights only) on CriticDrive samples: CE(critique) + "
                                          "SmoothL1 on the refined route and speed");
  add_common(s2, *o2);
  s2->add_option("--init", o2->opt.init, "The Stage-1 checkpoint to start from")->required();
  s2->add_option("--mix", o2->mix, "base (MGS + 15% GT) or full ((MGS + GT) and EPAS 1:1; default)");
  s2->add_option("--critic", o2->critic,
                 "language (default: critique then refinement) or implicit (the same refinement without language, "
                 "the paper's implicit-critic ablation; run it with agent.mode=implicit)");
  s2->add_option("--gen-critique-share", o2->opt.gen_critique_share,
                 "Share of samples whose refinement reads the model's own generated critique instead of the "
                 "annotator's (default 0; the language loss always targets the annotator's)")
      ->check(CLI::Range(0.0, 1.0));
  s2->add_option("--refine-reads", o2->opt.refine_reads,
                 "all (the paper: the refinement attends to the whole critique) or decisions (only up to its first "
                 "number: the risks and reduce/increase/maintain); default: the --init checkpoint's");
  s2->add_option("--vision-lora-rank", o2->opt.vision_lora_rank,
                 "Give the critic its own view of the image: LoRA of this rank on the vision encoder's convolutions "
                 "too (0: it reads Stage-1's visual tokens; default: the --init checkpoint's)")
      ->check(CLI::Range(0, 64));
  s2->add_option("--speed-history", o2->opt.speed_history,
                 "2: the critic also reads the ego's speed 0.25 s and 0.5 s ago (0: one frame, as Stage-1; "
                 "default: the --init checkpoint's)");
  s2->add_option("--train-only", o2->opt.train_only,
                 "Train only the critic parameters whose names start with one of these comma-separated prefixes, "
                 "e.g. motion_adaptor (default: the whole critic)")
      ->delimiter(',');
  s2->add_option("--w-lang", o2->opt.w_lang, "Loss weight of the critique cross-entropy (default 1)")
      ->check(CLI::Range(0.0, 1e6));
  s2->callback([o2] { run_train(*o2); });

  struct InitOpts {
    std::string out;
    std::vector<std::string> config;
    uint64_t seed = 1;
  };
  add_train_polish_command(*tr);
  auto oi = std::make_shared<InitOpts>();
  auto* in = tr->add_subcommand("init", "Write a freshly initialised (untrained) checkpoint, stage \"init\" (smoke tests)");
  in->add_option("--out", oi->out, "Checkpoint file to write")->required();
  in->add_option("--config", oi->config, "Architecture override key=value (repeatable)");
  in->add_option("--seed", oi->seed, "Seed of the weights (default 1)");
  in->callback([oi] {
    model::ModelConfig cfg;
    for (const auto& kv : oi->config) {
      auto eq = kv.find('=');
      if (eq == std::string::npos) return fail(kExitBadInput, "--config '" + kv + "': expected key=value");
      if (auto st = cfg.set(kv.substr(0, eq), kv.substr(eq + 1)); !st) return fail(kExitBadInput, "--config: " + st.message());
    }
    auto e = model::Engine::create(cfg, oi->seed);
    if (!e) return fail(kExitBadInput, e.message());
    model::CheckpointMeta meta;
    meta.stage = "init";
    meta.manifest = {{"note", "freshly initialised weights, not trained"}, {"seed", oi->seed}, {"config", oi->config}};
    if (auto st = e->save(oi->out, meta); !st) return fail(kExitFailed, st.message());
    std::cout << fmt::format("wrote {} (untrained, stage init, {} parameters)\n", oi->out, e->parameter_counts().total());
  });
}

}  // namespace cvla::app
