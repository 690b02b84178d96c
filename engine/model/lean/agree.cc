#include "engine/model/lean/agree.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>

namespace cvla::model::lean {

namespace {

double plan_distance(const Plan& a, const Plan& b) {
  double m = 0;
  for (int i = 0; i < kRoutePoints; ++i) m = std::max(m, (a.route[i] - b.route[i]).norm());
  for (int i = 0; i < kSpeedPoints; ++i) m = std::max(m, (a.speed[i] - b.speed[i]).norm());
  return m;
}

std::string one_line(std::string s) {
  std::replace(s.begin(), s.end(), '\n', ' ');
  return s;
}

}  // namespace

std::string AgreeReport::to_text() const {
  std::string s = fmt::format("samples: {}\n", samples);
  if (critiques > 0)
    s += fmt::format("identical critiques: {} / {} ({:.2f} %)\n", identical, critiques,
                     100.0 * static_cast<double>(identical) / static_cast<double>(critiques));
  s += fmt::format("largest plan difference: {:.3g} m (Stage-1 A0: {:.3g} m){}\n", max_plan_diff, max_rough_diff,
                   worst_sample >= 0 ? fmt::format(", at sample {}", worst_sample) : "");
  for (const auto& d : differing) s += "  " + d + "\n";
  s += fmt::format("wall time: torch {:.1f} ms, lean {:.1f} ms\n", torch_ms, lean_ms);
  return s;
}

nlohmann::json AgreeReport::to_json() const {
  return {{"samples", samples},       {"critiques", critiques},         {"identical", identical},
          {"max_plan_diff_m", max_plan_diff}, {"max_rough_diff_m", max_rough_diff}, {"worst_sample", worst_sample},
          {"differing", differing},   {"torch_ms", torch_ms},           {"lean_ms", lean_ms}};
}

Result<AgreeReport> agreement(Engine& engine, const criticdrive::SampleSource& data, const std::vector<int64_t>& indices,
                              const EngineSettings& settings) {
  using clk = std::chrono::steady_clock;
  EngineSettings ts = settings, ls = settings;
  ts.backend = Backend::Torch, ls.backend = Backend::Lean;
  if (Status st = engine.prepare(Backend::Lean); !st) return st;
  AgreeReport rep;
  criticdrive::TrainSample smp;
  for (int64_t i : indices) {
    if (Status st = data.read(i, &smp); !st) return Status::error(fmt::format("sample {}: {}", i, st.message()));
    SensorFrame f;
    f.step = smp.step, f.front = smp.image, f.speed = smp.speed, f.target_points = smp.target_points;
    f.past_speed = smp.past_speed, f.past_speed_known = smp.past_speed_known;
    for (const Plan* start : {static_cast<const Plan*>(nullptr), static_cast<const Plan*>(&smp.rough)}) {
      if (start && settings.mode == CriticMode::None) continue;
      auto t0 = clk::now();
      auto rt = start ? engine.infer_from(f, *start, ts) : engine.infer(f, ts);
      auto t1 = clk::now();
      auto rl = start ? engine.infer_from(f, *start, ls) : engine.infer(f, ls);
      auto t2 = clk::now();
      rep.torch_ms += std::chrono::duration<double, std::milli>(t1 - t0).count();
      rep.lean_ms += std::chrono::duration<double, std::milli>(t2 - t1).count();
      if (!rt) return Status::error(fmt::format("sample {} (torch): {}", i, rt.message()));
      if (!rl) return Status::error(fmt::format("sample {} (lean): {}", i, rl.message()));
      auto note = [&](double d) {
        if (d > rep.max_plan_diff) rep.max_plan_diff = d, rep.worst_sample = i;
      };
      const double rough = plan_distance(rt->rough, rl->rough);
      rep.max_rough_diff = std::max(rep.max_rough_diff, rough);
      note(rough);
      for (size_t k = 0; k < rt->refined.size() && k < rl->refined.size(); ++k) {
        note(plan_distance(rt->refined[k], rl->refined[k]));
        if (settings.mode != CriticMode::Language) continue;
        ++rep.critiques;
        if (rt->critiques[k] == rl->critiques[k]) {
          ++rep.identical;
        } else if (rep.differing.size() < 5) {
          rep.differing.push_back(fmt::format("sample {} ({}, step {}): torch '{}' vs lean '{}'", i,
                                              start ? "its rough plan" : "Stage-1's A0", k + 1,
                                              one_line(rt->critiques[k]), one_line(rl->critiques[k])));
        }
      }
    }
    ++rep.samples;
  }
  return rep;
}

}  // namespace cvla::model::lean
