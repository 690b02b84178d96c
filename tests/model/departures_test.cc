// Departures from the paper's method (engine/model/departures.h): none for the paper's config and
// training options; one line per method option, training option, data choice or Stage-1 option
// away from the paper's; the paper's own ablation rows are named apart, not as departures.
#include "engine/model/departures.h"

#include <gtest/gtest.h>

using namespace cvla::model;
using nlohmann::json;

namespace {

json paper_options() {
  return {{"stage", "stage2"},   {"epochs", 13},      {"batch", 16},        {"lr", 0.001},
          {"weight_decay", 0.1}, {"betas", {0.9, 0.999}}, {"warmup", 0.05}, {"clip", 0.3},
          {"loss_weights", {{"lang", 1.0}, {"route", 1.0}, {"speed", 1.0}}}, {"seed", 1},
          {"epoch_samples", 40000}, {"mix", "full"}, {"refine_reads", "all"}};
}

CheckpointMeta paper_meta() {
  CheckpointMeta m;
  m.stage = "stage2";
  m.manifest = {{"train_options", paper_options()},
                {"dataset", {{"attributes", {{"epas_per_frame", 10}}}}},
                {"init", {{"manifest", {{"train_options", {{"stage", "stage1"}, {"epochs", 13}, {"clip", 0.3}}}}}}}};
  m.metrics = {{"epoch", 13}};
  return m;
}

bool has(const std::vector<std::string>& v, const std::string& prefix) {
  for (const auto& s : v)
    if (s.rfind(prefix, 0) == 0) return true;
  return false;
}

}  // namespace

TEST(Departures, ThePapersMethodHasNone) {
  EXPECT_TRUE(departures(ModelConfig(), paper_meta()).empty());
  EXPECT_TRUE(paper_ablations(paper_meta()).empty());
  // Our compact architecture's sizes are scale, not method.
  ModelConfig small;
  small.d_model = 32, small.n_heads = 2, small.lora_rank = 4;
  EXPECT_TRUE(departures(small, paper_meta()).empty());
  EXPECT_TRUE(settings_departures(EngineSettings()).empty());
}

TEST(Departures, EachMethodOptionOffThePapersIsOneLine) {
  ModelConfig c;
  c.refine_reads = "decisions";
  auto d = departures(c, paper_meta());
  ASSERT_EQ(d.size(), 1u);
  EXPECT_EQ(d[0], "refine_reads=decisions (paper: all (the refinement reads the whole critique))");
  c = ModelConfig();
  c.polish_targets = 4;
  EXPECT_TRUE(has(departures(c, paper_meta()), "polish_targets=4 (paper: 0"));
  c = ModelConfig();
  c.speed_history = 2;
  EXPECT_TRUE(has(departures(c, paper_meta()), "speed_history=2"));
  c = ModelConfig();
  c.vision_lora_rank = 8;
  EXPECT_TRUE(has(departures(c, paper_meta()), "vision_lora_rank=8"));
  c.refine_reads = "decisions";
  EXPECT_EQ(departures(c, paper_meta()).size(), 2u);
}

TEST(Departures, TrainingDataAndStage1OptionsOffThePapers) {
  auto with = [](const char* key, const json& v) {
    CheckpointMeta m = paper_meta();
    m.manifest["train_options"][key] = v;
    return departures(ModelConfig(), m);
  };
  EXPECT_TRUE(has(with("gen_critique_share", 0.5), "gen_critique_share=0.5"));
  EXPECT_TRUE(has(with("train_only", json::array({"motion_adaptor"})), "train_only="));
  EXPECT_TRUE(has(with("clip", 1.0), "clip=1.0 (paper: 0.3)"));
  EXPECT_TRUE(has(with("epochs", 6), "epochs=6 (paper: 13)"));
  EXPECT_TRUE(has(with("warmup", 0.1), "warmup=0.1"));
  EXPECT_TRUE(has(with("smooth_l1_beta", 0.5), "smooth_l1_beta=0.5"));
  EXPECT_TRUE(has(with("held_out", "fold 0/2"), "held_out="));
  EXPECT_TRUE(has(with("betas", json::array({0.9, 0.99})), "betas="));
  EXPECT_TRUE(with("gen_critique_share", 0.0).empty());  // the paper's value is not a departure
  // The learning rate, batch and epoch size are the recipe's scale: not departures.
  EXPECT_TRUE(with("lr", 3e-5).empty());
  EXPECT_TRUE(with("batch", 64).empty());
  EXPECT_TRUE(with("epoch_samples", 960000).empty());
  CheckpointMeta m = paper_meta();
  m.manifest["train_options"]["loss_weights"]["lang"] = 2.0;
  EXPECT_TRUE(has(departures(ModelConfig(), m), "loss_weights.lang=2.0"));
  m = paper_meta();
  m.manifest["dataset"]["attributes"]["epas_per_frame"] = 4;
  EXPECT_TRUE(has(departures(ModelConfig(), m), "dataset.epas_per_frame=4 (paper: 10)"));
  m = paper_meta();
  m.manifest["init"]["manifest"]["train_options"]["held_out"] = "fold 1/2";  // a cross-fitted Stage-1
  EXPECT_TRUE(has(departures(ModelConfig(), m), "stage1.held_out="));
  m = paper_meta();
  m.stage = "init";
  EXPECT_TRUE(has(departures(ModelConfig(), m), "stage=init"));
}

TEST(Departures, ThePapersAblationRowsAreNamedNotDepartures) {
  CheckpointMeta m = paper_meta();
  m.manifest["train_options"]["mix"] = "base";
  EXPECT_TRUE(departures(ModelConfig(), m).empty());
  EXPECT_EQ(paper_ablations(m), std::vector<std::string>{"mix=base (Table 2: Base CriticDrive)"});
  m.manifest["train_options"]["critic"] = "implicit";
  EXPECT_EQ(paper_ablations(m).size(), 2u);
  m = paper_meta();
  m.metrics = {{"epoch", 5}};
  EXPECT_EQ(paper_ablations(m), std::vector<std::string>{"epoch=5 of 13 (the critic-epochs ablation)"});
  m.stage = "stage1";
  EXPECT_TRUE(paper_ablations(m).empty());
}

TEST(Departures, InferenceSettingsOffThePapers) {
  EngineSettings s;
  s.gate_on_risk = true;
  s.speed_merge = SpeedMerge::Slower;
  s.route_merge = RouteMerge::Flagged;
  s.expect_beams = 8;
  s.risk_margin = 1.0;
  s.action_margin = 0.5;
  auto d = settings_departures(s);
  EXPECT_EQ(d.size(), 6u);
  EXPECT_TRUE(has(d, "gate=risk"));
  EXPECT_TRUE(has(d, "expect_beams=8"));
  EngineSettings ablation;  // the paper's own knobs
  ablation.refine_steps = 3;
  ablation.noise_sigma = 0.5;
  ablation.mode = CriticMode::None;
  EXPECT_TRUE(settings_departures(ablation).empty());
}
