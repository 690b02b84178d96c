// Fitting the polish adaptor (engine/train/polish.h).
#include "engine/train/polish.h"

#include <fmt/format.h>

#include <chrono>

#include "engine/model/vla.h"
#include "engine/train/eval.h"

namespace cvla::train {

using model::PlanBatch;
using torch::Tensor;

namespace {

const char* kKinds[4] = {"gt", "mgs", "epas", "all"};

// The critic step's inputs and outputs of a set of samples, stacked.
struct Rows {
  Tensor a0_route, a0_speed, a1_route, a1_speed, frame, expert_route, expert_speed;  // [N, ...]
  std::vector<int> kind;
  int64_t size() const { return static_cast<int64_t>(kind.size()); }
};

Result<Rows> critic_steps(model::Engine& engine, const criticdrive::SampleSource& data, const std::vector<int64_t>& idx,
                          bool implicit) {
  auto& impl = engine.impl();
  auto& m = *impl.model;
  model::EngineSettings s;  // as the agents run a step (greedy, constrained), without the polish
  s.mode = implicit ? model::CriticMode::Implicit : model::CriticMode::Language;
  s.polish = model::PolishMode::Off;
  std::vector<Tensor> a0r, a0s, a1r, a1s, fr, er, es;
  Rows rows;
  criticdrive::TrainSample smp;
  c10::InferenceMode guard;
  for (int64_t i : idx) {
    if (Status st = data.read(i, &smp); !st) return Status::error(fmt::format("sample {}: {}", i, st.message()));
    auto in = impl.frame_input(sensor_frame_of(smp));
    if (!in) return Status::error(fmt::format("sample {} ({}): {}", i, smp.route_key, in.message()));
    Tensor ctx = m.critic_context(*in, m.encode_context(*in));
    PlanBatch a0 = model::make_plan_batch({smp.rough}), gt = model::make_plan_batch({smp.expert});
    std::string text;
    bool wf = false;
    int steps = 0, tokens = 0;
    PlanBatch a1 = impl.critic_step(ctx, a0, s, &text, &wf, &steps, &tokens);
    a0r.push_back(a0.route), a0s.push_back(a0.speed), a1r.push_back(a1.route), a1s.push_back(a1.speed);
    er.push_back(gt.route), es.push_back(gt.speed), fr.push_back(in->polish);
    rows.kind.push_back(static_cast<int>(smp.kind));
  }
  if (rows.kind.empty()) return rows;
  rows.a0_route = torch::cat(a0r), rows.a0_speed = torch::cat(a0s);
  rows.a1_route = torch::cat(a1r), rows.a1_speed = torch::cat(a1s);
  rows.expert_route = torch::cat(er), rows.expert_speed = torch::cat(es), rows.frame = torch::cat(fr);
  return rows;
}

// One part's loss over [B, P, 2] points: mean squared error per coordinate, or (l2) the mean
// Euclidean distance per point; the small epsilon keeps its gradient finite at zero distance.
Tensor part_loss(const Tensor& p, const Tensor& want, bool l2) {
  Tensor d = p - want;
  return l2 ? (d.pow(2).sum(-1) + 1e-8).sqrt().mean() : d.pow(2).mean();
}

PlanBatch polished(model::CriticVLAImpl& m, const Rows& r, const Tensor& at) {
  return m.polish({r.a0_route.index_select(0, at), r.a0_speed.index_select(0, at)},
                  {r.a1_route.index_select(0, at), r.a1_speed.index_select(0, at)}, r.frame.index_select(0, at));
}

PolishErrors errors(model::CriticVLAImpl& m, const Rows& r) {
  torch::NoGradGuard ng;
  PolishErrors e;
  PlanBatch p = m.polish({r.a0_route, r.a0_speed}, {r.a1_route, r.a1_speed}, r.frame);
  auto l2 = [](const Tensor& a, const Tensor& b) { return (a - b).norm(2, -1).mean(1); };  // [N]
  Tensor a1r = l2(r.a1_route, r.expert_route), a1s = l2(r.a1_speed, r.expert_speed);
  Tensor pr = l2(p.route, r.expert_route), ps = l2(p.speed, r.expert_speed);
  for (int64_t i = 0; i < r.size(); ++i)
    for (int k : {r.kind[static_cast<size_t>(i)], 3}) {
      const size_t s = static_cast<size_t>(k);
      e.n[s] += 1;
      e.a1_route[s] += a1r[i].item<double>(), e.a1_speed[s] += a1s[i].item<double>();
      e.route[s] += pr[i].item<double>(), e.speed[s] += ps[i].item<double>();
    }
  for (size_t k = 0; k < 4; ++k)
    if (e.n[k] > 0) {
      const double n = static_cast<double>(e.n[k]);
      e.a1_route[k] /= n, e.a1_speed[k] /= n, e.route[k] /= n, e.speed[k] /= n;
    }
  return e;
}

}  // namespace

nlohmann::json PolishOptions::to_json() const {
  return {{"targets", targets}, {"epochs", epochs}, {"batch", batch}, {"lr", lr}, {"seed", seed}, {"speed_share", speed_share},
          {"loss", loss}};
}

nlohmann::json PolishErrors::to_json() const {
  nlohmann::json j = nlohmann::json::object();
  for (size_t k = 0; k < 4; ++k)
    j[kKinds[k]] = {{"samples", n[k]},
                    {"refined", {{"route_l2", a1_route[k]}, {"speed_l2", a1_speed[k]}}},
                    {"polished", {{"route_l2", route[k]}, {"speed_l2", speed[k]}}}};
  return j;
}

nlohmann::json PolishReport::to_json() const {
  nlohmann::json epochs = nlohmann::json::array();
  for (size_t i = 0; i < train_loss.size(); ++i) {
    nlohmann::json e = {{"epoch", i + 1}, {"train_loss", train_loss[i]}};
    if (i < val.size()) e["val"] = val[i].to_json();
    epochs.push_back(e);
  }
  return {{"fit_samples", fit_samples}, {"val_samples", val_samples}, {"step_seconds", step_seconds},
          {"fit_seconds", fit_seconds}, {"epochs", epochs}, {"val_final", val_final.to_json()}};
}

Result<PolishReport> fit_polish(model::Engine& engine, const criticdrive::SampleSource& data,
                                const std::vector<int64_t>& fit, const std::vector<int64_t>& val, bool implicit,
                                const PolishOptions& o, const std::function<void(const std::string&)>& progress) {
  using clk = std::chrono::steady_clock;
  auto say = [&](const std::string& s) {
    if (progress) progress(s);
  };
  if (o.targets < 1 || o.targets > model::kMaxPolishTargets)
    return Status::error(fmt::format("polish: targets must be in 1..{}, got {}", model::kMaxPolishTargets, o.targets));
  if (o.epochs < 1 || o.batch < 1 || !(o.lr > 0)) return Status::error("polish: epochs, batch and lr must be positive");
  if (!(o.speed_share >= 0 && o.speed_share <= 1))
    return Status::error(fmt::format("polish: speed_share must be in 0..1, got {}", o.speed_share));
  if (o.loss != "mse" && o.loss != "l2") return Status::error("polish: loss must be mse or l2, got '" + o.loss + "'");
  const bool l2 = o.loss == "l2";
  if (fit.empty()) return Status::error("polish: no samples to fit on");
  if (engine.config().polish_targets != 0)
    return Status::error(fmt::format("polish: the model already has a polish adaptor (polish_targets {})",
                                     engine.config().polish_targets));
  model::use_one_thread();
  if (Status st = engine.impl().set_polish_targets(o.targets); !st) return Status::error("polish: " + st.message());
  PolishReport rep;
  try {
    auto t0 = clk::now();
    say(fmt::format("polish: one critic step on each of {} fit and {} validation samples", fit.size(), val.size()));
    auto rows = critic_steps(engine, data, fit, implicit);
    if (!rows) return Status::error("polish: " + rows.message());
    auto vrows = critic_steps(engine, data, val, implicit);
    if (!vrows) return Status::error("polish: " + vrows.message());
    rep.fit_samples = rows->size(), rep.val_samples = vrows->size();
    auto t1 = clk::now();
    rep.step_seconds = std::chrono::duration<double>(t1 - t0).count();
    auto& m = *engine.impl().model;
    std::vector<Tensor> params = m.critic_->polish_route->parameters();
    for (auto& p : m.critic_->polish_speed->parameters()) params.push_back(p);
    torch::optim::Adam opt(params, torch::optim::AdamOptions(o.lr));
    at::Generator gen = at::make_generator<at::CPUGeneratorImpl>(o.seed);
    const int64_t n = rows->size(), steps_per_epoch = (n + o.batch - 1) / o.batch;
    const double total_steps = static_cast<double>(steps_per_epoch) * o.epochs;
    int64_t step = 0;
    for (int epoch = 1; epoch <= o.epochs; ++epoch) {
      Tensor order = torch::randperm(n, gen, torch::kLong);
      double sum = 0;
      for (int64_t at = 0; at < n; at += o.batch) {
        Tensor ids = order.narrow(0, at, std::min<int64_t>(o.batch, n - at));
        PlanBatch p = polished(m, *rows, ids);
        // Each part's loss (PolishOptions::loss), summed: the speed's larger errors do not drown
        // the route's, and each MLP learns only from its own.
        Tensor loss = part_loss(p.route, rows->expert_route.index_select(0, ids), l2) +
                      part_loss(p.speed, rows->expert_speed.index_select(0, ids), l2);
        // Linear decay to zero over the fit, so the last epoch's adaptor is not one noisy step.
        for (auto& g : opt.param_groups())
          static_cast<torch::optim::AdamOptions&>(g.options()).lr(o.lr * (1.0 - static_cast<double>(step++) / total_steps));
        opt.zero_grad();
        loss.backward();
        opt.step();
        sum += loss.item<double>() * static_cast<double>(ids.size(0));
      }
      rep.train_loss.push_back(sum / static_cast<double>(n));
      std::string line = fmt::format("polish epoch {}/{}: train {} {:.5f}", epoch, o.epochs, o.loss, rep.train_loss.back());
      if (vrows->size() > 0) {
        rep.val.push_back(errors(m, *vrows));
        const auto& e = rep.val.back();
        for (size_t k : {size_t{1}, size_t{2}, size_t{3}})
          if (e.n[k] > 0)
            line += fmt::format(" | val {} route {:.3f} -> {:.3f} speed {:.3f} -> {:.3f}", kKinds[k], e.a1_route[k],
                                e.route[k], e.a1_speed[k], e.speed[k]);
      }
      say(line);
    }
    rep.fit_seconds = std::chrono::duration<double>(clk::now() - t1).count();
    if (o.speed_share != 1.0) {
      torch::NoGradGuard ng;
      auto& last = m.critic_->polish_speed->layers.back();
      last->weight.mul_(o.speed_share);
      last->bias.mul_(o.speed_share);
    }
    if (vrows->size() > 0) {
      rep.val_final = errors(m, *vrows);
      const auto& e = rep.val_final;
      say(fmt::format("polish: speed share {}: val mgs route {:.3f} -> {:.3f} speed {:.3f} -> {:.3f} | val epas route "
                      "{:.3f} -> {:.3f} speed {:.3f} -> {:.3f}",
                      o.speed_share, e.a1_route[1], e.route[1], e.a1_speed[1], e.speed[1], e.a1_route[2], e.route[2],
                      e.a1_speed[2], e.speed[2]));
    }
  } catch (const std::exception& e) {
    std::string w = e.what();
    return Status::error("polish: " + w.substr(0, w.find('\n')));
  }
  return rep;
}

}  // namespace cvla::train
