// The theorem check (engine/train/theorem.h).
#include "engine/train/theorem.h"

#include <Eigen/Dense>
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "engine/model/vla.h"

namespace cvla::train {

std::vector<float> action_vector(const Plan& a) {
  std::vector<float> v;
  v.reserve(kActionDims);
  for (const auto& p : a.route) v.push_back(static_cast<float>(p.x())), v.push_back(static_cast<float>(p.y()));
  for (const auto& p : a.speed) v.push_back(static_cast<float>(p.x())), v.push_back(static_cast<float>(p.y()));
  return v;
}

double action_distance(const Plan& a, const Plan& b) {
  double s = 0;
  for (size_t i = 0; i < a.route.size(); ++i) s += (a.route[i] - b.route[i]).squaredNorm();
  for (size_t i = 0; i < a.speed.size(); ++i) s += (a.speed[i] - b.speed[i]).squaredNorm();
  return std::sqrt(s);
}

void ActionSet::add(const Plan& a) {
  auto v = action_vector(a);
  rows_.insert(rows_.end(), v.begin(), v.end());
}

std::vector<double> ActionSet::distances(const std::vector<Plan>& queries) const {
  using Mat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const int64_t nq = static_cast<int64_t>(queries.size()), nt = size();
  std::vector<double> best(static_cast<size_t>(nq), std::numeric_limits<double>::infinity());
  if (nq == 0 || nt == 0) return best;
  Mat q(nq, kActionDims);
  for (int64_t i = 0; i < nq; ++i) {
    auto v = action_vector(queries[static_cast<size_t>(i)]);
    for (int k = 0; k < kActionDims; ++k) q(i, k) = v[static_cast<size_t>(k)];
  }
  // |t - q|^2 = |t|^2 - 2 t.q + |q|^2, in blocks of T; the winner is then recomputed exactly in
  // double so float cancellation cannot decide the reported distance.
  Eigen::VectorXf qn = q.rowwise().squaredNorm();
  std::vector<int64_t> arg(static_cast<size_t>(nq), -1);
  std::vector<float> bestf(static_cast<size_t>(nq), std::numeric_limits<float>::infinity());
  constexpr int64_t kBlock = 8192;
  for (int64_t b = 0; b < nt; b += kBlock) {
    const int64_t n = std::min(kBlock, nt - b);
    Eigen::Map<const Mat> t(rows_.data() + b * kActionDims, n, kActionDims);
    Mat d2 = (-2.0f * t * q.transpose()).eval();
    d2.colwise() += t.rowwise().squaredNorm();
    for (int64_t j = 0; j < nq; ++j) {
      Eigen::Index r;
      float m = d2.col(j).minCoeff(&r) + qn(j);
      if (m < bestf[static_cast<size_t>(j)]) bestf[static_cast<size_t>(j)] = m, arg[static_cast<size_t>(j)] = b + r;
    }
  }
  for (int64_t j = 0; j < nq; ++j) {
    auto v = action_vector(queries[static_cast<size_t>(j)]);
    const float* t = rows_.data() + arg[static_cast<size_t>(j)] * kActionDims;
    double s = 0;
    for (int k = 0; k < kActionDims; ++k) s += std::pow(static_cast<double>(t[k]) - v[static_cast<size_t>(k)], 2);
    best[static_cast<size_t>(j)] = std::sqrt(s);
  }
  return best;
}

void estimate_constants(const FrameEvidence& f, std::vector<double>* beta, std::vector<double>* lq,
                        std::vector<double>* lc) {
  const size_t n = f.a.size();
  for (size_t j = 0; j < n; ++j) {
    const double gap = f.q_star - f.qa[j];
    if (gap > 1e-9) beta->push_back((f.qc[j] - f.qa[j]) / gap);
    for (size_t k = j + 1; k < n; ++k) {
      const double d = action_distance(f.a[j], f.a[k]);
      if (d < 1e-6) continue;
      lq->push_back(std::abs(f.qa[j] - f.qa[k]) / d);
      lc->push_back(action_distance(f.c[j], f.c[k]) / d);
    }
  }
}

double theorem1_bound(double beta, double q_star, double q0, double rho0, double lq, double lc) {
  return beta * q_star + (1.0 - beta) * q0 - rho0 * lq * (1.0 - beta + lc);
}

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double pos = std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(pos)), hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

namespace {

double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0.0 : s / static_cast<double>(v.size());
}

nlohmann::json quantiles(const std::vector<double>& v) {
  return {{"n", v.size()},
          {"mean", mean(v)},
          {"p05", quantile(v, 0.05)},
          {"p25", quantile(v, 0.25)},
          {"median", quantile(v, 0.5)},
          {"p75", quantile(v, 0.75)},
          {"p95", quantile(v, 0.95)},
          {"max", v.empty() ? 0.0 : *std::max_element(v.begin(), v.end())}};
}

// 40 equal bins over [lo, hi]; values outside go to the end bins (counted, so the tails show).
nlohmann::json histogram(const std::vector<double>& v, double lo, double hi) {
  constexpr int kBins = 40;
  std::vector<int64_t> c(kBins, 0);
  for (double x : v) {
    int b = static_cast<int>(std::floor((x - lo) / (hi - lo) * kBins));
    c[static_cast<size_t>(std::clamp(b, 0, kBins - 1))] += 1;
  }
  return {{"lo", lo}, {"hi", hi}, {"counts", c}};
}

}  // namespace

nlohmann::json TheoremReport::to_json() const {
  nlohmann::json held = nlohmann::json::array();
  for (const auto& h : heldout)
    held.push_back({{"route", h.route_key}, {"q0", h.q0}, {"q1", h.q1}, {"q_star", h.q_star}, {"rho0", h.rho0},
                    {"d01", h.d01}, {"bound", h.bound}, {"holds", h.holds}});
  const double lq_hi = std::max(1e-3, quantile(lq, 0.99)), lc_hi = std::max(1e-3, quantile(lc, 0.99));
  return {{"model", model},
          {"data", data},
          {"train_frames", train_frames},
          {"train_actions", train_actions},
          {"heldout_frames", heldout_frames},
          {"action_set", action_set},
          {"beta", quantiles(beta)},
          {"beta_positive_share", beta.empty() ? 0.0
                                               : static_cast<double>(std::count_if(beta.begin(), beta.end(),
                                                                                   [](double b) { return b > 0; })) /
                                                     static_cast<double>(beta.size())},
          {"L_Q", quantiles(lq)},
          {"L_C", quantiles(lc)},
          {"histograms",
           {{"beta", histogram(beta, -1.0, 1.0)}, {"L_Q", histogram(lq, 0.0, lq_hi)}, {"L_C", histogram(lc, 0.0, lc_hi)}}},
          {"bound", {{"beta", beta_mean}, {"L_Q", lq_bound}, {"L_C", lc_bound}}},
          {"heldout_summary",
           {{"frames", heldout_frames}, {"bound_holds", holds}, {"improved", improved}, {"same", same}, {"worse", worse}}},
          {"heldout", held},
          {"seconds", seconds}};
}

std::string TheoremReport::to_text() const {
  auto q = [](const std::vector<double>& v) {
    return fmt::format("n {:6d}  mean {:7.3f}  median {:7.3f}  p95 {:7.3f}  max {:7.3f}", v.size(), mean(v),
                       quantile(v, 0.5), quantile(v, 0.95), v.empty() ? 0.0 : *std::max_element(v.begin(), v.end()));
  };
  const double hf = std::max<int64_t>(1, heldout_frames);
  std::string s = fmt::format("theorem check: {} on {} ({:.1f} s)\n", model, data, seconds);
  s += fmt::format("training frames {}, training actions {}; training action set T: {} actions\n", train_frames,
                   train_actions, action_set);
  s += "beta (critic improvement ratio, Assumption 1): " + q(beta) + "\n";
  s += "L_Q  (|dQ| / d, Assumption 2):                " + q(lq) + "\n";
  s += "L_C  (d(C,C) / d, Assumption 2):              " + q(lc) + "\n";
  s += fmt::format("Theorem 1 on {} held-out frames (A0 = Stage-1, A1 = C(A0); beta {:.3f}, L_Q {:.3f}, L_C {:.3f}):\n",
                   heldout_frames, beta_mean, lq_bound, lc_bound);
  s += fmt::format("  bound holds {} ({:.1f} %); Q raised {} ({:.1f} %), kept {} ({:.1f} %), lowered {} ({:.1f} %)\n",
                   holds, 100.0 * holds / hf, improved, 100.0 * improved / hf, same, 100.0 * same / hf, worse,
                   100.0 * worse / hf);
  std::vector<double> rho;
  for (const auto& h : heldout) rho.push_back(h.rho0);
  s += "  rho0 (distance of A0 to T, m):              " + q(rho) + "\n";
  return s;
}

Result<TheoremReport> analyze_theorem(model::Engine& engine, int64_t n_train,
                                      const std::function<Result<TheoremFrame>(int64_t)>& train_frame,
                                      int64_t n_heldout,
                                      const std::function<Result<TheoremFrame>(int64_t)>& heldout_frame,
                                      const ActionSet& T, const TheoremOptions& opt) {
  auto t0 = std::chrono::steady_clock::now();
  model::use_one_thread();
  model::EngineSettings s = opt.settings;
  s.mode = model::CriticMode::Language;
  auto& impl = engine.impl();
  auto& m = *impl.model;
  TheoremReport rep;
  rep.action_set = T.size();
  criticdrive::Critique crit;
  auto value = [&](criticdrive::CriticInput in, const Plan& a) {
    in.rough = a;
    criticdrive::annotate(in, &crit);
    return crit.q;
  };
  try {
    c10::InferenceMode guard;
    struct Contexts {
      torch::Tensor stage1, critic;  // what Stage-1 reads, what the critic reads
      torch::Tensor polish;          // what a polish adaptor reads of the frame
    };
    auto context = [&](const TheoremFrame& f) -> Result<Contexts> {
      auto in = impl.frame_input(f.input);
      if (!in) return Status::error(f.route_key + ": " + in.message());
      torch::Tensor c = m.encode_context(*in);
      return Contexts{c, m.critic_context(*in, c), in->polish};
    };
    auto refine = [&](const Contexts& ctx, const Plan& a) {
      std::string text;
      bool wf = false;
      int steps = 0, tokens = 0;
      return model::plan_from(
          impl.critic_step(ctx.critic, model::make_plan_batch({a}), s, &text, &wf, &steps, &tokens, nullptr, ctx.polish),
          0);
    };
    for (int64_t i = 0; i < n_train; ++i) {
      auto f = train_frame(i);
      if (!f) return f.status();
      if (f->actions.empty()) continue;
      auto ctx = context(*f);
      if (!ctx) return ctx.status();
      FrameEvidence ev;
      ev.q_star = value(f->scene, f->scene.expert);
      for (const Plan& a : f->actions) {
        ev.a.push_back(a);
        ev.c.push_back(refine(*ctx, a));
        ev.qa.push_back(value(f->scene, a));
        ev.qc.push_back(value(f->scene, ev.c.back()));
        ev.q_star = std::max({ev.q_star, ev.qa.back(), ev.qc.back()});
      }
      estimate_constants(ev, &rep.beta, &rep.lq, &rep.lc);
      rep.train_frames += 1;
      rep.train_actions += static_cast<int64_t>(ev.a.size());
    }
    rep.beta_mean = mean(rep.beta);
    rep.lq_bound = quantile(rep.lq, opt.quantile);
    rep.lc_bound = quantile(rep.lc, opt.quantile);
    std::vector<Plan> a0s;
    for (int64_t i = 0; i < n_heldout; ++i) {
      auto f = heldout_frame(i);
      if (!f) return f.status();
      auto ctx = context(*f);
      if (!ctx) return ctx.status();
      HeldOutCheck h;
      h.route_key = f->route_key;
      Plan a0 = model::plan_from(m.stage1(ctx->stage1), 0), a1 = refine(*ctx, a0);
      h.q0 = value(f->scene, a0);
      h.q1 = value(f->scene, a1);
      h.q_star = std::max({value(f->scene, f->scene.expert), h.q0, h.q1});
      for (const Plan& a : f->actions) h.q_star = std::max(h.q_star, value(f->scene, a));
      h.d01 = action_distance(a0, a1);
      a0s.push_back(a0);
      rep.heldout.push_back(h);
    }
    auto rho = T.distances(a0s);
    for (size_t j = 0; j < rep.heldout.size(); ++j) {
      auto& h = rep.heldout[j];
      h.rho0 = std::isfinite(rho[j]) ? rho[j] : 0.0;
      h.bound = theorem1_bound(rep.beta_mean, h.q_star, h.q0, h.rho0, rep.lq_bound, rep.lc_bound);
      h.holds = h.q1 >= h.bound - 1e-12;
      rep.holds += h.holds;
      (h.q1 > h.q0 + 1e-12 ? rep.improved : h.q1 < h.q0 - 1e-12 ? rep.worse : rep.same) += 1;
    }
    rep.heldout_frames = static_cast<int64_t>(rep.heldout.size());
  } catch (const std::exception& e) {
    return Status::error(std::string("theorem check: ") + e.what());
  }
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return rep;
}

}  // namespace cvla::train
