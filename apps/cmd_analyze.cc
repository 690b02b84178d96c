// criticvla analyze theorem: the paper's theorem check on a CriticDrive file and a trained critic
// (engine/train/theorem.h): beta, L_Q, L_C from training frames, Theorem 1's bound on held-out ones.
// --db F also stores the report (kind "theorem", results/analyses.h) for the report's
// reproduction page; --from-json FILE stores a report written earlier by --out instead of
// computing one. The store is opened before the analysis runs, so a bad --db fails at once.
#include <fmt/format.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "apps/commands.h"
#include "engine/dataset/dataset_file.h"
#include "engine/model/engine.h"
#include "engine/train/data_split.h"
#include "engine/train/theorem.h"
#include "results/analyses.h"
#include "results/store.h"

namespace cvla::app {

namespace {

// Frames of one split, evenly spaced, with the sample indices made from each.
struct FramePick {
  std::vector<int64_t> frames;
  std::vector<std::vector<int64_t>> samples;
};

FramePick pick_frames(const dataset::DatasetFile& d, dataset::Split split, int64_t n) {
  std::vector<int64_t> all;
  for (int64_t f = 0; f < d.frames(); ++f)
    if (d.route_split(d.frame_route(f)) == split) all.push_back(f);
  FramePick p;
  p.frames = train::evenly_spaced(all, n);
  p.samples.resize(p.frames.size());
  for (int64_t i = 0; i < d.size(); ++i) {
    auto it = std::lower_bound(p.frames.begin(), p.frames.end(), d.frame_of(i));
    if (it != p.frames.end() && *it == d.frame_of(i)) p.samples[static_cast<size_t>(it - p.frames.begin())].push_back(i);
  }
  return p;
}

Result<train::TheoremFrame> read_theorem_frame(const dataset::DatasetFile& d, const FramePick& p, int64_t k) {
  dataset::FrameRecord fr;
  const int64_t f = p.frames[static_cast<size_t>(k)];
  if (Status st = d.read_frame(f, &fr); !st) return Status::error(fmt::format("frame {}: {}", f, st.message()));
  train::TheoremFrame t;
  t.route_key = d.route_key_at(d.frame_route(f));
  t.input.time = fr.time, t.input.step = fr.step, t.input.front = fr.image, t.input.speed = fr.speed;
  t.input.target_points = fr.target_points;
  d.past_speeds(f, &t.input.past_speed, &t.input.past_speed_known);
  t.scene = fr.scene;
  for (int64_t i : p.samples[static_cast<size_t>(k)]) t.actions.push_back(d.rough(i));
  return t;
}

// Stores a theorem report; prints where it went.
void store_theorem(Store& store, const std::string& name, const nlohmann::json& report, const std::string& db) {
  StoredAnalysis a;
  a.kind = kTheoremAnalysis;
  a.name = name;
  a.json = report;
  auto id = store.put_analysis(a);
  if (!id) return fail(kExitBadInput, id.message());
  std::cerr << fmt::format("analyze theorem: stored as analysis {} in {}", *id, db) << std::endl;
}

}  // namespace

void add_analyze_commands(CLI::App& app) {
  auto* an = app.add_subcommand("analyze", "Analyses of trained models");
  an->require_subcommand(1);
  struct Opts {
    std::string data, model, out, db, from_json;
    int64_t train_frames = 300, heldout_frames = 300, max_actions = 0;
    double quantile = 0.95;
    bool json = false;
  };
  auto o = std::make_shared<Opts>();
  auto* th = an->add_subcommand("theorem",
                                "The paper's theorem check: Q(A) = share of untriggered risks, the L_Q / L_C and beta "
                                "distributions on training frames, how often Theorem 1's bound holds on held-out frames");
  th->add_option("--data", o->data, "CriticDrive dataset file (.h5) the critic was trained on (required)");
  th->add_option("--model", o->model, "Stage-2 checkpoint (required)");
  th->add_option("--train-frames", o->train_frames, "Training-split frames to estimate beta, L_Q, L_C on (default 300)")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  th->add_option("--heldout-frames", o->heldout_frames, "Validation-split frames to check the bound on (default 300)")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  th->add_option("--max-actions", o->max_actions, "Training actions in T, evenly spaced (0: all; fewer makes rho larger)")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  th->add_option("--quantile", o->quantile, "Quantile of L_Q and L_C used as their bound (default 0.95)")
      ->check(CLI::Range(0.5, 1.0));
  th->add_option("--out", o->out, "Also write the full report (histograms, every held-out frame) as JSON here");
  th->add_flag("--json", o->json, "Print the report as JSON");
  th->add_option("--db", o->db, "Also store the report in this results database (the report's reproduction page)");
  th->add_option("--from-json", o->from_json,
                 "Store this report (written earlier by --out) in --db instead of computing one");
  th->callback([o] {
    // Every argument is checked before the store is opened, so a failed command creates no file.
    nlohmann::json stored_report;
    if (!o->from_json.empty()) {
      if (o->db.empty()) return fail(kExitBadInput, "--from-json needs --db");
      std::ifstream f(o->from_json);
      if (!f) return fail(kExitBadInput, "--from-json " + o->from_json + ": cannot read");
      try {
        stored_report = nlohmann::json::parse(f);
      } catch (const std::exception&) {
        return fail(kExitBadInput, "--from-json " + o->from_json + ": not JSON");
      }
      if (Status st = check_theorem_json(stored_report); !st)
        return fail(kExitBadInput, "--from-json " + o->from_json + ": " + st.message());
    } else {
      if (o->data.empty()) throw CLI::RequiredError("--data");
      if (o->model.empty()) throw CLI::RequiredError("--model");
    }
    std::unique_ptr<Store> store;
    if (!o->db.empty()) {
      auto s = Store::open(o->db, Store::Mode::ReadWrite);
      if (!s) return fail(kExitBadInput, s.message());
      store = std::move(*s);
    }
    if (!o->from_json.empty()) {
      const auto& m = stored_report.contains("model") ? stored_report["model"] : nlohmann::json();
      return store_theorem(*store, m.is_string() ? m.get<std::string>() : o->from_json, stored_report, o->db);
    }
    std::error_code ec;
    if (!std::filesystem::is_regular_file(o->model, ec)) return fail(kExitBadInput, "--model " + o->model + ": no such file");
    model::CheckpointMeta meta;
    auto engine = model::Engine::load(o->model, nullptr, &meta);
    if (!engine) return fail(kExitBadInput, engine.message());
    if (meta.stage != "stage2") return fail(kExitBadInput, "--model " + o->model + ": stage " + meta.stage + ", need a stage2 critic");
    auto data = dataset::DatasetFile::open(o->data);
    if (!data) return fail(kExitBadInput, data.message());
    const auto& d = **data;
    FramePick tr = pick_frames(d, dataset::Split::Train, o->train_frames),
              va = pick_frames(d, dataset::Split::Val, o->heldout_frames);
    if (tr.frames.empty() || va.frames.empty())
      return fail(kExitBadInput, fmt::format("--data {}: needs frames on both sides of its split (train {}, val {})",
                                             o->data, tr.frames.size(), va.frames.size()));
    std::vector<int64_t> t_idx;
    for (int64_t i = 0; i < d.size(); ++i)
      if (d.split(i) == dataset::Split::Train) t_idx.push_back(i);
    train::ActionSet T;
    for (int64_t i : train::evenly_spaced(t_idx, o->max_actions)) T.add(d.rough(i));
    train::TheoremOptions opt;
    opt.quantile = o->quantile;
    auto rep = train::analyze_theorem(
        *engine, static_cast<int64_t>(tr.frames.size()), [&](int64_t k) { return read_theorem_frame(d, tr, k); },
        static_cast<int64_t>(va.frames.size()), [&](int64_t k) { return read_theorem_frame(d, va, k); }, T, opt);
    if (!rep) return fail(kExitFailed, rep.message());
    rep->model = o->model;
    rep->data = o->data;
    if (!o->out.empty()) {
      std::ofstream f(o->out);
      f << rep->to_json().dump(1) << "\n";
      if (!f) return fail(kExitFailed, "--out " + o->out + ": cannot write");
    }
    if (o->json)
      std::cout << rep->to_json().dump(2) << std::endl;
    else
      std::cout << rep->to_text();
    if (store) store_theorem(*store, o->model, rep->to_json(), o->db);
  });
}

}  // namespace cvla::app
