// The trainer: split, weighted sampling, tiny overfits of both stages, resume == uninterrupted,
// Stage-2 leaves Stage-1 alone, the open-loop eval. Small architecture, one core, no timing asserts.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <optional>
#include <functional>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "engine/criticdrive/critic.h"
#include "engine/criticdrive/synthetic.h"
#include "engine/model/engine.h"
#include "engine/model/tokenizer.h"
#include "engine/model/vla.h"
#include "engine/train/critique_parse.h"
#include "engine/train/data_split.h"
#include "engine/train/eval.h"
#include "engine/train/polish.h"
#include "engine/train/synthetic_samples.h"
#include "engine/train/trainer.h"

namespace cvla::train {
namespace {

namespace fs = std::filesystem;
using criticdrive::MemorySampleSource;
using criticdrive::TrainSample;

// The small architecture of tests/model (seconds on one core).
std::vector<std::string> small_config() {
  return {"image_height=32", "image_width=64", "conv_channels=8,16", "d_model=32", "n_heads=2", "n_layers=2",
          "d_ff=64", "state_hidden=32", "head_hidden=32", "lora_rank=4", "lora_alpha=8", "enc_hidden1=32",
          "enc_hidden2=64", "adaptor_hidden=32"};
}

std::string fresh_dir(const std::string& name) {
  std::string d = testing::TempDir() + "/cvla_train_" + name + "_" + std::to_string(::getpid());
  fs::remove_all(d);
  return d;
}

std::vector<TrainSample> samples(int n, int routes, bool all_kinds, uint64_t seed = 3) {
  SyntheticSpec s;
  s.samples = n, s.routes = routes, s.all_kinds = all_kinds, s.seed = seed;
  s.width = 64, s.height = 32;
  return synthetic_samples(s);
}

TrainOptions base_options(Stage stage, const std::string& dir) {
  TrainOptions o;
  o.stage = stage;
  o.out_dir = dir;
  o.config = stage == Stage::Stage1 ? small_config() : std::vector<std::string>{};
  o.batch = 8;
  o.lr = 3e-3;
  o.seed = 5;
  o.log_every = 0;
  o.val_fraction = 0.0;
  return o;
}

std::vector<nlohmann::json> read_log(const std::string& path) {
  std::vector<nlohmann::json> out;
  std::ifstream f(path);
  std::string line;
  while (std::getline(f, line))
    if (!line.empty()) out.push_back(nlohmann::json::parse(line));
  return out;
}

// Every tensor of two checkpoints, bitwise; `prefix` limits the comparison ("" = all).
void expect_same_tensors(const std::string& a, const std::string& b, const std::string& prefix, bool equal) {
  auto ea = model::Engine::load(a), eb = model::Engine::load(b);
  ASSERT_TRUE(ea) << ea.message();
  ASSERT_TRUE(eb) << eb.message();
  auto pa = ea->impl().model->named_parameters(true), pb = eb->impl().model->named_parameters(true);
  ASSERT_EQ(pa.size(), pb.size());
  int compared = 0, same = 0;
  for (const auto& p : pa) {
    if (p.key().rfind(prefix, 0) != 0) continue;
    ++compared;
    same += torch::equal(p.value(), pb[p.key()]);
    if (equal) {
      EXPECT_TRUE(torch::equal(p.value(), pb[p.key()])) << p.key();
    }
  }
  EXPECT_GT(compared, 0);
  if (!equal) {
    EXPECT_LT(same, compared) << "no tensor under '" << prefix << "' changed";
  }
}

// ------------------------------------------------------------------------------------ split

TEST(Split, NoRouteOnBothSidesDeterministicAndKindIndependent) {
  auto s = samples(300, 60, true);
  MemorySampleSource src(s);
  auto a = split_by_route(src, 0.2, 7), b = split_by_route(src, 0.2, 7);
  EXPECT_EQ(a.train, b.train);
  EXPECT_EQ(a.val, b.val);
  std::set<std::string> tr, va;
  for (auto i : a.train) tr.insert(src.route_key(i));
  for (auto i : a.val) va.insert(src.route_key(i));
  for (const auto& r : va) EXPECT_EQ(tr.count(r), 0u) << r << " is on both sides";
  EXPECT_EQ(a.train.size() + a.val.size(), s.size());
  EXPECT_EQ(tr.size() + va.size(), 60u);
  EXPECT_GT(va.size(), 3u);
  EXPECT_LT(va.size(), 25u);
  // The same routes are held out when only one kind is split (Stage-1 reads GT only).
  auto gt = select_kinds(src, kStage1Shares, 0);
  auto g = split_by_route(src, 0.2, 7, &gt);
  for (auto i : g.val) EXPECT_EQ(va.count(src.route_key(i)), 1u);
  for (auto i : g.train) EXPECT_EQ(tr.count(src.route_key(i)), 1u);
  // Another seed, another split.
  EXPECT_NE(split_by_route(src, 0.2, 8).val_routes, a.val_routes);
  // Few routes: still one on each side.
  MemorySampleSource two(samples(6, 2, false));
  auto t = split_by_route(two, 0.1, 1);
  EXPECT_EQ(t.val_routes.size(), 1u);
  EXPECT_EQ(t.train_routes.size(), 1u);
}

TEST(Sampler, RespectsWeightsAndGroupSharesStatistically) {
  std::vector<TrainSample> v;
  const double w[4] = {1, 2, 4, 8};
  for (int i = 0; i < 8; ++i) {
    TrainSample s;
    s.kind = i < 4 ? criticdrive::SampleKind::GT : criticdrive::SampleKind::MGS;
    s.route_key = "r" + std::to_string(i);
    s.weight = w[i % 4];
    v.push_back(s);
  }
  MemorySampleSource src(v);
  std::vector<int64_t> all = {0, 1, 2, 3, 4, 5, 6, 7};
  auto sm = WeightedSampler::create(src, all, kBaseShares);
  ASSERT_TRUE(sm) << sm.message();
  const int64_t n = 200000;
  auto d = sm->draw_epoch(11, 1, n);
  ASSERT_EQ(static_cast<int64_t>(d.size()), n);
  std::map<int64_t, int64_t> count;
  for (auto i : d) ++count[i];
  for (int i = 0; i < 8; ++i) {
    double p = (i < 4 ? kBaseGtShare : 1 - kBaseGtShare) * w[i % 4] / 15.0;
    double sd = std::sqrt(n * p * (1 - p));
    EXPECT_NEAR(static_cast<double>(count[i]), n * p, 5 * sd) << "sample " << i;
  }
  // Same (seed, epoch) -> same draws; another epoch -> others.
  EXPECT_EQ(sm->draw_epoch(11, 1, 100), std::vector<int64_t>(d.begin(), d.begin() + 100));
  EXPECT_NE(sm->draw_epoch(11, 2, 100), std::vector<int64_t>(d.begin(), d.begin() + 100));
  // A missing group drops out: Full mix without EPAS is the Base shares.
  auto full = WeightedSampler::create(src, all, kFullShares);
  ASSERT_TRUE(full);
  EXPECT_NEAR(full->effective_shares()[0], kBaseGtShare, 1e-12);
  EXPECT_EQ(full->effective_shares()[2], 0.0);
  // Nothing usable: a clear error.
  std::vector<int64_t> gt_only = {0, 1};
  auto none = WeightedSampler::create(src, gt_only, {0.0, 1.0, 0.0});
  ASSERT_FALSE(none);
  EXPECT_EQ(none.message(), "no mgs samples with a positive weight to train on");
}

TEST(OneCycle, WarmsUpThenAnneals) {
  const int64_t total = 1000;
  EXPECT_NEAR(one_cycle_lr(0, total, 1e-3, 0.05), 1e-3 / 25, 1e-12);
  EXPECT_NEAR(one_cycle_lr(49, total, 1e-3, 0.05), 1e-3, 1e-12);
  EXPECT_LT(one_cycle_lr(25, total, 1e-3, 0.05), 1e-3);
  EXPECT_GT(one_cycle_lr(25, total, 1e-3, 0.05), 1e-3 / 25);
  EXPECT_NEAR(one_cycle_lr(999, total, 1e-3, 0.05), 1e-3 / 25 / 1e4, 1e-12);
  for (int64_t s = 50; s < 999; ++s) EXPECT_LE(one_cycle_lr(s + 1, total, 1e-3, 0.05), one_cycle_lr(s, total, 1e-3, 0.05));
}

TEST(ParseCritique, ReadsTheAnnotatorsSixRisks) {
  for (uint64_t seed = 0; seed < 50; ++seed) {
    auto c = criticdrive::annotate(criticdrive::synthetic_frame(seed));
    auto p = parse_critique(c.text);
    ASSERT_TRUE(p) << p.message() << "\n" << c.text;
    for (size_t i = 0; i < 6; ++i) EXPECT_EQ(p->risks[i], c.risks[i]) << c.text;
    EXPECT_EQ(p->longitudinal, c.longitudinal);
    EXPECT_EQ(p->lateral, c.lateral);
  }
  EXPECT_FALSE(parse_critique("risk: collision=True speed=Maybe"));
  EXPECT_EQ(parse_critique("hello").message(), "critique: does not start with 'risk:'");
}

// ------------------------------------------------------------------------------------ training

// Stage-1 (10 epochs x 30 steps of 8, lr 3e-3): the epoch's mean SmoothL1 (route + speed) falls
// below 0.25 and below a fifth of the first epoch's. Stage-2 from that checkpoint (20 epochs x 30
// steps, lr 1e-2, Full mix): critique CE below 0.3, refined SmoothL1 below the first epoch's, every
// Stage-1 tensor bitwise unchanged, critic tensors changed. Then the open-loop eval of the result.
TEST(Trainer, TinyOverfitStage1ThenStage2LeavesStage1Alone) {
  MemorySampleSource src(samples(24, 6, true));
  const std::string d1 = fresh_dir("of1"), d2 = fresh_dir("of2");
  TrainOptions o = base_options(Stage::Stage1, d1);
  o.epochs = 10;
  o.epoch_samples = 240;
  o.augment.enabled = false;
  auto r1 = run_training(o, src, {{"path", "memory"}}, nullptr);
  ASSERT_TRUE(r1) << r1.message();
  ASSERT_EQ(r1->epochs.size(), 10u);
  const double first = r1->epochs.front().loss, last = r1->epochs.back().loss;
  std::printf("stage1 overfit: epoch loss %.4f -> %.4f\n", first, last);
  EXPECT_LT(last, 0.25);
  EXPECT_LT(last, first / 5);
  for (int e = 1; e <= 10; ++e) EXPECT_TRUE(fs::exists(fmt::format("{}/epoch_{:02d}.ckpt", d1, e)));
  EXPECT_TRUE(fs::exists(d1 + "/last.ckpt"));
  auto log = read_log(d1 + "/train_log.jsonl");
  ASSERT_EQ(log.size(), 10u);
  EXPECT_EQ(log[9]["epoch"], 10);
  EXPECT_TRUE(log[9]["train"].contains("route"));
  model::CheckpointMeta meta;
  ASSERT_TRUE(model::Engine::load(d1 + "/last.ckpt", nullptr, &meta));
  EXPECT_EQ(meta.stage, "stage1");
  EXPECT_EQ(meta.manifest["dataset"]["path"], "memory");
  EXPECT_EQ(meta.manifest["samples"]["used"]["gt"], 8);  // GT only: every third sample
  EXPECT_EQ(meta.metrics["epoch"], 10);

  TrainOptions o2 = base_options(Stage::Stage2, d2);
  o2.init = d1 + "/last.ckpt";
  o2.mix = Mix::Full;
  o2.epochs = 20;
  o2.epoch_samples = 240;
  o2.lr = 1e-2;
  o2.augment.enabled = false;
  o2.val_fraction = 0.0;
  auto r2 = run_training(o2, src, {{"path", "memory"}}, nullptr);
  ASSERT_TRUE(r2) << r2.message();
  const auto& f2 = r2->epochs.front();
  const auto& l2 = r2->epochs.back();
  std::printf("stage2 overfit: CE %.4f -> %.4f, route %.4f -> %.4f, speed %.4f -> %.4f\n", f2.lang, l2.lang, f2.route,
              l2.route, f2.speed, l2.speed);
  EXPECT_LT(l2.lang, 0.3);
  EXPECT_LT(l2.route + l2.speed, f2.route + f2.speed);
  expect_same_tensors(o2.init, d2 + "/last.ckpt", "s1.", true);
  expect_same_tensors(o2.init, d2 + "/last.ckpt", "critic.", false);

  // Teacher-forced token accuracy on the training set itself (validate() on train indices).
  TrainOptions o3 = o2;
  o3.out_dir = fresh_dir("of3");
  o3.init = d2 + "/last.ckpt";
  o3.epochs = 1;
  o3.epoch_samples = 1;
  o3.lr = 1e-9;
  o3.val_fraction = 0.34;  // some routes held out: validation over them
  auto r3 = run_training(o3, src, {{"path", "memory"}}, nullptr);
  ASSERT_TRUE(r3) << r3.message();
  std::printf("stage2 val: %s\n", r3->epochs.back().val.dump().c_str());
  EXPECT_GT(r3->epochs.back().val.value("samples", 0), 0);
  EXPECT_TRUE(r3->epochs.back().val.contains("critique_token_acc"));

  // Open-loop eval of the Stage-2 checkpoint on all samples: every section is there.
  auto eng = model::Engine::load(d2 + "/last.ckpt");
  ASSERT_TRUE(eng);
  std::vector<int64_t> idx;
  for (int64_t i = 0; i < src.size(); ++i) idx.push_back(i);
  auto rep = evaluate_open_loop(*eng, src, idx, true, model::EngineSettings{});
  ASSERT_TRUE(rep) << rep.message();
  rep->model_stage = "stage2";
  std::string text = rep->to_text();
  std::printf("%s", text.c_str());
  for (const char* s : {"gt ", "mgs ", "epas ", "all ", "stage1 A0 route", "refined route", "precision", "recall",
                        "collision", "traffic_light", "well-formed critiques: 24 / 24"})
    EXPECT_NE(text.find(s), std::string::npos) << s;
  EXPECT_EQ(rep->kinds[0].n, 8);
  EXPECT_EQ(rep->kinds[3].n, 24);
  EXPECT_EQ(rep->kinds[0].input.route, 0.0);  // GT: A0 = A*
  EXPECT_LT(rep->kinds[3].refined.route, rep->kinds[3].input.route);
  // The refinement reading the annotator's critique (what it was trained on): also measured.
  EXPECT_NE(text.find("annotator-critique A1 route"), std::string::npos);
  EXPECT_GT(rep->kinds[3].oracle.route, 0.0);
  EXPECT_LT(rep->kinds[3].oracle.route, rep->kinds[3].input.route);
  auto j = rep->to_json();
  EXPECT_TRUE(j["waypoint_l2"]["mgs"].contains("refined_with_annotator_critique"));
  EXPECT_TRUE(j["risks"].contains("stop_sign"));
  EXPECT_EQ(j["critiques"]["generated"], 24);
  fs::remove_all(d1), fs::remove_all(d2), fs::remove_all(o3.out_dir);
}

// One Stage-1 epoch of 32 draws into `dir`: a checkpoint for the Stage-2 option tests to start from.
bool train_quick_stage1(const MemorySampleSource& src, const std::string& dir) {
  TrainOptions o = base_options(Stage::Stage1, dir);
  o.epochs = 1;
  o.epoch_samples = 32;
  auto r = run_training(o, src, {{"path", "memory"}}, nullptr);
  EXPECT_TRUE(r) << r.message();
  return static_cast<bool>(r);
}

// --gen-critique-share: the refinement reads the model's own critique for the drawn samples. Two runs
// with the same options give the same weights; the option changes them (vs share 0); the language
// loss still targets the annotator's text; Stage-1 stays untouched; bad values are refused.
TEST(Trainer, GeneratedCritiqueShareIsDeterministicAndChangesTheRefinement) {
  MemorySampleSource src(samples(24, 6, true));
  const std::string d1 = fresh_dir("gc_init");
  ASSERT_TRUE(train_quick_stage1(src, d1));
  auto stage2 = [&](const std::string& name, double share) {
    TrainOptions o2 = base_options(Stage::Stage2, fresh_dir(name));
    o2.init = d1 + "/last.ckpt";
    o2.epochs = 1;
    o2.epoch_samples = 32;
    o2.val_fraction = 0.0;
    o2.gen_critique_share = share;
    auto r = run_training(o2, src, {{"path", "memory"}}, nullptr);
    EXPECT_TRUE(r) << r.message();
    return o2.out_dir;
  };
  const std::string a = stage2("gc_a", 1.0), b = stage2("gc_b", 1.0), z = stage2("gc_z", 0.0);
  expect_same_tensors(a + "/last.ckpt", b + "/last.ckpt", "critic.", true);
  expect_same_tensors(a + "/last.ckpt", z + "/last.ckpt", "critic.", false);
  expect_same_tensors(d1 + "/last.ckpt", a + "/last.ckpt", "s1.", true);
  model::CheckpointMeta meta;
  ASSERT_TRUE(model::Engine::load(a + "/last.ckpt", nullptr, &meta));
  EXPECT_EQ(meta.manifest["train_options"]["gen_critique_share"], 1.0);
  EXPECT_GT(meta.metrics["train"]["lang"].get<double>(), 0.0);
  TrainOptions bad = base_options(Stage::Stage2, fresh_dir("gc_bad"));
  bad.init = d1 + "/last.ckpt";
  bad.gen_critique_share = 1.5;
  auto r = run_training(bad, src, {{"path", "memory"}}, nullptr);
  ASSERT_FALSE(r);
  EXPECT_NE(r.message().find("--gen-critique-share"), std::string::npos) << r.message();
  bad.gen_critique_share = 0.5;
  bad.implicit_critic = true;
  EXPECT_FALSE(run_training(bad, src, {{"path", "memory"}}, nullptr));
  for (const auto& d : {d1, a, b, z, bad.out_dir}) fs::remove_all(d);
}

// A Stage-2 option that grows the critic (`grow` sets it on the options), trained for one short
// epoch from a fresh Stage-1: Stage-1's tensors stay bitwise those of the init and the same
// command twice gives the same weights, the grown ones included. Leaves the result in *out and
// *meta; `dirs` gets the folders to remove.
void train_grown_critic(const MemorySampleSource& src, const std::string& name,
                        const std::function<void(TrainOptions&)>& grow, std::optional<model::Engine>* out,
                        model::CheckpointMeta* meta, std::vector<std::string>* dirs) {
  const std::string d1 = fresh_dir(name + "_init"), d2 = fresh_dir(name + "_s2"), d3 = fresh_dir(name + "_s2b");
  *dirs = {d1, d2, d3};
  ASSERT_TRUE(train_quick_stage1(src, d1));
  TrainOptions o2 = base_options(Stage::Stage2, d2);
  o2.init = d1 + "/last.ckpt";
  o2.epochs = 1;
  o2.epoch_samples = 48;
  o2.val_fraction = 0.0;
  grow(o2);
  auto r = run_training(o2, src, {{"path", "memory"}}, nullptr);
  ASSERT_TRUE(r) << r.message();
  auto e = model::Engine::load(d2 + "/last.ckpt", nullptr, meta);
  ASSERT_TRUE(e) << e.message();
  auto init = model::Engine::load(o2.init);  // fewer tensors: compared by hand
  ASSERT_TRUE(init);
  auto pa = init->impl().model->s1->named_parameters(true), pb = e->impl().model->s1->named_parameters(true);
  for (const auto& p : pa) EXPECT_TRUE(torch::equal(p.value(), pb[p.key()])) << p.key();
  TrainOptions o3 = o2;
  o3.out_dir = d3;
  ASSERT_TRUE(run_training(o3, src, {{"path", "memory"}}, nullptr));
  expect_same_tensors(d2 + "/last.ckpt", d3 + "/last.ckpt", "", true);
  out->emplace(std::move(*e));
}

// --vision-lora-rank: the critic trained with its own view of the image. Stage-1 stays bitwise
// untouched, the conv LoRA learns, the rank is in the checkpoint's config and the manifest; the
// option needs stage2.
TEST(Trainer, VisionLoraTrainsTheCriticsOwnViewAndLeavesStage1Alone) {
  MemorySampleSource src(samples(24, 6, true));
  std::optional<model::Engine> e;
  model::CheckpointMeta meta;
  std::vector<std::string> dirs;
  train_grown_critic(src, "vl", [](TrainOptions& o) { o.vision_lora_rank = 2; }, &e, &meta, &dirs);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->config().vision_lora_rank, 2);
  EXPECT_EQ(meta.manifest["train_options"]["vision_lora_rank"], 2);
  for (const auto& b : e->impl().model->critic_->conv_B) EXPECT_GT(b.abs().sum().item<double>(), 0.0);
  TrainOptions bad = base_options(Stage::Stage1, fresh_dir("vl_bad"));
  bad.vision_lora_rank = 2;
  auto rb = run_training(bad, src, {{"path", "memory"}}, nullptr);
  ASSERT_FALSE(rb);
  EXPECT_EQ(rb.message(), "--vision-lora-rank needs stage2");
  dirs.push_back(bad.out_dir);
  for (const auto& d : dirs) fs::remove_all(d);
}

// --speed-history 2: the critic trained reading the ego's past speeds. Stage-1 stays bitwise
// untouched, the motion adaptor learns (its last layer leaves zero), the value is in the
// checkpoint's config and the manifest; the option needs stage2 and a value of 0 or 2.
TEST(Trainer, SpeedHistoryTrainsTheMotionAdaptorAndLeavesStage1Alone) {
  MemorySampleSource src(samples(24, 6, true));
  int known = 0;
  for (int64_t i = 0; i < src.size(); ++i) {
    TrainSample s;
    ASSERT_TRUE(src.read(i, &s));
    known += s.past_speed_known[0];
  }
  EXPECT_GT(known, 0);  // the synthetic samples carry a motion history
  std::optional<model::Engine> e;
  model::CheckpointMeta meta;
  std::vector<std::string> dirs;
  train_grown_critic(src, "sh", [](TrainOptions& o) { o.speed_history = 2; }, &e, &meta, &dirs);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->config().speed_history, 2);
  EXPECT_EQ(meta.manifest["train_options"]["speed_history"], 2);
  EXPECT_GT(e->impl().model->critic_->motion_adaptor->layers.back()->weight.abs().sum().item<double>(), 0.0);
  TrainOptions bad = base_options(Stage::Stage1, fresh_dir("sh_bad"));
  bad.speed_history = 2;
  auto rb = run_training(bad, src, {{"path", "memory"}}, nullptr);
  ASSERT_FALSE(rb);
  EXPECT_EQ(rb.message(), "--speed-history needs stage2");
  TrainOptions bad2 = base_options(Stage::Stage2, bad.out_dir);
  bad2.init = dirs[0] + "/last.ckpt";
  bad2.speed_history = 1;
  auto rb2 = run_training(bad2, src, {{"path", "memory"}}, nullptr);
  ASSERT_FALSE(rb2);
  EXPECT_EQ(rb2.message(), "--speed-history: expected 0 or 2, got 1");
  dirs.push_back(bad.out_dir);
  for (const auto& d : dirs) fs::remove_all(d);
}

// --train-only motion_adaptor: a speed-history critic grown from a trained one learns its motion
// adaptor while every other critic weight stays bitwise the --init checkpoint's; the prefixes are
// in the manifest; a prefix that names no parameter, or a Stage-1 run, is refused.
TEST(Trainer, TrainOnlyMovesTheNamedCriticPartsAndNothingElse) {
  MemorySampleSource src(samples(24, 6, true));
  std::optional<model::Engine> first;
  model::CheckpointMeta meta;
  std::vector<std::string> dirs;
  train_grown_critic(src, "to_base", [](TrainOptions&) {}, &first, &meta, &dirs);  // a trained critic
  ASSERT_TRUE(first);
  TrainOptions o = base_options(Stage::Stage2, fresh_dir("to_s2"));
  dirs.push_back(o.out_dir);
  o.init = dirs[1] + "/last.ckpt";
  o.epochs = 1;
  o.epoch_samples = 48;
  o.val_fraction = 0.0;
  o.speed_history = 2;
  o.train_only = {"motion_adaptor"};
  auto r = run_training(o, src, {{"path", "memory"}}, nullptr);
  ASSERT_TRUE(r) << r.message();
  auto e = model::Engine::load(o.out_dir + "/last.ckpt", nullptr, &meta);
  ASSERT_TRUE(e) << e.message();
  EXPECT_EQ(meta.manifest["train_options"]["train_only"], nlohmann::json::array({"motion_adaptor"}));
  auto before = first->impl().model->critic_->named_parameters(true);
  int compared = 0;
  for (const auto& p : e->impl().model->critic_->named_parameters(true)) {
    if (p.key().rfind("motion_adaptor", 0) == 0) continue;
    ASSERT_TRUE(before.contains(p.key())) << p.key();
    EXPECT_TRUE(torch::equal(p.value(), before[p.key()])) << p.key();
    ++compared;
  }
  EXPECT_GT(compared, 10);
  EXPECT_GT(e->impl().model->critic_->motion_adaptor->layers.back()->weight.abs().sum().item<double>(), 0.0);
  for (const auto& p : first->impl().model->s1->named_parameters(true))
    EXPECT_TRUE(torch::equal(p.value(), e->impl().model->s1->named_parameters(true)[p.key()])) << p.key();

  TrainOptions typo = o;
  typo.out_dir = fresh_dir("to_typo");
  dirs.push_back(typo.out_dir);
  typo.train_only = {"motion_adaptor", "moton"};
  auto rt = run_training(typo, src, {{"path", "memory"}}, nullptr);
  ASSERT_FALSE(rt);
  EXPECT_EQ(rt.message().rfind("--train-only 'moton': no critic parameter's name starts with it (its parts: ", 0), 0u)
      << rt.message();
  EXPECT_NE(rt.message().find("motion_adaptor"), std::string::npos) << rt.message();
  TrainOptions s1 = base_options(Stage::Stage1, typo.out_dir);
  s1.train_only = {"motion_adaptor"};
  auto rs = run_training(s1, src, {{"path", "memory"}}, nullptr);
  ASSERT_FALSE(rs);
  EXPECT_EQ(rs.message(), "--train-only needs stage2");
  for (const auto& d : dirs) fs::remove_all(d);
}

// Stage-2 from a polished checkpoint: the adaptor was fitted to the critic being trained, so the
// trained model has none, and the manifest says what was dropped.
TEST(Trainer, Stage2FromAPolishedCheckpointDropsTheStaleAdaptor) {
  MemorySampleSource src(samples(24, 6, true));
  std::optional<model::Engine> first;
  model::CheckpointMeta meta;
  std::vector<std::string> dirs;
  train_grown_critic(src, "pd_base", [](TrainOptions&) {}, &first, &meta, &dirs);
  ASSERT_TRUE(first);
  std::vector<int64_t> idx;
  for (int64_t i = 0; i < src.size(); ++i) idx.push_back(i);
  PolishOptions po;
  po.epochs = 1, po.batch = 8, po.targets = 2;
  ASSERT_TRUE(fit_polish(*first, src, idx, {}, false, po));
  const std::string polished = dirs[1] + "/polished.ckpt";
  ASSERT_TRUE(first->save(polished, meta));
  TrainOptions o = base_options(Stage::Stage2, fresh_dir("pd_s2"));
  dirs.push_back(o.out_dir);
  o.init = polished;
  o.epochs = 1;
  o.epoch_samples = 16;
  o.val_fraction = 0.0;
  auto r = run_training(o, src, {{"path", "memory"}}, nullptr);
  ASSERT_TRUE(r) << r.message();
  auto e = model::Engine::load(o.out_dir + "/last.ckpt", nullptr, &meta);
  ASSERT_TRUE(e) << e.message();
  EXPECT_EQ(e->config().polish_targets, 0);
  EXPECT_EQ(meta.manifest["init"]["polish_dropped"], 2);
  for (const auto& d : dirs) fs::remove_all(d);
}

// Interrupted after epoch 1 of 3 and resumed == 3 epochs in one go: every tensor bitwise, the log.
TEST(Trainer, ResumeEqualsUninterrupted) {
  MemorySampleSource src(samples(30, 6, true));
  for (Stage stage : {Stage::Stage1, Stage::Stage2}) {
    const std::string a = fresh_dir(std::string("ra") + to_string(stage)), b = fresh_dir(std::string("rb") + to_string(stage));
    std::string init;
    if (stage == Stage::Stage2) {
      init = fresh_dir("rinit") + ".ckpt";
      auto cfg = model::ModelConfig{};
      for (const auto& kv : small_config()) ASSERT_TRUE(cfg.set(kv.substr(0, kv.find('=')), kv.substr(kv.find('=') + 1)));
      auto e = model::Engine::create(cfg, 9);
      ASSERT_TRUE(e);
      model::CheckpointMeta m;
      m.stage = "stage1";
      ASSERT_TRUE(e->save(init, m));
    }
    auto opts = [&](const std::string& dir) {
      TrainOptions o = base_options(stage, dir);
      o.init = init;
      o.epochs = 3;
      o.epoch_samples = 40;
      o.val_fraction = 0.2;
      return o;  // augmentation on: its streams must resume too
    };
    TrainOptions oa = opts(a);
    ASSERT_TRUE(run_training(oa, src, {}, nullptr));
    TrainOptions ob = opts(b);
    ob.stop_after_epoch = 1;
    auto first = run_training(ob, src, {}, nullptr);
    ASSERT_TRUE(first) << first.message();
    EXPECT_EQ(first->last_epoch, 1);
    EXPECT_FALSE(fs::exists(b + "/epoch_02.ckpt"));
    ob.stop_after_epoch = 0;
    ob.resume = true;
    auto rest = run_training(ob, src, {}, nullptr);
    ASSERT_TRUE(rest) << rest.message();
    EXPECT_EQ(rest->first_epoch, 2);
    EXPECT_EQ(rest->last_epoch, 3);
    expect_same_tensors(a + "/last.ckpt", b + "/last.ckpt", "", true);
    auto la = read_log(a + "/train_log.jsonl"), lb = read_log(b + "/train_log.jsonl");
    ASSERT_EQ(la.size(), 3u);
    ASSERT_EQ(lb.size(), 3u);
    for (size_t i = 0; i < 3; ++i) {
      EXPECT_EQ(la[i]["train"], lb[i]["train"]) << to_string(stage) << " epoch " << i + 1;
      EXPECT_EQ(la[i]["val"], lb[i]["val"]) << to_string(stage) << " epoch " << i + 1;
    }
    // Resuming a finished run does nothing.
    auto again = run_training(ob, src, {}, nullptr);
    ASSERT_TRUE(again);
    EXPECT_TRUE(again->epochs.empty());
    fs::remove_all(a), fs::remove_all(b);
    if (!init.empty()) fs::remove(init);
  }
}

// Cross-fitting (`train stage1 --fold K/N`): the held-out training routes are left out of
// training, validation is unchanged, and the manifest says so; a resume must hold out the same.
TEST(Trainer, HeldOutRoutesAreLeftOutOfTraining) {
  MemorySampleSource src(samples(24, 6, true));
  std::set<std::string> keys;  // routes with GT samples (what Stage-1 reads)
  for (int64_t i = 0; i < src.size(); ++i)
    if (src.kind(i) == criticdrive::SampleKind::GT) keys.insert(src.route_key(i));
  ASSERT_GE(keys.size(), 2u);
  const std::string dropped = *keys.begin();
  const std::string d = fresh_dir("heldout");
  TrainOptions o = base_options(Stage::Stage1, d);
  o.epochs = 2;
  o.stop_after_epoch = 1;
  o.held_out = [&](int64_t i) { return src.route_key(i) == dropped; };
  o.held_out_name = "one route";
  auto r = run_training(o, src, {}, nullptr);
  ASSERT_TRUE(r) << r.message();
  const auto& m = r->manifest;
  EXPECT_EQ(m["split"]["held_out"], "one route");
  EXPECT_EQ(m["split"]["train_routes"].get<int64_t>(), static_cast<int64_t>(keys.size()) - 1);
  int64_t gt_of_others = 0;
  for (int64_t i = 0; i < src.size(); ++i)
    gt_of_others += src.kind(i) == criticdrive::SampleKind::GT && src.route_key(i) != dropped;
  EXPECT_EQ(m["samples"]["train"]["gt"].get<int64_t>(), gt_of_others);
  // Resuming with another held-out set is refused; holding out everything leaves nothing to train.
  o.resume = true;
  o.stop_after_epoch = 0;
  o.held_out_name = "another route";
  auto other = run_training(o, src, {}, nullptr);
  ASSERT_FALSE(other);
  EXPECT_NE(other.message().find("held_out"), std::string::npos) << other.message();
  TrainOptions all = base_options(Stage::Stage1, fresh_dir("heldout_all"));
  all.held_out = [](int64_t) { return true; };
  all.held_out_name = "all";
  EXPECT_EQ(run_training(all, src, {}, nullptr).message(), "the split leaves no training samples");
  fs::remove_all(d);
}

TEST(Trainer, ClearErrors) {
  MemorySampleSource src(samples(12, 3, true));
  const std::string d = fresh_dir("err");
  TrainOptions o = base_options(Stage::Stage1, d);
  o.epochs = 2;
  o.stop_after_epoch = 1;
  ASSERT_TRUE(run_training(o, src, {}, nullptr));
  // A second run into the same directory.
  o.stop_after_epoch = 0;
  auto again = run_training(o, src, {}, nullptr);
  ASSERT_FALSE(again);
  EXPECT_NE(again.message().find("already holds a training run"), std::string::npos) << again.message();
  // Resume with an option that changes the result.
  o.resume = true;
  o.batch = 4;
  auto changed = run_training(o, src, {}, nullptr);
  ASSERT_FALSE(changed);
  EXPECT_EQ(changed.message(), "--resume: " + d + " was trained with batch 8, not 4");
  // Resume where there is nothing.
  TrainOptions n = base_options(Stage::Stage1, fresh_dir("none"));
  n.resume = true;
  auto nothing = run_training(n, src, {}, nullptr);
  ASSERT_FALSE(nothing);
  EXPECT_NE(nothing.message().find("nothing to resume"), std::string::npos) << nothing.message();
  // Stage-2 needs --init; Stage-1 needs GT samples; a critique the model cannot take.
  TrainOptions s2 = base_options(Stage::Stage2, fresh_dir("s2"));
  EXPECT_EQ(run_training(s2, src, {}, nullptr).message(), "stage2: --init STAGE1_CKPT is required");
  auto v = samples(6, 2, true);
  for (auto& s : v) s.kind = criticdrive::SampleKind::EPAS;
  MemorySampleSource epas(v);
  EXPECT_EQ(run_training(base_options(Stage::Stage1, fresh_dir("nogt")), epas, {}, nullptr).message(),
            "the data has no GT (expert) samples for stage1");
  fs::remove_all(d);
}

}  // namespace
}  // namespace cvla::train
