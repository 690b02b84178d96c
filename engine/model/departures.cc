#include "engine/model/departures.h"

#include <fmt/format.h>

namespace cvla::model {

namespace {

using nlohmann::json;

std::string text(const json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); }

// The paper's value of each method option ModelConfig::to_json writes only off its default.
std::string paper_value_of(const std::string& key) {
  if (key == "refine_reads") return "all (the refinement reads the whole critique)";
  if (key == "polish_targets") return "0 (no adaptor after the critic step)";
  if (key == "speed_history") return "0 (one frame, as Stage-1)";
  if (key == "vision_lora_rank") return "0 (the critic reads Stage-1's visual tokens)";
  return "its default (absent)";
}

// The trainer's options (manifest["train_options"]) against the paper's; `prefix` names whose.
void training_departures(const json& t, const std::string& prefix, std::vector<std::string>* out) {
  if (!t.is_object()) return;
  auto add = [&](const std::string& key, const json& v, const std::string& paper) {
    out->push_back(fmt::format("{}{}={} (paper: {})", prefix, key, text(v), paper));
  };
  auto num = [&](const char* key, double paper, const std::string& shown) {
    if (t.contains(key) && t[key].is_number() && t[key].get<double>() != paper) add(key, t[key], shown);
  };
  num("weight_decay", 0.1, "0.1");
  num("warmup", 0.05, "0.05");
  num("clip", 0.3, "0.3");
  num("epochs", 13, "13");
  num("smooth_l1_beta", 1.0, "1");
  num("gen_critique_share", 0.0, "0, the refinement reads the annotator's critique in training");
  if (t.contains("betas") && t["betas"] != json::array({0.9, 0.999})) add("betas", t["betas"], "[0.9,0.999]");
  if (t.contains("loss_weights") && t["loss_weights"].is_object())
    for (const char* k : {"lang", "route", "speed"})
      if (t["loss_weights"].value(k, 1.0) != 1.0) add(std::string("loss_weights.") + k, t["loss_weights"][k], "1");
  if (t.contains("train_only")) add("train_only", t["train_only"], "the whole critic");
  if (t.contains("held_out")) add("held_out", t["held_out"], "none (no cross-fitting fold)");
}

}  // namespace

std::vector<std::string> departures(const ModelConfig& config, const CheckpointMeta& meta) {
  std::vector<std::string> out;
  if (meta.stage == "init") out.push_back("stage=init (paper: trained weights)");
  // Method options: the keys to_json writes beyond a default config's.
  const json base = ModelConfig().to_json(), now = config.to_json();
  for (const auto& [k, v] : now.items())
    if (!base.contains(k)) out.push_back(fmt::format("{}={} (paper: {})", k, text(v), paper_value_of(k)));
  const json& m = meta.manifest;
  if (!m.is_object()) return out;
  training_departures(m.value("train_options", json::object()), "", &out);
  const json attrs = m.value("dataset", json::object()).value("attributes", json::object());
  if (attrs.is_object() && attrs.contains("epas_per_frame") && attrs["epas_per_frame"].is_number() &&
      attrs["epas_per_frame"].get<int>() != 10)
    out.push_back(fmt::format("dataset.epas_per_frame={} (paper: 10)", attrs["epas_per_frame"].dump()));
  if (meta.stage == "stage2") {
    const json init = m.value("init", json::object());
    if (init.is_object())
      training_departures(init.value("manifest", json::object()).value("train_options", json::object()), "stage1.",
                          &out);
  }
  return out;
}

std::vector<std::string> paper_ablations(const CheckpointMeta& meta) {
  std::vector<std::string> out;
  if (meta.stage != "stage2") return out;
  const json t = meta.manifest.is_object() ? meta.manifest.value("train_options", json::object()) : json::object();
  if (t.value("mix", std::string("full")) == "base") out.push_back("mix=base (Table 2: Base CriticDrive)");
  if (meta.implicit_critic()) out.push_back("critic=implicit (Table 2: implicit critic)");
  const int epochs = t.value("epochs", 13);
  const int epoch = meta.metrics.is_object() ? meta.metrics.value("epoch", epochs) : epochs;
  if (epoch < epochs) out.push_back(fmt::format("epoch={} of {} (the critic-epochs ablation)", epoch, epochs));
  return out;
}

std::vector<std::string> settings_departures(const EngineSettings& s) {
  std::vector<std::string> out;
  if (s.gate_on_risk) out.push_back("gate=risk (paper: off, the critic always refines)");
  if (s.risk_margin != 0) out.push_back(fmt::format("risk_margin={} (paper: 0, greedy)", s.risk_margin));
  if (s.action_margin != 0) out.push_back(fmt::format("action_margin={} (paper: 0, greedy)", s.action_margin));
  if (s.speed_merge == SpeedMerge::Slower) out.push_back("speed_merge=slower (paper: refined)");
  if (s.speed_merge == SpeedMerge::Input) out.push_back("speed_merge=input (paper: refined)");
  if (s.route_merge == RouteMerge::Flagged) out.push_back("route_merge=flagged (paper: refined)");
  if (s.route_merge == RouteMerge::Input) out.push_back("route_merge=input (paper: refined)");
  if (s.expect_beams != 0) out.push_back(fmt::format("expect_beams={} (paper: 0, the greedy critique)", s.expect_beams));
  return out;
}

}  // namespace cvla::model
