// `criticvla train polish`: fits a Stage-2 checkpoint's polish adaptor (engine/train/polish.h).
#include <fmt/format.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "apps/commands.h"
#include "apps/train_data.h"
#include "engine/model/engine.h"
#include "engine/train/data_split.h"
#include "engine/train/polish.h"

namespace cvla::app {

namespace fs = std::filesystem;

namespace {

struct PolishCli {
  std::string data, init, out;
  int64_t fit_samples = 60000, val_samples = 3000;
  train::PolishOptions opt;
};

void run_polish(const PolishCli& o) {
  std::error_code ec;
  if (!fs::is_regular_file(o.init, ec)) return fail(kExitBadInput, "--init " + o.init + ": no such file");
  if (fs::exists(o.out + "/last.ckpt", ec))
    return fail(kExitBadInput, "--out " + o.out + ": already holds a checkpoint (last.ckpt); choose another folder");
  model::CheckpointMeta meta;
  auto engine = model::Engine::load(o.init, nullptr, &meta);
  if (!engine) return fail(kExitBadInput, "--init " + o.init + ": " + engine.message());
  if (meta.stage != "stage2")
    return fail(kExitBadInput, fmt::format("--init {}: a polish adaptor needs a Stage-2 checkpoint, this one is stage {}",
                                           o.init, meta.stage));
  if (engine->config().polish_targets != 0)
    return fail(kExitBadInput, fmt::format("--init {}: already has a polish adaptor (polish_targets {})", o.init,
                                           engine->config().polish_targets));
  nlohmann::json info;
  std::function<bool(int64_t)> file_split;
  auto data = open_train_data(o.data, &info, &file_split);
  if (!data) return fail(kExitBadInput, data.message());
  std::string fit_split, val_split;
  auto fit = train::evenly_spaced(checkpoint_split(**data, file_split, meta.manifest, "train", -1, -1, &fit_split),
                                  o.fit_samples);
  std::vector<int64_t> val;
  if (o.val_samples > 0)
    val = train::evenly_spaced(checkpoint_split(**data, file_split, meta.manifest, "val", -1, -1, &val_split),
                               o.val_samples);
  if (fit.empty()) return fail(kExitBadInput, "--data " + o.data + ": no training samples under the checkpoint's split");
  fs::create_directories(o.out, ec);
  if (ec) return fail(kExitBadInput, "--out " + o.out + ": " + ec.message());
  auto rep = train::fit_polish(*engine, **data, fit, val, meta.implicit_critic(), o.opt,
                               [](const std::string& line) { std::cout << line << std::endl; });
  if (!rep) return fail(kExitFailed, rep.message());
  const std::string log_path = o.out + "/polish_log.json";
  {
    std::ofstream log(log_path, std::ios::trunc);
    log << rep->to_json().dump(1) << "\n";
    if (!log) return fail(kExitFailed, "--out " + o.out + ": could not write polish_log.json");
  }
  nlohmann::json polish = {{"init", o.init},       {"data", info},
                           {"options", o.opt.to_json()},
                           {"fit_samples", rep->fit_samples}, {"fit_split", fit_split},
                           {"val_samples", rep->val_samples}, {"val_split", val_split}};
  meta.manifest["polish"] = polish;
  if (!rep->val.empty()) meta.metrics["polish_val"] = rep->val_final.to_json();
  const std::string ckpt = o.out + "/last.ckpt";
  if (Status st = engine->save(ckpt, meta); !st) return fail(kExitFailed, st.message());
  std::cout << fmt::format("polish: {} fit samples ({:.0f} s of critic steps), {} epochs in {:.0f} s -> {} (log {})\n",
                           rep->fit_samples, rep->step_seconds, o.opt.epochs, rep->fit_seconds, ckpt, log_path);
}

}  // namespace

void add_train_polish_command(CLI::App& train) {
  auto o = std::make_shared<PolishCli>();
  auto* c = train.add_subcommand(
      "polish", "Fit a Stage-2 checkpoint's polish adaptor on its critic's own greedy refinements (A* - A1 from A1, A0, "
                "target points, speed, recent speed changes); every other weight kept");
  c->add_option("--data", o->data, "CriticDrive file (.h5), or synthetic:N")->required();
  c->add_option("--init", o->init, "The Stage-2 checkpoint to polish")->required();
  c->add_option("--out", o->out, "Folder for last.ckpt and polish_log.json (must not hold a checkpoint)")->required();
  c->add_option("--targets", o->opt.targets, "Target points the adaptor reads, nearest first (default 4: 5 to 50 m)")
      ->check(CLI::Range(1, model::kMaxPolishTargets));
  c->add_option("--fit-samples", o->fit_samples,
                "Training samples to fit on, evenly spaced under the checkpoint's split (default 60000; 0: all)")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  c->add_option("--val-samples", o->val_samples, "Validation samples reported after each epoch (default 3000; 0: none)")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  c->add_option("--epochs", o->opt.epochs, "Passes over the fit samples (default 30)")->check(CLI::Range(1, 10000));
  c->add_option("--batch", o->opt.batch, "Rows per Adam step (default 200)")->check(CLI::Range(1, 1 << 20));
  c->add_option("--lr", o->opt.lr, "Adam learning rate (default 1e-3)")->check(CLI::Range(1e-9, 1.0));
  c->add_option("--seed", o->opt.seed, "Seed of the adaptor's row order (default 1)");
  c->add_option("--speed-share", o->opt.speed_share,
                "Share of the fitted speed correction the adaptor applies, 0..1 (default 1; the route part is whole)")
      ->check(CLI::Range(0.0, 1.0));
  c->add_option("--loss", o->opt.loss,
                "What each part minimises: mse (mean squared error per coordinate, default) or l2 (mean distance per "
                "point, the metric eval open-loop reports)")
      ->check(CLI::IsMember({"mse", "l2"}));
  c->callback([o] { run_polish(*o); });
}

}  // namespace cvla::app
