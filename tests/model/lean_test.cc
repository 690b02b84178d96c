// The lean inference path against the libtorch reference, ggml-style: each kernel against its
// torch op (LeanOps), the checkpoint reader against torch's pickles and its refusals
// (LeanCheckpoint), and the whole engine on the tiny model with random weights and inputs
// (LeanAgree): every intermediate the critic produces, tokens identical, logits and plans within
// 1e-4.
#include <gtest/gtest.h>

#include <torch/csrc/jit/serialization/pickle.h>

#include <fstream>
#include <set>
#include <random>

#include "engine/model/engine.h"
#include "engine/model/lean/agree.h"
#include "engine/model/lean/checkpoint.h"
#include "engine/model/lean/lean.h"
#include "engine/model/lean/ops.h"
#include "engine/model/tokenizer.h"
#include "engine/model/vla.h"
#include "tests/tiny_model.h"

namespace cvla::model {
namespace {

constexpr float kTol = 1e-4f;

// A torch [rows, cols] tensor as features x tokens (column per row of the tensor).
lean::Mat cols_of(const Tensor& t) {
  Tensor c = t.contiguous().to(torch::kFloat);
  const int64_t rows = c.size(0), cols = c.numel() / rows;
  return Eigen::Map<const lean::Mat>(c.data_ptr<float>(), cols, rows);
}
float max_diff(const lean::Mat& a, const Tensor& b) { return (a - cols_of(b)).cwiseAbs().maxCoeff(); }
float max_diff(const float* lean, const Tensor& ref) {
  Tensor r = ref.contiguous().to(torch::kFloat);
  float m = 0;
  for (int64_t i = 0; i < r.numel(); ++i) m = std::max(m, std::abs(lean[i] - r.data_ptr<float>()[i]));
  return m;
}
double max_diff(const Plan& a, const Plan& b) {
  double m = 0;
  for (int i = 0; i < kRoutePoints; ++i) m = std::max(m, (a.route[i] - b.route[i]).cwiseAbs().maxCoeff());
  for (int i = 0; i < kSpeedPoints; ++i) m = std::max(m, (a.speed[i] - b.speed[i]).cwiseAbs().maxCoeff());
  return m;
}

SensorFrame make_frame(uint64_t seed, int width = 256, int height = 128) {
  std::mt19937_64 rng(seed);
  SensorFrame f;
  f.step = static_cast<int>(seed);
  f.front.width = width, f.front.height = height, f.front.channels = 3;
  f.front.data.resize(static_cast<size_t>(width * height * 3));
  for (auto& b : f.front.data) b = static_cast<uint8_t>(rng() & 0xff);
  f.speed = static_cast<double>(rng() % 100) / 10.0;
  f.target_points = {Vec2(20.0 + rng() % 10, static_cast<double>(rng() % 7) - 3.0), Vec2(45, 5), Vec2(60, 9)};
  f.past_speed = {f.speed - 0.4, f.speed - 0.9};
  f.past_speed_known = {true, seed % 3 != 0};
  return f;
}

// Random weights everywhere, the layers that start at zero included, and a language head whose
// decisions vary from frame to frame.
// Sharper attention and larger LoRA than at initialisation, so the critique follows the input.
void randomize(Engine& e, uint64_t seed) {
  torch::NoGradGuard ng;
  torch::manual_seed(seed);
  auto& m = *e.impl().model;
  for (auto& p : m.critic_->named_parameters())
    if (p.value().abs().max().item<float>() == 0.0f) p.value().normal_(0.0, 0.3);
  for (auto& b : m.s1->blocks) b->qkv_w.mul_(4.0);
  m.critic_->lm_w.normal_(0.0, 1.0);
  m.critic_->a0_pos.mul_(0.1);
}

Engine tiny_engine(uint64_t seed, void (*tweak)(ModelConfig&) = nullptr) {
  ModelConfig c = cvla::testing::tiny_model_config();
  if (tweak) tweak(c);
  EXPECT_TRUE(c.finalize());
  auto e = Engine::create(c, seed);
  EXPECT_TRUE(e) << e.message();
  randomize(*e, seed + 100);
  return std::move(*e);
}

std::string tmp_path(const std::string& name) {
  return ::testing::TempDir() + "/cvla_lean_" + name + "_" + std::to_string(::getpid());
}

// ---------------------------------------------------------------------------------------------
// LeanOps: one kernel against one torch op.

TEST(LeanOps, LinearLayerNormAndActivationsMatchTorch) {
  torch::manual_seed(1);
  Tensor x = torch::randn({7, 24}), w = torch::randn({40, 24}), b = torch::randn({40});
  lean::Linear l{cols_of(w).transpose(), cols_of(b.view({1, -1}))};
  lean::Mat y(40, 7);
  lean::linear(l, cols_of(x), y);
  EXPECT_LT(max_diff(y, at::linear(x, w, b)), kTol);
  Tensor lw = torch::randn({24}), lb = torch::randn({24});
  lean::Mat n(24, 7);
  lean::layer_norm(cols_of(lw.view({1, -1})), cols_of(lb.view({1, -1})), cols_of(x), n);
  EXPECT_LT(max_diff(n, at::layer_norm(x, {24}, lw, lb, 1e-5)), kTol);
  for (auto [act, ref] : {std::pair{lean::Act::ReLU, torch::relu(x * 3)}, std::pair{lean::Act::SiLU, torch::silu(x * 3)},
                          std::pair{lean::Act::GELU, at::gelu(x * 3)}}) {
    lean::Mat a = cols_of(x * 3);
    lean::activate(act, a);
    EXPECT_LT(max_diff(a, ref), kTol) << static_cast<int>(act);
  }
}

TEST(LeanOps, MlpMatchesTheReferenceModule) {
  torch::manual_seed(2);
  for (Act act : {Act::ReLU, Act::SiLU}) {
    Mlp ref(std::vector<int64_t>{5, 33, 17, 3}, act);
    lean::Mlp m;
    m.act = act == Act::ReLU ? lean::Act::ReLU : lean::Act::SiLU;
    for (auto& l : ref->layers) m.layers.push_back({cols_of(l->weight).transpose(), cols_of(l->bias.view({1, -1}))});
    Tensor x = torch::randn({9, 5});
    lean::Mat y(3, 9), s0(33, 9), s1(33, 9);
    lean::mlp(m, cols_of(x), y, s0, s1);
    torch::NoGradGuard ng;
    EXPECT_LT(max_diff(y, ref->forward(x)), kTol);
  }
}

TEST(LeanOps, Conv2dMatchesTorchForEveryKernelAndStride) {
  torch::manual_seed(3);
  for (auto [k, s] : {std::pair{5, 4}, std::pair{3, 2}, std::pair{3, 1}, std::pair{1, 1}}) {
    const int cin = 3, cout = 6, H = 13, W = 18;
    Tensor img = torch::randn({1, cin, H, W}), w = torch::randn({cout, cin, k, k}), b = torch::randn({cout});
    Tensor ref = torch::conv2d(img, w, b, s, k / 2)[0];  // [cout, ho, wo]
    lean::Conv c;
    c.cin = cin, c.cout = cout, c.k = k, c.stride = s, c.pad = k / 2;
    c.w = cols_of(w.reshape({cout, -1})).transpose();
    c.b = cols_of(b.view({1, -1}));
    const int ho = c.out_size(H), wo = c.out_size(W);
    ASSERT_EQ(ho, ref.size(1));
    lean::Mat in = cols_of(img[0].permute({1, 2, 0}).reshape({H * W, cin}));  // HWC
    lean::Mat col(cin * k * k, ho * wo), out(cout, ho * wo);
    lean::conv2d(c, in, H, W, col, out);
    EXPECT_LT(max_diff(out, ref.reshape({cout, -1}).t()), kTol) << "k=" << k << " s=" << s;
  }
}

TEST(LeanOps, AttentionMatchesMaskedSoftmaxWithACacheAndHiddenKeys) {
  torch::manual_seed(4);
  const int d = 16, heads = 4, dh = 4, past = 5, n = 6, L = past + n;
  Tensor q = torch::randn({n, d}), k = torch::randn({L, d}), v = torch::randn({L, d});
  lean::Hide hide{4, 2, 7};  // query rows 4, 5 do not see keys 2 .. 6
  Tensor mask = causal_mask(n, past);
  mask.narrow(0, 4, 2).narrow(1, 2, 5).fill_(-std::numeric_limits<float>::infinity());
  Tensor qh = q.view({n, heads, dh}).transpose(0, 1), kh = k.view({L, heads, dh}).transpose(0, 1),
         vh = v.view({L, heads, dh}).transpose(0, 1);
  Tensor att = torch::softmax(torch::matmul(qh, kh.transpose(1, 2)) / std::sqrt(4.0) + mask, -1);
  Tensor ref = torch::matmul(att, vh).transpose(0, 1).reshape({n, d});
  lean::Mat out(d, n), scores(L, n);
  lean::attention(cols_of(q), cols_of(k), cols_of(v), heads, past, hide, scores, out);
  EXPECT_LT(max_diff(out, ref), kTol);
}

// ---------------------------------------------------------------------------------------------
// LeanCheckpoint: the reader without libtorch.

// Writes engine.h's format around `dict` (the header's tensor list is informative only).
void write_checkpoint(const std::string& path, const ModelConfig& c, const c10::Dict<std::string, at::Tensor>& dict) {
  std::vector<char> payload = torch::pickle_save(c10::IValue(dict));
  nlohmann::json header = {{"config", c.to_json()}, {"stage", "stage2"}, {"payload_bytes", payload.size()}};
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f << "criticvla-checkpoint 1\n" << header.dump() << '\n';
  f.write(payload.data(), static_cast<std::streamsize>(payload.size()));
}

c10::Dict<std::string, at::Tensor> state_dict(Engine& e) {
  c10::Dict<std::string, at::Tensor> d;
  for (const auto& p : e.impl().model->named_parameters(true)) d.insert(p.key(), p.value().detach().clone());
  return d;
}

TEST(LeanCheckpoint, ReadsEveryTensorOfASavedCheckpointExactly) {
  Engine e = tiny_engine(1);
  const std::string path = tmp_path("read.ckpt");
  ASSERT_TRUE(e.save(path, CheckpointMeta{}));
  auto f = lean::read_checkpoint(path);
  ASSERT_TRUE(f) << f.message();
  EXPECT_EQ(f->config.diff(e.config()), "");
  auto params = e.impl().model->named_parameters(true);
  EXPECT_EQ(f->tensors.size(), params.size());
  for (const auto& p : params) {
    auto it = f->tensors.find(p.key());
    ASSERT_NE(it, f->tensors.end()) << p.key();
    EXPECT_EQ(it->second.shape, p.value().sizes().vec()) << p.key();
    EXPECT_EQ(max_diff(it->second.data.data(), p.value()), 0.0f) << p.key();
  }
  // A non-contiguous tensor (a transposed view) is read by its strides.
  c10::Dict<std::string, at::Tensor> d;
  Tensor t = torch::arange(6, torch::kFloat).view({2, 3});
  d.insert("t", t.t());
  std::vector<char> payload = torch::pickle_save(c10::IValue(d));
  auto m = lean::read_tensor_payload(payload.data(), payload.size());
  ASSERT_TRUE(m) << m.message();
  EXPECT_EQ(m->at("t").shape, (std::vector<int64_t>{3, 2}));
  EXPECT_EQ(m->at("t").data, (std::vector<float>{0, 3, 1, 4, 2, 5}));
  std::remove(path.c_str());
}

TEST(LeanCheckpoint, ACheckpointTheLeanPathCannotRunIsRefusedWithOneLineNamingTheTensor) {
  Engine e = tiny_engine(2);
  const ModelConfig& c = e.config();
  const std::string path = tmp_path("bad.ckpt");
  auto expect_refused = [&](const c10::Dict<std::string, at::Tensor>& d, const std::string& want) {
    write_checkpoint(path, c, d);
    auto m = lean::Model::load(path);
    ASSERT_FALSE(m) << want;
    EXPECT_NE(m.message().find(want), std::string::npos) << m.message();
    EXPECT_EQ(m.message().find('\n'), std::string::npos) << m.message();
    EXPECT_EQ(m.message().rfind("checkpoint " + path + ": ", 0), 0u) << m.message();
  };
  auto d = state_dict(e);
  d.erase("critic.lora1.fc2_B");
  expect_refused(d, "no tensor 'critic.lora1.fc2_B'");
  d = state_dict(e);
  d.insert_or_assign("s1.conv1.weight", torch::zeros({16, 8, 5, 5}));
  expect_refused(d, "tensor 's1.conv1.weight' is [16, 8, 5, 5] in the file, the config needs [16, 8, 3, 3]");
  d = state_dict(e);
  d.insert("critic.mystery_adaptor.l0.weight", torch::zeros({4, 4}));
  expect_refused(d, "unknown tensor 'critic.mystery_adaptor.l0.weight'");
  d = state_dict(e);
  d.insert_or_assign("s1.prompt", torch::zeros({1, c.d_model}, torch::kDouble));
  expect_refused(d, "tensor 's1.prompt' is DoubleStorage");
  // A truncated payload and a file that is no checkpoint: one line each, no crash.
  write_checkpoint(path, c, state_dict(e));
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  const size_t nl = bytes.find('\n', bytes.find('\n') + 1) + 1;
  for (size_t cut : {bytes.size() - 10, nl + 100, nl + 2}) {
    std::string head = bytes.substr(0, nl), payload = bytes.substr(nl, cut - nl);
    auto hdr = nlohmann::json::parse(head.substr(head.find('\n') + 1));
    hdr["payload_bytes"] = payload.size();  // a consistent header over a damaged archive
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out << "criticvla-checkpoint 1\n" << hdr.dump() << '\n' << payload;
    out.close();
    auto m = lean::Model::load(path);
    ASSERT_FALSE(m) << cut;
    EXPECT_EQ(m.message().find('\n'), std::string::npos);
  }
  {
    std::ofstream out(path, std::ios::trunc);
    out << "hello\n";
  }
  EXPECT_NE(lean::Model::load(path).message().find("not a criticvla checkpoint"), std::string::npos);
  std::remove(path.c_str());
}

// ---------------------------------------------------------------------------------------------
// LeanAgree: the engine, intermediate by intermediate.

struct Pair {
  Engine engine;
  std::unique_ptr<lean::Model> lean;
};
Pair make_pair(uint64_t seed, void (*tweak)(ModelConfig&) = nullptr) {
  Pair p{tiny_engine(seed, tweak), nullptr};
  auto m = p.engine.impl().lean_from_memory();
  EXPECT_TRUE(m) << m.message();
  p.lean = std::move(*m);
  return p;
}

// Stage-1's context and A0, and the critic's context, on integer and other image sizes.
void expect_stage1_agrees(Pair& p, const SensorFrame& f) {
  auto& impl = p.engine.impl();
  auto& m = *impl.model;
  c10::InferenceMode guard;
  auto in = impl.frame_input(f);
  ASSERT_TRUE(in);
  Tensor ctx = m.encode_context(*in);
  PlanBatch a0 = m.stage1(ctx);
  ASSERT_TRUE(p.lean->encode(f));
  EXPECT_LT(max_diff(p.lean->stage1_context(), ctx), kTol);
  EXPECT_LT(max_diff(p.lean->critic_context(), m.critic_context(*in, ctx)), kTol);
  EXPECT_LT(max_diff(p.lean->a0(), plan_from(a0, 0)), kTol);
}

// One critic step from Stage-1's A0 and from a perturbed plan: every decision's token and logits,
// the refinement before the polish, and the step's plan.
void expect_step_agrees(Pair& p, const SensorFrame& f, EngineSettings s) {
  auto& impl = p.engine.impl();
  auto& m = *impl.model;
  c10::InferenceMode guard;
  auto in = impl.frame_input(f);
  ASSERT_TRUE(in);
  Tensor ctx = m.encode_context(*in);
  PlanBatch a0 = m.stage1(ctx);
  Tensor cctx = m.critic_context(*in, ctx);
  ASSERT_TRUE(p.lean->encode(f));
  Plan perturbed = plan_from(a0, 0);
  for (auto& v : perturbed.speed) v *= 1.4;
  perturbed.route[10] += Vec2(0.0, 1.5);
  for (const Plan& start : {plan_from(a0, 0), perturbed}) {
    PlanBatch sb = make_plan_batch({start});
    DecodeTrace tt;
    std::string text;
    bool wf = false;
    int steps = 0, tokens = 0;
    PlanBatch ref = impl.critic_step(cctx, sb, s, &text, &wf, &steps, &tokens, &tt, in->polish);
    lean::StepTrace lt;
    lean::StepResult r = p.lean->critic_step(plan_from(sb, 0), s, &lt);
    if (s.mode == CriticMode::Language) {
      ASSERT_EQ(lt.ids, tt.ids) << text << "\nvs\n" << r.critique;
      EXPECT_EQ(r.critique, text);
      EXPECT_EQ(lt.decision_pos, tt.decision_pos);
      ASSERT_EQ(lt.logits.size(), tt.logits.size());
      for (size_t i = 0; i < tt.logits.size(); ++i) EXPECT_LT(max_diff(lt.logits[i].data(), tt.logits[i]), kTol) << i;
    }
    EXPECT_EQ(r.well_formed, wf);
    EXPECT_EQ(r.backbone_calls, steps);
    EXPECT_EQ(r.text_tokens, tokens);
    EXPECT_LT(max_diff(r.plan, plan_from(ref, 0)), kTol) << text;
    if (lt.refined_valid) {  // the DeltaAdaptor's plan, before the polish and the merges
      EngineSettings raw = s;
      raw.polish = PolishMode::Off, raw.speed_merge = SpeedMerge::Refined, raw.route_merge = RouteMerge::Refined;
      PlanBatch unpolished = impl.critic_step(cctx, sb, raw, nullptr, nullptr, nullptr, nullptr, nullptr, in->polish);
      EXPECT_LT(max_diff(lt.refined, plan_from(unpolished, 0)), kTol);
    }
  }
}

TEST(LeanAgree, Stage1OnEveryImageSize) {
  Pair p = make_pair(3);
  for (uint64_t seed : {1, 2, 3}) expect_stage1_agrees(p, make_frame(seed));
  expect_stage1_agrees(p, make_frame(4, 64, 32));   // the model's own size
  expect_stage1_agrees(p, make_frame(5, 200, 90));  // not an integer factor: the generic resize
}

TEST(LeanAgree, LanguageCriticConstrainedAndFreeBothRefineReads) {
  for (const char* reads : {"all", "decisions"}) {
    static std::string r;
    r = reads;
    Pair p = make_pair(4, [](ModelConfig& c) { c.refine_reads = r; });
    for (bool constrained : {true, false})
      for (uint64_t seed : {1, 2, 3, 4}) {
        SCOPED_TRACE(std::string(reads) + (constrained ? " constrained" : " free") + " seed " + std::to_string(seed));
        EngineSettings s;
        s.constrained = constrained;
        expect_step_agrees(p, make_frame(seed), s);
      }
  }
}

TEST(LeanAgree, DecodedCritiquesVary) {  // the tests above would be weak on one fixed critique
  Pair p = make_pair(4);
  std::set<std::string> texts;
  for (uint64_t seed = 1; seed <= 6; ++seed) {
    ASSERT_TRUE(p.lean->encode(make_frame(seed)));
    Plan a = p.lean->a0();
    for (auto& v : a.speed) v *= 0.5 + 0.3 * static_cast<double>(seed);
    texts.insert(p.lean->critic_step(a, EngineSettings{}).critique);
  }
  EXPECT_GT(texts.size(), 2u);
}

TEST(LeanAgree, ImplicitCritic) {
  Pair p = make_pair(5);
  EngineSettings s;
  s.mode = CriticMode::Implicit;
  for (uint64_t seed : {1, 2, 3}) expect_step_agrees(p, make_frame(seed), s);
}

TEST(LeanAgree, MarginsMergesAndTheRiskGate) {
  Pair p = make_pair(6);
  std::vector<EngineSettings> all;
  EngineSettings s;
  s.risk_margin = 0.7, s.action_margin = 0.4;
  all.push_back(s);
  for (SpeedMerge m : {SpeedMerge::Slower, SpeedMerge::Input}) {
    s = {};
    s.speed_merge = m;
    all.push_back(s);
  }
  for (RouteMerge m : {RouteMerge::Flagged, RouteMerge::Input}) {
    s = {};
    s.route_merge = m;
    all.push_back(s);
  }
  s = {};
  s.gate_on_risk = true;
  all.push_back(s);
  s.max_text_tokens = 9;  // the cap: not well formed, EOS forced
  all.push_back(s);
  for (size_t i = 0; i < all.size(); ++i)
    for (uint64_t seed : {1, 2}) {
      SCOPED_TRACE("settings " + std::to_string(i) + " seed " + std::to_string(seed));
      expect_step_agrees(p, make_frame(seed), all[i]);
    }
}

TEST(LeanAgree, EachOptionalAdaptor) {
  struct Variant {
    const char* name;
    void (*tweak)(ModelConfig&);
  };
  for (Variant v : {Variant{"polish", [](ModelConfig& c) { c.polish_targets = 3; }},
                    Variant{"speed history", [](ModelConfig& c) { c.speed_history = 2; }},
                    Variant{"vision lora", [](ModelConfig& c) { c.vision_lora_rank = 2; }},
                    Variant{"all three", [](ModelConfig& c) { c.polish_targets = 4, c.speed_history = 2, c.vision_lora_rank = 3; }}}) {
    SCOPED_TRACE(v.name);
    Pair p = make_pair(7, v.tweak);
    expect_stage1_agrees(p, make_frame(1));
    for (PolishMode pm : {PolishMode::On, PolishMode::Off, PolishMode::Route, PolishMode::Speed})
      for (CriticMode mode : {CriticMode::Language, CriticMode::Implicit}) {
        EngineSettings s;
        s.polish = pm, s.mode = mode;
        expect_step_agrees(p, make_frame(2), s);
      }
  }
}

// Through Engine::infer: backend=lean gives the reference's critiques and plans for 1 and 2
// steps, with noise, and from a given A0; the lean model read from the file equals the one built
// from memory, bit for bit.
TEST(LeanAgree, EngineInferOnBothBackendsOneAndTwoSteps) {
  Engine e = tiny_engine(8, [](ModelConfig& c) { c.polish_targets = 4; });
  const std::string path = tmp_path("infer.ckpt");
  ASSERT_TRUE(e.save(path, CheckpointMeta{}));
  auto loaded = Engine::load(path);
  ASSERT_TRUE(loaded) << loaded.message();
  auto file_lean = lean::Model::load(path);
  ASSERT_TRUE(file_lean) << file_lean.message();
  auto s = EngineSettings::from_map({{"backend", "torch"}});
  ASSERT_TRUE(s);
  EXPECT_EQ(s->backend, Backend::Torch);
  EXPECT_EQ(EngineSettings{}.backend, Backend::Lean);  // the default, as it agrees
  EXPECT_EQ(EngineSettings::from_map({{"backend", "gpu"}}).message(), "setting backend=gpu: expected lean or torch");
  for (CriticMode mode : {CriticMode::None, CriticMode::Language, CriticMode::Implicit})
    for (int steps : {1, 2})
      for (double noise : {0.0, 0.3})
        for (uint64_t seed : {1, 2}) {
          SCOPED_TRACE(std::string(to_string(mode)) + " steps " + std::to_string(steps) + " seed " + std::to_string(seed));
          EngineSettings ts;
          ts.mode = mode, ts.refine_steps = steps, ts.noise_sigma = noise, ts.noise_seed = 3;
          EngineSettings ls = ts;
          ls.backend = Backend::Lean;
          SensorFrame f = make_frame(seed);
          auto rt = loaded->infer(f, ts), rl = loaded->infer(f, ls), rf = (*file_lean)->infer(f, ls);
          ASSERT_TRUE(rt && rl && rf) << rt.message() << rl.message() << rf.message();
          EXPECT_LT(max_diff(rl->rough, rt->rough), kTol);
          ASSERT_EQ(rl->refined.size(), rt->refined.size());
          for (size_t k = 0; k < rt->refined.size(); ++k) {
            EXPECT_LT(max_diff(rl->refined[k], rt->refined[k]), kTol) << k;
            EXPECT_EQ(rl->critiques[k], rt->critiques[k]) << k;
            EXPECT_EQ(rl->well_formed[k], rt->well_formed[k]);
            EXPECT_EQ(max_diff(rf->refined[k], rl->refined[k]), 0.0);
          }
          EXPECT_EQ(rl->decode_steps, rt->decode_steps);
          EXPECT_EQ(rl->text_tokens, rt->text_tokens);
          Plan start = rt->rough;
          start.speed[9] += Vec2(3.0, 0.0);
          auto ft = loaded->infer_from(f, start, ts), fl = loaded->infer_from(f, start, ls);
          ASSERT_TRUE(ft && fl);
          for (size_t k = 0; k < ft->refined.size(); ++k) {
            EXPECT_LT(max_diff(fl->refined[k], ft->refined[k]), kTol);
            EXPECT_EQ(fl->critiques[k], ft->critiques[k]);
          }
        }
  std::remove(path.c_str());
}

TEST(LeanAgree, WeightsChangedInMemoryAreSeenAndExpectBeamsIsRefused) {
  Engine e = tiny_engine(9, [](ModelConfig& c) { c.refine_reads = "decisions"; });
  EngineSettings ls;
  ls.backend = Backend::Lean;
  SensorFrame f = make_frame(1);
  auto before = e.infer(f, ls);
  ASSERT_TRUE(before);
  {
    torch::NoGradGuard ng;
    e.impl().model->s1->queries.add_(torch::randn_like(e.impl().model->s1->queries));  // as a training step would
  }
  EngineSettings ts;
  auto rt = e.infer(f, ts), rl = e.infer(f, ls);
  ASSERT_TRUE(rt && rl);
  EXPECT_GT(max_diff(rl->rough, before->rough), 1e-3);
  EXPECT_LT(max_diff(rl->rough, rt->rough), kTol);
  ls.expect_beams = 4;
  EXPECT_EQ(e.infer(f, ls).message(), "engine: backend=lean does not run expect_beams (use backend=torch)");
}

TEST(LeanAgree, AgreementReportOnSamples) {
  Engine e = tiny_engine(10, [](ModelConfig& c) { c.polish_targets = 2; });
  std::vector<criticdrive::TrainSample> samples;
  for (uint64_t i = 0; i < 6; ++i) {
    SensorFrame f = make_frame(i + 1);
    criticdrive::TrainSample s;
    s.route_key = "r" + std::to_string(i % 2), s.step = static_cast<int>(i), s.image = f.front, s.speed = f.speed;
    s.target_points = f.target_points;
    auto r = e.infer(f, EngineSettings{});
    ASSERT_TRUE(r);
    s.rough = r->rough;
    for (auto& v : s.rough.speed) v *= 1.3;
    s.expert = r->rough;
    samples.push_back(s);
  }
  criticdrive::MemorySampleSource data(samples);
  auto rep = lean::agreement(e, data, {0, 1, 2, 3, 4, 5}, EngineSettings{});
  ASSERT_TRUE(rep) << rep.message();
  EXPECT_EQ(rep->samples, 6);
  EXPECT_EQ(rep->critiques, 12);  // from Stage-1's A0 and from the sample's rough plan
  EXPECT_EQ(rep->identical, 12);
  EXPECT_LT(rep->max_plan_diff, 1e-4);
  EXPECT_NE(rep->to_text().find("identical critiques: 12 / 12"), std::string::npos) << rep->to_text();
}

}  // namespace
}  // namespace cvla::model
