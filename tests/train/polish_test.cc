// Fitting the polish adaptor (engine/train/polish.h): it learns what the critic step leaves, on
// the fit samples, moves no other weight, is deterministic in its seed, and refuses bad input.
#include <gtest/gtest.h>

#include "engine/model/engine.h"
#include "engine/model/vla.h"
#include "engine/train/eval.h"
#include "engine/train/polish.h"
#include "engine/train/synthetic_samples.h"
#include "tests/tiny_model.h"

namespace cvla::train {
namespace {

criticdrive::MemorySampleSource synthetic(int n) {
  SyntheticSpec s;
  s.samples = n, s.routes = 6, s.seed = 5, s.width = 64, s.height = 32;
  return criticdrive::MemorySampleSource(synthetic_samples(s));
}

std::vector<int64_t> all_of(const criticdrive::SampleSource& src) {
  std::vector<int64_t> v;
  for (int64_t i = 0; i < src.size(); ++i) v.push_back(i);
  return v;
}

std::map<std::string, torch::Tensor> weights(model::Engine& e) {
  std::map<std::string, torch::Tensor> out;
  for (const auto& p : e.impl().model->named_parameters(true)) out[p.key()] = p.value().detach().clone();
  return out;
}

TEST(Polish, FitLowersTheStepsErrorOnItsSamplesAndMovesNothingElse) {
  auto src = synthetic(48);
  auto e = model::Engine::create(cvla::testing::tiny_model_config(), 3);
  ASSERT_TRUE(e);
  const auto before = weights(*e);
  PolishOptions o;
  o.epochs = 60, o.batch = 16, o.lr = 3e-3;
  const auto idx = all_of(src);
  auto r = fit_polish(*e, src, idx, idx, false, o);
  ASSERT_TRUE(r) << r.message();
  EXPECT_EQ(e->config().polish_targets, 4);
  EXPECT_EQ(r->fit_samples, 48);
  ASSERT_EQ(r->train_loss.size(), 60u);
  EXPECT_LT(r->train_loss.back(), 0.5 * r->train_loss.front());
  const auto& first = r->val.front(), & last = r->val.back();
  EXPECT_EQ(last.n[3], 48);
  EXPECT_GT(last.n[1], 0);  // MGS samples among them
  // On the samples it was fitted to: below what the step gave, in route and speed, by a margin.
  EXPECT_LT(last.route[3], 0.7 * last.a1_route[3]) << last.to_json().dump();
  EXPECT_LT(last.speed[3], 0.8 * last.a1_speed[3]) << last.to_json().dump();
  EXPECT_EQ(first.a1_route[3], last.a1_route[3]);  // the step itself does not change
  int compared = 0;
  for (const auto& p : e->impl().model->named_parameters(true)) {
    if (p.key().rfind("critic.polish_", 0) == 0) continue;
    ASSERT_TRUE(before.count(p.key())) << p.key();
    EXPECT_TRUE(torch::equal(p.value(), before.at(p.key()))) << p.key();
    ++compared;
  }
  EXPECT_GT(compared, 20);

  // Deterministic: the same options and seed give the same adaptor; another seed another one.
  auto again = model::Engine::create(cvla::testing::tiny_model_config(), 3), other = model::Engine::create(cvla::testing::tiny_model_config(), 3);
  ASSERT_TRUE(again && other);
  ASSERT_TRUE(fit_polish(*again, src, idx, {}, false, o));
  PolishOptions o2 = o;
  o2.seed = 2;
  ASSERT_TRUE(fit_polish(*other, src, idx, {}, false, o2));
  const auto w = weights(*e), wa = weights(*again), wo = weights(*other);
  bool differs = false;
  for (const auto& [k, t] : w)
    if (k.rfind("critic.polish_", 0) == 0) {
      EXPECT_TRUE(torch::equal(t, wa.at(k))) << k;
      differs = differs || !torch::equal(t, wo.at(k));
    }
  EXPECT_TRUE(differs);
}

// --loss l2: each part minimises the mean distance per point (what eval reports) instead of the
// mean squared error; it too lowers the step's error on its samples, and it is another fit.
TEST(Polish, TheL2LossFitsTheReportedDistance) {
  auto src = synthetic(48);
  const auto idx = all_of(src);
  auto e = model::Engine::create(cvla::testing::tiny_model_config(), 3), m = model::Engine::create(cvla::testing::tiny_model_config(), 3);
  ASSERT_TRUE(e && m);
  PolishOptions o;
  o.epochs = 60, o.batch = 16, o.lr = 3e-3;
  ASSERT_TRUE(fit_polish(*m, src, idx, {}, false, o));
  o.loss = "l2";
  auto r = fit_polish(*e, src, idx, idx, false, o);
  ASSERT_TRUE(r) << r.message();
  EXPECT_EQ(r->to_json()["epochs"][0].count("train_loss"), 1u);
  EXPECT_LT(r->train_loss.back(), 0.7 * r->train_loss.front());
  const auto& last = r->val.back();
  EXPECT_LT(last.route[3], 0.7 * last.a1_route[3]) << last.to_json().dump();
  EXPECT_LT(last.speed[3], 0.8 * last.a1_speed[3]) << last.to_json().dump();
  const auto w = weights(*e), wm = weights(*m);
  bool differs = false;
  for (const auto& [k, t] : w)
    if (k.rfind("critic.polish_", 0) == 0) differs = differs || !torch::equal(t, wm.at(k));
  EXPECT_TRUE(differs);
  EXPECT_EQ(o.to_json()["loss"], "l2");
}

// --speed-share S: the same fit, then the speed part's correction scaled by S; the route part whole.
TEST(Polish, SpeedShareScalesOnlyTheSpeedCorrection) {
  auto src = synthetic(24);
  const auto idx = all_of(src);
  PolishOptions o;
  o.epochs = 3, o.batch = 8;
  auto whole = model::Engine::create(cvla::testing::tiny_model_config(), 3), half = model::Engine::create(cvla::testing::tiny_model_config(), 3);
  ASSERT_TRUE(whole && half);
  ASSERT_TRUE(fit_polish(*whole, src, idx, {}, false, o));
  o.speed_share = 0.5;
  auto r = fit_polish(*half, src, idx, idx, false, o);
  ASSERT_TRUE(r) << r.message();
  const auto w = weights(*whole), h = weights(*half);
  for (const auto& [k, t] : w) {
    if (k.rfind("critic.polish_speed.l2.", 0) == 0) {
      EXPECT_TRUE(torch::allclose(h.at(k), 0.5 * t)) << k;
      EXPECT_GT(t.abs().sum().item<double>(), 0.0) << k;
    } else {
      EXPECT_TRUE(torch::equal(h.at(k), t)) << k;
    }
  }
  EXPECT_EQ(r->val_final.route[3], r->val.back().route[3]);  // the route part is whole
  EXPECT_NE(r->val_final.speed[3], r->val.back().speed[3]);
  o.speed_share = 1.5;
  auto e = model::Engine::create(cvla::testing::tiny_model_config(), 3);
  EXPECT_EQ(fit_polish(*e, src, idx, {}, false, o).message(), "polish: speed_share must be in 0..1, got 1.5");
}

// drop_polish: the model without its adaptor steps exactly as the polished one with polish=off.
TEST(Polish, DropPolishGivesTheUnpolishedStep) {
  auto src = synthetic(12);
  const auto idx = all_of(src);
  auto e = model::Engine::create(cvla::testing::tiny_model_config(), 3);
  ASSERT_TRUE(e);
  const int64_t plain = e->parameter_counts().total();
  PolishOptions o;
  o.epochs = 2, o.batch = 4;
  ASSERT_TRUE(fit_polish(*e, src, idx, {}, false, o));
  criticdrive::TrainSample smp;
  ASSERT_TRUE(src.read(1, &smp));
  const SensorFrame f = sensor_frame_of(smp);
  model::EngineSettings on, off;
  on.polish = model::PolishMode::On;
  off.polish = model::PolishMode::Off;
  auto polished = e->infer(f, on), unpolished = e->infer(f, off);
  ASSERT_TRUE(polished && unpolished);
  ASSERT_TRUE(e->impl().drop_polish());
  EXPECT_EQ(e->config().polish_targets, 0);
  EXPECT_EQ(e->parameter_counts().total(), plain);
  auto dropped = e->infer(f, {});
  ASSERT_TRUE(dropped);
  double moved = 0, same = 0;
  for (int i = 0; i < kSpeedPoints; ++i) {
    moved += (polished->refined[0].speed[i] - dropped->refined[0].speed[i]).norm();
    same += (unpolished->refined[0].speed[i] - dropped->refined[0].speed[i]).norm();
  }
  EXPECT_GT(moved, 0.0);
  EXPECT_EQ(same, 0.0);
  EXPECT_TRUE(e->impl().drop_polish());  // nothing to do
}

TEST(Polish, RefusesABadFit) {
  auto src = synthetic(12);
  const auto idx = all_of(src);
  auto e = model::Engine::create(cvla::testing::tiny_model_config(), 3);
  ASSERT_TRUE(e);
  PolishOptions o;
  o.epochs = 1;
  o.targets = 0;
  EXPECT_EQ(fit_polish(*e, src, idx, {}, false, o).message(), "polish: targets must be in 1..4, got 0");
  o.targets = 2;
  o.loss = "l1";
  EXPECT_EQ(fit_polish(*e, src, idx, {}, false, o).message(), "polish: loss must be mse or l2, got 'l1'");
  o.loss = "mse";
  EXPECT_EQ(fit_polish(*e, src, {}, {}, false, o).message(), "polish: no samples to fit on");
  auto bad = fit_polish(*e, src, {99}, {}, false, o);
  ASSERT_FALSE(bad);
  EXPECT_EQ(bad.message().rfind("polish: sample 99", 0), 0u) << bad.message();
  EXPECT_EQ(e->config().polish_targets, 2);  // grown before the failing step: a failed fit is not to be saved
  auto e2 = model::Engine::create(cvla::testing::tiny_model_config(), 3);
  ASSERT_TRUE(e2);
  ASSERT_TRUE(fit_polish(*e2, src, idx, {}, false, o));
  EXPECT_EQ(fit_polish(*e2, src, idx, {}, false, o).message(),
            "polish: the model already has a polish adaptor (polish_targets 2)");
}

}  // namespace
}  // namespace cvla::train
