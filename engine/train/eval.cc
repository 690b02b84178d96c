// Open-loop evaluation (engine/train/eval.h).
#include "engine/train/eval.h"

#include <fmt/format.h>

#include <chrono>
#include <set>

#include "engine/model/tokenizer.h"
#include "engine/model/vla.h"
#include "engine/train/critique_parse.h"

namespace cvla::train {

using model::PlanBatch;
using torch::Tensor;

namespace {

const char* kKindNames[4] = {"gt", "mgs", "epas", "all"};

double mean_l2(const Tensor& a, const Tensor& b) { return (a - b).norm(2, -1).mean().item<double>(); }

}  // namespace

nlohmann::json OpenLoopReport::to_json() const {
  nlohmann::json kinds_j = nlohmann::json::object();
  for (int k = 0; k < 4; ++k) {
    const auto& e = kinds[static_cast<size_t>(k)];
    nlohmann::json j = {{"samples", e.n},
                        {"stage1", {{"route_l2", e.stage1.route}, {"speed_l2", e.stage1.speed}}},
                        {"baseline", {{"route_l2", e.baseline.route}, {"speed_l2", e.baseline.speed}}}};
    if (critic) {
      j["input"] = {{"route_l2", e.input.route}, {"speed_l2", e.input.speed}};
      j["refined"] = {{"route_l2", e.refined.route}, {"speed_l2", e.refined.speed}};
      if (!implicit) j["refined_with_annotator_critique"] = {{"route_l2", e.oracle.route}, {"speed_l2", e.oracle.speed}};
    }
    kinds_j[kKindNames[k]] = j;
  }
  nlohmann::json out = {{"model", model_path}, {"stage", model_stage}, {"data", data},  {"split", split},
                        {"samples", samples},  {"routes", routes},     {"waypoint_l2", kinds_j},
                        {"seconds", seconds}};
  if (implicit) out["critique"] = "n/a (implicit critic)";
  if (critic && !implicit) out["expect_beams"] = expect_beams;
  if (critic && !implicit) {
    nlohmann::json r = nlohmann::json::object();
    for (int i = 0; i < 6; ++i) {
      const auto& c = risks[static_cast<size_t>(i)];
      r[model::kRiskNames[i]] = {{"precision", c.precision()}, {"recall", c.recall()}, {"tp", c.tp},
                                 {"fp", c.fp},                 {"fn", c.fn},         {"tn", c.tn}};
    }
    out["risks"] = r;
    out["critiques"] = {{"generated", critiques},
                        {"well_formed", well_formed},
                        {"well_formed_share", critiques ? static_cast<double>(well_formed) / critiques : 0.0},
                        {"parsed", parsed}};
  }
  return out;
}

std::string OpenLoopReport::to_text() const {
  std::string s = fmt::format("open-loop eval: {} ({}), data {}, split {}: {} samples, {} routes ({:.1f} s)\n",
                              model_path, model_stage, data, split, samples, routes, seconds);
  s += "waypoint L2 error vs the expert (m, mean over points and samples; baseline = straight ahead at the "
       "current speed):\n";
  const bool oracle = critic && !implicit;
  if (oracle && expect_beams > 0)
    s += fmt::format("refined A1 = the probability-weighted mean over the {} most probable decision prefixes "
                     "(--expect-beams)\n", expect_beams);
  if (critic)
    s += fmt::format("  {:<5} {:>7}  {:>13} {:>7}  {:>13} {:>7}  {:>13} {:>7}  {:>14} {:>7}{}\n", "kind", "samples",
                     "stage1 A0 route", "speed", "input A0 route", "speed", "refined route", "speed", "baseline route",
                     "speed", oracle ? "  annotator-critique A1 route   speed" : "");
  else
    s += fmt::format("  {:<5} {:>7}  {:>15} {:>7}  {:>14} {:>7}\n", "kind", "samples", "stage1 A0 route", "speed",
                     "baseline route", "speed");
  for (int k = 0; k < 4; ++k) {
    const auto& e = kinds[static_cast<size_t>(k)];
    if (e.n == 0) {
      s += fmt::format("  {:<5} {:>7}  (none)\n", kKindNames[k], 0);
      continue;
    }
    if (critic)
      s += fmt::format("  {:<5} {:>7}  {:>15.3f} {:>7.3f}  {:>14.3f} {:>7.3f}  {:>13.3f} {:>7.3f}  {:>14.3f} {:>7.3f}{}\n",
                       kKindNames[k], e.n, e.stage1.route, e.stage1.speed, e.input.route, e.input.speed,
                       e.refined.route, e.refined.speed, e.baseline.route, e.baseline.speed,
                       oracle ? fmt::format("  {:>26.3f} {:>7.3f}", e.oracle.route, e.oracle.speed) : "");
    else
      s += fmt::format("  {:<5} {:>7}  {:>15.3f} {:>7.3f}  {:>14.3f} {:>7.3f}\n", kKindNames[k], e.n, e.stage1.route,
                       e.stage1.speed, e.baseline.route, e.baseline.speed);
  }
  if (!critic) {
    s += "critique and refinement: n/a (the checkpoint's critic is not trained: stage " + model_stage + ")\n";
    return s;
  }
  if (implicit) {
    s += "critique: n/a (an implicit critic: the refinement reads no language)\n";
    return s;
  }
  s += "critique risks vs the annotator (generated from the sample's A0):\n";
  s += fmt::format("  {:<14} {:>9} {:>7} {:>9} {:>9}\n", "risk", "precision", "recall", "true", "predicted");
  for (int i = 0; i < 6; ++i) {
    const auto& c = risks[static_cast<size_t>(i)];
    s += fmt::format("  {:<14} {:>9.3f} {:>7.3f} {:>9} {:>9}\n", model::kRiskNames[i], c.precision(), c.recall(),
                     c.tp + c.fn, c.tp + c.fp);
  }
  s += fmt::format("well-formed critiques: {} / {} ({:.1f} %); risk line readable: {}\n", well_formed, critiques,
                   critiques ? 100.0 * static_cast<double>(well_formed) / static_cast<double>(critiques) : 0.0,
                   parsed);
  return s;
}

SensorFrame sensor_frame_of(const criticdrive::TrainSample& s) {
  SensorFrame f;
  f.step = s.step;
  f.front = s.image;
  f.speed = s.speed;
  f.target_points = s.target_points;
  f.past_speed = s.past_speed, f.past_speed_known = s.past_speed_known;
  return f;
}

Result<OpenLoopReport> evaluate_open_loop(model::Engine& engine, const criticdrive::SampleSource& data,
                                          const std::vector<int64_t>& indices, bool critic,
                                          const model::EngineSettings& settings, const SampleSink& sink) {
  auto t0 = std::chrono::steady_clock::now();
  model::use_one_thread();
  OpenLoopReport rep;
  rep.critic = critic;
  rep.implicit = critic && settings.mode == model::CriticMode::Implicit;
  rep.expect_beams = rep.implicit ? 0 : settings.expect_beams;
  model::EngineSettings s = settings;
  s.mode = rep.implicit ? model::CriticMode::Implicit : model::CriticMode::Language;
  if (critic)
    if (Status st = s.check_for(engine.config()); !st) return Status::error("eval: " + st.message());
  auto& impl = engine.impl();
  auto& m = *impl.model;
  std::array<std::array<double, 10>, 4> acc{};  // per kind: stage1, input, refined, baseline, oracle (route, speed)
  std::set<std::string> routes;
  criticdrive::TrainSample smp;
  try {
    c10::InferenceMode guard;
    for (int64_t i : indices) {
      if (Status st = data.read(i, &smp); !st) return Status::error(fmt::format("sample {}: {}", i, st.message()));
      routes.insert(smp.route_key);
      const SensorFrame f = sensor_frame_of(smp);
      auto in = impl.frame_input(f);
      if (!in) return Status::error(fmt::format("sample {} ({}): {}", i, smp.route_key, in.message()));
      Tensor ctx = m.encode_context(*in);
      PlanBatch a0 = m.stage1(ctx);
      PlanBatch gt = model::make_plan_batch({smp.expert}), rough = model::make_plan_batch({smp.rough});
      Plan base;
      for (int p = 0; p < kRoutePoints; ++p) base.route[static_cast<size_t>(p)] = Vec2(p + 1.0, 0.0);
      for (int p = 0; p < kSpeedPoints; ++p) base.speed[static_cast<size_t>(p)] = Vec2(smp.speed * 0.25 * (p + 1), 0.0);
      PlanBatch bb = model::make_plan_batch({base});
      SampleEval se;
      if (sink) {
        se.index = i, se.route_key = smp.route_key, se.step = smp.step, se.kind = smp.kind;
        se.expert = smp.expert, se.input = smp.rough, se.stage1 = model::plan_from(a0, 0);
        se.annotator_critique = smp.critique;
      }
      double v[10] = {mean_l2(a0.route, gt.route), mean_l2(a0.speed, gt.speed), 0, 0, 0, 0,
                      mean_l2(bb.route, gt.route), mean_l2(bb.speed, gt.speed), 0, 0};
      if (critic) {
        ctx = m.critic_context(*in, ctx);
        std::string text;
        bool wf = false;
        int steps = 0, tokens = 0;
        PlanBatch a1 = impl.critic_step(ctx, rough, s, &text, &wf, &steps, &tokens, nullptr, in->polish);
        v[2] = mean_l2(rough.route, gt.route), v[3] = mean_l2(rough.speed, gt.speed);
        v[4] = mean_l2(a1.route, gt.route), v[5] = mean_l2(a1.speed, gt.speed);
        if (sink) se.refined = model::plan_from(a1, 0), se.critique = text;
        if (!rep.implicit) {  // score the critique (the implicit critic writes none)
          ++rep.critiques;
          rep.well_formed += wf;
          auto truth = parse_critique(smp.critique);
          if (!truth)
            return Status::error(fmt::format("sample {} ({} step {}): the annotator's {}", i, smp.route_key, smp.step,
                                             truth.message()));
          auto tb = model::make_text_batch({smp.critique}, engine.config());
          if (!tb) return Status::error(fmt::format("sample {} ({}): {}", i, smp.route_key, tb.message()));
          PlanBatch ao = m.critic(ctx, rough, &*tb, model::CriticMode::Language).refined;
          ao = m.polish_as(s.polish, rough, ao, in->polish);  // as the step does
          v[8] = mean_l2(ao.route, gt.route), v[9] = mean_l2(ao.speed, gt.speed);
          if (sink) se.oracle = model::plan_from(ao, 0);
          if (auto gen = parse_critique(text)) {
            ++rep.parsed;
            for (size_t r = 0; r < 6; ++r) {
              auto& c = rep.risks[r];
              bool p = gen->risks[r], t = truth->risks[r];
              (p && t ? c.tp : p ? c.fp : t ? c.fn : c.tn) += 1;
            }
          }
        }
      }
      if (sink) sink(se);
      for (int k : {static_cast<int>(smp.kind), 3}) {
        rep.kinds[static_cast<size_t>(k)].n += 1;
        for (int j = 0; j < 10; ++j) acc[static_cast<size_t>(k)][static_cast<size_t>(j)] += v[j];
      }
    }
  } catch (const std::exception& e) {
    std::string w = e.what();
    return Status::error("eval: " + w.substr(0, w.find('\n')));
  }
  for (size_t k = 0; k < 4; ++k) {
    auto& e = rep.kinds[k];
    if (!e.n) continue;
    const double n = static_cast<double>(e.n);
    e.stage1 = {acc[k][0] / n, acc[k][1] / n};
    e.input = {acc[k][2] / n, acc[k][3] / n};
    e.refined = {acc[k][4] / n, acc[k][5] / n};
    e.baseline = {acc[k][6] / n, acc[k][7] / n};
    e.oracle = {acc[k][8] / n, acc[k][9] / n};
  }
  rep.samples = static_cast<int64_t>(indices.size());
  rep.routes = static_cast<int64_t>(routes.size());
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return rep;
}

}  // namespace cvla::train
