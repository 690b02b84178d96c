// The libtorch model: shapes, determinism, KV-cache decoding, LoRA, checkpoints, a tiny overfit.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <random>
#include <set>

#include <time.h>

#include "engine/controller.h"
#include "engine/model/engine.h"
#include "engine/model/tokenizer.h"
#include "engine/model/vla.h"
#include "tests/tiny_model.h"

namespace cvla::model {
namespace {

ModelConfig small_config() { return cvla::testing::tiny_model_config(); }

SensorFrame make_frame(uint64_t seed, int width = 256, int height = 128) {
  std::mt19937_64 rng(seed);
  SensorFrame f;
  f.step = static_cast<int>(seed);
  f.front.width = width, f.front.height = height, f.front.channels = 3;
  f.front.data.resize(static_cast<size_t>(width * height * 3));
  for (auto& b : f.front.data) b = static_cast<uint8_t>(rng() & 0xff);
  f.speed = static_cast<double>(rng() % 100) / 10.0;
  f.target_points = {Vec2(20.0 + rng() % 10, static_cast<double>(rng() % 7) - 3.0), Vec2(45, 5)};
  return f;
}

std::string tmp_path(const std::string& name) {
  return ::testing::TempDir() + "/cvla_model_" + name + "_" + std::to_string(::getpid());
}

// Gives LoRA non-zero B so the critic path differs from the plain backbone.
void randomize_lora(Engine& e, double scale = 0.05) {
  torch::NoGradGuard ng;
  torch::manual_seed(11);
  for (auto& l : e.impl().model->critic_->lora)
    for (auto& p : l->named_parameters())
      if (p.key().find("_B") != std::string::npos) p.value().normal_(0.0, scale);
}

// The DeltaAdaptors start at zero (A1 = A0); weights for them, so refinement moves the plan.
void randomize_delta_adaptors(Engine& e) {
  torch::NoGradGuard ng;
  for (auto* mlp : {&e.impl().model->critic_->route_delta, &e.impl().model->critic_->speed_delta})
    for (auto& p : (*mlp)->parameters()) p.normal_(0.0, 0.1);
}

double max_abs_diff(const Plan& a, const Plan& b) {
  double m = 0;
  for (int i = 0; i < kRoutePoints; ++i) m = std::max(m, (a.route[i] - b.route[i]).cwiseAbs().maxCoeff());
  for (int i = 0; i < kSpeedPoints; ++i) m = std::max(m, (a.speed[i] - b.speed[i]).cwiseAbs().maxCoeff());
  return m;
}

bool plans_equal(const Plan& a, const Plan& b) { return max_abs_diff(a, b) == 0.0; }

// Largest coordinate difference of two plan batches.
float max_batch_diff(const PlanBatch& a, const PlanBatch& b) {
  return std::max((a.route - b.route).abs().max().item<float>(), (a.speed - b.speed).abs().max().item<float>());
}

TEST(Model, ShapesOfEveryPass) {
  auto e = Engine::create(small_config(), 1);
  ASSERT_TRUE(e) << e.message();
  auto& m = *e->impl().model;
  const auto& c = e->config();
  SensorFrame f1 = make_frame(1), f2 = make_frame(2);
  auto in = make_frame_batch({&f1, &f2}, c);
  ASSERT_TRUE(in) << in.message();
  EXPECT_EQ(in->image.sizes(), (std::vector<int64_t>{2, 3, 32, 64}));
  EXPECT_LE(in->image.max().item<float>(), 1.0f);
  EXPECT_GE(in->image.min().item<float>(), -1.0f);
  Tensor ctx = m.encode_context(*in);
  EXPECT_EQ(c.visual_tokens(), 2 * 4);
  EXPECT_EQ(ctx.sizes(), (std::vector<int64_t>{2, c.visual_tokens() + c.state_tokens(), 32}));
  PlanBatch a0 = m.stage1(ctx);
  EXPECT_EQ(a0.route.sizes(), (std::vector<int64_t>{2, 20, 2}));
  EXPECT_EQ(a0.speed.sizes(), (std::vector<int64_t>{2, 10, 2}));
  auto tb = make_text_batch({"risk: collision=False speed=False direction=False pedestrian=False stop_sign=False "
                             "traffic_light=False\naction: maintain speed at 5.0 m/s; maintain direction",
                             "risk: collision=True speed=False direction=False pedestrian=False stop_sign=False "
                             "traffic_light=False\naction: maintain speed at 12.5 m/s; collision risk with "
                             "bicycle, proceed with caution and yield"},
                            c);
  ASSERT_TRUE(tb) << tb.message();
  EXPECT_EQ(tb->len[0].item<int64_t>() + 3, tb->len[1].item<int64_t>());
  auto out = m.critic(ctx, a0, &*tb, CriticMode::Language);
  EXPECT_EQ(out.logits.sizes(), (std::vector<int64_t>{2, tb->ids.size(1), c.vocab_size}));
  EXPECT_EQ(out.refined.route.sizes(), a0.route.sizes());
  // A fresh critic is a no-op: the DeltaAdaptors' last layers start at zero.
  EXPECT_TRUE(torch::equal(out.refined.route, a0.route));
  auto imp = m.critic(ctx, a0, nullptr, CriticMode::Implicit);
  EXPECT_FALSE(imp.logits.defined());
  EXPECT_EQ(imp.refined.speed.sizes(), a0.speed.sizes());
  auto losses = critic_loss(out, &*tb, a0);
  EXPECT_GT(losses.lang.item<float>(), 0.0f);
  EXPECT_FLOAT_EQ(losses.route.item<float>(), 0.0f);

  EngineSettings s;
  s.refine_steps = 2;
  auto r = e->infer(f1, s);
  ASSERT_TRUE(r) << r.message();
  EXPECT_EQ(r->refined.size(), 2u);
  EXPECT_EQ(r->critiques.size(), 2u);
  EXPECT_TRUE(r->well_formed[0]);
  EXPECT_TRUE(well_formed(r->critique())) << r->critique();
  EXPECT_GT(r->decode_steps, 10);
  // The Stage-1 route starts as 1 m steps ahead (head bias), so it is ordered along x.
  EXPECT_GT(r->rough.route[19].x(), r->rough.route[0].x());
}

// LossWeights::smooth_l1_beta: per coordinate 0.5 e^2 / beta below beta, |e| - 0.5 beta above,
// averaged; the same for Stage-1's loss and the critic's.
TEST(Model, SmoothL1BetaIsQuadraticBelowItAndLinearAbove) {
  Plan pred, gt;
  for (int i = 0; i < kRoutePoints; ++i) pred.route[static_cast<size_t>(i)] = Vec2(i + 1.0, 0.0), gt.route[static_cast<size_t>(i)] = pred.route[static_cast<size_t>(i)];
  for (int i = 0; i < kSpeedPoints; ++i) pred.speed[static_cast<size_t>(i)] = Vec2(i + 1.0, 0.0), gt.speed[static_cast<size_t>(i)] = pred.speed[static_cast<size_t>(i)];
  pred.route[0].x() += 0.05;  // below beta = 0.1
  pred.route[1].y() -= 0.3;   // above it
  pred.speed[2].x() += 0.09;  // just below
  pred.speed[3].x() -= 0.11;  // just above
  PlanBatch p = make_plan_batch({pred}), g = make_plan_batch({gt});
  LossWeights w;
  w.smooth_l1_beta = 0.1;
  auto l = stage1_loss(p, g, w);
  const double n_route = kRoutePoints * 2, n_speed = kSpeedPoints * 2;
  EXPECT_NEAR(l.route.item<double>(), (0.5 * 0.05 * 0.05 / 0.1 + (0.3 - 0.05)) / n_route, 1e-6);
  EXPECT_NEAR(l.speed.item<double>(), (0.5 * 0.09 * 0.09 / 0.1 + (0.11 - 0.05)) / n_speed, 1e-6);
  auto d = stage1_loss(p, g);  // beta 1: all four quadratic
  EXPECT_NEAR(d.route.item<double>(), 0.5 * (0.05 * 0.05 + 0.3 * 0.3) / n_route, 1e-6);
  CriticForward out;
  out.refined = p;
  auto c = critic_loss(out, nullptr, g, w);
  EXPECT_NEAR(c.route.item<double>(), l.route.item<double>(), 1e-9);
  EXPECT_NEAR(c.speed.item<double>(), l.speed.item<double>(), 1e-9);
}

TEST(Model, FastImageResizeEqualsTheGenericPath) {
  ModelConfig c = small_config();
  for (auto [w, h] : {std::pair{256, 128}, std::pair{64, 32}, std::pair{128, 96}}) {
    SensorFrame f = make_frame(7, w, h);
    auto fast = image_tensor(f.front, c), slow = image_tensor(f.front, c, true);
    ASSERT_TRUE(fast && slow);
    EXPECT_EQ(fast->sizes(), (std::vector<int64_t>{1, 3, 32, 64}));
    EXPECT_LT((*fast - *slow).abs().max().item<float>(), 1e-5f) << w << "x" << h;
  }
}

TEST(Model, DefaultArchitectureRunsAFrame) {
  auto e = Engine::create(ModelConfig{}, 3);
  ASSERT_TRUE(e) << e.message();
  auto counts = e->parameter_counts();
  EXPECT_GT(counts.stage1, 50000);
  EXPECT_GT(counts.critic, counts.lora);
  auto r = e->infer(make_frame(4), EngineSettings{});
  ASSERT_TRUE(r) << r.message();
  EXPECT_EQ(r->refined.size(), 1u);
  EXPECT_TRUE(r->well_formed[0]) << r->critique();
}

TEST(Model, BadInputsAreOneLineErrors) {
  auto e = Engine::create(small_config(), 1);
  ASSERT_TRUE(e);
  SensorFrame f = make_frame(1);
  f.front.data.clear();
  auto r = e->infer(f, EngineSettings{});
  ASSERT_FALSE(r);
  EXPECT_EQ(r.message(), "engine: front image is empty");
  f = make_frame(1);
  f.front.channels = 1;
  EXPECT_FALSE(e->infer(f, EngineSettings{}));
  auto tb = make_text_batch({"risk: nope"}, e->config());
  EXPECT_FALSE(tb);
}

TEST(Model, DeterministicForASeedAndAcrossCalls) {
  auto a = Engine::create(small_config(), 5), b = Engine::create(small_config(), 5),
       c = Engine::create(small_config(), 6);
  ASSERT_TRUE(a && b && c);
  auto pa = a->impl().model->named_parameters(), pb = b->impl().model->named_parameters(),
       pc = c->impl().model->named_parameters();
  bool all_equal = true, any_diff = false;
  for (const auto& p : pa) {
    all_equal = all_equal && torch::equal(p.value(), pb[p.key()]);
    any_diff = any_diff || !torch::equal(p.value(), pc[p.key()]);
  }
  EXPECT_TRUE(all_equal);
  EXPECT_TRUE(any_diff);
  randomize_lora(*a), randomize_lora(*b);
  EngineSettings s;
  s.noise_sigma = 0.3, s.noise_seed = 4;
  SensorFrame f = make_frame(9);
  auto r1 = a->infer(f, s), r2 = a->infer(f, s), r3 = b->infer(f, s);
  ASSERT_TRUE(r1 && r2 && r3);
  for (const auto* r : {&*r2, &*r3}) {
    EXPECT_TRUE(plans_equal(r1->rough, r->rough));
    EXPECT_TRUE(plans_equal(r1->refined[0], r->refined[0]));
    EXPECT_EQ(r1->critique(), r->critique());
  }
  // The noise stream depends on the seed and the frame's step.
  s.noise_seed = 5;
  auto r4 = a->infer(f, s);
  EXPECT_FALSE(plans_equal(r1->refined[0], r4->refined[0]));
  EXPECT_TRUE(plans_equal(r1->rough, r4->rough));
}

// gate=risk: a critique that flags no risk leaves A0 as it is; one that flags a risk refines
// exactly as without the gate. The language head's bias picks which: "False" or "True" wins every
// risk decision.
TEST(Model, RiskGateKeepsA0OnlyWhenNoRiskIsFlagged) {
  auto e = Engine::create(small_config(), 5);
  ASSERT_TRUE(e);
  randomize_lora(*e);
  const int t_true = Tokenizer::get().id("True"), t_false = Tokenizer::get().id("False");
  ASSERT_GE(t_true, 0);
  ASSERT_GE(t_false, 0);
  EngineSettings plain, gated;
  gated.gate_on_risk = true;
  randomize_delta_adaptors(*e);
  SensorFrame f = make_frame(3);
  for (bool flag : {false, true}) {
    {
      torch::NoGradGuard ng;
      auto& b = e->impl().model->critic_->lm_b;
      b[flag ? t_true : t_false] = 100.0;
      b[flag ? t_false : t_true] = -100.0;
    }
    auto a = e->infer(f, plain), g = e->infer(f, gated);
    ASSERT_TRUE(a && g);
    ASSERT_EQ(a->critique(), g->critique());  // the gate does not change what the critic says
    EXPECT_EQ(g->critique().find("=True") != std::string::npos, flag) << g->critique();
    EXPECT_FALSE(plans_equal(a->refined[0], a->rough));
    if (flag) EXPECT_TRUE(plans_equal(g->refined[0], a->refined[0]));
    else EXPECT_TRUE(plans_equal(g->refined[0], g->rough));
  }
}

// speed_merge=slower, the rule: per row, the refined speed points are kept when their desired
// speed is at most the input's (equal included), the input's otherwise; the route is always A1's.
TEST(Model, KeepSlowerSpeedKeepsTheInputsSpeedPointsOnlyWhereTheRefinedAreFaster) {
  auto straight = [](double v, double lateral) {  // constant speed v along x, route offset sideways
    Plan p;
    for (int i = 0; i < kRoutePoints; ++i) p.route[static_cast<size_t>(i)] = Vec2(i + 1.0, lateral);
    for (int i = 0; i < kSpeedPoints; ++i) p.speed[static_cast<size_t>(i)] = Vec2(v * 0.25 * (i + 1), 0.0);
    return p;
  };
  // Rows: refined faster (6 > 5), slower (4 < 5), equal (5 = 5; the 5 m/s profile is exact in float).
  PlanBatch in = make_plan_batch({straight(5, 0), straight(5, 0), straight(5, 0)});
  PlanBatch a1 = make_plan_batch({straight(6, 1), straight(4, 1), straight(5, 1)});
  PlanBatch out = keep_slower_speed(in, a1);
  const double want[] = {5, 4, 5};
  for (int64_t b = 0; b < 3; ++b) {
    Plan p = plan_from(out, b), r = plan_from(a1, b);
    EXPECT_NEAR(plan_desired_speed(p), want[b], 1e-5) << b;
    EXPECT_TRUE(p.route == r.route) << b;  // the refined route either way
  }
  // Only the two endpoints of the desired speed decide: a refined plan slower there but faster
  // later is kept whole.
  Plan late = straight(4, 1);
  late.speed[9] = Vec2(20.0, 0.0);
  PlanBatch kept = keep_slower_speed(make_plan_batch({straight(5, 0)}), make_plan_batch({late}));
  EXPECT_NEAR(plan_from(kept, 0).speed[9].x(), 20.0, 1e-5);
}

// speed_merge=slower in the engine: the driven plan is never faster than Stage-1's, and where
// the refined plan is slower it is exactly the plain refinement.
TEST(Model, SlowerSpeedOnlyNeverDrivesFasterThanStageOne) {
  auto e = Engine::create(small_config(), 5);
  ASSERT_TRUE(e);
  randomize_lora(*e);
  randomize_delta_adaptors(*e);
  EngineSettings plain, slower;
  slower.speed_merge = SpeedMerge::Slower;
  int faster = 0, not_faster = 0;
  for (int step = 0; step < 8; ++step) {
    if (step == 4) {  // the opposite speed deltas: refinement that slows the plan down
      torch::NoGradGuard ng;
      auto& last = e->impl().model->critic_->speed_delta->layers.back();
      last->weight.neg_();
      last->bias.neg_();
    }
    SensorFrame f = make_frame(static_cast<uint64_t>(step));
    auto a = e->infer(f, plain), b = e->infer(f, slower);
    ASSERT_TRUE(a && b);
    EXPECT_EQ(a->critique(), b->critique());
    EXPECT_TRUE(b->refined[0].route == a->refined[0].route);
    EXPECT_LE(plan_desired_speed(b->refined[0]), plan_desired_speed(b->rough) + 1e-9) << step;
    const bool a_faster = plan_desired_speed(a->refined[0]) > plan_desired_speed(a->rough);
    (a_faster ? faster : not_faster) += 1;
    EXPECT_TRUE(b->refined[0].speed == (a_faster ? a->rough.speed : a->refined[0].speed)) << step;
  }
  EXPECT_GT(faster, 0);  // both cases happen on these frames
  EXPECT_GT(not_faster, 0);
}

// route_merge=flagged: the refined route is driven only when the critique flags a direction risk;
// otherwise Stage-1's route, while the speed points are the plain refinement's either way.
TEST(Model, RouteWhenFlaggedKeepsStageOnesRouteUnlessTheCritiqueFlagsDirection) {
  EXPECT_TRUE(critique_flags_direction("risk: collision=False speed=True direction=True pedestrian=False"));
  EXPECT_FALSE(critique_flags_direction("risk: collision=True speed=True direction=False pedestrian=True"));
  EXPECT_FALSE(critique_flags_direction(""));
  auto e = Engine::create(small_config(), 5);
  ASSERT_TRUE(e);
  randomize_lora(*e);
  randomize_delta_adaptors(*e);
  {
    torch::NoGradGuard ng;
    auto& cr = e->impl().model->critic_;
    cr->lm_w.zero_();  // every risk's True leads False by exactly 3
    cr->lm_b[Tokenizer::get().id("True")] = 3.0;
    cr->lm_b[Tokenizer::get().id("False")] = 0.0;
  }
  for (double margin : {0.0, 3.1}) {  // all six flagged, none flagged
    SCOPED_TRACE(margin);
    EngineSettings plain, flagged;
    plain.risk_margin = flagged.risk_margin = margin;
    flagged.route_merge = RouteMerge::Flagged;
    for (uint64_t step : {1, 2}) {
      SensorFrame f = make_frame(step);
      auto a = e->infer(f, plain), b = e->infer(f, flagged);
      ASSERT_TRUE(a && b);
      EXPECT_EQ(a->critique(), b->critique());
      EXPECT_EQ(critique_flags_direction(b->critique()), margin == 0.0) << b->critique();
      EXPECT_FALSE(a->refined[0].route == a->rough.route);  // the refinement does move the route
      EXPECT_TRUE(b->refined[0].route == (margin == 0.0 ? a->refined[0].route : a->rough.route));
      EXPECT_TRUE(b->refined[0].speed == a->refined[0].speed);
    }
  }
}

// speed_merge=input / route_merge=input, the ablations: the step hands on the input's speed points
// (or route points) and the refinement's others, whatever the critique says.
TEST(Model, InputMergesKeepOneHalfOfTheInputAndTheRefinementsOther) {
  auto e = Engine::create(small_config(), 5);
  ASSERT_TRUE(e);
  randomize_lora(*e);
  randomize_delta_adaptors(*e);
  EngineSettings plain, route_only, speed_only;
  route_only.speed_merge = SpeedMerge::Input;
  speed_only.route_merge = RouteMerge::Input;
  for (uint64_t step : {1, 2, 3}) {
    SensorFrame f = make_frame(step);
    auto a = e->infer(f, plain), r = e->infer(f, route_only), v = e->infer(f, speed_only);
    ASSERT_TRUE(a && r && v);
    EXPECT_FALSE(a->refined[0].route == a->rough.route);  // the refinement moves both halves
    EXPECT_FALSE(a->refined[0].speed == a->rough.speed);
    EXPECT_TRUE(r->refined[0].route == a->refined[0].route);
    EXPECT_TRUE(r->refined[0].speed == a->rough.speed);
    EXPECT_TRUE(v->refined[0].route == a->rough.route);
    EXPECT_TRUE(v->refined[0].speed == a->refined[0].speed);
  }
}

// The risk margin: with True's logit ahead of False's by d, a margin below d still flags the
// risks, a margin above d flags none (and the rest of the critique is still well formed).
TEST(Model, RiskMarginFlagsARiskOnlyWhenTrueLeadsByMoreThanIt) {
  auto e = Engine::create(small_config(), 5);
  ASSERT_TRUE(e);
  const int t_true = Tokenizer::get().id("True"), t_false = Tokenizer::get().id("False");
  {
    torch::NoGradGuard ng;
    auto& cr = e->impl().model->critic_;
    cr->lm_w.zero_();  // logits = the bias alone: True leads False by exactly 3
    cr->lm_b[t_true] = 3.0;
    cr->lm_b[t_false] = 0.0;
  }
  SensorFrame f = make_frame(3);
  for (double margin : {0.0, 2.9, 3.1}) {
    EngineSettings s;
    s.risk_margin = margin;
    auto o = e->infer(f, s);
    ASSERT_TRUE(o);
    EXPECT_EQ(o->critique().find("=True") != std::string::npos, margin < 3.0) << margin << ": " << o->critique();
    EXPECT_EQ(o->critique().find("=False") != std::string::npos, margin > 3.0) << margin << ": " << o->critique();
    EXPECT_TRUE(o->well_formed[0]) << margin;
  }
  EXPECT_FALSE(EngineSettings::from_map({{"risk_margin", "-1"}}));
  EXPECT_FALSE(EngineSettings::from_map({{"risk_margin", "x"}}));
  auto ok = EngineSettings::from_map({{"risk_margin", "0.5"}});
  ASSERT_TRUE(ok);
  EXPECT_DOUBLE_EQ(ok->risk_margin, 0.5);
}

TEST(Model, CachedDecodingEqualsUncachedAndTeacherForcing) {
 for (const char* reads : {"all", "decisions"}) {
  SCOPED_TRACE(reads);
  ModelConfig cfg = small_config();
  cfg.refine_reads = reads;
  auto e = Engine::create(cfg, 2);
  ASSERT_TRUE(e);
  randomize_lora(*e, 0.2);
  {  // A non-trivial language head and refinement so decisions and deltas vary.
    torch::NoGradGuard ng;
    auto& cr = e->impl().model->critic_;
    cr->lm_w.normal_(0.0, 1.0);
    cr->route_delta->layers.back()->weight.normal_(0.0, 0.1);
  }
  auto& impl = e->impl();
  auto& m = *impl.model;
  for (bool constrained : {true, false}) {
    for (uint64_t seed : {1, 2, 3}) {
      SensorFrame f = make_frame(seed);
      c10::InferenceMode guard;
      auto in = impl.frame_input(f);
      ASSERT_TRUE(in);
      Tensor ctx = m.encode_context(*in);
      PlanBatch a0 = m.stage1(ctx);
      EngineSettings s;
      s.constrained = constrained;
      DecodeTrace tc, tu;
      std::string text_c, text_u;
      bool wf_c = false, wf_u = false;
      int steps_c = 0, steps_u = 0, tok_c = 0, tok_u = 0;
      s.kv_cache = true;
      PlanBatch rc = impl.critic_step(ctx, a0, s, &text_c, &wf_c, &steps_c, &tok_c, &tc);
      s.kv_cache = false;
      PlanBatch ru = impl.critic_step(ctx, a0, s, &text_u, &wf_u, &steps_u, &tok_u, &tu);
      ASSERT_EQ(tc.ids, tu.ids) << "constrained=" << constrained << " seed=" << seed;
      EXPECT_EQ(text_c, text_u);
      EXPECT_EQ(steps_c, steps_u);
      ASSERT_EQ(tc.logits.size(), tu.logits.size());
      ASSERT_GT(tc.logits.size(), 5u);
      for (size_t i = 0; i < tc.logits.size(); ++i)
        EXPECT_LT((tc.logits[i] - tu.logits[i]).abs().max().item<float>(), 1e-5f) << i;
      EXPECT_LT((rc.route - ru.route).abs().max().item<float>(), 1e-5f);
      EXPECT_LT((rc.speed - ru.speed).abs().max().item<float>(), 1e-5f);
      if (constrained) {
        EXPECT_TRUE(wf_c) << text_c;
      }
      // The batched teacher-forced pass (the training path) agrees with the decoder.
      std::vector<int64_t> ids(tc.ids.begin(), tc.ids.end());
      TextBatch tb{torch::tensor(ids).unsqueeze(0), torch::tensor(std::vector<int64_t>{static_cast<int64_t>(ids.size())})};
      auto tf = m.critic(ctx, a0, &tb, CriticMode::Language);
      for (size_t i = 0; i < tc.logits.size(); ++i) {
        Tensor row = tf.logits[0][tc.decision_pos[i] - 1];
        EXPECT_LT((row - tc.logits[i]).abs().max().item<float>(), 1e-4f) << i;
      }
      EXPECT_LT((tf.refined.route - rc.route).abs().max().item<float>(), 1e-4f);
      EXPECT_LT((tf.refined.speed - rc.speed).abs().max().item<float>(), 1e-4f);
    }
  }
 }
}

TEST(Model, RefineReadsDecisionsHidesTheCritiqueFromItsFirstNumberOn) {
  std::string base = "risk: collision=True speed=True direction=False pedestrian=False stop_sign=False "
                     "traffic_light=False\naction: reduce speed from 7.4 m/s to 3.5 m/s; maintain direction";
  std::string other_numbers = "risk: collision=True speed=True direction=False pedestrian=False stop_sign=False "
                              "traffic_light=False\naction: reduce speed from 9.1 m/s to 0.2 m/s; adjust direction to the left";
  std::string other_risk = "risk: collision=False speed=True direction=False pedestrian=False stop_sign=False "
                           "traffic_light=False\naction: reduce speed from 7.4 m/s to 3.5 m/s; maintain direction";
  std::string other_action = "risk: collision=True speed=True direction=False pedestrian=False stop_sign=False "
                             "traffic_light=False\naction: increase speed from 7.4 m/s to 3.5 m/s; maintain direction";
  for (const char* reads : {"all", "decisions"}) {
    SCOPED_TRACE(reads);
    ModelConfig cfg = small_config();
    cfg.refine_reads = reads;
    auto e = Engine::create(cfg, 4);
    ASSERT_TRUE(e);
    randomize_lora(*e, 0.2);
    torch::NoGradGuard ng;
    auto& m = *e->impl().model;
    m.critic_->route_delta->layers.back()->weight.normal_(0.0, 0.1);
    m.critic_->speed_delta->layers.back()->weight.normal_(0.0, 0.1);
    SensorFrame f = make_frame(5);
    auto in = make_frame_batch({&f}, e->config());
    ASSERT_TRUE(in);
    Tensor ctx = m.encode_context(*in);
    PlanBatch a0 = m.stage1(ctx);
    auto refined = [&](const std::string& text) {
      auto tb = make_text_batch({text}, e->config());
      EXPECT_TRUE(tb) << tb.message();
      return m.critic(ctx, a0, &*tb, CriticMode::Language).refined;
    };
    PlanBatch r = refined(base);
    if (std::string(reads) == "decisions") {
      // Numbers and all after them: unseen (to rounding: the texts differ in length, so the
      // matrix products do too).
      EXPECT_LT(max_batch_diff(r, refined(other_numbers)), 1e-6f);
    } else {
      EXPECT_GT(max_batch_diff(r, refined(other_numbers)), 1e-4f);
    }
    EXPECT_GT(max_batch_diff(r, refined(other_risk)), 1e-4f);    // a risk decision: seen
    EXPECT_GT(max_batch_diff(r, refined(other_action)), 1e-4f);  // reduce vs increase: seen
  }
  std::vector<int> ids = {Tokenizer::kBos};
  auto enc = Tokenizer::get().encode(base);
  ASSERT_TRUE(enc);
  ids.insert(ids.end(), enc->begin(), enc->end());
  ids.push_back(Tokenizer::kEos);
  ModelConfig dc = small_config();
  dc.refine_reads = "decisions";
  const int64_t vis = refine_visible_text(ids, dc);
  EXPECT_EQ(Tokenizer::get().piece(ids[static_cast<size_t>(vis) - 1]), " reduce speed from ");
  EXPECT_EQ(Tokenizer::get().piece(ids[static_cast<size_t>(vis)]), "7");
  EXPECT_EQ(refine_visible_text(ids, small_config()), static_cast<int64_t>(ids.size()));
}

// EngineSettings::expect_beams: the beams are the critique's decision prefixes with their
// probabilities (all 192 of them sum to 1), one beam is the greedy refinement, and the expected
// refinement equals the probability-weighted mean of the teacher-forced refinements (the training
// path) of the same prefixes.
TEST(Model, ExpectedRefinementIsTheProbabilityWeightedMeanOverDecisionPrefixes) {
  ModelConfig cfg = small_config();
  cfg.refine_reads = "decisions";
  auto e = Engine::create(cfg, 6);
  ASSERT_TRUE(e);
  randomize_lora(*e, 0.2);
  randomize_delta_adaptors(*e);
  {
    torch::NoGradGuard ng;
    e->impl().model->critic_->lm_w.normal_(0.0, 0.3);  // decisions neither certain nor uniform
  }
  auto& impl = e->impl();
  auto& m = *impl.model;
  const int digit = Tokenizer::get().id("0");
  for (uint64_t seed : {1, 2, 3}) {
    SCOPED_TRACE(seed);
    SensorFrame f = make_frame(seed);
    c10::InferenceMode guard;
    auto in = impl.frame_input(f);
    ASSERT_TRUE(in);
    Tensor ctx = m.encode_context(*in);
    PlanBatch a0 = m.stage1(ctx);
    EngineSettings greedy;
    DecodeTrace trace;
    std::string text;
    PlanBatch rg = impl.critic_step(ctx, a0, greedy, &text, nullptr, nullptr, nullptr, &trace);

    // The exhaustive beam: every decision prefix once, most probable first, probabilities sum to 1.
    Tensor prefix = m.critic_prefix(ctx, a0, CriticMode::Language);
    const int64_t P = prefix.size(1);
    KVCache cache;
    cache.init(cfg, 1, P + cfg.max_text_tokens + 2 + kRoutePoints + kSpeedPoints);
    (void)m.backbone(impl.merged_weights(), prefix, &cache, causal_mask(P));
    auto all = impl.decision_beams(cache, P, kMaxExpectBeams, cfg.max_text_tokens);
    EXPECT_EQ(cache.len, P);
    ASSERT_EQ(all.size(), 192u);  // 2^6 risk decisions x reduce / increase / maintain
    double total = 0;
    std::set<std::vector<int>> distinct;
    for (size_t i = 0; i < all.size(); ++i) {
      total += std::exp(all[i].logp);
      distinct.insert(all[i].ids);
      if (i) {
        EXPECT_GE(all[i - 1].logp, all[i].logp);
      }
      EXPECT_EQ(refine_visible_text(all[i].ids, cfg), static_cast<int64_t>(all[i].ids.size()));
    }
    EXPECT_NEAR(total, 1.0, 1e-9);
    EXPECT_EQ(distinct.size(), all.size());
    EXPECT_GT(std::exp(all[0].logp), 0.0);
    EXPECT_LT(std::exp(all[0].logp), 0.9);  // the test needs uncertain decisions

    // One beam: the greedy critique's decisions, and the greedy refinement.
    auto one = impl.decision_beams(cache, P, 1, cfg.max_text_tokens);
    ASSERT_EQ(one.size(), 1u);
    const int64_t vis = refine_visible_text(trace.ids, cfg);
    EXPECT_EQ(one[0].ids, std::vector<int>(trace.ids.begin(), trace.ids.begin() + vis));
    EXPECT_EQ(one[0].ids, all[0].ids);
    EngineSettings s1;
    s1.expect_beams = 1;
    std::string text1;
    EXPECT_LT(max_batch_diff(impl.critic_step(ctx, a0, s1, &text1, nullptr, nullptr, nullptr), rg), 1e-5f);
    EXPECT_EQ(text1, text);  // the critique text stays the greedy one

    // K beams: the weighted mean of the teacher-forced refinements of the K best prefixes.
    for (int K : {4, 192}) {
      EngineSettings sk;
      sk.expect_beams = K;
      PlanBatch got = impl.critic_step(ctx, a0, sk, nullptr, nullptr, nullptr, nullptr);
      sk.kv_cache = false;
      EXPECT_LT(max_batch_diff(impl.critic_step(ctx, a0, sk, nullptr, nullptr, nullptr, nullptr), got), 1e-5f) << K;
      double z = 0;
      for (int k = 0; k < K; ++k) z += std::exp(all[static_cast<size_t>(k)].logp);
      PlanBatch want{torch::zeros_like(a0.route), torch::zeros_like(a0.speed)};
      for (int k = 0; k < K; ++k) {
        std::vector<int64_t> ids(all[static_cast<size_t>(k)].ids.begin(), all[static_cast<size_t>(k)].ids.end());
        ids.push_back(digit);  // hidden from the refinement, as is all after it
        ids.push_back(Tokenizer::kEos);
        TextBatch tb{torch::tensor(ids).unsqueeze(0), torch::tensor(std::vector<int64_t>{static_cast<int64_t>(ids.size())})};
        PlanBatch r = m.critic(ctx, a0, &tb, CriticMode::Language).refined;
        const double w = std::exp(all[static_cast<size_t>(k)].logp) / z;
        want.route.add_(r.route, w);
        want.speed.add_(r.speed, w);
      }
      EXPECT_LT(max_batch_diff(got, want), 1e-4f) << K;
      EXPECT_GT(max_batch_diff(got, rg), 1e-4f) << K;  // and it is not the greedy refinement
    }
  }
}

TEST(Model, ExpectBeamsIsCheckedAgainstTheModelAndTheOtherSettings) {
  for (const char* bad : {"-1", "x", "257", "2.5"}) EXPECT_FALSE(EngineSettings::from_map({{"expect_beams", bad}})) << bad;
  auto ok = EngineSettings::from_map({{"expect_beams", "8"}});
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->expect_beams, 8);
  ModelConfig all = small_config(), dec = small_config();
  dec.refine_reads = "decisions";
  EXPECT_TRUE(ok->check_for(dec));
  Status st = ok->check_for(all);
  ASSERT_FALSE(st);
  EXPECT_NE(st.message().find("refine_reads = all"), std::string::npos) << st.message();
  EXPECT_EQ(st.message().find('\n'), std::string::npos);
  EngineSettings with_margin = *ok;
  with_margin.risk_margin = 1.0;
  EXPECT_FALSE(with_margin.check_for(dec));
  EngineSettings stage1 = *ok;
  stage1.mode = CriticMode::None;  // nothing to refine: any model
  EXPECT_TRUE(stage1.check_for(all));
  auto e = Engine::create(all, 3);
  ASSERT_TRUE(e);
  auto r = e->infer(make_frame(1), *ok);
  ASSERT_FALSE(r);
  EXPECT_NE(r.message().find("expect_beams"), std::string::npos) << r.message();
}

TEST(Model, PaddingInABatchChangesNothing) {
  auto e = Engine::create(small_config(), 8);
  ASSERT_TRUE(e);
  randomize_lora(*e, 0.2);
  auto& m = *e->impl().model;
  torch::NoGradGuard ng;
  SensorFrame f1 = make_frame(1), f2 = make_frame(2);
  auto in = make_frame_batch({&f1, &f2}, e->config());
  Tensor ctx = m.encode_context(*in);
  PlanBatch a0 = m.stage1(ctx);
  std::string short_text = "risk: collision=False speed=False direction=False pedestrian=False stop_sign=False "
                           "traffic_light=False\naction: maintain speed at 5.0 m/s; maintain direction";
  std::string long_text = "risk: collision=True speed=True direction=False pedestrian=False stop_sign=False "
                          "traffic_light=False\naction: reduce speed from 12.4 m/s to 3.5 m/s; collision risk with "
                          "vehicle, proceed with caution and yield";
  auto both = make_text_batch({short_text, long_text}, e->config());
  auto alone = make_text_batch({short_text}, e->config());
  auto ob = m.critic(ctx, a0, &*both, CriticMode::Language);
  auto oa = m.critic(ctx.narrow(0, 0, 1), {a0.route.narrow(0, 0, 1), a0.speed.narrow(0, 0, 1)}, &*alone,
                     CriticMode::Language);
  int64_t L = alone->ids.size(1);
  EXPECT_LT((ob.logits[0].narrow(0, 0, L) - oa.logits[0]).abs().max().item<float>(), 1e-5f);
  EXPECT_LT((ob.refined.route[0] - oa.refined.route[0]).abs().max().item<float>(), 1e-5f);
}

TEST(Model, ZeroLoraLeavesStage1UnchangedAndCriticTrainingLeavesItAlone) {
  auto e = Engine::create(small_config(), 3);
  ASSERT_TRUE(e);
  auto& m = *e->impl().model;
  SensorFrame f = make_frame(3);
  auto in = make_frame_batch({&f}, e->config());
  Tensor ctx;
  {
    torch::NoGradGuard ng;
    ctx = m.encode_context(*in);
    PlanBatch plain = m.stage1(ctx, false), with = m.stage1(ctx, true);
    EXPECT_TRUE(torch::equal(plain.route, with.route));
    EXPECT_TRUE(torch::equal(plain.speed, with.speed));
  }
  auto before = e->infer(f, EngineSettings{});
  ASSERT_TRUE(before);
  // Train the critic's parameters only: Stage-1 outputs must not move; the critic's must.
  for (auto& p : m.s1->parameters()) p.set_requires_grad(false);
  std::vector<Tensor> params = m.critic_->parameters();
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(1e-2));
  auto tb = make_text_batch({"risk: collision=False speed=True direction=False pedestrian=False stop_sign=False "
                             "traffic_light=False\naction: increase speed from 1.0 m/s to 5.0 m/s; maintain direction"},
                            e->config());
  PlanBatch gt;
  {
    torch::NoGradGuard ng;
    PlanBatch a0 = m.stage1(ctx);
    gt = {a0.route + 0.5, a0.speed * 1.3};
  }
  for (int i = 0; i < 5; ++i) {
    opt.zero_grad();
    PlanBatch a0;
    {
      torch::NoGradGuard ng;
      a0 = m.stage1(ctx);
    }
    auto l = critic_loss(m.critic(ctx, a0, &*tb, CriticMode::Language), &*tb, gt);
    l.total.backward();
    opt.step();
  }
  auto after = e->infer(f, EngineSettings{});
  ASSERT_TRUE(after);
  EXPECT_TRUE(plans_equal(before->rough, after->rough));
  EXPECT_GT(max_abs_diff(before->refined[0], after->refined[0]), 1e-3);
  {
    torch::NoGradGuard ng;
    PlanBatch plain = m.stage1(ctx, false), with = m.stage1(ctx, true);
    EXPECT_FALSE(torch::equal(plain.route, with.route));  // LoRA is live now
  }
}

// EngineSettings::action_margin: reduce / increase speed only when its logit leads maintain's by
// more than the margin.
TEST(Model, ActionMarginChoosesReduceOnlyWhenItLeadsMaintainByMoreThanIt) {
  auto e = Engine::create(small_config(), 5);
  ASSERT_TRUE(e);
  const auto& tk = Tokenizer::get();
  {
    torch::NoGradGuard ng;
    auto& cr = e->impl().model->critic_;
    cr->lm_w.zero_();  // logits = the bias alone: reduce leads maintain by 2, increase by 1
    cr->lm_b.zero_();
    cr->lm_b[tk.id(" reduce speed from ")] = 2.0;
    cr->lm_b[tk.id(" increase speed from ")] = 1.0;
  }
  SensorFrame f = make_frame(3);
  for (double margin : {0.0, 1.9, 2.1}) {
    EngineSettings s;
    s.action_margin = margin;
    auto o = e->infer(f, s);
    ASSERT_TRUE(o);
    const std::string c = o->critique();
    EXPECT_EQ(c.find("reduce speed from") != std::string::npos, margin < 2.0) << margin << ": " << c;
    EXPECT_EQ(c.find("maintain speed at") != std::string::npos, margin > 2.0) << margin << ": " << c;
    EXPECT_EQ(c.find("increase speed"), std::string::npos) << margin << ": " << c;
    EXPECT_TRUE(o->well_formed[0]) << margin;
  }
  EXPECT_FALSE(EngineSettings::from_map({{"action_margin", "-0.5"}}));
  EXPECT_FALSE(EngineSettings::from_map({{"action_margin", "inf"}}));
  auto ok = EngineSettings::from_map({{"action_margin", "3"}});
  ASSERT_TRUE(ok);
  EXPECT_DOUBLE_EQ(ok->action_margin, 3.0);
  ok->expect_beams = 4;
  ModelConfig dc = small_config();
  dc.refine_reads = "decisions";
  EXPECT_EQ(ok->check_for(dc).message(),
            "expect_beams=4 with action_margin=3: the beams weigh the critic's own probabilities, so a margin does "
            "not apply; set one of them");
}

// The features a speed_history critic reads: the two speed changes, zero where unknown, and flags.
TEST(Model, MotionFeaturesAreTheSpeedChangesWhereKnown) {
  auto f = motion_features(5.0, {4.5, 4.25}, {true, true});
  EXPECT_FLOAT_EQ(f[0], 0.5f);
  EXPECT_FLOAT_EQ(f[1], 0.25f);
  EXPECT_EQ(f[2], 1.f);
  EXPECT_EQ(f[3], 1.f);
  f = motion_features(5.0, {4.5, 4.25}, {true, false});
  EXPECT_FLOAT_EQ(f[0], 0.5f);
  EXPECT_EQ(f[1], 0.f);
  EXPECT_EQ(f[3], 0.f);
  f = motion_features(5.0, {4.5, 4.25}, {false, true});  // the older one alone says nothing
  for (float x : f) EXPECT_EQ(x, 0.f);
}

// ModelConfig::speed_history: grown from a trained model, the critic reads its context exactly as
// before (the motion adaptor's last layer is zero), so every output is unchanged; with weights
// there the critic's speed state token moves with the ego's past speeds and nothing else does,
// Stage-1 never; the checkpoint keeps it, and a model without it is another architecture.
TEST(Model, SpeedHistoryStartsUnchangedAndMovesOnlyTheCriticsSpeedToken) {
  auto e = Engine::create(small_config(), 3);
  ASSERT_TRUE(e);
  randomize_lora(*e);
  randomize_delta_adaptors(*e);
  SensorFrame f = make_frame(9), braking = make_frame(9);
  braking.past_speed = {f.speed + 1.0, f.speed + 2.0};
  braking.past_speed_known = {true, true};
  auto before = e->infer(braking, EngineSettings{});
  ASSERT_TRUE(before) << before.message();
  const ParameterCounts counts = e->parameter_counts();
  ASSERT_TRUE(e->impl().set_speed_history(2));
  EXPECT_EQ(e->config().speed_history, 2);
  const int64_t h = small_config().state_hidden, d = small_config().d_model;
  EXPECT_EQ(e->parameter_counts().critic - counts.critic, (4 * h + h) + (h * h + h) + (h * d + d));
  EXPECT_EQ(e->parameter_counts().stage1, counts.stage1);
  ASSERT_TRUE(e->impl().set_speed_history(2));  // the same: nothing to do
  EXPECT_EQ(e->impl().set_speed_history(0).message(), "the critic already reads a speed history of 2");
  auto after = e->infer(braking, EngineSettings{});
  ASSERT_TRUE(after);
  EXPECT_TRUE(plans_equal(before->refined[0], after->refined[0]));
  EXPECT_EQ(before->critique(), after->critique());

  auto& m = *e->impl().model;
  {
    torch::NoGradGuard ng;
    for (auto& p : m.critic_->motion_adaptor->parameters()) p.normal_(0.0, 0.3);
  }
  auto in = e->impl().frame_input(braking);
  ASSERT_TRUE(in);
  Tensor ctx = m.encode_context(*in);
  Tensor own = m.critic_context(*in, ctx);
  const int64_t n = ctx.size(1);
  EXPECT_TRUE(torch::equal(own.narrow(1, 0, n - 1), ctx.narrow(1, 0, n - 1)));
  EXPECT_FALSE(torch::equal(own.narrow(1, n - 1, 1), ctx.narrow(1, n - 1, 1)));
  auto moved = e->infer(braking, EngineSettings{}), still = e->infer(f, EngineSettings{});
  ASSERT_TRUE(moved && still);
  EXPECT_TRUE(plans_equal(before->rough, moved->rough));  // Stage-1 does not read it
  EXPECT_TRUE(plans_equal(moved->rough, still->rough));
  EXPECT_GT(max_abs_diff(moved->refined[0], still->refined[0]), 0.0);  // the critic does

  std::string path = tmp_path("speedhist");
  ASSERT_TRUE(e->save(path, {}));
  auto l2 = Engine::load(path);
  ASSERT_TRUE(l2) << l2.message();
  EXPECT_EQ(l2->config().speed_history, 2);
  auto again = l2->infer(braking, EngineSettings{});
  ASSERT_TRUE(again);
  EXPECT_TRUE(plans_equal(moved->refined[0], again->refined[0]));
  ModelConfig plain = small_config();
  auto r = Engine::load(path, &plain);
  ASSERT_FALSE(r);
  EXPECT_NE(r.message().find("speed_history 2 vs 0"), std::string::npos) << r.message();
  EXPECT_FALSE(small_config().to_json().contains("speed_history"));  // the paper's layout
  ModelConfig bad = small_config();
  bad.speed_history = 1;
  EXPECT_EQ(bad.finalize().message(), "model config: speed_history must be 0 or 2");
  std::remove(path.c_str());
}

TEST(Model, PolishFeaturesAreTheScaledTargetsTheSpeedAndTheMotion) {
  ModelConfig c = small_config();
  c.polish_targets = 3;
  SensorFrame f;
  f.target_points = {Vec2(5, 1), Vec2(15, -2)};
  f.speed = 8.0;
  f.past_speed = {7.0, 6.5};
  f.past_speed_known = {true, true};
  auto v = polish_features(f, c);
  ASSERT_EQ(v.size(), static_cast<size_t>(polish_frame_inputs(c)));
  ASSERT_EQ(v.size(), 11u);
  const float ts = static_cast<float>(c.target_scale);
  EXPECT_FLOAT_EQ(v[0], 5 * ts);
  EXPECT_FLOAT_EQ(v[1], 1 * ts);
  EXPECT_FLOAT_EQ(v[2], 15 * ts);
  EXPECT_FLOAT_EQ(v[3], -2 * ts);
  EXPECT_FLOAT_EQ(v[4], 15 * ts);  // fewer points than read: the last one repeated
  EXPECT_FLOAT_EQ(v[5], -2 * ts);
  EXPECT_FLOAT_EQ(v[6], static_cast<float>(8.0 * c.speed_scale));
  EXPECT_FLOAT_EQ(v[7], 1.0f);  // motion_features: v - v(-0.25 s), v(-0.25 s) - v(-0.5 s), known flags
  EXPECT_FLOAT_EQ(v[8], 0.5f);
  EXPECT_EQ(v[9], 1.f);
  EXPECT_EQ(v[10], 1.f);
  f.target_points.clear();
  f.past_speed_known = {false, false};
  v = polish_features(f, c);  // none at all: zeros, the speed alone
  for (size_t i = 0; i < v.size(); ++i) EXPECT_EQ(v[i], i == 6 ? static_cast<float>(8.0 * c.speed_scale) : 0.f) << i;
}

// ModelConfig::polish_targets: grown from a trained model a critic step is unchanged (the
// adaptor's last layer is zero); with weights there the refined route and speed move, with the far
// target points too, while the critique and Stage-1 do not; agent.polish=off is the step without
// it; the checkpoint keeps it; a model without it is another architecture; the bounds hold.
TEST(Model, PolishStartsUnchangedAndMovesOnlyTheRefinedPlan) {
  auto e = Engine::create(small_config(), 3);
  ASSERT_TRUE(e);
  randomize_lora(*e);
  randomize_delta_adaptors(*e);
  SensorFrame f = make_frame(9), bend = make_frame(9);
  f.target_points = {Vec2(5, 0), Vec2(15, 0), Vec2(30, 0), Vec2(50, 0)};
  bend.target_points = {Vec2(5, 0), Vec2(15, 0), Vec2(29, 6), Vec2(45, 20)};  // the same first two
  auto before = e->infer(bend, EngineSettings{});
  ASSERT_TRUE(before) << before.message();
  const ParameterCounts counts = e->parameter_counts();
  ASSERT_TRUE(e->impl().set_polish_targets(4));
  EXPECT_EQ(e->config().polish_targets, 4);
  const int64_t h = 2 * small_config().state_hidden, nf = 8 + 5;
  auto mlp = [h](int64_t in, int64_t out) { return (in * h + h) + (h * h + h) + (h * out + out); };
  EXPECT_EQ(e->parameter_counts().critic - counts.critic, mlp(80 + nf, 40) + mlp(40 + nf, 20));
  EXPECT_EQ(e->parameter_counts().stage1, counts.stage1);
  ASSERT_TRUE(e->impl().set_polish_targets(4));  // the same: nothing to do
  EXPECT_EQ(e->impl().set_polish_targets(2).message(), "the model already has a polish adaptor reading 4 target points");
  EngineSettings on;  // the adaptor runs only when asked for (the paper has none)
  on.polish = PolishMode::On;
  auto after = e->infer(bend, on);
  ASSERT_TRUE(after);
  EXPECT_TRUE(plans_equal(before->refined[0], after->refined[0]));
  EXPECT_EQ(before->critique(), after->critique());

  auto& m = *e->impl().model;
  {
    torch::NoGradGuard ng;
    for (auto* mlp : {&m.critic_->polish_route, &m.critic_->polish_speed})
      for (auto& p : (*mlp)->parameters()) p.normal_(0.0, 0.3);
  }
  auto moved = e->infer(bend, on), straight = e->infer(f, on);
  ASSERT_TRUE(moved && straight);
  EXPECT_TRUE(plans_equal(before->rough, moved->rough));    // Stage-1 does not read it
  EXPECT_TRUE(plans_equal(moved->rough, straight->rough));  // nor the far targets
  EXPECT_EQ(moved->critique(), before->critique());         // it comes after the critique
  double route_moved = 0, speed_moved = 0, far_moved = 0;
  for (int i = 0; i < kRoutePoints; ++i) {
    route_moved = std::max(route_moved, (moved->refined[0].route[i] - before->refined[0].route[i]).norm());
    far_moved = std::max(far_moved, (moved->refined[0].route[i] - straight->refined[0].route[i]).norm());
  }
  for (int i = 0; i < kSpeedPoints; ++i)
    speed_moved = std::max(speed_moved, (moved->refined[0].speed[i] - before->refined[0].speed[i]).norm());
  EXPECT_GT(route_moved, 0.0);
  EXPECT_GT(speed_moved, 0.0);
  EXPECT_GT(far_moved, 0.0);  // the 30 and 50 m targets reach the plan
  EngineSettings off, route_only, speed_only;
  off.polish = PolishMode::Off, route_only.polish = PolishMode::Route, speed_only.polish = PolishMode::Speed;
  auto unpolished = e->infer(bend, off), rp = e->infer(bend, route_only), sp = e->infer(bend, speed_only);
  ASSERT_TRUE(unpolished && rp && sp);
  EXPECT_TRUE(plans_equal(unpolished->refined[0], before->refined[0]));
  for (int i = 0; i < kRoutePoints; ++i) {  // each ablation polishes its own part only
    EXPECT_EQ(rp->refined[0].route[i], moved->refined[0].route[i]);
    EXPECT_EQ(sp->refined[0].route[i], unpolished->refined[0].route[i]);
  }
  for (int i = 0; i < kSpeedPoints; ++i) {
    EXPECT_EQ(rp->refined[0].speed[i], unpolished->refined[0].speed[i]);
    EXPECT_EQ(sp->refined[0].speed[i], moved->refined[0].speed[i]);
  }
  // The step polishes what it refined: polish(A0, unpolished A1) is the polished A1.
  auto in = e->impl().frame_input(bend);
  ASSERT_TRUE(in);
  ASSERT_TRUE(in->polish.defined());
  EXPECT_EQ(in->polish.size(1), polish_frame_inputs(e->config()));
  PlanBatch a0 = make_plan_batch({before->rough});
  PlanBatch p = m.polish(a0, make_plan_batch({unpolished->refined[0]}), in->polish);
  EXPECT_LT(max_abs_diff(plan_from(p, 0), moved->refined[0]), 1e-5);
  Tensor ctx = m.critic_context(*in, m.encode_context(*in));
  std::string text;
  bool wf = false;
  int steps = 0, tokens = 0;
  EXPECT_THROW(e->impl().critic_step(ctx, a0, on, &text, &wf, &steps, &tokens), std::exception);

  std::string path = tmp_path("polish");
  ASSERT_TRUE(e->save(path, {}));
  auto l2 = Engine::load(path);
  ASSERT_TRUE(l2) << l2.message();
  EXPECT_EQ(l2->config().polish_targets, 4);
  auto again = l2->infer(bend, on);
  ASSERT_TRUE(again);
  EXPECT_TRUE(plans_equal(moved->refined[0], again->refined[0]));
  ModelConfig plain = small_config();
  auto r = Engine::load(path, &plain);
  ASSERT_FALSE(r);
  EXPECT_NE(r.message().find("polish_targets 4 vs 0"), std::string::npos) << r.message();
  EXPECT_FALSE(small_config().to_json().contains("polish_targets"));  // the paper's layout
  ModelConfig bad = small_config();
  bad.polish_targets = kMaxPolishTargets + 1;
  EXPECT_EQ(bad.finalize().message(), "model config: polish_targets must be in 0..4");
  bad.polish_targets = -1;
  EXPECT_FALSE(bad.finalize());
  bad.polish_targets = 1;
  EXPECT_TRUE(bad.finalize());
  std::remove(path.c_str());
}

// ModelConfig::vision_lora_rank: the critic computes its own visual tokens through LoRA on the
// convolutions. Grown from a trained model with B = 0 it sees exactly Stage-1's tokens (every
// output unchanged); with B != 0 only its visual tokens move, Stage-1 and the state tokens stay;
// gradients reach the conv LoRA and nothing of Stage-1; the checkpoint keeps it.
TEST(Model, VisionLoraStartsAtStage1sViewAndOnlyTheCriticsTokensMove) {
  auto e = Engine::create(small_config(), 3);
  ASSERT_TRUE(e);
  randomize_lora(*e);
  randomize_delta_adaptors(*e);
  SensorFrame f = make_frame(9);
  auto before = e->infer(f, EngineSettings{});
  ASSERT_TRUE(before) << before.message();
  const ParameterCounts counts = e->parameter_counts();
  ASSERT_TRUE(e->impl().set_vision_lora_rank(3));
  EXPECT_EQ(e->config().vision_lora_rank, 3);
  // Per convolution A [3, cin k k] + B [cout, 3]: 3-8-16-32 channels, kernels 5, 3, 3.
  const int64_t conv_lora = 3 * (3 * 25 + 8) + 3 * (8 * 9 + 16) + 3 * (16 * 9 + 32);
  EXPECT_EQ(e->parameter_counts().lora - counts.lora, conv_lora);
  EXPECT_EQ(e->parameter_counts().critic - counts.critic, conv_lora);
  EXPECT_EQ(e->parameter_counts().stage1, counts.stage1);
  ASSERT_TRUE(e->impl().set_vision_lora_rank(3));  // the same rank: nothing to do
  EXPECT_EQ(e->impl().set_vision_lora_rank(5).message(), "the critic already has vision LoRA of rank 3");
  auto& m = *e->impl().model;
  ASSERT_EQ(m.critic_->conv_A.size(), small_config().conv_kernels.size());
  auto after = e->infer(f, EngineSettings{});
  ASSERT_TRUE(after) << after.message();
  EXPECT_TRUE(plans_equal(before->rough, after->rough));
  EXPECT_TRUE(plans_equal(before->refined[0], after->refined[0]));
  EXPECT_EQ(before->critique(), after->critique());
  auto in = e->impl().frame_input(f);
  ASSERT_TRUE(in);
  Tensor ctx = m.encode_context(*in);
  EXPECT_TRUE(torch::equal(m.critic_context(*in, ctx), ctx));

  {
    torch::NoGradGuard ng;
    for (auto& b : m.critic_->conv_B) b.normal_(0.0, 0.05);
  }
  const int64_t nv = e->config().visual_tokens();
  Tensor own = m.critic_context(*in, ctx);
  EXPECT_FALSE(torch::equal(own.narrow(1, 0, nv), ctx.narrow(1, 0, nv)));
  EXPECT_TRUE(torch::equal(own.narrow(1, nv, ctx.size(1) - nv), ctx.narrow(1, nv, ctx.size(1) - nv)));
  auto moved = e->infer(f, EngineSettings{});
  ASSERT_TRUE(moved);
  EXPECT_TRUE(plans_equal(before->rough, moved->rough));  // Stage-1 reads its own tokens
  EXPECT_FALSE(plans_equal(before->refined[0], moved->refined[0]));

  // Gradients: the conv LoRA gets one, Stage-1's kernels none (frozen, as the trainer has them).
  for (auto& p : m.s1->parameters()) p.set_requires_grad(false);
  auto tb = make_text_batch({"risk: collision=False speed=False direction=False pedestrian=False stop_sign=False "
                             "traffic_light=False\naction: maintain speed at 5.0 m/s; maintain direction"},
                            e->config());
  ASSERT_TRUE(tb);
  PlanBatch a0 = m.stage1(ctx.detach());
  auto l = critic_loss(m.critic(m.critic_context(*in, ctx.detach()), a0, &*tb, CriticMode::Language), &*tb, a0);
  l.total.backward();
  for (size_t i = 0; i < m.critic_->conv_A.size(); ++i) {
    ASSERT_TRUE(m.critic_->conv_A[i].grad().defined()) << i;
    EXPECT_GT(m.critic_->conv_A[i].grad().abs().sum().item<double>(), 0.0) << i;
  }
  for (auto& c : m.s1->convs) EXPECT_FALSE(c->weight.grad().defined());
  for (auto& p : m.s1->parameters()) p.set_requires_grad(true);

  // The checkpoint keeps the rank and the weights; a model without it is another architecture.
  std::string path = tmp_path("vislora");
  ASSERT_TRUE(e->save(path, {}));
  auto l2 = Engine::load(path);
  ASSERT_TRUE(l2) << l2.message();
  EXPECT_EQ(l2->config().vision_lora_rank, 3);
  auto again = l2->infer(f, EngineSettings{});
  ASSERT_TRUE(again);
  EXPECT_TRUE(plans_equal(moved->refined[0], again->refined[0]));
  ModelConfig plain = small_config();
  auto r = Engine::load(path, &plain);
  ASSERT_FALSE(r);
  EXPECT_NE(r.message().find("vision_lora_rank 3 vs 0"), std::string::npos) << r.message();
  std::remove(path.c_str());
}

TEST(Checkpoint, RoundTripsExactly) {
  auto e = Engine::create(small_config(), 4);
  ASSERT_TRUE(e);
  randomize_lora(*e);
  std::string path = tmp_path("rt");
  CheckpointMeta meta;
  meta.stage = "stage2";
  meta.manifest = {{"dataset", "criticdrive-full"}, {"frames", 1234}};
  meta.metrics = {{"val_route_l1", 0.25}};
  ASSERT_TRUE(e->save(path, meta));
  {
    std::ifstream f(path);
    std::string l1;
    std::getline(f, l1);
    EXPECT_EQ(l1, "criticvla-checkpoint 1");
  }
  CheckpointMeta back;
  torch::manual_seed(99);
  float expected_draw = torch::rand({1}).item<float>();
  torch::manual_seed(99);
  auto l = Engine::load(path, &e->config(), &back);
  EXPECT_EQ(torch::rand({1}).item<float>(), expected_draw);  // loading leaves the global RNG alone
  ASSERT_TRUE(l) << l.message();
  EXPECT_EQ(l->config().diff(e->config()), "");
  EXPECT_EQ(back.stage, "stage2");
  EXPECT_EQ(back.manifest, meta.manifest);
  EXPECT_EQ(back.metrics, meta.metrics);
  auto pa = e->impl().model->named_parameters(), pb = l->impl().model->named_parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (const auto& p : pa) EXPECT_TRUE(torch::equal(p.value(), pb[p.key()])) << p.key();
  SensorFrame f = make_frame(5);
  auto r1 = e->infer(f, EngineSettings{}), r2 = l->infer(f, EngineSettings{});
  ASSERT_TRUE(r1 && r2);
  EXPECT_TRUE(plans_equal(r1->refined[0], r2->refined[0]));
  EXPECT_EQ(r1->critique(), r2->critique());
  std::remove(path.c_str());
}

TEST(Checkpoint, AnotherArchitectureIsAClearOneLineError) {
  auto e = Engine::create(small_config(), 4);
  ASSERT_TRUE(e);
  std::string path = tmp_path("arch");
  ASSERT_TRUE(e->save(path, {}));
  ModelConfig other = small_config();
  other.d_model = 48;
  auto r = Engine::load(path, &other);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.message(), "checkpoint " + path + ": another architecture: d_model 32 vs 48 (checkpoint vs expected)");

  // A header whose config disagrees with the tensors (edited file): the tensor is named.
  std::string text;
  {
    std::ifstream f(path, std::ios::binary);
    text.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  }
  std::string edited = text;
  auto pos = edited.find("\"d_ff\":64");
  ASSERT_NE(pos, std::string::npos);
  edited.replace(pos, 9, "\"d_ff\":80");
  std::string path2 = tmp_path("arch2");
  {
    std::ofstream f(path2, std::ios::binary);
    f << edited;
  }
  auto r2 = Engine::load(path2);
  ASSERT_FALSE(r2);
  EXPECT_NE(r2.message().find("architecture mismatch: tensor 's1.block0.fc1_w' is [64, 32] in the file, [80, 32] in the model"), std::string::npos) << r2.message();
  EXPECT_EQ(r2.message().find('\n'), std::string::npos);
  // Truncated payload, wrong magic, missing file.
  {
    std::ofstream f(path2, std::ios::binary);
    f << text.substr(0, text.size() - 100);
  }
  EXPECT_NE(Engine::load(path2).message().find("truncated"), std::string::npos);
  {
    std::ofstream f(path2, std::ios::binary);
    f << "hello\n";
  }
  EXPECT_NE(Engine::load(path2).message().find("not a criticvla checkpoint"), std::string::npos);
  EXPECT_NE(Engine::load(path2 + ".none").message().find("cannot open"), std::string::npos);
  std::remove(path.c_str());
  std::remove(path2.c_str());
}

// Synthetic task: 4 classes, each a fixed plan; the class is drawn as a coloured bar in a noisy
// image, targets and speed are the same for all samples (so only the image tells the class).
struct Synthetic {
  std::vector<SensorFrame> frames;
  std::vector<Plan> gt, rough;
  std::vector<std::string> texts;
};

Plan class_plan(int k) {
  const double curv[4] = {-0.8, -0.25, 0.25, 0.8}, v[4] = {2.0, 4.0, 6.0, 8.0};
  Plan p;
  for (int i = 0; i < kRoutePoints; ++i) p.route[i] = Vec2(i + 1.0, curv[k] * (i + 1.0) * (i + 1.0) / 40.0);
  for (int i = 0; i < kSpeedPoints; ++i) p.speed[i] = Vec2(v[k] * 0.25 * (i + 1), 0.0);
  return p;
}

Synthetic make_synthetic(int n) {
  Synthetic s;
  std::mt19937_64 rng(42);
  for (int i = 0; i < n; ++i) {
    int k = i % 4;
    SensorFrame f;
    f.step = i;
    f.front.width = 64, f.front.height = 32, f.front.channels = 3;
    f.front.data.resize(64 * 32 * 3);
    for (auto& b : f.front.data) b = static_cast<uint8_t>(rng() % 96);
    for (int y = 8 * k; y < 8 * k + 8; ++y)
      for (int x = 0; x < 64; ++x) f.front.data[static_cast<size_t>((y * 64 + x) * 3 + (k % 3))] = 255;
    f.speed = 5.0;
    f.target_points = {Vec2(30, 0)};
    s.frames.push_back(std::move(f));
    Plan gt = class_plan(k), rough = gt;
    // The rough plan: too fast (odd samples) or drifting left (even samples).
    char buf[64];
    std::string risk = "risk: collision=False speed=";
    if (i % 2) {
      for (auto& p : rough.speed) p *= 1.4;
      risk += "True direction=False";
      std::snprintf(buf, sizeof buf, " reduce speed from %.1f m/s to %.1f m/s", 1.4 * (k + 1) * 2.0, (k + 1) * 2.0);
    } else {
      for (int j = 0; j < kRoutePoints; ++j) rough.route[j].y() += 0.1 * j;
      risk += "False direction=True";
      std::snprintf(buf, sizeof buf, " maintain speed at %.1f m/s", (k + 1) * 2.0);
    }
    s.texts.push_back(risk + " pedestrian=False stop_sign=False traffic_light=False\naction:" + buf + ";" +
                      (i % 2 ? " maintain direction" : " adjust direction to the right"));
    s.gt.push_back(gt);
    s.rough.push_back(rough);
  }
  return s;
}

double thread_cpu_s() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + ts.tv_nsec / 1e9;
}

// Bounds: Stage-1 SmoothL1 (route + speed) below 0.05 and a tenth of its start; Stage-2 CE below
// 0.05 and refinement SmoothL1 below 0.02; greedy constrained decoding reproduces >= 22 of 24
// critiques. 300 + 300 AdamW steps, ~15 s of one core.
TEST(Model, TinyOverfitStage1ThenCritic) {
  auto t0 = std::chrono::steady_clock::now();
  double c0 = thread_cpu_s();
  use_one_thread();
  auto e = Engine::create(small_config(), 12);
  ASSERT_TRUE(e);
  auto& m = *e->impl().model;
  const int n = 24;
  Synthetic data = make_synthetic(n);
  std::vector<const SensorFrame*> fp;
  for (const auto& f : data.frames) fp.push_back(&f);
  auto in = make_frame_batch(fp, e->config());
  ASSERT_TRUE(in);
  PlanBatch gt = make_plan_batch(data.gt), rough = make_plan_batch(data.rough);
  auto tb = make_text_batch(data.texts, e->config());
  ASSERT_TRUE(tb) << tb.message();

  // Stage-1: all generator weights.
  std::vector<Tensor> p1 = m.s1->parameters();
  torch::optim::AdamW opt1(p1, torch::optim::AdamWOptions(3e-3).weight_decay(0.0));
  float first1 = 0, last1 = 0;
  for (int step = 0; step < 300; ++step) {
    opt1.zero_grad();
    auto l = stage1_loss(m.stage1(m.encode_context(*in)), gt);
    l.total.backward();
    torch::nn::utils::clip_grad_norm_(p1, 1.0);
    opt1.step();
    if (step == 0) first1 = l.total.item<float>();
    last1 = l.total.item<float>();
  }
  std::printf("stage-1 overfit: loss %.4f -> %.4f\n", first1, last1);
  EXPECT_LT(last1, 0.05f);
  EXPECT_LT(last1, first1 / 10);

  // Stage-2 on the given rough plans: critic weights only, Stage-1 frozen.
  for (auto& p : m.s1->parameters()) p.set_requires_grad(false);
  Tensor ctx;
  PlanBatch a0_before;
  {
    torch::NoGradGuard ng;
    ctx = m.encode_context(*in);
    a0_before = m.stage1(ctx);
  }
  std::vector<Tensor> p2 = m.critic_->parameters();
  torch::optim::AdamW opt2(p2, torch::optim::AdamWOptions(3e-3).weight_decay(0.0));
  Losses first2, last2;
  for (int step = 0; step < 300; ++step) {
    opt2.zero_grad();
    auto l = critic_loss(m.critic(ctx, rough, &*tb, CriticMode::Language), &*tb, gt);
    l.total.backward();
    torch::nn::utils::clip_grad_norm_(p2, 1.0);
    opt2.step();
    if (step == 0) first2 = l;
    last2 = l;
  }
  std::printf("stage-2 overfit: CE %.4f -> %.4f, route %.4f -> %.4f, speed %.4f -> %.4f\n",
              first2.lang.item<float>(), last2.lang.item<float>(), first2.route.item<float>(),
              last2.route.item<float>(), first2.speed.item<float>(), last2.speed.item<float>());
  EXPECT_LT(last2.lang.item<float>(), 0.05f);
  EXPECT_LT(last2.route.item<float>() + last2.speed.item<float>(), 0.02f);
  {
    torch::NoGradGuard ng;
    PlanBatch a0_after = m.stage1(ctx);
    EXPECT_TRUE(torch::equal(a0_before.route, a0_after.route));
  }
  // Greedy constrained decoding reproduces the critiques.
  int exact = 0;
  auto& impl = e->impl();
  for (int i = 0; i < n; ++i) {
    c10::InferenceMode guard;
    std::string text;
    bool wf = false;
    int steps = 0, tokens = 0;
    PlanBatch a0{rough.route.narrow(0, i, 1), rough.speed.narrow(0, i, 1)};
    PlanBatch r = impl.critic_step(ctx.narrow(0, i, 1), a0, EngineSettings{}, &text, &wf, &steps, &tokens);
    exact += text == data.texts[static_cast<size_t>(i)];
    EXPECT_LT((r.route - gt.route.narrow(0, i, 1)).abs().max().item<float>(), 0.5f);
  }
  std::printf("decoded critiques equal to the targets: %d / %d\n", exact, n);
  EXPECT_GE(exact, n - 2);
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  double cpu = thread_cpu_s() - c0;
  std::printf("overfit test: %.1f s wall, %.1f s CPU\n", secs, cpu);
  EXPECT_LT(cpu, 60.0);
}

}  // namespace
}  // namespace cvla::model
