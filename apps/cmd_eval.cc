// criticvla eval open-loop: waypoint errors of Stage-1 and of the refinement, and the critique's
// risk precision / recall against the annotator, on a CriticDrive file (engine/train/eval.h).
#include <fmt/format.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <regex>

#include "apps/commands.h"
#include "apps/train_data.h"
#include "engine/model/engine.h"
#include "engine/train/data_split.h"
#include "engine/train/eval.h"

namespace cvla::app {

namespace {

nlohmann::json plan_json(const Plan& p) {
  nlohmann::json route = nlohmann::json::array(), speed = nlohmann::json::array();
  for (const Vec2& v : p.route) route.push_back({v.x(), v.y()});
  for (const Vec2& v : p.speed) speed.push_back({v.x(), v.y()});
  return {{"route", route}, {"speed", speed}};
}

// One line of `eval open-loop --dump`.
nlohmann::json sample_eval_json(const train::SampleEval& e, bool critic) {
  static const char* kinds[3] = {"gt", "mgs", "epas"};
  nlohmann::json j = {{"index", e.index},
                      {"route_key", e.route_key},
                      {"step", e.step},
                      {"kind", kinds[static_cast<int>(e.kind)]},
                      {"expert", plan_json(e.expert)},
                      {"stage1", plan_json(e.stage1)},
                      {"input", plan_json(e.input)},
                      {"annotator_critique", e.annotator_critique}};
  if (critic) {
    j["refined"] = plan_json(e.refined);
    if (!e.critique.empty()) j["critique"] = e.critique, j["oracle"] = plan_json(e.oracle);
  }
  return j;
}

}  // namespace

void add_eval_agree_command(CLI::App& eval);  // apps/cmd_eval_agree.cc

void add_eval_commands(CLI::App& app) {
  auto* ev = app.add_subcommand("eval", "Evaluate checkpoints");
  ev->require_subcommand(1);
  struct Opts {
    std::string data, model, split = "val", decode = "constrained", gate = "off", speed_merge = "refined",
        route_merge = "refined", polish = "off", route_keys, dump;
    int64_t max_samples = 0;
    int expect_beams = 0;
    double risk_margin = 0.0, action_margin = 0.0;
    double val_fraction = -1;
    int64_t seed = -1;
    bool json = false;
  };
  auto o = std::make_shared<Opts>();
  auto* ol = ev->add_subcommand("open-loop", "Route / speed waypoint L2 errors (Stage-1 A0, refined A1) on GT, MGS and "
                                             "EPAS samples; critique risk precision / recall; well-formed share");
  ol->add_option("--data", o->data, "CriticDrive file (.h5), or synthetic:N")->required();
  ol->add_option("--model", o->model, "Checkpoint to evaluate")->required();
  ol->add_option("--split", o->split, "val (default), train or all: the route split recorded in the checkpoint");
  ol->add_option("--max-samples", o->max_samples, "Evaluate at most this many samples, evenly spaced (0: all)")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  ol->add_option("--decode", o->decode, "Critique decoding: constrained (default) or free");
  ol->add_option("--gate", o->gate, "off (default) or risk: keep A0 when the critique flags no risk");
  ol->add_option("--speed-merge", o->speed_merge,
                 "refined (default), slower (keep the input's speed points where the refined ones are faster) or input "
                 "(always keep them: refine the route only)");
  ol->add_option("--route-merge", o->route_merge,
                 "refined (default), flagged (keep the input's route unless the critique flags a direction risk) or input "
                 "(always keep it: refine the speed only)");
  ol->add_option("--polish", o->polish,
                 "off (default: the paper has none), on, route or speed: end the step with the model's polish adaptor "
                 "(when it has one), or only its route or speed part");
  ol->add_option("--risk-margin", o->risk_margin, "A risk is flagged only when True's logit exceeds False's by this (default 0)")
      ->check(CLI::Range(0.0, 100.0));
  ol->add_option("--action-margin", o->action_margin,
                 "Reduce / increase speed is chosen only when its logit exceeds maintain's by this (default 0)")
      ->check(CLI::Range(0.0, 100.0));
  ol->add_option("--expect-beams", o->expect_beams,
                 "Refine on the K most probable decision prefixes and average them by probability (default 0: "
                 "the greedy critique; needs refine_reads = decisions)")
      ->check(CLI::Range(0, model::kMaxExpectBeams));
  ol->add_option("--val-fraction", o->val_fraction, "Override the checkpoint's split fraction")->check(CLI::Range(0.0, 0.95));
  ol->add_option("--seed", o->seed, "Override the checkpoint's split seed")->check(CLI::Range(int64_t{0}, INT64_MAX));
  ol->add_option("--route-keys", o->route_keys,
                 "Only samples whose route key matches this regex (ECMAScript, searched), e.g. '/seed[0-9]+/' for "
                 "the shards another driver made (their keys carry a variant)");
  ol->add_option("--dump", o->dump,
                 "Also write every sample's plans and critiques here, one JSON object per line (written to "
                 "PATH.tmp, renamed when the evaluation is complete)");
  ol->add_flag("--json", o->json, "Print the report as JSON");
  ol->callback([o] {
    if (o->split != "val" && o->split != "train" && o->split != "all")
      return fail(kExitBadInput, "--split: expected val, train or all, got '" + o->split + "'");
    auto settings = model::EngineSettings::from_map({{"decode", o->decode},
                                                     {"gate", o->gate},
                                                     {"speed_merge", o->speed_merge},
                                                     {"route_merge", o->route_merge},
                                                     {"polish", o->polish},
                                                     {"risk_margin", fmt::format("{}", o->risk_margin)},
                                                     {"action_margin", fmt::format("{}", o->action_margin)},
                                                     {"expect_beams", std::to_string(o->expect_beams)}});
    if (!settings) {  // "setting route_merge=X: expected ..." -> "--route-merge X: expected ..."
      std::string m = settings.message();
      if (const size_t eq = m.find('='); m.rfind("setting ", 0) == 0 && eq != std::string::npos) {
        std::string key = m.substr(8, eq - 8);
        std::replace(key.begin(), key.end(), '_', '-');
        m = "--" + key + " " + m.substr(eq + 1);
      }
      return fail(kExitBadInput, m);
    }
    std::error_code ec;
    if (!std::filesystem::is_regular_file(o->model, ec)) return fail(kExitBadInput, "--model " + o->model + ": no such file");
    model::CheckpointMeta meta;
    auto engine = model::Engine::load(o->model, nullptr, &meta);
    if (!engine) return fail(kExitBadInput, engine.message());
    // An implicit critic is evaluated on its own path (no critique); the risk gate reads a critique.
    if (meta.implicit_critic()) {
      if (settings->gate_on_risk)
        return fail(kExitBadInput, "--gate " + o->gate + ": " + o->model + " has an implicit critic, which writes no critique");
      settings->mode = model::CriticMode::Implicit;
    }
    if (meta.stage == "stage2")
      if (Status st = settings->check_for(engine->config()); !st) return fail(kExitBadInput, o->model + ": " + st.message());
    std::optional<std::regex> keys;
    if (!o->route_keys.empty()) {
      try {
        keys.emplace(o->route_keys, std::regex::ECMAScript);
      } catch (const std::regex_error& e) {
        return fail(kExitBadInput, "--route-keys '" + o->route_keys + "': not a regular expression (" + e.what() + ")");
      }
    }
    nlohmann::json info;
    std::function<bool(int64_t)> file_split;
    auto data = open_train_data(o->data, &info, &file_split);
    if (!data) return fail(kExitBadInput, data.message());
    std::string split_text;
    std::vector<int64_t> idx =
        checkpoint_split(**data, file_split, meta.manifest, o->split, o->val_fraction, o->seed, &split_text);
    if (keys) {
      std::vector<int64_t> kept;
      for (int64_t i : idx)
        if (std::regex_search((*data)->route_key(i), *keys)) kept.push_back(i);
      if (kept.empty())
        return fail(kExitBadInput, fmt::format("--route-keys '{}': no {} sample's route key matches", o->route_keys, o->split));
      idx = std::move(kept);
    }
    idx = train::evenly_spaced(idx, o->max_samples);
    if (idx.empty()) return fail(kExitBadInput, fmt::format("--split {}: no samples in {}", o->split, o->data));
    const bool critic = meta.stage == "stage2";
    std::ofstream dump;
    const std::string dump_tmp = o->dump + ".tmp";
    if (!o->dump.empty()) {
      dump.open(dump_tmp, std::ios::trunc);
      if (!dump) return fail(kExitBadInput, "--dump " + o->dump + ": cannot write " + dump_tmp);
    }
    train::SampleSink sink;
    if (dump.is_open())
      sink = [&dump, critic](const train::SampleEval& e) { dump << sample_eval_json(e, critic).dump() << "\n"; };
    auto rep = train::evaluate_open_loop(*engine, **data, idx, critic, *settings, sink);
    if (dump.is_open()) {
      dump.close();
      if (!rep) std::remove(dump_tmp.c_str());
      else if (!dump || std::rename(dump_tmp.c_str(), o->dump.c_str()) != 0)
        return fail(kExitFailed, "--dump " + o->dump + ": could not write it");
    }
    if (!rep) return fail(kExitFailed, rep.message());
    rep->model_path = o->model;
    rep->model_stage = meta.stage;
    rep->data = o->data;
    rep->split = split_text;
    if (keys) rep->split += fmt::format(", route keys matching '{}'", o->route_keys);
    if (o->json)
      std::cout << rep->to_json().dump(2) << std::endl;
    else
      std::cout << rep->to_text();
  });
  add_eval_agree_command(*ev);
}

}  // namespace cvla::app
