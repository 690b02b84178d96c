// The compact CriticVLA in libtorch: module, batched (training) passes, single-frame inference
// with a KV cache, checkpoints, and the throughput probes of `bench engine`. One TU on purpose:
// every libtorch TU costs ~20 s and 1.1 GB to compile.
#include "engine/model/vla.h"

#include <dlfcn.h>
#include <fmt/format.h>
#include <torch/csrc/jit/serialization/pickle.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <sstream>

#include "core/hash.h"
#include "core/version.h"
#include "engine/controller.h"
#include "engine/model/lean/checkpoint.h"
#include "engine/model/lean/decode.h"

namespace cvla::model {

namespace F = torch::nn::functional;

namespace {

Tensor uniform_init(std::vector<int64_t> shape, int64_t fan_in) {
  double b = 1.0 / std::sqrt(static_cast<double>(fan_in));
  return torch::empty(shape).uniform_(-b, b);
}

Tensor slot_init(std::vector<int64_t> shape) { return torch::randn(shape) * 0.1; }

std::string first_line(const std::string& s) {
  auto nl = s.find('\n');
  return nl == std::string::npos ? s : s.substr(0, nl);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Modules

MlpImpl::MlpImpl(const std::vector<int64_t>& widths, Act a) : act(a) {
  for (size_t i = 0; i + 1 < widths.size(); ++i)
    layers.push_back(register_module("l" + std::to_string(i),
                                     torch::nn::Linear(widths[i], widths[i + 1])));
}

Tensor MlpImpl::forward(Tensor x) {
  for (size_t i = 0; i < layers.size(); ++i) {
    x = layers[i]->forward(x);
    if (i + 1 < layers.size()) x = act == Act::ReLU ? torch::relu(x) : torch::silu(x);
  }
  return x;
}

BlockImpl::BlockImpl(int64_t d, int64_t ff) {
  ln1_w = register_parameter("ln1_w", torch::ones({d}));
  ln1_b = register_parameter("ln1_b", torch::zeros({d}));
  qkv_w = register_parameter("qkv_w", uniform_init({3 * d, d}, d));
  qkv_b = register_parameter("qkv_b", torch::zeros({3 * d}));
  out_w = register_parameter("out_w", uniform_init({d, d}, d));
  out_b = register_parameter("out_b", torch::zeros({d}));
  ln2_w = register_parameter("ln2_w", torch::ones({d}));
  ln2_b = register_parameter("ln2_b", torch::zeros({d}));
  fc1_w = register_parameter("fc1_w", uniform_init({ff, d}, d));
  fc1_b = register_parameter("fc1_b", torch::zeros({ff}));
  fc2_w = register_parameter("fc2_w", uniform_init({d, ff}, ff));
  fc2_b = register_parameter("fc2_b", torch::zeros({d}));
}

BlockLoraImpl::BlockLoraImpl(int64_t d, int64_t ff, int64_t r) {
  qkv_A = register_parameter("qkv_A", uniform_init({r, d}, d));
  qkv_B = register_parameter("qkv_B", torch::zeros({3 * d, r}));
  out_A = register_parameter("out_A", uniform_init({r, d}, d));
  out_B = register_parameter("out_B", torch::zeros({d, r}));
  fc1_A = register_parameter("fc1_A", uniform_init({r, d}, d));
  fc1_B = register_parameter("fc1_B", torch::zeros({ff, r}));
  fc2_A = register_parameter("fc2_A", uniform_init({r, ff}, ff));
  fc2_B = register_parameter("fc2_B", torch::zeros({d, r}));
}

Stage1Impl::Stage1Impl(const ModelConfig& c)
    : state_adaptor(std::vector<int64_t>{3, c.state_hidden, c.state_hidden, c.d_model}, Act::ReLU),
      route_head(std::vector<int64_t>{c.d_model, c.head_hidden, 2 * kRoutePoints / c.route_queries}, Act::SiLU),
      speed_head(std::vector<int64_t>{c.d_model, c.head_hidden, 2 * kSpeedPoints / c.speed_queries}, Act::SiLU) {
  const int64_t d = c.d_model;
  int64_t cin = 3;
  for (size_t i = 0; i < c.conv_kernels.size(); ++i) {
    int64_t cout = i < c.conv_channels.size() ? c.conv_channels[i] : d;
    int64_t k = c.conv_kernels[i];
    convs.push_back(register_module(
        "conv" + std::to_string(i),
        torch::nn::Conv2d(torch::nn::Conv2dOptions(cin, cout, k).stride(c.conv_strides[i]).padding(k / 2))));
    cin = cout;
  }
  vis_pos = register_parameter("vis_pos", slot_init({c.visual_tokens(), d}));
  register_module("state_adaptor", state_adaptor);
  state_type = register_parameter("state_type", slot_init({c.state_tokens(), d}));
  prompt = register_parameter("prompt", slot_init({1, d}));
  queries = register_parameter("queries", slot_init({c.route_queries + c.speed_queries, d}));
  for (int i = 0; i < c.n_layers; ++i)
    blocks.push_back(register_module("block" + std::to_string(i), Block(d, c.d_ff)));
  lnf_w = register_parameter("lnf_w", torch::ones({d}));
  lnf_b = register_parameter("lnf_b", torch::zeros({d}));
  register_module("route_head", route_head);
  register_module("speed_head", speed_head);
  // Start the route as 1 m steps straight ahead.
  torch::NoGradGuard ng;
  auto& rb = route_head->layers.back()->bias;
  rb.zero_();
  rb.view({-1, 2}).select(1, 0).fill_(1.0);
}

CriticImpl::CriticImpl(const ModelConfig& c)
    : route_enc(std::vector<int64_t>{2, c.enc_hidden1, c.enc_hidden2, c.d_model}, Act::ReLU),
      speed_enc(std::vector<int64_t>{2, c.enc_hidden1, c.enc_hidden2, c.d_model}, Act::ReLU),
      route_delta(std::vector<int64_t>{c.d_model, 2 * c.adaptor_hidden, c.adaptor_hidden, 2}, Act::SiLU),
      speed_delta(std::vector<int64_t>{c.d_model, 2 * c.adaptor_hidden, c.adaptor_hidden, 2}, Act::SiLU) {
  const int64_t d = c.d_model;
  for (int i = 0; i < c.n_layers; ++i)
    lora.push_back(register_module("lora" + std::to_string(i), BlockLora(d, c.d_ff, c.lora_rank)));
  tok_emb = register_parameter("tok_emb", slot_init({c.vocab_size, d}));
  text_pos = register_parameter("text_pos", slot_init({c.max_text_tokens + 2, d}));
  register_module("route_enc", route_enc);
  register_module("speed_enc", speed_enc);
  a0_pos = register_parameter("a0_pos", slot_init({kRoutePoints + kSpeedPoints, d}));
  refine_queries = register_parameter("refine_queries", slot_init({kRoutePoints + kSpeedPoints, d}));
  register_module("route_delta", route_delta);
  register_module("speed_delta", speed_delta);
  lm_w = register_parameter("lm_w", uniform_init({c.vocab_size, d}, d));
  lm_b = register_parameter("lm_b", torch::zeros({c.vocab_size}));
  if (c.vision_lora_rank > 0) {
    int64_t cin = 3;
    const int64_t r = c.vision_lora_rank;
    for (size_t i = 0; i < c.conv_kernels.size(); ++i) {
      const int64_t cout = i < c.conv_channels.size() ? c.conv_channels[i] : d;
      const int64_t fan_in = cin * c.conv_kernels[i] * c.conv_kernels[i];
      conv_A.push_back(register_parameter("conv" + std::to_string(i) + "_A", uniform_init({r, fan_in}, fan_in)));
      conv_B.push_back(register_parameter("conv" + std::to_string(i) + "_B", torch::zeros({cout, r})));
      cin = cout;
    }
  }
  if (c.speed_history > 0)
    motion_adaptor = register_module(
        "motion_adaptor", Mlp(std::vector<int64_t>{4, c.state_hidden, c.state_hidden, d}, Act::ReLU));
  if (c.polish_targets > 0) {
    const int64_t h = polish_hidden(c), f = polish_frame_inputs(c), r = 2 * kRoutePoints, s = 2 * kSpeedPoints;
    polish_route = register_module("polish_route", Mlp(std::vector<int64_t>{2 * r + f, h, h, r}, Act::ReLU));
    polish_speed = register_module("polish_speed", Mlp(std::vector<int64_t>{2 * s + f, h, h, s}, Act::ReLU));
  }
  // A1 = A0 at initialisation: the last DeltaAdaptor layers start at zero.
  torch::NoGradGuard ng;
  // And an added adaptor starts silent: the model first runs exactly as without it.
  for (Mlp* m : {&motion_adaptor, &polish_route, &polish_speed}) {
    if (!*m) continue;
    (*m)->layers.back()->weight.zero_();
    (*m)->layers.back()->bias.zero_();
  }
  for (auto* m : {&route_delta, &speed_delta}) {
    (*m)->layers.back()->weight.zero_();
    (*m)->layers.back()->bias.zero_();
  }
}

CriticVLAImpl::CriticVLAImpl(const ModelConfig& c) : cfg_(c) {
  s1 = register_module("s1", Stage1(c));
  critic_ = register_module("critic", Critic(c));
}

void KVCache::init(const ModelConfig& c, int64_t batch, int64_t capacity) {
  const int64_t h = c.n_heads, dh = c.d_model / c.n_heads;
  k.clear(), v.clear();
  for (int i = 0; i < c.n_layers; ++i) {
    k.push_back(torch::zeros({batch, h, capacity, dh}));
    v.push_back(torch::zeros({batch, h, capacity, dh}));
  }
  len = 0;
}

Tensor causal_mask(int64_t n, int64_t past) {
  return torch::full({n, past + n}, -std::numeric_limits<float>::infinity()).triu(past + 1);
}

bool is_digit_token(int id) {
  static const std::vector<int> digits = [] {
    std::vector<int> d;
    for (int i = 0; i < 10; ++i) d.push_back(Tokenizer::get().id(std::to_string(i)));
    return d;
  }();
  return std::find(digits.begin(), digits.end(), id) != digits.end();
}

int64_t refine_visible_text(const std::vector<int>& ids, const ModelConfig& c) {
  const int64_t n = static_cast<int64_t>(ids.size());
  if (c.refine_reads != "decisions") return n;
  for (int64_t i = 0; i < n; ++i)
    if (is_digit_token(ids[static_cast<size_t>(i)])) return i;
  return n;
}

// ---------------------------------------------------------------------------------------------
// Passes

std::vector<LayerWeights> CriticVLAImpl::base_weights() {
  std::vector<LayerWeights> out;
  for (auto& b : s1->blocks)
    out.push_back({b->ln1_w, b->ln1_b, b->qkv_w, b->qkv_b, b->out_w, b->out_b, b->ln2_w, b->ln2_b,
                   b->fc1_w, b->fc1_b, b->fc2_w, b->fc2_b});
  return out;
}

std::vector<LayerWeights> CriticVLAImpl::lora_weights() {
  auto out = base_weights();
  const double s = cfg_.lora_alpha / cfg_.lora_rank;
  for (size_t i = 0; i < out.size(); ++i) {
    auto& l = critic_->lora[i];
    out[i].qkv_w = out[i].qkv_w + s * torch::mm(l->qkv_B, l->qkv_A);
    out[i].out_w = out[i].out_w + s * torch::mm(l->out_B, l->out_A);
    out[i].fc1_w = out[i].fc1_w + s * torch::mm(l->fc1_B, l->fc1_A);
    out[i].fc2_w = out[i].fc2_w + s * torch::mm(l->fc2_B, l->fc2_A);
  }
  return out;
}

Tensor CriticVLAImpl::backbone(const std::vector<LayerWeights>& ws, Tensor x, KVCache* cache,
                               const Tensor& mask) {
  const int64_t d = cfg_.d_model, H = cfg_.n_heads, dh = d / H;
  const int64_t B = x.size(0), T = x.size(1);
  const double scale = 1.0 / std::sqrt(static_cast<double>(dh));
  if (B == 1 && !at::GradMode::is_enabled()) {
    // Single-sequence inference: 2-D/3-D kernels (bmm, baddbmm folding scale and mask), fewer
    // dispatches per layer than the batched path below; same maths (tests compare both).
    Tensor x2 = x.reshape({T, d});
    Tensor m3 = mask.defined() ? mask.reshape({-1, T, mask.size(-1)}) : Tensor();
    for (size_t l = 0; l < ws.size(); ++l) {
      const auto& w = ws[l];
      Tensor h = at::layer_norm(x2, {d}, w.ln1_w, w.ln1_b, 1e-5);
      Tensor qkv = at::linear(h, w.qkv_w, w.qkv_b).view({T, 3, H, dh}).permute({1, 2, 0, 3});
      Tensor q = qkv[0], k = qkv[1], v = qkv[2];
      if (cache) {
        Tensor ck = cache->k[l].select(0, 0), cv = cache->v[l].select(0, 0);
        ck.narrow(1, cache->len, T).copy_(k);
        cv.narrow(1, cache->len, T).copy_(v);
        k = ck.narrow(1, 0, cache->len + T);
        v = cv.narrow(1, 0, cache->len + T);
      }
      Tensor att = m3.defined() ? at::baddbmm(m3, q, k.transpose(1, 2), 1.0, scale)
                                : at::bmm(q, k.transpose(1, 2)).mul_(scale);
      att = at::softmax(att, -1);
      Tensor o = at::bmm(att, v).transpose(0, 1).reshape({T, d});
      x2 = x2 + at::linear(o, w.out_w, w.out_b);
      h = at::layer_norm(x2, {d}, w.ln2_w, w.ln2_b, 1e-5);
      x2 = x2 + at::linear(at::gelu(at::linear(h, w.fc1_w, w.fc1_b)), w.fc2_w, w.fc2_b);
    }
    if (cache) cache->len += T;
    return x2.view({1, T, d});
  }
  for (size_t l = 0; l < ws.size(); ++l) {
    const auto& w = ws[l];
    Tensor h = at::layer_norm(x, {d}, w.ln1_w, w.ln1_b, 1e-5);
    Tensor qkv = at::linear(h, w.qkv_w, w.qkv_b).view({B, T, 3, H, dh}).permute({2, 0, 3, 1, 4});
    Tensor q = qkv[0] * scale, k = qkv[1], v = qkv[2];
    if (cache) {
      cache->k[l].narrow(2, cache->len, T).copy_(k);
      cache->v[l].narrow(2, cache->len, T).copy_(v);
      k = cache->k[l].narrow(2, 0, cache->len + T);
      v = cache->v[l].narrow(2, 0, cache->len + T);
    }
    Tensor att = at::matmul(q, k.transpose(-2, -1));
    if (mask.defined()) att = att + mask;
    att = at::softmax(att, -1);
    Tensor o = at::matmul(att, v).transpose(1, 2).reshape({B, T, d});
    x = x + at::linear(o, w.out_w, w.out_b);
    h = at::layer_norm(x, {d}, w.ln2_w, w.ln2_b, 1e-5);
    x = x + at::linear(at::gelu(at::linear(h, w.fc1_w, w.fc1_b)), w.fc2_w, w.fc2_b);
  }
  if (cache) cache->len += T;
  return x;
}

Tensor CriticVLAImpl::final_norm(const Tensor& h) {
  return at::layer_norm(h, {cfg_.d_model}, s1->lnf_w, s1->lnf_b, 1e-5);
}

Tensor CriticVLAImpl::lm_logits(const Tensor& h) {
  return at::linear(final_norm(h), critic_->lm_w, critic_->lm_b);
}

namespace {
// The vision encoder's visual tokens [B, Nv, d]; with `lora`, each kernel W + s (B A).
Tensor visual_tokens(Stage1Impl& s1, const CriticImpl* lora, double scale, const Tensor& image) {
  Tensor x = image;
  for (size_t i = 0; i < s1.convs.size(); ++i) {
    auto& conv = s1.convs[i];
    if (lora) {
      const auto& o = conv->options;
      Tensor w = conv->weight + scale * torch::mm(lora->conv_B[i], lora->conv_A[i]).view(conv->weight.sizes());
      const int64_t pad = conv->weight.size(2) / 2;  // as Stage1Impl builds them: padding k / 2
      x = torch::conv2d(x, w, conv->bias, o.stride(), {pad, conv->weight.size(3) / 2});
    } else {
      x = conv->forward(x);
    }
    if (i + 1 < s1.convs.size()) x = torch::relu(x);
  }
  return x.flatten(2).transpose(1, 2) + s1.vis_pos;
}
}  // namespace

Tensor CriticVLAImpl::critic_context(const FrameBatch& in, const Tensor& stage1_ctx) {
  Tensor ctx = stage1_ctx;
  const int64_t nv = cfg_.visual_tokens();
  if (critic_has_own_vision())
    ctx = torch::cat({visual_tokens(*s1, critic_.get(), CriticImpl::kVisionLoraScale, in.image),
                      stage1_ctx.narrow(1, nv, stage1_ctx.size(1) - nv)},
                     1);
  if (cfg_.speed_history == 0) return ctx;
  const int64_t n = ctx.size(1), d = ctx.size(2);
  Tensor m = critic_->motion_adaptor->forward(in.motion).unsqueeze(1);  // [B, 1, d]
  return torch::cat({ctx.narrow(1, 0, n - 1), ctx.narrow(1, n - 1, 1) + m.view({-1, 1, d})}, 1);
}

Tensor CriticVLAImpl::encode_context(const FrameBatch& in) {
  Tensor vis = visual_tokens(*s1, nullptr, 0.0, in.image);
  const int64_t B = vis.size(0);
  Tensor tp = in.targets * cfg_.target_scale;
  Tensor rows = torch::cat({torch::cat({tp, torch::zeros({B, cfg_.n_targets, 1})}, 2),
                            torch::cat({torch::zeros({B, 1, 2}), (in.speed * cfg_.speed_scale).view({B, 1, 1})}, 2)},
                           1);
  Tensor st = s1->state_adaptor->forward(rows) + s1->state_type;
  return torch::cat({vis, st}, 1);
}

PlanBatch CriticVLAImpl::stage1(const Tensor& ctx, bool with_lora) {
  const int64_t B = ctx.size(0), d = cfg_.d_model;
  const int64_t rq = cfg_.route_queries, sq = cfg_.speed_queries, nq = rq + sq;
  Tensor x = torch::cat({ctx, s1->prompt.expand({B, 1, d}), s1->queries.expand({B, nq, d})}, 1);
  const int64_t T = x.size(1);
  Tensor h = backbone(with_lora ? lora_weights() : base_weights(), x, nullptr, causal_mask(T));
  Tensor hq = final_norm(h.narrow(1, T - nq, nq));
  PlanBatch out;
  out.route = s1->route_head->forward(hq.narrow(1, 0, rq)).reshape({B, kRoutePoints, 2}).cumsum(1);
  out.speed = s1->speed_head->forward(hq.narrow(1, rq, sq)).reshape({B, kSpeedPoints, 2}).cumsum(1);
  return out;
}

Tensor CriticVLAImpl::a0_tokens(const PlanBatch& a0) {
  Tensor r = critic_->route_enc->forward(a0.route * cfg_.plan_scale) + critic_->a0_pos.narrow(0, 0, kRoutePoints);
  Tensor s = critic_->speed_enc->forward(a0.speed * cfg_.plan_scale) +
             critic_->a0_pos.narrow(0, kRoutePoints, kSpeedPoints);
  return torch::cat({r, s}, 1);
}

Tensor CriticVLAImpl::text_embed(const Tensor& ids, int64_t offset) {
  return at::embedding(critic_->tok_emb, ids) + critic_->text_pos.narrow(0, offset, ids.size(1));
}

PlanBatch CriticVLAImpl::refine_from(const Tensor& hq, const PlanBatch& a0) {
  PlanBatch delta{critic_->route_delta->forward(hq.narrow(1, 0, kRoutePoints)),
                  critic_->speed_delta->forward(hq.narrow(1, kRoutePoints, kSpeedPoints))};
  return {a0.route + delta.route, a0.speed + delta.speed};
}

PlanBatch CriticVLAImpl::polish(const PlanBatch& a0, const PlanBatch& a1, const Tensor& frame) {
  TORCH_CHECK(cfg_.polish_targets > 0, "polish(): the model has no polish adaptor");
  TORCH_CHECK(frame.defined() && frame.dim() == 2 && frame.size(1) == polish_frame_inputs(cfg_),
              "polish(): the frame's polish features are missing or have the wrong width");
  const int64_t B = a1.route.size(0), nr = 2 * kRoutePoints, ns = 2 * kSpeedPoints;
  const double s = cfg_.plan_scale;
  Tensor f = frame.size(0) == B ? frame : frame.expand({B, -1});
  Tensor route = critic_->polish_route->forward(
      torch::cat({(a1.route * s).reshape({B, nr}), (a0.route * s).reshape({-1, nr}).expand({B, nr}), f}, 1));
  Tensor speed = critic_->polish_speed->forward(
      torch::cat({(a1.speed * s).reshape({B, ns}), (a0.speed * s).reshape({-1, ns}).expand({B, ns}), f}, 1));
  return {a1.route + route.view({B, kRoutePoints, 2}), a1.speed + speed.view({B, kSpeedPoints, 2})};
}

PlanBatch CriticVLAImpl::polish_as(PolishMode mode, const PlanBatch& a0, const PlanBatch& a1, const Tensor& frame) {
  if (mode == PolishMode::Off || cfg_.polish_targets == 0) return a1;
  PlanBatch p = polish(a0, a1, frame);
  if (mode == PolishMode::Route) p.speed = a1.speed;
  if (mode == PolishMode::Speed) p.route = a1.route;
  return p;
}

Tensor CriticVLAImpl::critic_prefix(const Tensor& ctx, const PlanBatch& a0, CriticMode mode) {
  const int prompt_id = mode == CriticMode::Implicit ? Tokenizer::kImplicitPrompt : Tokenizer::kCriticPrompt;
  Tensor prompt = critic_->tok_emb.narrow(0, prompt_id, 1).unsqueeze(0).expand({ctx.size(0), 1, cfg_.d_model});
  return torch::cat({ctx, prompt, a0_tokens(a0)}, 1);
}

CriticForward CriticVLAImpl::critic(const Tensor& ctx, const PlanBatch& a0, const TextBatch* text,
                                    CriticMode mode) {
  TORCH_CHECK(mode != CriticMode::None, "critic(): mode must be Language or Implicit");
  const int64_t B = ctx.size(0), d = cfg_.d_model, na = kRoutePoints + kSpeedPoints;
  Tensor prefix = critic_prefix(ctx, a0, mode);
  const int64_t P = prefix.size(1);
  Tensor queries = critic_->refine_queries.unsqueeze(0).expand({B, na, d});
  auto w = lora_weights();
  CriticForward out;
  Tensor hq;
  if (mode == CriticMode::Language) {
    TORCH_CHECK(text && text->ids.defined(), "critic(): language mode needs the critique tokens");
    const int64_t L = text->ids.size(1), T = P + L + na;
    Tensor x = torch::cat({prefix, text_embed(text->ids, 0), queries}, 1);
    // Causal, and no query sees padding: key j in [P + len_b, P + L) is masked for sample b.
    Tensor idx = torch::arange(T);
    Tensor causal = idx.unsqueeze(0) > idx.unsqueeze(1);  // [T, T] key > query
    Tensor pad = (idx.unsqueeze(0) >= (P + text->len).unsqueeze(1)) & (idx.unsqueeze(0) < P + L);  // [B, T]
    Tensor blocked = causal.unsqueeze(0) | pad.unsqueeze(1);
    if (cfg_.refine_reads == "decisions") {
      // The refinement rows [P + L, T) do not see text keys from each sample's first digit on.
      Tensor ids = text->ids.contiguous();
      std::vector<int64_t> vis(static_cast<size_t>(B));
      Tensor lens = text->len.contiguous();
      auto acc = ids.accessor<int64_t, 2>();
      auto len = lens.accessor<int64_t, 1>();
      for (int64_t b = 0; b < B; ++b) {
        std::vector<int> row(static_cast<size_t>(len[b]));
        for (size_t i = 0; i < row.size(); ++i) row[i] = static_cast<int>(acc[b][static_cast<int64_t>(i)]);
        vis[static_cast<size_t>(b)] = refine_visible_text(row, cfg_);
      }
      Tensor first = torch::tensor(vis);
      Tensor hidden = (idx.unsqueeze(0) >= (P + first).unsqueeze(1)) & (idx.unsqueeze(0) < P + L);  // [B, T] keys
      Tensor rows = idx >= P + L;                                                                   // [T] queries
      blocked = blocked | (rows.view({1, T, 1}) & hidden.unsqueeze(1));
    }
    Tensor mask = torch::zeros({B, T, T}).masked_fill(blocked, -std::numeric_limits<float>::infinity()).unsqueeze(1);
    Tensor h = backbone(w, x, nullptr, mask);
    out.logits = lm_logits(h.narrow(1, P, L));
    hq = final_norm(h.narrow(1, P + L, na));
  } else {
    Tensor x = torch::cat({prefix, queries}, 1);
    const int64_t T = x.size(1);
    Tensor h = backbone(w, x, nullptr, causal_mask(T));
    hq = final_norm(h.narrow(1, T - na, na));
  }
  out.refined = refine_from(hq, a0);
  out.delta = {out.refined.route - a0.route, out.refined.speed - a0.speed};
  return out;
}

// ---------------------------------------------------------------------------------------------
// Losses and conversions

Losses stage1_loss(const PlanBatch& pred, const PlanBatch& gt, const LossWeights& w) {
  Losses l;
  // beta goes as its own argument: libtorch 1.13's functional ignores SmoothL1LossFuncOptions::beta.
  l.route = F::smooth_l1_loss(pred.route, gt.route, {}, w.smooth_l1_beta);
  l.speed = F::smooth_l1_loss(pred.speed, gt.speed, {}, w.smooth_l1_beta);
  l.lang = torch::zeros({});
  l.total = w.route * l.route + w.speed * l.speed;
  return l;
}

Losses critic_loss(const CriticForward& out, const TextBatch* text, const PlanBatch& gt, const LossWeights& w) {
  Losses l;
  l.route = F::smooth_l1_loss(out.refined.route, gt.route, {}, w.smooth_l1_beta);
  l.speed = F::smooth_l1_loss(out.refined.speed, gt.speed, {}, w.smooth_l1_beta);
  if (out.logits.defined() && text) {
    const int64_t B = text->ids.size(0), L = text->ids.size(1), V = out.logits.size(2);
    Tensor tgt = torch::cat({text->ids.narrow(1, 1, L - 1), torch::full({B, 1}, -100, torch::kLong)}, 1);
    Tensor valid = torch::arange(L).unsqueeze(0) < (text->len - 1).unsqueeze(1);
    tgt = torch::where(valid, tgt, torch::full_like(tgt, -100));
    l.lang = F::cross_entropy(out.logits.reshape({B * L, V}), tgt.reshape({B * L}),
                              F::CrossEntropyFuncOptions().ignore_index(-100));
    l.total = w.lang * l.lang + w.route * l.route + w.speed * l.speed;
  } else {
    l.lang = torch::zeros({});
    l.total = w.route * l.route + w.speed * l.speed;
  }
  return l;
}

Result<Tensor> image_tensor(const Image& img, const ModelConfig& c, bool generic) {
  if (img.empty() || img.width <= 0 || img.height <= 0) return Status::error("front image is empty");
  if (img.channels != 3) return Status::error("front image has " + std::to_string(img.channels) + " channels, expected 3 (BGR)");
  if (img.data.size() != static_cast<size_t>(img.width) * img.height * 3)
    return Status::error("front image data size does not match its width x height x 3");
  const int H = c.image_height, W = c.image_width;
  if (!generic && img.height % H == 0 && img.width % W == 0) {
    // Integer factor: box-filter (area) downsampling straight from the bytes, ~10x faster than
    // the generic tensor path below and the same numbers up to float rounding.
    const int fy = img.height / H, fx = img.width / W;
    Tensor t = torch::empty({1, 3, H, W});
    float* out = t.data_ptr<float>();
    std::vector<float> acc(static_cast<size_t>(3 * W));
    const float scale = 1.0f / (127.5f * static_cast<float>(fy * fx));
    for (int y = 0; y < H; ++y) {
      std::fill(acc.begin(), acc.end(), 0.0f);
      for (int r = 0; r < fy; ++r) {
        const uint8_t* p = img.data.data() + static_cast<size_t>(y * fy + r) * img.width * 3;
        for (int x = 0; x < W; ++x)
          for (int k = 0; k < fx; ++k, p += 3) {
            acc[static_cast<size_t>(x)] += p[0];
            acc[static_cast<size_t>(W + x)] += p[1];
            acc[static_cast<size_t>(2 * W + x)] += p[2];
          }
      }
      for (int ch = 0; ch < 3; ++ch)
        for (int x = 0; x < W; ++x)
          out[(static_cast<size_t>(ch) * H + y) * W + x] = acc[static_cast<size_t>(ch * W + x)] * scale - 1.0f;
    }
    return t;
  }
  Tensor t = torch::from_blob(const_cast<uint8_t*>(img.data.data()), {img.height, img.width, 3}, torch::kUInt8)
                 .permute({2, 0, 1})
                 .to(torch::kFloat)
                 .unsqueeze(0);
  if (img.height != c.image_height || img.width != c.image_width)
    t = at::adaptive_avg_pool2d(t, {c.image_height, c.image_width});
  return t.mul_(1.0 / 127.5).sub_(1.0);
}

Result<FrameBatch> make_frame_batch(const std::vector<const SensorFrame*>& frames, const ModelConfig& c) {
  const int64_t B = static_cast<int64_t>(frames.size());
  std::vector<Tensor> imgs;
  std::vector<float> tp(static_cast<size_t>(B * c.n_targets * 2), 0.f), sp(static_cast<size_t>(B), 0.f), mo, pf;
  for (int64_t b = 0; b < B; ++b) {
    const SensorFrame& f = *frames[static_cast<size_t>(b)];
    for (float x : motion_features(f.speed, f.past_speed, f.past_speed_known)) mo.push_back(x);
    auto t = image_tensor(f.front, c);
    if (!t) return t.status();
    imgs.push_back(*t);
    put_targets(f.target_points, c.n_targets, &tp[static_cast<size_t>(b * c.n_targets * 2)]);
    sp[static_cast<size_t>(b)] = static_cast<float>(f.speed);
    if (c.polish_targets > 0)
      for (float x : polish_features(f, c)) pf.push_back(x);
  }
  FrameBatch out;
  out.image = B == 1 ? imgs[0] : torch::cat(imgs, 0);
  out.targets = torch::from_blob(tp.data(), {B, c.n_targets, 2}, torch::kFloat).clone();
  out.speed = torch::from_blob(sp.data(), {B}, torch::kFloat).clone();
  out.motion = torch::from_blob(mo.data(), {B, 4}, torch::kFloat).clone();
  if (c.polish_targets > 0) out.polish = torch::from_blob(pf.data(), {B, polish_frame_inputs(c)}, torch::kFloat).clone();
  return out;
}

PlanBatch make_plan_batch(const std::vector<Plan>& plans) {
  const int64_t B = static_cast<int64_t>(plans.size());
  std::vector<float> r(static_cast<size_t>(B * kRoutePoints * 2)), s(static_cast<size_t>(B * kSpeedPoints * 2));
  for (int64_t b = 0; b < B; ++b) {
    const Plan& p = plans[static_cast<size_t>(b)];
    for (int i = 0; i < kRoutePoints; ++i)
      for (int k = 0; k < 2; ++k) r[static_cast<size_t>((b * kRoutePoints + i) * 2 + k)] = static_cast<float>(p.route[i][k]);
    for (int i = 0; i < kSpeedPoints; ++i)
      for (int k = 0; k < 2; ++k) s[static_cast<size_t>((b * kSpeedPoints + i) * 2 + k)] = static_cast<float>(p.speed[i][k]);
  }
  return {torch::from_blob(r.data(), {B, kRoutePoints, 2}, torch::kFloat).clone(),
          torch::from_blob(s.data(), {B, kSpeedPoints, 2}, torch::kFloat).clone()};
}

Plan plan_from(const PlanBatch& b, int64_t index) {
  Plan p;
  Tensor r = b.route[index].to(torch::kDouble).contiguous(), s = b.speed[index].to(torch::kDouble).contiguous();
  const double* rp = r.data_ptr<double>();
  const double* spp = s.data_ptr<double>();
  for (int i = 0; i < kRoutePoints; ++i) p.route[i] = Vec2(rp[2 * i], rp[2 * i + 1]);
  for (int i = 0; i < kSpeedPoints; ++i) p.speed[i] = Vec2(spp[2 * i], spp[2 * i + 1]);
  return p;
}

bool critique_flags_direction(const std::string& critique) {
  return critique.find("direction=True") != std::string::npos;
}

PlanBatch keep_slower_speed(const PlanBatch& input, PlanBatch refined) {
  // The controller's desired speed up to its constant gap: |W[to] - W[from]|.
  auto desired = [](const Tensor& speed) {
    return (speed.select(1, ctrl::kDesiredTo) - speed.select(1, ctrl::kDesiredFrom)).norm(2, -1);  // [B]
  };
  Tensor faster = (desired(refined.speed) > desired(input.speed)).view({-1, 1, 1});
  refined.speed = torch::where(faster, input.speed, refined.speed);
  return refined;
}

Result<TextBatch> make_text_batch(const std::vector<std::string>& texts, const ModelConfig& c) {
  const auto& tk = Tokenizer::get();
  std::vector<std::vector<int>> enc;
  size_t longest = 0;
  for (size_t i = 0; i < texts.size(); ++i) {
    auto e = tk.encode(texts[i]);
    if (!e) return Status::error("critique " + std::to_string(i) + ": " + e.message());
    if (e->size() > static_cast<size_t>(c.max_text_tokens))
      return Status::error("critique " + std::to_string(i) + ": " + std::to_string(e->size()) +
                           " tokens, the model takes at most " + std::to_string(c.max_text_tokens));
    longest = std::max(longest, e->size());
    enc.push_back(std::move(*e));
  }
  const int64_t B = static_cast<int64_t>(texts.size()), L = static_cast<int64_t>(longest) + 2;
  TextBatch out;
  out.ids = torch::full({B, L}, Tokenizer::kPad, torch::kLong);
  out.len = torch::empty({B}, torch::kLong);
  auto ids = out.ids.accessor<int64_t, 2>();
  auto len = out.len.accessor<int64_t, 1>();
  for (int64_t b = 0; b < B; ++b) {
    const auto& e = enc[static_cast<size_t>(b)];
    ids[b][0] = Tokenizer::kBos;
    for (size_t i = 0; i < e.size(); ++i) ids[b][static_cast<int64_t>(i) + 1] = e[i];
    ids[b][static_cast<int64_t>(e.size()) + 1] = Tokenizer::kEos;
    len[b] = static_cast<int64_t>(e.size()) + 2;
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Engine

Engine::Impl::Impl(const ModelConfig& c) : cfg(c), model(c) {}

Status Engine::Impl::set_refine_reads(const std::string& r) {
  ModelConfig c = cfg;
  c.refine_reads = r;
  if (Status st = c.finalize(); !st) return st;
  cfg = c;
  model->set_refine_reads(r);
  lean.reset(), source_path.clear();
  return Status::ok();
}

Status Engine::Impl::grow(const ModelConfig& grown_config, const char* what) {
  ModelConfig c = grown_config;
  if (Status st = c.finalize(); !st) return st;
  try {
    // The new weights are drawn from a generator at torch's default seed, whatever the global
    // RNG's state (restored after): the same grown model in any process, for any --seed, as the
    // critic's other weights come from the checkpoint.
    auto gen = at::detail::getDefaultCPUGenerator();
    Tensor rng_state = gen.get_state();
    torch::manual_seed(c10::default_rng_seed_val);
    CriticVLA grown(c);
    gen.set_state(rng_state);
    torch::NoGradGuard ng;
    auto have = model->named_parameters(true);
    for (auto& p : grown->named_parameters(true))
      if (const Tensor* t = have.find(p.key())) p.value().copy_(*t);
    auto bufs = model->named_buffers(true);
    for (auto& b : grown->named_buffers(true))
      if (const Tensor* t = bufs.find(b.key())) b.value().copy_(*t);
    model = grown;
    cfg = c;
    merged_.clear();
    merged_key_ = -1;
    lean.reset(), source_path.clear();
  } catch (const std::exception& e) {
    return Status::error(std::string(what) + ": " + first_line(e.what()));
  }
  return Status::ok();
}

Status Engine::Impl::set_vision_lora_rank(int rank) {
  if (rank == cfg.vision_lora_rank) return Status::ok();
  if (cfg.vision_lora_rank != 0)
    return Status::error(fmt::format("the critic already has vision LoRA of rank {}", cfg.vision_lora_rank));
  ModelConfig c = cfg;
  c.vision_lora_rank = rank;
  return grow(c, "vision LoRA");
}

Status Engine::Impl::set_speed_history(int n) {
  if (n == cfg.speed_history) return Status::ok();
  if (cfg.speed_history != 0)
    return Status::error(fmt::format("the critic already reads a speed history of {}", cfg.speed_history));
  ModelConfig c = cfg;
  c.speed_history = n;
  return grow(c, "speed history");
}

Status Engine::Impl::drop_polish() {
  if (cfg.polish_targets == 0) return Status::ok();
  ModelConfig c = cfg;
  c.polish_targets = 0;
  return grow(c, "polish adaptor");
}

Status Engine::Impl::set_polish_targets(int k) {
  if (k == cfg.polish_targets) return Status::ok();
  if (cfg.polish_targets != 0)
    return Status::error(fmt::format("the model already has a polish adaptor reading {} target points", cfg.polish_targets));
  ModelConfig c = cfg;
  c.polish_targets = k;
  return grow(c, "polish adaptor");
}

Result<FrameBatch> Engine::Impl::frame_input(const SensorFrame& f) const {
  return make_frame_batch({&f}, cfg);
}

int64_t Engine::Impl::weights_key() {
  int64_t key = 0;
  for (auto& b : model->s1->blocks)
    for (auto& p : b->parameters()) key += p._version() + 1;
  for (auto& l : model->critic_->lora)
    for (auto& p : l->parameters()) key += p._version() + 1;
  return key;
}

const std::vector<LayerWeights>& Engine::Impl::merged_weights() {
  int64_t key = weights_key();
  if (key != merged_key_ || merged_.empty()) {
    // Fresh copies, so an in-place update of the parameters never aliases the merged set.
    merged_ = model->lora_weights();
    for (auto& w : merged_)
      for (Tensor* t : {&w.ln1_w, &w.ln1_b, &w.qkv_w, &w.qkv_b, &w.out_w, &w.out_b, &w.ln2_w, &w.ln2_b,
                        &w.fc1_w, &w.fc1_b, &w.fc2_w, &w.fc2_b})
        *t = t->detach().clone();
    merged_key_ = key;
  }
  return merged_;
}

PlanBatch Engine::Impl::critic_step(const Tensor& ctx, const PlanBatch& a0, const EngineSettings& s,
                                    std::string* critique, bool* well_formed, int* steps, int* tokens,
                                    DecodeTrace* trace, const Tensor& polish_frame) {
  c10::InferenceMode guard;
  auto& m = *model;
  const int64_t na = kRoutePoints + kSpeedPoints;
  const auto& w = merged_weights();
  Tensor queries = m.critic_->refine_queries.unsqueeze(0);
  std::string text;  // the generated critique (empty in implicit mode)
  const bool polish = s.polish != PolishMode::Off && cfg.polish_targets > 0;
  TORCH_CHECK(!polish || polish_frame.defined(), "critic step: the polish adaptor needs the frame's polish features");
  auto finish = [&](PlanBatch a1) {
    if (polish) a1 = m.polish_as(s.polish, a0, a1, polish_frame);
    if (s.speed_merge == SpeedMerge::Slower) a1 = keep_slower_speed(a0, std::move(a1));
    if (s.speed_merge == SpeedMerge::Input) a1.speed = a0.speed.clone();
    if (s.route_merge == RouteMerge::Input || (s.route_merge == RouteMerge::Flagged && !critique_flags_direction(text)))
      a1.route = a0.route.clone();
    return a1;
  };
  if (s.mode == CriticMode::Implicit) {
    Tensor x = torch::cat({m.critic_prefix(ctx, a0, CriticMode::Implicit), queries}, 1);
    const int64_t T = x.size(1);
    Tensor h = m.backbone(w, x, nullptr, causal_mask(T));
    if (critique) *critique = "";
    if (well_formed) *well_formed = true;
    if (steps) ++*steps;
    return finish(m.refine_from(m.final_norm(h.narrow(1, T - na, na)), a0));
  }
  const int max_text = s.max_text_tokens > 0 ? std::min(s.max_text_tokens, cfg.max_text_tokens) : cfg.max_text_tokens;
  const int vocab = cfg.vocab_size;
  Tensor prefix = m.critic_prefix(ctx, a0, CriticMode::Language);
  KVCache cache;
  if (s.kv_cache) cache.init(cfg, 1, prefix.size(1) + max_text + 2 + na);
  std::vector<Tensor> seq;      // every embedding so far (uncached mode)
  std::vector<int> ids;         // BOS ..
  std::vector<int64_t> pending; // ids not yet through the backbone
  bool first = true;
  auto push = [&](int t) {
    ids.push_back(t);
    pending.push_back(t);
  };
  auto run = [&](bool final) -> Tensor {
    std::vector<Tensor> parts;
    if (first) parts.push_back(prefix);
    if (!pending.empty()) {
      Tensor idt = torch::from_blob(pending.data(), {1, static_cast<int64_t>(pending.size())}, torch::kLong);
      parts.push_back(m.text_embed(idt, static_cast<int64_t>(ids.size() - pending.size())));
    }
    if (final) parts.push_back(queries);
    Tensor x = parts.size() == 1 ? parts[0] : torch::cat(parts, 1);
    first = false;
    pending.clear();
    if (steps) ++*steps;
    const int64_t n = x.size(1);
    // The refinement queries (the last na rows of the final call) see the text up to
    // refine_visible_text only (ModelConfig::refine_reads).
    auto hide_text = [&](Tensor mask) {
      if (!final) return mask;
      const int64_t P = prefix.size(1), vis = refine_visible_text(ids, cfg);
      const int64_t len = static_cast<int64_t>(ids.size()), rows = mask.size(0);
      if (vis < len)
        mask.narrow(0, rows - na, na).narrow(1, P + vis, len - vis).fill_(-std::numeric_limits<float>::infinity());
      return mask;
    };
    if (s.kv_cache) return m.backbone(w, x, &cache, n > 1 ? hide_text(causal_mask(n, cache.len)) : Tensor());
    seq.push_back(x);
    Tensor all = torch::cat(seq, 1);
    const int64_t total = all.size(1);
    return m.backbone(w, all, nullptr, hide_text(causal_mask(total))).narrow(1, total - n, n);
  };
  auto decide = [&](const std::vector<int>* allowed) {
    Tensor h = run(false);
    Tensor logits = m.lm_logits(h.narrow(1, h.size(1) - 1, 1)).reshape({vocab}).contiguous();
    const int best = choose_token(logits.data_ptr<float>(), vocab, allowed, s);
    if (trace) {
      trace->decision_pos.push_back(static_cast<int>(ids.size()));
      trace->logits.push_back(logits.clone());
    }
    push(best);
    return best;
  };
  const bool ok = decode_critique(s.constrained, max_text, ids, push, decide);
  std::vector<int> text_ids(ids.begin() + 1, ids.end() - 1);
  text = Tokenizer::get().decode(text_ids);
  if (well_formed) *well_formed = ok && well_formed_ids(ids);
  if (tokens) *tokens += static_cast<int>(text_ids.size());
  if (trace) trace->ids = ids;
  const bool keep_a0 = s.gate_on_risk && text.find("=True") == std::string::npos;
  if (critique) *critique = text;
  if (keep_a0) return a0;
  if (s.expect_beams > 0) {
    const int64_t P = prefix.size(1);
    if (!s.kv_cache) {  // the beams share one cache of the prefix
      cache.init(cfg, 1, P + max_text + 2 + na);
      (void)m.backbone(w, prefix, &cache, causal_mask(P));
    }
    cache.len = P;
    return finish(expected_refinement(cache, P, a0, decision_beams(cache, P, s.expect_beams, max_text)));
  }
  Tensor h = run(true);
  return finish(m.refine_from(m.final_norm(h.narrow(1, h.size(1) - na, na)), a0));
}

namespace {

// A cache whose `rows` batch rows are all `one`'s (batch 1) first `len` positions, capacity kept.
KVCache repeat_cache(const KVCache& one, int64_t rows) {
  KVCache c;
  for (size_t l = 0; l < one.k.size(); ++l) {
    c.k.push_back(one.k[l].expand({rows, -1, -1, -1}).clone());
    c.v.push_back(one.v[l].expand({rows, -1, -1, -1}).clone());
  }
  c.len = one.len;
  return c;
}

// The first `rows` batch rows of `c` (views: writes go to `c`).
KVCache first_rows(KVCache& c, int64_t rows) {
  KVCache v;
  for (size_t l = 0; l < c.k.size(); ++l) {
    v.k.push_back(c.k[l].narrow(0, 0, rows));
    v.v.push_back(c.v[l].narrow(0, 0, rows));
  }
  v.len = c.len;
  return v;
}

// Indices grouped by their length (ascending length, then index), so each group is one batch.
std::vector<std::vector<size_t>> by_length(const std::vector<size_t>& lengths) {
  std::map<size_t, std::vector<size_t>> g;
  for (size_t i = 0; i < lengths.size(); ++i) g[lengths[i]].push_back(i);
  std::vector<std::vector<size_t>> out;
  for (auto& [len, v] : g) out.push_back(std::move(v));
  return out;
}

}  // namespace

Tensor Engine::Impl::run_after_prefix(KVCache& beams_cache, int64_t P, const std::vector<const std::vector<int>*>& rows,
                                      bool with_queries) {
  auto& m = *model;
  const int64_t B = static_cast<int64_t>(rows.size()), n_text = static_cast<int64_t>(rows[0]->size());
  std::vector<int64_t> flat;
  for (const auto* r : rows) flat.insert(flat.end(), r->begin(), r->end());
  Tensor idt = torch::from_blob(flat.data(), {B, n_text}, torch::kLong);
  Tensor x = m.text_embed(idt, 0);
  if (with_queries) x = torch::cat({x, m.critic_->refine_queries.unsqueeze(0).expand({B, -1, -1})}, 1);
  KVCache view = first_rows(beams_cache, B);
  view.len = P;
  return m.backbone(merged_weights(), x, &view, causal_mask(x.size(1), P));
}

std::vector<Engine::Impl::DecisionBeam> Engine::Impl::decision_beams(KVCache& cache, int64_t P, int beams,
                                                                     int max_text) {
  auto& m = *model;
  struct Live {
    DecisionBeam b;
    CritiqueGrammar g;
  };
  cache.len = P;
  // Every live beam re-runs its text (a few dozen tokens) after the cached prefix, one batch per
  // text length (the template keeps them in step, so one batch per decision).
  KVCache rows = repeat_cache(cache, beams);
  std::vector<Live> live(1), done;
  live[0].b.ids.push_back(Tokenizer::kBos);
  (void)live[0].g.advance(Tokenizer::kBos);
  while (!live.empty()) {
    std::vector<Live> open;  // beams at a decision
    std::vector<CritiqueGrammar::Next> at;
    for (auto& x : live) {
      auto n = x.g.next();
      while (n.forced >= 0 && n.forced != Tokenizer::kEos) {
        x.b.ids.push_back(n.forced);
        (void)x.g.advance(n.forced);
        n = x.g.next();
      }
      // Complete: the next token would be the first number (or the end, or over the text cap).
      const bool at_number = std::any_of(n.allowed.begin(), n.allowed.end(), is_digit_token);
      if (n.done || n.forced == Tokenizer::kEos || at_number || n.allowed.empty() ||
          static_cast<int>(x.b.ids.size()) - 1 >= max_text) {
        done.push_back(std::move(x));
      } else {
        open.push_back(std::move(x));
        at.push_back(n);
      }
    }
    std::vector<Live> next;
    std::vector<size_t> lengths;
    for (const auto& x : open) lengths.push_back(x.b.ids.size());
    for (const auto& group : by_length(lengths)) {
      std::vector<const std::vector<int>*> ids;
      for (size_t i : group) ids.push_back(&open[i].b.ids);
      Tensor h = run_after_prefix(rows, P, ids, false);
      const int64_t n = h.size(1);
      Tensor logits = m.lm_logits(h.narrow(1, n - 1, 1)).reshape({h.size(0), cfg.vocab_size}).to(torch::kDouble).contiguous();
      for (size_t gi = 0; gi < group.size(); ++gi) {
        const Live& x = open[group[gi]];
        const auto& allowed = at[group[gi]].allowed;
        const double* lp = logits.data_ptr<double>() + static_cast<int64_t>(gi) * cfg.vocab_size;
        double mx = -std::numeric_limits<double>::infinity(), sum = 0;
        for (int t : allowed) mx = std::max(mx, lp[t]);
        for (int t : allowed) sum += std::exp(lp[t] - mx);
        const double lse = mx + std::log(sum);
        for (int t : allowed) {
          Live c = x;
          c.b.ids.push_back(t);
          (void)c.g.advance(t);
          c.b.logp += lp[t] - lse;
          next.push_back(std::move(c));
        }
      }
    }
    // Ties keep the order children were made in: the grammar's token order within a parent.
    std::stable_sort(next.begin(), next.end(), [](const Live& a, const Live& b) { return a.b.logp > b.b.logp; });
    if (static_cast<int>(next.size()) > beams) next.resize(static_cast<size_t>(beams));
    live = std::move(next);
  }
  std::stable_sort(done.begin(), done.end(), [](const Live& a, const Live& b) { return a.b.logp > b.b.logp; });
  if (static_cast<int>(done.size()) > beams) done.resize(static_cast<size_t>(beams));
  std::vector<DecisionBeam> out;
  for (auto& x : done) out.push_back(std::move(x.b));
  return out;
}

PlanBatch Engine::Impl::expected_refinement(KVCache& cache, int64_t P, const PlanBatch& a0,
                                            const std::vector<DecisionBeam>& beams) {
  auto& m = *model;
  const int64_t na = kRoutePoints + kSpeedPoints;
  double mx = -std::numeric_limits<double>::infinity(), sum = 0;
  for (const auto& b : beams) mx = std::max(mx, b.logp);
  for (const auto& b : beams) sum += std::exp(b.logp - mx);
  cache.len = P;
  KVCache rows = repeat_cache(cache, static_cast<int64_t>(beams.size()));
  PlanBatch mean{torch::zeros_like(a0.route), torch::zeros_like(a0.speed)};
  std::vector<size_t> lengths;
  for (const auto& b : beams) lengths.push_back(b.ids.size());
  for (const auto& group : by_length(lengths)) {
    std::vector<const std::vector<int>*> ids;
    std::vector<double> w;
    for (size_t i : group) {
      ids.push_back(&beams[i].ids);
      w.push_back(std::exp(beams[i].logp - mx) / sum);
    }
    const int64_t B = static_cast<int64_t>(group.size());
    Tensor h = run_after_prefix(rows, P, ids, true);
    PlanBatch a0b{a0.route.expand({B, -1, -1}), a0.speed.expand({B, -1, -1})};
    PlanBatch r = m.refine_from(m.final_norm(h.narrow(1, h.size(1) - na, na)), a0b);
    Tensor wt = torch::tensor(w, torch::kDouble).to(torch::kFloat).view({B, 1, 1});
    mean.route.add_((r.route * wt).sum(0, true));
    mean.speed.add_((r.speed * wt).sum(0, true));
  }
  return mean;
}

Engine::Engine(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Engine::Engine(Engine&&) noexcept = default;
Engine& Engine::operator=(Engine&&) noexcept = default;
Engine::~Engine() = default;

const ModelConfig& Engine::config() const { return impl_->cfg; }

void use_one_thread() {
  static bool done = false;
  if (done) return;
  done = true;
  torch::set_num_threads(1);
  // libtorch does not know its BLAS is OpenBLAS (Debian: BLAS_INFO=generic), so set_num_threads
  // leaves OpenBLAS's pool alone, and OpenBLAS read OPENBLAS_NUM_THREADS when it was loaded,
  // before main() could set it. Tell it directly.
  using SetThreads = void (*)(int);
  if (auto fn = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) fn(1);
  try {
    at::set_num_interop_threads(1);
  } catch (const std::exception&) {  // already set, or work already started: keep going
  }
}

Result<Engine> Engine::create(ModelConfig config, uint64_t seed) {
  if (auto st = config.finalize(); !st) return st;
  try {
    torch::manual_seed(seed);
    return Engine(std::make_unique<Impl>(config));
  } catch (const std::exception& e) {
    return Status::error("engine: " + first_line(e.what()));
  }
}

ParameterCounts Engine::parameter_counts() const {
  ParameterCounts c;
  for (const auto& p : impl_->model->s1->parameters()) c.stage1 += p.numel();
  for (const auto& p : impl_->model->critic_->parameters()) c.critic += p.numel();
  for (const auto& l : impl_->model->critic_->lora)
    for (const auto& p : l->parameters()) c.lora += p.numel();
  for (const auto* v : {&impl_->model->critic_->conv_A, &impl_->model->critic_->conv_B})
    for (const auto& p : *v) c.lora += p.numel();
  return c;
}

int64_t Engine::Impl::all_weights_key() {
  uint64_t key = 1469598103934665603ull;
  auto mix = [&](uint64_t v) { key = (key ^ v) * 1099511628211ull; };
  for (const auto& p : model->parameters(true)) mix(reinterpret_cast<uintptr_t>(p.data_ptr())), mix(p._version());
  for (const auto& b : model->buffers(true)) mix(reinterpret_cast<uintptr_t>(b.data_ptr())), mix(b._version());
  return static_cast<int64_t>(key >> 1);
}

Result<std::unique_ptr<lean::Model>> Engine::Impl::lean_from_memory() {
  lean::TensorMap t;
  c10::InferenceMode guard;
  auto put = [&](const std::string& name, const Tensor& v) {
    Tensor c = v.detach().to(torch::kFloat).contiguous();
    lean::HostTensor& h = t[name];
    h.shape = c.sizes().vec();
    h.data.assign(c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
  };
  for (const auto& p : model->named_parameters(true)) put(p.key(), p.value());
  for (const auto& b : model->named_buffers(true)) put(b.key(), b.value());
  return lean::Model::build(cfg, t);
}

Status Engine::prepare(Backend backend) {
  if (backend == Backend::Torch) return Status::ok();
  auto& im = *impl_;
  const int64_t key = im.all_weights_key();
  if (im.lean && im.lean_key == key) return Status::ok();
  im.lean.reset();
  auto built = !im.source_path.empty() && key == im.source_key ? lean::Model::load(im.source_path) : im.lean_from_memory();
  if (!built) return Status::error(built.message());
  im.lean = std::move(*built);
  im.lean_key = key;
  return Status::ok();
}

namespace {
// The libtorch reference's frame (Engine::infer, infer_from).
Result<EngineOutput> torch_infer(Engine::Impl* impl_, const SensorFrame& frame, const EngineSettings& settings,
                                 const Plan* start) {
  using clk = std::chrono::steady_clock;
  try {
    c10::InferenceMode guard;
    auto t0 = clk::now();
    auto in = impl_->frame_input(frame);
    if (!in) return Status::error("engine: " + in.message());
    auto& m = *impl_->model;
    Tensor ctx = m.encode_context(*in);
    PlanBatch a0 = m.stage1(ctx);
    EngineOutput out;
    out.rough = plan_from(a0, 0);
    auto t1 = clk::now();
    out.stage1_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
    if (settings.mode == CriticMode::None) return out;
    PlanBatch cur = start ? make_plan_batch({*start}) : a0;
    ctx = m.critic_context(*in, ctx);
    if (settings.noise_sigma > 0) cur = make_plan_batch({noisy_plan(start ? *start : out.rough, settings, frame.step)});
    for (int k = 0; k < settings.refine_steps; ++k) {
      std::string text;
      bool wf = true;
      cur = impl_->critic_step(ctx, cur, settings, &text, &wf, &out.decode_steps, &out.text_tokens, nullptr, in->polish);
      out.refined.push_back(plan_from(cur, 0));
      out.critiques.push_back(std::move(text));
      out.well_formed.push_back(wf);
    }
    out.critic_ms = std::chrono::duration<double, std::milli>(clk::now() - t1).count();
    return out;
  } catch (const std::exception& e) {
    return Status::error("engine: " + first_line(e.what()));
  }
}

Result<EngineOutput> infer_on(Engine& e, const SensorFrame& frame, const EngineSettings& settings, const Plan* start) {
  use_one_thread();
  if (settings.refine_steps < 1) return Status::error("engine: refine_steps must be >= 1");
  if (Status st = settings.check_for(e.config()); !st) return Status::error("engine: " + st.message());
  if (settings.backend == Backend::Torch) return torch_infer(&e.impl(), frame, settings, start);
  if (Status st = e.prepare(Backend::Lean); !st) return Status::error("engine: " + st.message());
  return e.impl().lean->infer(frame, settings, start);
}
}  // namespace

Result<EngineOutput> Engine::infer(const SensorFrame& frame, const EngineSettings& settings) {
  return infer_on(*this, frame, settings, nullptr);
}

Result<EngineOutput> Engine::infer_from(const SensorFrame& frame, const Plan& a0, const EngineSettings& settings) {
  return infer_on(*this, frame, settings, &a0);
}

// ---------------------------------------------------------------------------------------------
// Checkpoints

namespace {
constexpr const char* kMagic = "criticvla-checkpoint 1";
}

Status Engine::save(const std::string& path, const CheckpointMeta& meta) const {
  try {
    c10::Dict<std::string, at::Tensor> dict;
    nlohmann::json list = nlohmann::json::array();
    for (const auto& p : impl_->model->named_parameters(true)) {
      dict.insert(p.key(), p.value().detach());
      list.push_back({{"name", p.key()}, {"shape", p.value().sizes().vec()}});
    }
    for (const auto& b : impl_->model->named_buffers(true)) {
      dict.insert(b.key(), b.value().detach());
      list.push_back({{"name", b.key()}, {"shape", b.value().sizes().vec()}});
    }
    std::vector<char> payload = torch::pickle_save(c10::IValue(dict));
    nlohmann::json header = {{"config", impl_->cfg.to_json()},
                             {"stage", meta.stage},
                             {"manifest", meta.manifest},
                             {"metrics", meta.metrics},
                             {"code_version", std::string(version()) + " (" + git_version() + ")"},
                             {"tensors", list},
                             {"payload_bytes", payload.size()}};
    std::string tmp = path + ".tmp";
    {
      std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
      if (!f) return Status::error("checkpoint " + path + ": cannot write");
      f << kMagic << '\n' << header.dump() << '\n';
      f.write(payload.data(), static_cast<std::streamsize>(payload.size()));
      if (!f) return Status::error("checkpoint " + path + ": write failed");
    }
    if (std::rename(tmp.c_str(), path.c_str()) != 0) return Status::error("checkpoint " + path + ": cannot rename");
    return Status::ok();
  } catch (const std::exception& e) {
    return Status::error("checkpoint " + path + ": " + first_line(e.what()));
  }
}

Result<Engine> Engine::load(const std::string& path, const ModelConfig* expected, CheckpointMeta* meta_out) {
  auto bad = [&](const std::string& m) { return Status::error("checkpoint " + path + ": " + m); };
  auto parts = lean::read_checkpoint_parts(path);  // magic, header, payload size
  if (!parts) return parts.status();
  const nlohmann::json& header = parts->header;
  const std::vector<char>& payload = parts->payload;
  auto cfg = ModelConfig::from_json(header["config"]);
  if (!cfg) return bad(cfg.message());
  if (expected) {
    ModelConfig want = *expected;
    (void)want.finalize();
    std::string d = cfg->diff(want);
    if (!d.empty()) return bad("another architecture: " + d + " (checkpoint vs expected)");
  }
  if (auto st = cfg->finalize(); !st) return bad(st.message());
  // Building the module draws its (then overwritten) initial weights: keep the caller's RNG state.
  auto gen = at::detail::getDefaultCPUGenerator();
  Tensor rng_state = gen.get_state();
  auto engine = create(*cfg, 0);
  gen.set_state(rng_state);
  if (!engine) return bad(engine.message());
  try {
    c10::IValue iv = torch::pickle_load(payload);
    if (!iv.isGenericDict()) return bad("payload is not a tensor dictionary");
    auto dict = iv.toGenericDict();
    auto& model = engine->impl_->model;
    torch::NoGradGuard ng;
    size_t used = 0;
    auto fill = [&](const std::string& name, Tensor& dst) -> Status {
      auto it = dict.find(c10::IValue(name));
      if (it == dict.end()) return bad("architecture mismatch: no tensor '" + name + "'");
      Tensor src = it->value().toTensor();
      if (src.sizes() != dst.sizes()) {
        std::ostringstream os;
        os << "architecture mismatch: tensor '" << name << "' is " << src.sizes() << " in the file, " << dst.sizes()
           << " in the model";
        return bad(os.str());
      }
      dst.copy_(src);
      ++used;
      return Status::ok();
    };
    for (auto& p : model->named_parameters(true))
      if (auto st = fill(p.key(), p.value()); !st) return st;
    for (auto& b : model->named_buffers(true))
      if (auto st = fill(b.key(), b.value()); !st) return st;
    if (used != dict.size()) return bad("architecture mismatch: the file has tensors the model lacks");
  } catch (const std::exception& e) {
    return bad(first_line(e.what()));
  }
  engine->impl_->source_path = path;
  engine->impl_->source_key = engine->impl_->all_weights_key();
  if (meta_out) {
    meta_out->stage = header.value("stage", "");
    meta_out->manifest = header.value("manifest", nlohmann::json::object());
    meta_out->metrics = header.value("metrics", nlohmann::json::object());
  }
  return engine;
}

// ---------------------------------------------------------------------------------------------
// Throughput probes

double measure_matmul_gflops(int n, int k, int m, int reps) {
  use_one_thread();
  c10::InferenceMode guard;
  Tensor a = torch::randn({n, k}), b = torch::randn({k, m});
  for (int i = 0; i < 3; ++i) (void)torch::mm(a, b);
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    auto t0 = std::chrono::steady_clock::now();
    Tensor c = torch::mm(a, b);
    t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(t.begin(), t.end());
  return 2.0 * n * k * m / t[t.size() / 2] / 1e9;
}

double measure_train_samples_per_s(Engine& engine, bool stage2, int batch, int steps) {
  use_one_thread();
  auto& impl = engine.impl();
  auto& m = *impl.model;
  const auto& c = impl.cfg;
  torch::manual_seed(7);
  FrameBatch in{torch::rand({batch, 3, c.image_height, c.image_width}) * 2 - 1,
                torch::randn({batch, c.n_targets, 2}) * 10, torch::rand({batch}) * 10, torch::randn({batch, 4}), Tensor()};
  PlanBatch gt{torch::randn({batch, kRoutePoints, 2}), torch::randn({batch, kSpeedPoints, 2})};
  std::string text =
      "risk: collision=True speed=True direction=False pedestrian=False stop_sign=False traffic_light=False\n"
      "action: reduce speed from 7.4 m/s to 3.5 m/s; collision risk with vehicle, proceed with caution and yield";
  auto tb = make_text_batch(std::vector<std::string>(static_cast<size_t>(batch), text), c);
  std::vector<Tensor> params;
  for (auto& p : (stage2 ? m.critic_->parameters() : m.s1->parameters())) params.push_back(p);
  for (auto& p : m.s1->parameters()) p.set_requires_grad(!stage2);
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(1e-4).weight_decay(0.1));
  std::vector<double> t;
  for (int i = 0; i < steps + 2; ++i) {
    auto t0 = std::chrono::steady_clock::now();
    opt.zero_grad();
    Losses l;
    if (stage2) {
      Tensor ctx;
      PlanBatch a0;
      {
        torch::NoGradGuard ng;
        ctx = m.encode_context(in);
        a0 = m.stage1(ctx);
      }
      l = critic_loss(m.critic(m.critic_context(in, ctx), a0, &*tb, CriticMode::Language), &*tb, gt);
    } else {
      l = stage1_loss(m.stage1(m.encode_context(in)), gt);
    }
    l.total.backward();
    torch::nn::utils::clip_grad_norm_(params, 0.3);
    opt.step();
    if (i >= 2) t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  for (auto& p : m.s1->parameters()) p.set_requires_grad(true);
  std::sort(t.begin(), t.end());
  return batch / t[t.size() / 2];
}

}  // namespace cvla::model
