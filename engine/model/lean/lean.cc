#include "engine/model/lean/lean.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>

#include "engine/controller.h"
#include "engine/model/lean/decode.h"
#include "engine/model/lean/inputs.h"
#include "engine/model/lean/ops.h"
#include "engine/model/tokenizer.h"

namespace cvla::model::lean {

namespace {

constexpr int kNa = kRoutePoints + kSpeedPoints;  // A0 tokens, refinement queries
constexpr double kVisionLoraScale = 2.0;          // CriticImpl::kVisionLoraScale (alpha = 2 r)
constexpr int kMaxTargets = 16;                   // the state tokens' stack buffer

// Row-major [rows, cols] floats -> a column-major matrix of the same shape.
Mat from_row_major(const float* p, Eigen::Index rows, Eigen::Index cols) {
  return Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(p, rows, cols);
}

// Takes tensors by name and shape; the first problem is kept (one line naming the tensor).
class Loader {
 public:
  explicit Loader(const TensorMap& t) : t_(t) {}
  const HostTensor* get(const std::string& name, std::vector<int64_t> shape) {
    if (!st_) return nullptr;
    auto it = t_.find(name);
    if (it == t_.end()) return fail("no tensor '" + name + "' (the config needs " + shape_string(shape) + ")");
    if (it->second.shape != shape)
      return fail("tensor '" + name + "' is " + shape_string(it->second.shape) + " in the file, the config needs " +
                  shape_string(shape));
    used_.insert(name);
    return &it->second;
  }
  Mat mat(const std::string& name, int64_t rows, int64_t cols) {  // a [rows, cols] tensor
    const HostTensor* h = get(name, {rows, cols});
    return h ? from_row_major(h->data.data(), rows, cols) : Mat::Zero(rows, cols);
  }
  Mat mat_t(const std::string& name, int64_t rows, int64_t cols) { return mat(name, rows, cols).transpose(); }
  Vec vec(const std::string& name, int64_t n) {
    const HostTensor* h = get(name, {n});
    return h ? Vec(Eigen::Map<const Vec>(h->data.data(), n)) : Vec::Zero(n);
  }
  Linear linear(const std::string& name, int64_t in, int64_t out) { return {mat(name + ".weight", out, in), vec(name + ".bias", out)}; }
  Mlp mlp(const std::string& name, const std::vector<int64_t>& widths, Act act) {
    Mlp m;
    m.act = act;
    for (size_t i = 0; i + 1 < widths.size(); ++i)
      m.layers.push_back(linear(name + ".l" + std::to_string(i), widths[i], widths[i + 1]));
    return m;
  }
  // Every tensor of the file must have been taken: one the lean path does not know is a layer it
  // would silently skip.
  Status finish() {
    if (!st_) return st_;
    for (const auto& [name, t] : t_)
      if (!used_.count(name)) return Status::error("unknown tensor '" + name + "' " + shape_string(t.shape) +
                                                   " (a layer the lean path does not run)");
    return Status::ok();
  }

 private:
  const HostTensor* fail(std::string m) {
    st_ = Status::error(std::move(m));
    return nullptr;
  }
  const TensorMap& t_;
  std::set<std::string> used_;
  Status st_;
};

struct Layer {
  Vec ln1_w, ln1_b, ln2_w, ln2_b;
  Linear qkv, out, fc1, fc2;
};

float desired_speed(const float* speed) {  // plan_desired_speed's |W[to] - W[from]| (keep_slower_speed)
  const float dx = speed[2 * ctrl::kDesiredTo] - speed[2 * ctrl::kDesiredFrom];
  const float dy = speed[2 * ctrl::kDesiredTo + 1] - speed[2 * ctrl::kDesiredFrom + 1];
  return std::sqrt(dx * dx + dy * dy);
}

// A plan as 60 floats: 20 route points, then 10 speed points, x y each (the reference's float A0).
using PlanF = std::array<float, 2 * kNa>;
PlanF to_f(const Plan& p) {
  PlanF o;
  for (int i = 0; i < kRoutePoints; ++i) o[2 * i] = static_cast<float>(p.route[i].x()), o[2 * i + 1] = static_cast<float>(p.route[i].y());
  for (int i = 0; i < kSpeedPoints; ++i)
    o[2 * (kRoutePoints + i)] = static_cast<float>(p.speed[i].x()), o[2 * (kRoutePoints + i) + 1] = static_cast<float>(p.speed[i].y());
  return o;
}
Plan to_plan(const PlanF& f) {
  Plan p;
  for (int i = 0; i < kRoutePoints; ++i) p.route[i] = Vec2(f[2 * i], f[2 * i + 1]);
  for (int i = 0; i < kSpeedPoints; ++i) p.speed[i] = Vec2(f[2 * (kRoutePoints + i)], f[2 * (kRoutePoints + i) + 1]);
  return p;
}

}  // namespace

struct Model::Impl {
  ModelConfig c;
  int d = 0, nv = 0, ns = 0, nctx = 0, nq = 0, P = 0, cap = 0, vocab = 0;
  // Stage-1
  std::vector<Conv> convs, critic_convs;  // critic_convs: with vision LoRA merged (vision_lora_rank > 0)
  Mat vis_pos, state_type, prompt, queries;  // d x tokens
  Mlp state_adaptor, route_head, speed_head;
  std::vector<Layer> base, merged;  // merged: W + alpha / r (B A)
  Vec lnf_w, lnf_b;
  // Critic
  Mat tok_emb, text_pos, a0_pos, refine_queries;  // d x tokens
  Mat lm_w;                                       // vocab x d
  Vec lm_b;
  Mlp route_enc, speed_enc, route_delta, speed_delta, motion, polish_route, polish_speed;
  // Buffers (allocated once).
  Mat img, col, act0, act1;     // vision
  Mat ctx, cctx, prefix;        // d x nctx, d x nctx, d x P
  Mat x, h, qkv, o, ff, scores, logits;
  std::vector<Mat> kc, vc;      // per layer, d x cap
  Mat s0, s1, io0, io1;         // MLP scratch and inputs / outputs
  std::vector<float> polish_frame;  // the frame's polish_features (encode)
  PlanF a0f{};
  Plan a0;
  int cache_len = 0;

  Status load(const ModelConfig& cfg, const TensorMap& t);
  void vision(const std::vector<Conv>& cv, MatRef tokens);
  void backbone(const std::vector<Layer>& w, int n, const Hide& hide);
  void final_norm_cols(int from, int n, MatRef out);
  void refine(int from, const PlanF& a0, PlanF* a1);
  void polish(const PlanF& a0, const PlanF& a1, PlanF* out, PolishMode mode);
};

Status Model::Impl::load(const ModelConfig& cfg, const TensorMap& t) {
  c = cfg;
  d = c.d_model, nv = c.visual_tokens(), ns = c.state_tokens(), nctx = nv + ns;
  nq = c.route_queries + c.speed_queries, vocab = c.vocab_size;
  P = nctx + 1 + kNa;
  const int max_text = c.max_text_tokens;
  cap = std::max(nctx + 1 + nq, P + max_text + 2 + kNa);
  if (d % c.n_heads) return Status::error("d_model is not a multiple of n_heads");
  if (c.n_targets > kMaxTargets) return Status::error("n_targets " + std::to_string(c.n_targets) + " is over the lean path's " + std::to_string(kMaxTargets));
  if (vocab != Tokenizer::get().size())
    return Status::error("vocab_size " + std::to_string(vocab) + " is not the tokenizer's " +
                         std::to_string(Tokenizer::get().size()));
  Loader L(t);
  int cin = 3, hh = c.image_height, ww = c.image_width;
  size_t col_rows = 0, col_cols = 0, act_rows = 0, act_cols = 0;
  for (size_t i = 0; i < c.conv_kernels.size(); ++i) {
    Conv cv;
    cv.cin = cin, cv.cout = i < c.conv_channels.size() ? c.conv_channels[i] : d, cv.k = c.conv_kernels[i];
    cv.stride = c.conv_strides[i], cv.pad = cv.k / 2;
    const std::string n = "s1.conv" + std::to_string(i);
    const int64_t fan = static_cast<int64_t>(cin) * cv.k * cv.k;
    if (const HostTensor* w = L.get(n + ".weight", {cv.cout, cin, cv.k, cv.k})) cv.w = from_row_major(w->data.data(), cv.cout, fan);
    cv.b = L.vec(n + ".bias", cv.cout);
    const int ho = cv.out_size(hh), wo = cv.out_size(ww);
    col_rows = std::max(col_rows, static_cast<size_t>(fan)), col_cols = std::max(col_cols, static_cast<size_t>(ho * wo));
    act_rows = std::max(act_rows, static_cast<size_t>(cv.cout)), act_cols = std::max(act_cols, static_cast<size_t>(ho * wo));
    hh = ho, ww = wo;
    if (c.vision_lora_rank > 0) {
      Conv m = cv;
      const std::string ln = "critic.conv" + std::to_string(i);
      Mat A = L.mat(ln + "_A", c.vision_lora_rank, fan), B = L.mat(ln + "_B", cv.cout, c.vision_lora_rank);
      if (cv.w.size()) m.w = cv.w + static_cast<float>(kVisionLoraScale) * (B * A);
      critic_convs.push_back(std::move(m));
    }
    convs.push_back(std::move(cv));
    cin = convs.back().cout;
  }
  if (hh * ww != nv) return Status::error("the convolutions give " + std::to_string(hh * ww) + " visual tokens, the config " + std::to_string(nv));
  vis_pos = L.mat_t("s1.vis_pos", nv, d);
  state_adaptor = L.mlp("s1.state_adaptor", {3, c.state_hidden, c.state_hidden, d}, Act::ReLU);
  state_type = L.mat_t("s1.state_type", ns, d);
  prompt = L.mat_t("s1.prompt", 1, d);
  queries = L.mat_t("s1.queries", nq, d);
  const double lora_s = c.lora_alpha / c.lora_rank;
  for (int i = 0; i < c.n_layers; ++i) {
    const std::string n = "s1.block" + std::to_string(i) + ".";
    Layer l;
    l.ln1_w = L.vec(n + "ln1_w", d), l.ln1_b = L.vec(n + "ln1_b", d);
    l.qkv = {L.mat(n + "qkv_w", 3 * d, d), L.vec(n + "qkv_b", 3 * d)};
    l.out = {L.mat(n + "out_w", d, d), L.vec(n + "out_b", d)};
    l.ln2_w = L.vec(n + "ln2_w", d), l.ln2_b = L.vec(n + "ln2_b", d);
    l.fc1 = {L.mat(n + "fc1_w", c.d_ff, d), L.vec(n + "fc1_b", c.d_ff)};
    l.fc2 = {L.mat(n + "fc2_w", d, c.d_ff), L.vec(n + "fc2_b", d)};
    Layer m = l;
    const std::string ln = "critic.lora" + std::to_string(i) + ".";
    const int r = c.lora_rank;
    auto merge = [&](Linear& lin, const std::string& what, int64_t out, int64_t in) {
      Mat A = L.mat(ln + what + "_A", r, in), B = L.mat(ln + what + "_B", out, r);
      lin.w += static_cast<float>(lora_s) * (B * A);  // merged once, at load
    };
    merge(m.qkv, "qkv", 3 * d, d), merge(m.out, "out", d, d), merge(m.fc1, "fc1", c.d_ff, d), merge(m.fc2, "fc2", d, c.d_ff);
    base.push_back(std::move(l));
    merged.push_back(std::move(m));
  }
  lnf_w = L.vec("s1.lnf_w", d), lnf_b = L.vec("s1.lnf_b", d);
  route_head = L.mlp("s1.route_head", {d, c.head_hidden, 2 * kRoutePoints / c.route_queries}, Act::SiLU);
  speed_head = L.mlp("s1.speed_head", {d, c.head_hidden, 2 * kSpeedPoints / c.speed_queries}, Act::SiLU);
  tok_emb = L.mat_t("critic.tok_emb", vocab, d);
  text_pos = L.mat_t("critic.text_pos", max_text + 2, d);
  route_enc = L.mlp("critic.route_enc", {2, c.enc_hidden1, c.enc_hidden2, d}, Act::ReLU);
  speed_enc = L.mlp("critic.speed_enc", {2, c.enc_hidden1, c.enc_hidden2, d}, Act::ReLU);
  a0_pos = L.mat_t("critic.a0_pos", kNa, d);
  refine_queries = L.mat_t("critic.refine_queries", kNa, d);
  route_delta = L.mlp("critic.route_delta", {d, 2 * c.adaptor_hidden, c.adaptor_hidden, 2}, Act::SiLU);
  speed_delta = L.mlp("critic.speed_delta", {d, 2 * c.adaptor_hidden, c.adaptor_hidden, 2}, Act::SiLU);
  lm_w = L.mat("critic.lm_w", vocab, d);
  lm_b = L.vec("critic.lm_b", vocab);
  if (c.speed_history > 0) motion = L.mlp("critic.motion_adaptor", {4, c.state_hidden, c.state_hidden, d}, Act::ReLU);
  if (c.polish_targets > 0) {
    const int64_t ph = polish_hidden(c), f = polish_frame_inputs(c), r = 2 * kRoutePoints, s = 2 * kSpeedPoints;
    polish_route = L.mlp("critic.polish_route", {2 * r + f, ph, ph, r}, Act::ReLU);
    polish_speed = L.mlp("critic.polish_speed", {2 * s + f, ph, ph, s}, Act::ReLU);
    polish_frame.assign(static_cast<size_t>(f), 0.0f);
  }
  if (Status st = L.finish(); !st) return st;

  // Buffers: the widest of every use, once.
  img = Mat::Zero(3, static_cast<Eigen::Index>(c.image_height) * c.image_width);
  col = Mat::Zero(static_cast<Eigen::Index>(col_rows), static_cast<Eigen::Index>(col_cols));
  act0 = Mat::Zero(static_cast<Eigen::Index>(act_rows), static_cast<Eigen::Index>(act_cols));
  act1 = act0;
  ctx = Mat::Zero(d, nctx), cctx = ctx, prefix = Mat::Zero(d, P);
  x = Mat::Zero(d, cap), h = x, o = x;
  qkv = Mat::Zero(3 * d, cap), ff = Mat::Zero(c.d_ff, cap), scores = Mat::Zero(cap, cap);
  logits = Mat::Zero(vocab, 1);
  kc.assign(static_cast<size_t>(c.n_layers), Mat::Zero(d, cap));
  vc = kc;
  int widest = 0, io = 2 * kRoutePoints + polish_frame_inputs(c);
  for (const Mlp* m : {&state_adaptor, &route_head, &speed_head, &route_enc, &speed_enc, &route_delta, &speed_delta,
                       &motion, &polish_route, &polish_speed}) {
    if (m->layers.empty()) continue;
    widest = std::max(widest, m->widest_hidden());
    io = std::max({io, m->in(), m->out()});
  }
  const int cols = std::max({kRoutePoints, ns, c.route_queries, c.speed_queries});
  s0 = Mat::Zero(widest, cols), s1 = s0;
  io0 = Mat::Zero(std::max(io, d), cols), io1 = io0;
  return Status::ok();
}

void Model::Impl::vision(const std::vector<Conv>& cv, MatRef tokens) {
  int hh = c.image_height, ww = c.image_width;
  Mat* bufs[2] = {&act0, &act1};
  for (size_t i = 0; i < cv.size(); ++i) {
    const Conv& k = cv[i];
    const int ho = k.out_size(hh), wo = k.out_size(ww);
    const Eigen::Index n = static_cast<Eigen::Index>(ho) * wo;
    const CMatRef in = i == 0 ? CMatRef(img) : CMatRef(bufs[(i + 1) % 2]->topLeftCorner(k.cin, static_cast<Eigen::Index>(hh) * ww));
    if (i + 1 == cv.size()) {
      conv2d(k, in, hh, ww, col, tokens);
    } else {
      auto out = bufs[i % 2]->topLeftCorner(k.cout, n);
      conv2d(k, in, hh, ww, col, out);
      activate(Act::ReLU, out);
    }
    hh = ho, ww = wo;
  }
  tokens += vis_pos;
}

// x's first n columns: the new tokens after cache_len cached positions; replaced by their hidden
// states and appended to the cache.
void Model::Impl::backbone(const std::vector<Layer>& w, int n, const Hide& hide) {
  const int past = cache_len, Lk = past + n;
  auto X = x.leftCols(n), H = h.leftCols(n), QKV = qkv.leftCols(n), O = o.leftCols(n), FF = ff.leftCols(n);
  for (size_t l = 0; l < w.size(); ++l) {
    const Layer& lw = w[l];
    layer_norm(lw.ln1_w, lw.ln1_b, X, H);
    linear(lw.qkv, H, QKV);
    kc[l].middleCols(past, n) = QKV.middleRows(d, d);
    vc[l].middleCols(past, n) = QKV.middleRows(2 * d, d);
    attention(QKV.topRows(d), kc[l].leftCols(Lk), vc[l].leftCols(Lk), c.n_heads, past, hide, scores, O);
    linear(lw.out, O, H);
    X += H;
    layer_norm(lw.ln2_w, lw.ln2_b, X, H);
    linear(lw.fc1, H, FF);
    activate(Act::GELU, FF);
    linear(lw.fc2, FF, H);
    X += H;
  }
  cache_len += n;
}

void Model::Impl::final_norm_cols(int from, int n, MatRef out) { layer_norm(lnf_w, lnf_b, x.middleCols(from, n), out); }

void Model::Impl::refine(int from, const PlanF& a0, PlanF* a1) {
  auto hq = h.leftCols(kNa);
  final_norm_cols(from, kNa, hq);
  auto dr = io0.topLeftCorner(2, kRoutePoints), ds = io1.topLeftCorner(2, kSpeedPoints);
  mlp(route_delta, hq.leftCols(kRoutePoints), dr, s0, s1);
  mlp(speed_delta, hq.rightCols(kSpeedPoints), ds, s0, s1);
  for (int i = 0; i < kRoutePoints; ++i)
    for (int k = 0; k < 2; ++k) (*a1)[2 * i + k] = a0[2 * i + k] + dr(k, i);
  for (int i = 0; i < kSpeedPoints; ++i)
    for (int k = 0; k < 2; ++k) (*a1)[2 * (kRoutePoints + i) + k] = a0[2 * (kRoutePoints + i) + k] + ds(k, i);
}

// The polish adaptor: [a1 part * s, a0 part * s, the frame's polish features] -> a correction of
// the part; both parts read the unpolished a1 (as the reference's polish()).
void Model::Impl::polish(const PlanF& a0, const PlanF& a1, PlanF* out, PolishMode mode) {
  const float s = static_cast<float>(c.plan_scale);
  const int f = polish_frame_inputs(c);
  *out = a1;
  auto run = [&](const Mlp& mp, int off, int n) {
    auto in = io0.topLeftCorner(2 * n + f, 1);
    for (int i = 0; i < n; ++i) in(i, 0) = a1[static_cast<size_t>(off + i)] * s, in(n + i, 0) = a0[static_cast<size_t>(off + i)] * s;
    for (int i = 0; i < f; ++i) in(2 * n + i, 0) = polish_frame[static_cast<size_t>(i)];
    auto y = io1.topLeftCorner(n, 1);
    mlp(mp, in, y, s0.leftCols(1), s1.leftCols(1));
    for (int i = 0; i < n; ++i) (*out)[static_cast<size_t>(off + i)] = a1[static_cast<size_t>(off + i)] + y(i, 0);
  };
  if (mode != PolishMode::Speed) run(polish_route, 0, 2 * kRoutePoints);
  if (mode != PolishMode::Route) run(polish_speed, 2 * kRoutePoints, 2 * kSpeedPoints);
}

// ---------------------------------------------------------------------------------------------

Model::Model(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Model::~Model() = default;
const ModelConfig& Model::config() const { return impl_->c; }
const float* Model::stage1_context() const { return impl_->ctx.data(); }
const float* Model::critic_context() const { return impl_->cctx.data(); }
int Model::context_tokens() const { return impl_->nctx; }
const Plan& Model::a0() const { return impl_->a0; }

Result<std::unique_ptr<Model>> Model::build(const ModelConfig& config, const TensorMap& tensors) {
  auto impl = std::make_unique<Impl>();
  if (Status st = impl->load(config, tensors); !st) return Status::error("lean model: " + st.message());
  return std::unique_ptr<Model>(new Model(std::move(impl)));
}

Result<std::unique_ptr<Model>> Model::load(const std::string& path, CheckpointMeta* meta) {
  auto file = read_checkpoint(path);
  if (!file) return file.status();
  auto impl = std::make_unique<Impl>();
  if (Status st = impl->load(file->config, file->tensors); !st) return Status::error("checkpoint " + path + ": " + st.message());
  if (meta) {
    meta->stage = file->stage;
    meta->manifest = file->manifest;
  }
  return std::unique_ptr<Model>(new Model(std::move(impl)));
}

Status Model::encode(const SensorFrame& f, bool critic) {
  Impl& m = *impl_;
  const ModelConfig& c = m.c;
  if (Status st = image_hwc(f.front, c, m.img.data()); !st) return st;
  m.vision(m.convs, m.ctx.leftCols(m.nv));
  // State tokens: one per target point (x, y, 0) and one for the speed (0, 0, v), scaled.
  auto rows = m.io0.topLeftCorner(3, m.ns);
  rows.setZero();
  float tp[2 * kMaxTargets];
  put_targets(f.target_points, c.n_targets, tp);
  for (int i = 0; i < c.n_targets; ++i)
    rows(0, i) = tp[2 * i] * static_cast<float>(c.target_scale), rows(1, i) = tp[2 * i + 1] * static_cast<float>(c.target_scale);
  rows(2, c.n_targets) = static_cast<float>(f.speed) * static_cast<float>(c.speed_scale);
  auto st = m.ctx.rightCols(m.ns);
  mlp(m.state_adaptor, rows, st, m.s0, m.s1);
  st += m.state_type;
  // Stage-1: [context | prompt | queries] -> queries' outputs -> heads -> cumulative deltas.
  const int T = m.nctx + 1 + m.nq;
  m.x.leftCols(m.nctx) = m.ctx;
  m.x.col(m.nctx) = m.prompt.col(0);
  m.x.middleCols(m.nctx + 1, m.nq) = m.queries;
  m.cache_len = 0;
  m.backbone(m.base, T, Hide{});
  auto hq = m.h.leftCols(m.nq);
  m.final_norm_cols(T - m.nq, m.nq, hq);
  auto r = m.io1.topLeftCorner(2 * kRoutePoints / c.route_queries, c.route_queries);
  mlp(m.route_head, hq.leftCols(c.route_queries), r, m.s0, m.s1);
  // Query q's output rows 2p, 2p + 1 are point q * ppq + p (the reference's reshape to [20, 2]).
  const int rpq = kRoutePoints / c.route_queries, spq = kSpeedPoints / c.speed_queries;
  float sx = 0, sy = 0;
  for (int i = 0; i < kRoutePoints; ++i) {
    sx += r(2 * (i % rpq), i / rpq), sy += r(2 * (i % rpq) + 1, i / rpq);
    m.a0f[2 * i] = sx, m.a0f[2 * i + 1] = sy;
  }
  auto sp = m.io1.topLeftCorner(2 * kSpeedPoints / c.speed_queries, c.speed_queries);
  mlp(m.speed_head, hq.rightCols(c.speed_queries), sp, m.s0, m.s1);
  sx = sy = 0;
  for (int i = 0; i < kSpeedPoints; ++i) {
    sx += sp(2 * (i % spq), i / spq), sy += sp(2 * (i % spq) + 1, i / spq);
    m.a0f[2 * (kRoutePoints + i)] = sx, m.a0f[2 * (kRoutePoints + i) + 1] = sy;
  }
  m.a0 = to_plan(m.a0f);
  if (!critic) return Status::ok();
  // The critic's context: its own visual tokens with vision LoRA, the motion adaptor's output
  // added to the speed state token with a speed history.
  if (c.vision_lora_rank > 0) {
    m.vision(m.critic_convs, m.cctx.leftCols(m.nv));
    m.cctx.rightCols(m.ns) = m.ctx.rightCols(m.ns);
  } else {
    m.cctx = m.ctx;
  }
  if (c.speed_history > 0) {
    auto mf = motion_features(f.speed, f.past_speed, f.past_speed_known);
    auto in = m.io0.topLeftCorner(4, 1);
    for (int i = 0; i < 4; ++i) in(i, 0) = mf[static_cast<size_t>(i)];
    auto out = m.io1.topLeftCorner(m.d, 1);
    mlp(m.motion, in, out, m.s0.leftCols(1), m.s1.leftCols(1));
    m.cctx.col(m.nctx - 1) += out;
  }
  if (c.polish_targets > 0)
    put_polish_features(f, c, m.polish_frame.data());
  return Status::ok();
}

StepResult Model::critic_step(const Plan& a0_plan, const EngineSettings& s, StepTrace* trace) {
  Impl& m = *impl_;
  const ModelConfig& c = m.c;
  const PlanF a0 = to_f(a0_plan);
  StepResult res;
  // The prefix: [critic context | <critic> or <implicit> | A0 route tokens | A0 speed tokens].
  const int prompt_id = s.mode == CriticMode::Implicit ? Tokenizer::kImplicitPrompt : Tokenizer::kCriticPrompt;
  m.prefix.leftCols(m.nctx) = m.cctx;
  m.prefix.col(m.nctx) = m.tok_emb.col(prompt_id);
  const float ps = static_cast<float>(c.plan_scale);
  auto enc = [&](const Mlp& e, int first, int n) {
    auto in = m.io0.topLeftCorner(2, n);
    for (int i = 0; i < n; ++i) in(0, i) = a0[static_cast<size_t>(2 * (first + i))] * ps, in(1, i) = a0[static_cast<size_t>(2 * (first + i) + 1)] * ps;
    auto out = m.prefix.middleCols(m.nctx + 1 + first, n);
    mlp(e, in, out, m.s0, m.s1);
    out += m.a0_pos.middleCols(first, n);
  };
  enc(m.route_enc, 0, kRoutePoints);
  enc(m.speed_enc, kRoutePoints, kSpeedPoints);
  std::string& text = res.critique;
  auto finish = [&](const PlanF& a1_in) {
    PlanF a1 = a1_in;
    if (trace) trace->refined = to_plan(a1_in), trace->refined_valid = true;
    if (s.polish != PolishMode::Off && c.polish_targets > 0) m.polish(a0, a1_in, &a1, s.polish);
    const int so = 2 * kRoutePoints;
    if (s.speed_merge == SpeedMerge::Slower && desired_speed(&a1[so]) > desired_speed(&a0[so]))
      std::copy(a0.begin() + so, a0.end(), a1.begin() + so);
    if (s.speed_merge == SpeedMerge::Input) std::copy(a0.begin() + so, a0.end(), a1.begin() + so);
    if (s.route_merge == RouteMerge::Input || (s.route_merge == RouteMerge::Flagged && text.find("direction=True") == std::string::npos))
      std::copy(a0.begin(), a0.begin() + so, a1.begin());
    res.plan = to_plan(a1);
  };
  PlanF a1{};
  if (s.mode == CriticMode::Implicit) {
    m.x.leftCols(m.P) = m.prefix;
    m.x.middleCols(m.P, kNa) = m.refine_queries;
    m.cache_len = 0;
    m.backbone(m.merged, m.P + kNa, Hide{});
    ++res.backbone_calls;
    m.refine(m.P, a0, &a1);
    finish(a1);
    return res;
  }
  const int max_text = s.max_text_tokens > 0 ? std::min(s.max_text_tokens, c.max_text_tokens) : c.max_text_tokens;
  std::vector<int> ids;  // BOS ..
  ids.reserve(static_cast<size_t>(max_text + 2));
  int pending = 0;       // ids not yet through the backbone (the last `pending` of ids)
  bool first = true;
  m.cache_len = 0;
  auto push = [&](int t) {
    ids.push_back(t);
    ++pending;
  };
  // One backbone call over what is new: the prefix (first call), the pending ids (forced template
  // tokens and the last decision, in one pass) and, in the final call, the refinement queries.
  // Returns the column of the last new token in x.
  auto run = [&](bool final) {
    int n = 0;
    if (first) m.x.leftCols(m.P) = m.prefix, n = m.P;
    const int len = static_cast<int>(ids.size());
    for (int i = len - pending; i < len; ++i, ++n)
      m.x.col(n) = m.tok_emb.col(ids[static_cast<size_t>(i)]) + m.text_pos.col(i);
    Hide hide;
    if (final) {
      m.x.middleCols(n, kNa) = m.refine_queries;
      n += kNa;
      // The refinement queries see the text up to refine_visible_text only.
      int vis = len;
      if (c.refine_reads == "decisions")
        for (int i = 0; i < len; ++i) {
          const std::string& p = Tokenizer::get().piece(ids[static_cast<size_t>(i)]);
          if (p.size() == 1 && p[0] >= '0' && p[0] <= '9') {
            vis = i;
            break;
          }
        }
      hide = {n - kNa, m.P + vis, m.P + len};
    }
    first = false;
    pending = 0;
    ++res.backbone_calls;
    m.backbone(m.merged, n, hide);
    return n - 1;
  };
  auto decide = [&](const std::vector<int>* allowed) {
    const int last = run(false);
    auto hn = m.h.col(0);
    layer_norm(m.lnf_w, m.lnf_b, m.x.col(last), hn);
    m.logits.noalias() = m.lm_w * hn;
    m.logits += m.lm_b;
    const int best = choose_token(m.logits.data(), m.vocab, allowed, s);
    if (trace) {
      trace->decision_pos.push_back(static_cast<int>(ids.size()));
      trace->logits.emplace_back(m.logits.data(), m.logits.data() + m.vocab);
    }
    push(best);
    return best;
  };
  const bool ok = decode_critique(s.constrained, max_text, ids, push, decide);
  const std::vector<int> text_ids(ids.begin() + 1, ids.end() - 1);
  text = Tokenizer::get().decode(text_ids);
  res.well_formed = ok && well_formed_ids(ids);
  res.text_tokens = static_cast<int>(text_ids.size());
  if (trace) trace->ids = ids;
  if (s.gate_on_risk && text.find("=True") == std::string::npos) {
    res.plan = a0_plan;  // the reference returns its input batch itself: no polish, no merges
    return res;
  }
  const int last = run(true);
  m.refine(last + 1 - kNa, a0, &a1);
  finish(a1);
  return res;
}

Result<EngineOutput> Model::infer(const SensorFrame& f, const EngineSettings& s, const Plan* start) {
  using clk = std::chrono::steady_clock;
  if (s.refine_steps < 1) return Status::error("engine: refine_steps must be >= 1");
  if (Status st = s.check_for(impl_->c); !st) return Status::error("engine: " + st.message());
  if (s.mode != CriticMode::None && s.expect_beams > 0)
    return Status::error("engine: backend=lean does not run expect_beams (use backend=torch)");
  auto t0 = clk::now();
  if (Status st = encode(f, s.mode != CriticMode::None); !st) return Status::error("engine: " + st.message());
  EngineOutput out;
  out.rough = impl_->a0;
  auto t1 = clk::now();
  out.stage1_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
  if (s.mode == CriticMode::None) return out;
  // The reference hands A0 on as its float tensor; noise goes through a double Plan and back.
  Plan cur = start ? to_plan(to_f(*start)) : out.rough;
  if (s.noise_sigma > 0) cur = to_plan(to_f(noisy_plan(start ? *start : out.rough, s, f.step)));
  for (int k = 0; k < s.refine_steps; ++k) {
    StepResult r = critic_step(cur, s);
    cur = r.plan;
    out.refined.push_back(cur);
    out.critiques.push_back(std::move(r.critique));
    out.well_formed.push_back(r.well_formed);
    out.decode_steps += r.backbone_calls;
    out.text_tokens += r.text_tokens;
  }
  out.critic_ms = std::chrono::duration<double, std::milli>(clk::now() - t1).count();
  return out;
}

}  // namespace cvla::model::lean
