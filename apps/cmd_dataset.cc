// criticvla dataset build|stats|show: CriticDrive datasets from collected frame shards
// (engine/dataset; the layout is docs/criticdrive_format.md).
//   dataset build --frames DIR_OR_FILES... --out FILE.h5 [--stage1 CKPT] [--mix base|full|gt+epas]
//                 [--epas-per-frame 10] [--val-fraction 0.1] [--seed S] [--quiet]
//   dataset stats FILE [--json]
//   dataset show FILE --sample I --out X.png
// The Stage-1 model (MGS) runs here, where libtorch is linked; engine/dataset stays torch-free.
#include <fmt/format.h>

#include <cmath>
#include <iostream>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "apps/commands.h"
#include "engine/criticdrive/critic.h"
#include "engine/dataset/dataset_file.h"
#include "engine/dataset/stats.h"
#include "engine/model/engine.h"

namespace cvla::app {

namespace {

struct BuildOpts {
  std::vector<std::string> frames;
  std::string out, stage1, mix;
  std::vector<std::string> stage1_folds;
  int epas = 10;
  double val = 0.1;
  uint64_t seed = 0;
  bool quiet = false, json = false;
};

// A Stage-1 checkpoint's rough plan on a stored frame (the MGS sample), or a one-line error.
Result<dataset::Stage1Fn> stage1_plan_fn(const std::string& path) {
  auto e = model::Engine::load(path);
  if (!e) return e.status();
  auto engine = std::make_shared<model::Engine>(std::move(e).value());
  return dataset::Stage1Fn([engine](const dataset::FrameRecord& f) -> Result<Plan> {
    SensorFrame sf;
    sf.time = f.time;
    sf.step = f.step;
    sf.front = f.image;
    sf.speed = f.speed;
    sf.target_points = f.target_points;
    model::EngineSettings s;
    s.mode = model::CriticMode::None;
    auto out = engine->infer(sf, s);
    if (!out) return out.status();
    return out->rough;
  });
}

struct ShowOpts {
  std::string file, out;
  int64_t sample = 0;
};

// ---------------------------------------------------------------- show: the picture

const cv::Scalar kWhite(255, 255, 255), kBlack(0, 0, 0), kGrey(170, 170, 170), kLight(235, 235, 235);
const cv::Scalar kExpert(0, 170, 0), kRough(230, 200, 0), kActor(200, 90, 20), kHazard(0, 0, 230);

void text(cv::Mat& m, const std::string& s, int x, int y, const cv::Scalar& c, double scale = 0.5, int thick = 1) {
  cv::putText(m, s, cv::Point(x, y), cv::FONT_HERSHEY_SIMPLEX, scale, c, thick, cv::LINE_AA);
}

// Wraps `s` into lines of at most `width` characters at spaces.
std::vector<std::string> wrap(const std::string& s, size_t width) {
  std::vector<std::string> out;
  std::string line;
  size_t i = 0;
  while (i < s.size()) {
    size_t j = s.find(' ', i);
    if (j == std::string::npos) j = s.size();
    std::string word = s.substr(i, j - i);
    if (!line.empty() && line.size() + 1 + word.size() > width) {
      out.push_back(line);
      line.clear();
    }
    line += (line.empty() ? "" : " ") + word;
    i = j + 1;
  }
  if (!line.empty()) out.push_back(line);
  return out;
}

std::array<double, kSpeedPoints> speeds(const Plan& p) {
  std::array<double, kSpeedPoints> v{};
  Vec2 prev = Vec2::Zero();
  for (int k = 0; k < kSpeedPoints; ++k) {
    v[k] = (p.speed[k] - prev).norm() / criticdrive::kSpeedDt;
    prev = p.speed[k];
  }
  return v;
}

cv::Mat render_sample(const dataset::DatasetFile& d, int64_t i, const dataset::FrameRecord& fr,
                      const criticdrive::Critique& c, const criticdrive::CriticInput& in) {
  const int W = 1320, H = 940, L = 640;
  cv::Mat m(H, W, CV_8UC3, kWhite);
  // Front view.
  cv::Mat img(fr.image.height, fr.image.width, CV_8UC3, const_cast<uint8_t*>(fr.image.data.data()));
  cv::Mat big;
  cv::resize(img, big, cv::Size(L, L * fr.image.height / fr.image.width), 0, 0, cv::INTER_LINEAR);
  big.copyTo(m(cv::Rect(10, 30, big.cols, big.rows)));
  text(m, fmt::format("front camera ({}x{} model input)", fr.image.width, fr.image.height), 10, 20, kBlack);
  // Bird's-eye panel: ego frame, x forward = up, drawn on its own canvas (clipped) and pasted.
  const int by = 40 + big.rows, bh = 380;
  cv::Rect bev(10, by, L, bh);
  cv::Mat bm(bh, L, CV_8UC3, kLight);
  const double ppm = 7.0;
  const cv::Point2d origin(L / 2.0, bh - 60);
  auto px = [&](const Vec2& p) { return cv::Point(cvRound(origin.x - p.y() * ppm), cvRound(origin.y - p.x() * ppm)); };
  for (int x = -10; x <= 50; x += 10) cv::line(bm, px({double(x), -45}), px({double(x), 45}), kWhite, 1);
  for (int y = -40; y <= 40; y += 10) cv::line(bm, px({-10, double(y)}), px({50, double(y)}), kWhite, 1);
  auto box = [&](const Vec2& ctr, double yaw, double hl, double hw, const cv::Scalar& col, int thick) {
    OrientedBox b{ctr, yaw, hl, hw};
    std::vector<cv::Point> pts;
    for (const Vec2& q : b.corners()) pts.push_back(px(q));
    cv::polylines(bm, pts, true, col, thick, cv::LINE_AA);
  };
  for (size_t a = 0; a < in.actors.size(); ++a) {
    const auto& ac = in.actors[a];
    for (int k = 1; k < kSpeedPoints; k += 2)
      box(ac.future[k].p, ac.future[k].yaw, ac.half_length, ac.half_width, cv::Scalar(235, 190, 150), 1);
    box(ac.now.p, ac.now.yaw, ac.half_length, ac.half_width, kActor, 2);
  }
  box(Vec2::Zero(), 0.0, in.ego_half_length, in.ego_half_width, kBlack, 2);
  for (const auto& p : fr.expert().route) cv::circle(bm, px(p), 4, kExpert, cv::FILLED, cv::LINE_AA);
  const Plan rough = d.rough(i);
  for (const auto& p : rough.route) cv::circle(bm, px(p), 3, kRough, cv::FILLED, cv::LINE_AA);
  if (c.col.hit) {
    const auto& ac = in.actors[c.col.actor];
    int k = c.col.step;
    box(ac.future[k].p, ac.future[k].yaw, ac.half_length, ac.half_width, kHazard, 2);
    for (int j = k; j < kSpeedPoints; ++j) cv::circle(bm, px(c.col.ego[j].p), 5, kHazard, 2, cv::LINE_AA);
    box(c.col.ego[k].p, c.col.ego[k].yaw, in.ego_half_length, in.ego_half_width, kHazard, 1);
  }
  text(bm, "bird's-eye view (ego frame, 10 m grid): expert green, rough cyan, actors blue (futures light),", 4, 16,
       kBlack, 0.42);
  text(bm, "collision hazard red", 4, 32, kHazard, 0.42);
  bm.copyTo(m(bev));
  cv::rectangle(m, bev, kGrey, 1);
  // Speed profiles.
  const int sy = by + bh + 10, sh = H - sy - 10;
  cv::Rect sp(10, sy, L, sh);
  cv::rectangle(m, sp, kLight, cv::FILLED);
  auto ve = speeds(fr.expert()), vr = speeds(rough);
  double vmax = 1.0;
  for (int k = 0; k < kSpeedPoints; ++k) vmax = std::max({vmax, ve[k], vr[k]});
  vmax = std::ceil(vmax / 2.0) * 2.0;
  auto sp_px = [&](double t, double v) {
    return cv::Point(cvRound(sp.x + 50 + (t / 2.5) * (sp.width - 70)), cvRound(sp.y + sp.height - 30 - v / vmax * (sp.height - 50)));
  };
  cv::line(m, sp_px(0, 0), sp_px(2.5, 0), kBlack, 1);
  cv::line(m, sp_px(0, 0), sp_px(0, vmax), kBlack, 1);
  for (double v = 0; v <= vmax + 1e-9; v += vmax / 4) {
    text(m, fmt::format("{:.1f}", v), sp.x + 8, sp_px(0, v).y + 4, kBlack, 0.4);
    cv::line(m, sp_px(0, v), sp_px(2.5, v), kWhite, 1);
  }
  for (int k = 0; k < kSpeedPoints; ++k) text(m, fmt::format("{:.2f}", 0.25 * (k + 1)), sp_px(0.25 * (k + 1), 0).x - 14, sp.y + sp.height - 10, kBlack, 0.35);
  for (int k = 0; k + 1 < kSpeedPoints; ++k) {
    cv::line(m, sp_px(0.25 * (k + 1), ve[k]), sp_px(0.25 * (k + 2), ve[k + 1]), kExpert, 2, cv::LINE_AA);
    cv::line(m, sp_px(0.25 * (k + 1), vr[k]), sp_px(0.25 * (k + 2), vr[k + 1]), kRough, 2, cv::LINE_AA);
  }
  for (int k = 0; k < kSpeedPoints; ++k) {
    cv::circle(m, sp_px(0.25 * (k + 1), ve[k]), 3, kExpert, cv::FILLED);
    cv::circle(m, sp_px(0.25 * (k + 1), vr[k]), 3, kRough, cv::FILLED);
  }
  text(m, "speed profile v_k (m/s) over t (s): expert green, rough cyan", sp.x + 60, sp.y + 16, kBlack, 0.42);
  // The critique panel.
  const int tx = L + 30;
  int y = 30;
  const int64_t f = d.frame_of(i);
  text(m, fmt::format("sample {} of {}  ({}{})", i, d.size(), criticdrive::to_string(d.kind(i)),
                      d.perturbation(i) ? std::string(", ") + dataset::perturbation_name(d.perturbation(i)) : ""),
       tx, y, kBlack, 0.6, 2);
  y += 24;
  text(m, fmt::format("route {}  step {}  scenario {}  split {}", d.route_key(i), fr.step,
                      d.scenario_type_at(d.frame_route(f)), d.split(i) == dataset::Split::Val ? "val" : "train"),
       tx, y, kBlack, 0.45);
  y += 20;
  text(m, fmt::format("speed {:.2f} m/s  limit {:.2f} m/s  light {}  stop sign {}  Q = {:.3f}  weight {:.2f}",
                      in.ego_speed, in.speed_limit, criticdrive::to_string(in.traffic_light),
                      in.stop_sign ? "yes" : "no", d.q(i), d.weight(i)),
       tx, y, kBlack, 0.45);
  y += 34;
  text(m, "Risk analysis", tx, y, kBlack, 0.6, 2);
  y += 26;
  auto risks = d.risks(i);
  for (int r = 0; r < criticdrive::kRiskCount; ++r) {
    cv::Scalar col = risks[r] ? kHazard : kExpert;
    cv::circle(m, cv::Point(tx + 8, y - 5), 6, col, cv::FILLED, cv::LINE_AA);
    text(m, fmt::format("{} risk: {}", criticdrive::risk_name(r), risks[r] ? "True" : "False"), tx + 22, y, col, 0.55,
         risks[r] ? 2 : 1);
    y += 24;
  }
  y += 10;
  text(m, "Critique (model target)", tx, y, kBlack, 0.6, 2);
  y += 24;
  const std::string& crit = d.critique(i);
  size_t nl = crit.find('\n');
  for (const std::string& part : {crit.substr(0, nl), nl == std::string::npos ? std::string() : crit.substr(nl + 1)})
    for (const auto& line : wrap(part, 72)) {
      bool bad = line.find("True") != std::string::npos || line.find("reduce") != std::string::npos ||
                 line.find("increase") != std::string::npos || line.find("collision risk") != std::string::npos ||
                 line.find("adjust") != std::string::npos;
      text(m, line, tx, y, bad ? kHazard : kBlack, 0.47);
      y += 20;
    }
  y += 12;
  text(m, "Detail", tx, y, kBlack, 0.6, 2);
  y += 22;
  std::string detail = criticdrive::detail_text(in, c);
  size_t pos = 0;
  while (pos < detail.size() && y < H - 12) {
    size_t e = detail.find('\n', pos);
    if (e == std::string::npos) e = detail.size();
    for (const auto& line : wrap(detail.substr(pos, e - pos), 92)) {
      if (y >= H - 12) break;
      text(m, line, tx, y, cv::Scalar(60, 60, 60), 0.38);
      y += 16;
    }
    pos = e + 1;
  }
  return m;
}

}  // namespace

void add_dataset_commands(CLI::App& app) {
  auto* ds = app.add_subcommand("dataset", "CriticDrive datasets: build from collected frame shards, stats, show a sample");
  ds->require_subcommand(1);

  // ---- build
  auto* build = ds->add_subcommand("build", "Annotate collected frames (GT, MGS, EPAS) into one CriticDrive dataset file");
  auto bo = std::make_shared<BuildOpts>();
  build->add_option("--frames", bo->frames, "Frame shards (*.h5) or folders of them (sim.collect.dir)")->required();
  build->add_option("--out", bo->out, "The dataset file to write (atomically)")->required();
  build->add_option("--stage1", bo->stage1, "Stage-1 checkpoint: its plan on each frame is the MGS sample");
  build->add_option("--stage1-folds", bo->stage1_folds,
                    "Cross-fitted MGS: checkpoints K = 0..N-1 (comma-separated), model K trained with "
                    "`train stage1 --fold K/N`; a training route of fold K gets model K's plan, validation routes --stage1's")
      ->delimiter(',');
  build->add_option("--mix", bo->mix, "base | full (need --stage1) | gt+epas (default without --stage1); default full with --stage1");
  build->add_option("--epas-per-frame", bo->epas, "EPAS perturbations made per frame (default 10)");
  build->add_option("--val-fraction", bo->val, "Share of the routes held out for validation (default 0.1)");
  build->add_option("--seed", bo->seed, "Seed of the split, the draws and the perturbations (default 0)");
  build->add_flag("--quiet", bo->quiet, "No progress lines");
  build->add_flag("--json", bo->json, "Print the summary as JSON");
  build->callback([bo] {
    dataset::BuildOptions opt;
    opt.inputs = bo->frames;
    opt.out = bo->out;
    opt.epas_per_frame = bo->epas;
    opt.val_fraction = bo->val;
    opt.seed = bo->seed;
    std::string mix = bo->mix.empty() ? (bo->stage1.empty() ? "gt+epas" : "full") : bo->mix;
    if (!dataset::parse_mix(mix, &opt.mix))
      return fail(kExitBadInput, fmt::format("dataset build: --mix '{}': expected base, full or gt+epas", mix));
    if (!bo->stage1.empty()) {
      auto fn = stage1_plan_fn(bo->stage1);
      if (!fn) return fail(kExitBadInput, "dataset build: --stage1 " + bo->stage1 + ": " + fn.message());
      opt.stage1 = std::move(fn).value();
      opt.stage1_name = bo->stage1;
    }
    for (const auto& path : bo->stage1_folds) {
      auto fn = stage1_plan_fn(path);
      if (!fn) return fail(kExitBadInput, "dataset build: --stage1-folds " + path + ": " + fn.message());
      opt.stage1_folds.push_back(std::move(fn).value());
      opt.stage1_fold_names.push_back(path);
    }
    if (!bo->quiet) {
      opt.progress = [n = 0](const std::string& line) mutable {
        if (++n % 25 == 0) std::cerr << "dataset build: " << line << std::endl;
      };
    }
    auto sum = dataset::build_dataset(opt);
    if (!sum) return fail(kExitBadInput, "dataset build: " + sum.message());
    if (bo->json) {
      std::cout << nlohmann::json{{"out", bo->out},           {"mix", dataset::to_string(opt.mix)},
                                  {"shards", sum->shards},     {"empty_shards", sum->empty_shards},
                                  {"routes", sum->routes},     {"train_routes", sum->train_routes},
                                  {"val_routes", sum->val_routes}, {"frames", sum->frames},
                                  {"samples", sum->samples},   {"gt", sum->gt},
                                  {"mgs", sum->mgs},           {"epas", sum->epas},
                                  {"train_samples", sum->train_samples}, {"val_samples", sum->val_samples},
                                  {"seconds", sum->seconds}}
                       .dump()
                << std::endl;
    } else {
      std::cout << fmt::format("{}: {} frames from {} shards ({} empty), {} routes ({} train, {} val) -> {} samples "
                               "(GT {}, MGS {}, EPAS {}; train {}, val {}), mix {}, {:.1f} s\n",
                               bo->out, sum->frames, sum->shards, sum->empty_shards, sum->routes, sum->train_routes,
                               sum->val_routes, sum->samples, sum->gt, sum->mgs, sum->epas, sum->train_samples,
                               sum->val_samples, dataset::to_string(opt.mix), sum->seconds);
    }
  });

  // ---- stats
  auto* stats = ds->add_subcommand("stats", "Totals and the paper's two tables (risk shares, perturbation shares)");
  auto sf = std::make_shared<std::string>();
  auto sj = std::make_shared<bool>(false);
  stats->add_option("file", *sf, "A built dataset file")->required();
  stats->add_flag("--json", *sj, "Print JSON");
  stats->callback([sf, sj] {
    auto d = dataset::DatasetFile::open(*sf);
    if (!d) return fail(kExitBadInput, "dataset stats: " + d.message());
    dataset::DatasetStats s = dataset::dataset_stats(**d);
    if (*sj)
      std::cout << dataset::to_json(s).dump(2) << std::endl;
    else
      std::cout << dataset::to_text(s);
  });

  // ---- show
  auto* show = ds->add_subcommand("show", "Draw one sample like the paper's dataset figures (PNG)");
  auto so = std::make_shared<ShowOpts>();
  show->add_option("file", so->file, "A built dataset file")->required();
  show->add_option("--sample", so->sample, "Sample index")->required();
  show->add_option("--out", so->out, "PNG to write")->required();
  show->callback([so] {
    auto d = dataset::DatasetFile::open(so->file);
    if (!d) return fail(kExitBadInput, "dataset show: " + d.message());
    if (so->sample < 0 || so->sample >= (*d)->size())
      return fail(kExitBadInput, fmt::format("dataset show: --sample {}: out of range ({} samples in {})", so->sample,
                                             (*d)->size(), so->file));
    dataset::FrameRecord fr;
    if (Status st = (*d)->read_frame((*d)->frame_of(so->sample), &fr); !st)
      return fail(kExitBadInput, "dataset show: " + st.message());
    criticdrive::CriticInput in = fr.scene;
    in.expert = fr.expert();
    in.rough = (*d)->rough(so->sample);
    in.lanes = nullptr;  // the built file keeps no lane map: the rule-violation flag reads "not checked"
    criticdrive::Critique c = criticdrive::annotate(in);
    cv::Mat m = render_sample(**d, so->sample, fr, c, in);
    try {
      if (!cv::imwrite(so->out, m)) return fail(kExitFailed, fmt::format("dataset show: --out {}: cannot write", so->out));
    } catch (const cv::Exception& e) {
      return fail(kExitBadInput, fmt::format("dataset show: --out {}: {}", so->out, e.what()));
    }
    std::cout << so->out << "\n";
  });
}

}  // namespace cvla::app
