#include "engine/dataset/stats.h"

#include <fmt/format.h>

#include "engine/criticdrive/critic.h"

namespace cvla::dataset {

namespace {

double share(int64_t n, int64_t of) { return of > 0 ? static_cast<double>(n) / static_cast<double>(of) : 0.0; }

nlohmann::json kind_json(const KindStats& k) {
  nlohmann::json risks = nlohmann::json::object(), context = nlohmann::json::object();
  for (int r = 0; r < 6; ++r) risks[criticdrive::risk_name(r)] = share(k.risks[r], k.samples);
  const char* cn[] = {"complex", "adverse", "rule_violation"};
  for (int c = 0; c < 3; ++c) context[cn[c]] = share(k.context[c], k.samples);
  return {{"samples", k.samples},
          {"train", k.train},
          {"val", k.val},
          {"risk_share", risks},
          {"any_risk_share", share(k.any_risk, k.samples)},
          {"context_share", context},
          {"mean_q", k.samples ? k.q_sum / k.samples : 0.0},
          {"mean_weight", k.samples ? k.weight_sum / k.samples : 0.0}};
}

}  // namespace

DatasetStats dataset_stats(const DatasetFile& d) {
  DatasetStats s;
  s.info = d.info();
  s.routes = d.routes();
  for (int64_t r = 0; r < d.routes(); ++r) (d.route_split(r) == Split::Val ? s.val_routes : s.train_routes) += 1;
  s.frames = d.frames();
  for (int64_t f = 0; f < d.frames(); ++f) {
    s.junction_frames += d.frame_junction(f);
    s.stopping_frames += d.frame_stopping(f);
    s.frames_by_scenario[d.scenario_type_at(d.frame_route(f))] += 1;
  }
  s.samples = d.size();
  for (int64_t i = 0; i < d.size(); ++i) {
    KindStats& k = d.kind(i) == criticdrive::SampleKind::GT ? s.gt : d.kind(i) == criticdrive::SampleKind::MGS ? s.mgs : s.epas;
    ++k.samples;
    (d.split(i) == Split::Val ? k.val : k.train) += 1;
    auto r = d.risks(i);
    bool any = false;
    for (int j = 0; j < 6; ++j) k.risks[j] += r[j], any = any || r[j];
    k.any_risk += any;
    auto c = d.context(i);
    for (int j = 0; j < 3; ++j) k.context[j] += c[j];
    k.q_sum += d.q(i);
    k.weight_sum += d.weight(i);
    s.hard += d.weight(i) > 1.0;
    if (d.kind(i) == criticdrive::SampleKind::EPAS && d.perturbation(i) > 0 && d.perturbation(i) < 5)
      s.perturbations[d.perturbation(i)] += 1;
  }
  // Distinct critique texts actually used.
  std::map<std::string, int> texts;
  for (int64_t i = 0; i < d.size(); ++i) texts[d.critique(i)];
  s.distinct_critiques = static_cast<int64_t>(texts.size());
  return s;
}

nlohmann::json to_json(const DatasetStats& s) {
  nlohmann::json pert = nlohmann::json::object();
  for (int c = 1; c < 5; ++c) pert[perturbation_name(c)] = share(s.perturbations[c], s.epas.samples);
  nlohmann::json scen = nlohmann::json::object();
  for (const auto& [k, v] : s.frames_by_scenario) scen[k.empty() ? "none" : k] = v;
  return {{"file", s.info.path},
          {"mix", s.info.mix},
          {"code_version", s.info.code_version},
          {"stage1", s.info.stage1},
          {"seed", s.info.seed},
          {"suites", s.info.suites},
          {"collection_seeds", s.info.collection_seeds},
          {"epas_per_frame", s.info.epas_per_frame},
          {"val_fraction", s.info.val_fraction},
          {"image", {s.info.image_height, s.info.image_width, 3}},
          {"shards", s.info.shards},
          {"routes", s.routes},
          {"train_routes", s.train_routes},
          {"val_routes", s.val_routes},
          {"frames", s.frames},
          {"junction_frames", s.junction_frames},
          {"stopping_frames", s.stopping_frames},
          {"samples", s.samples},
          {"hard_samples", s.hard},
          {"distinct_critiques", s.distinct_critiques},
          {"gt", kind_json(s.gt)},
          {"mgs", kind_json(s.mgs)},
          {"epas", kind_json(s.epas)},
          {"epas_perturbation_share", pert},
          {"weights", s.info.weights},
          {"frames_by_scenario", scen}};
}

std::string to_text(const DatasetStats& s) {
  std::string o;
  auto out = std::back_inserter(o);
  fmt::format_to(out, "{}: CriticDrive dataset, mix {}, built by {}{}\n", s.info.path, s.info.mix, s.info.code_version,
                 s.info.stage1.empty() ? "" : ", stage-1 " + s.info.stage1);
  fmt::format_to(out, "  suites {}, collection seeds {}\n", s.info.suites, s.info.collection_seeds);
  fmt::format_to(out, "  {} shards, {} routes ({} train, {} val), {} frames ({} at a junction, {} stopping), image {}x{}\n",
                 s.info.shards, s.routes, s.train_routes, s.val_routes, s.frames, s.junction_frames, s.stopping_frames,
                 s.info.image_height, s.info.image_width);
  fmt::format_to(out, "  {} samples: GT {} ({:.1f} %), MGS {} ({:.1f} %), EPAS {} ({:.1f} %); train {}, val {}\n", s.samples,
                 s.gt.samples, 100 * share(s.gt.samples, s.samples), s.mgs.samples, 100 * share(s.mgs.samples, s.samples),
                 s.epas.samples, 100 * share(s.epas.samples, s.samples), s.gt.train + s.mgs.train + s.epas.train,
                 s.gt.val + s.mgs.val + s.epas.val);
  fmt::format_to(out, "  {} hard samples (weight > 1, {:.1f} %); {} distinct critique texts\n", s.hard,
                 100 * share(s.hard, s.samples), s.distinct_critiques);
  fmt::format_to(out, "\nRisk share (paper Table: MGS; GT and EPAS alongside)\n");
  fmt::format_to(out, "  {:<6} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>8}\n", "subset", "collision", "speed",
                 "direction", "pedestrian", "stop_sign", "light", "any", "mean Q");
  auto row = [&](const char* name, const KindStats& k) {
    if (k.samples == 0) {
      fmt::format_to(out, "  {:<6} {:>10}\n", name, "(none)");
      return;
    }
    fmt::format_to(out, "  {:<6}", name);
    for (int r = 0; r < 6; ++r) fmt::format_to(out, " {:>9.2f}%", 100 * share(k.risks[r], k.samples));
    fmt::format_to(out, " {:>9.2f}% {:>8.3f}\n", 100 * share(k.any_risk, k.samples), k.q_sum / k.samples);
  };
  row("MGS", s.mgs);
  row("GT", s.gt);
  row("EPAS", s.epas);
  fmt::format_to(out, "\nPerturbation share in EPAS (paper Table; default mixture 36.88 / 37.18 / 9.46 / 16.48 %)\n");
  fmt::format_to(out, "  {:>16} {:>16} {:>20} {:>18}\n", "increase_speed", "reduce_speed", "forced_lane_change",
                 "forced_collision");
  fmt::format_to(out, "  {:>15.2f}% {:>15.2f}% {:>19.2f}% {:>17.2f}%\n", 100 * share(s.perturbations[1], s.epas.samples),
                 100 * share(s.perturbations[2], s.epas.samples), 100 * share(s.perturbations[3], s.epas.samples),
                 100 * share(s.perturbations[4], s.epas.samples));
  return o;
}

}  // namespace cvla::dataset
