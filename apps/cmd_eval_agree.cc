// criticvla eval agree: the lean backend against the libtorch reference on dataset samples (the
// share of identical critiques, the largest plan difference); engine/model/lean/agree.h.
#include <fmt/format.h>

#include <filesystem>
#include <iostream>
#include <memory>

#include "apps/commands.h"
#include "apps/train_data.h"
#include "engine/model/engine.h"
#include "engine/model/lean/agree.h"
#include "engine/train/data_split.h"

namespace cvla::app {

void add_eval_agree_command(CLI::App& eval) {
  struct Opts {
    std::string data, model, split = "val";
    int64_t samples = 2000;
    int steps = 1;
    bool json = false;
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = eval.add_subcommand("agree", "Both backends (lean, torch) on the same samples: the share of identical "
                                           "critiques and the largest plan difference");
  cmd->add_option("--data", o->data, "CriticDrive file (.h5), or synthetic:N")->required();
  cmd->add_option("--model", o->model, "Checkpoint")->required();
  cmd->add_option("--samples", o->samples, "At most this many samples of the split, evenly spaced (0: all; default 2000)")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  cmd->add_option("--split", o->split, "val (default), train or all: the route split recorded in the checkpoint");
  cmd->add_option("--steps", o->steps, "Critic steps per sample (default 1)")->check(CLI::Range(1, 16));
  cmd->add_flag("--json", o->json, "Print the report as JSON");
  cmd->callback([o] {
    if (o->split != "val" && o->split != "train" && o->split != "all")
      return fail(kExitBadInput, "--split: expected val, train or all, got '" + o->split + "'");
    std::error_code ec;
    if (!std::filesystem::is_regular_file(o->model, ec)) return fail(kExitBadInput, "--model " + o->model + ": no such file");
    model::CheckpointMeta meta;
    auto engine = model::Engine::load(o->model, nullptr, &meta);
    if (!engine) return fail(kExitBadInput, engine.message());
    if (Status st = engine->prepare(model::Backend::Lean); !st) return fail(kExitBadInput, st.message());
    model::EngineSettings s;
    s.refine_steps = o->steps;
    s.mode = meta.stage != "stage2" ? model::CriticMode::None
             : meta.implicit_critic() ? model::CriticMode::Implicit
                                      : model::CriticMode::Language;
    nlohmann::json info;
    std::function<bool(int64_t)> file_split;
    auto data = open_train_data(o->data, &info, &file_split);
    if (!data) return fail(kExitBadInput, data.message());
    std::string split_text;
    std::vector<int64_t> idx = checkpoint_split(**data, file_split, meta.manifest, o->split, -1, -1, &split_text);
    idx = train::evenly_spaced(idx, o->samples);
    if (idx.empty()) return fail(kExitBadInput, fmt::format("--split {}: no samples in {}", o->split, o->data));
    auto rep = model::lean::agreement(*engine, **data, idx, s);
    if (!rep) return fail(kExitFailed, rep.message());
    if (o->json) {
      nlohmann::json j = rep->to_json();
      j["model"] = o->model, j["data"] = o->data, j["split"] = split_text, j["mode"] = model::to_string(s.mode);
      j["steps"] = o->steps;
      std::cout << j.dump(2) << std::endl;
    } else {
      std::cout << fmt::format("eval agree: {} on {} ({}), mode {}, {} step(s); torch vs lean\n", o->model, o->data,
                               split_text, model::to_string(s.mode), o->steps)
                << rep->to_text();
    }
  });
}

}  // namespace cvla::app
