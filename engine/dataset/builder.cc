// build_dataset: shards in, one annotated CriticDrive dataset file out (dataset_file.h).
#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>
#include <unordered_map>

#include "core/hash.h"
#include "core/version.h"
#include "engine/criticdrive/perturb.h"
#include "engine/criticdrive/zones.h"
#include "engine/dataset/dataset_file.h"
#include "engine/dataset/frame_table.h"
#include "engine/dataset/h5.h"

namespace cvla::dataset {

namespace {

namespace fs = std::filesystem;
using criticdrive::SeedStream;

Status bad(const std::string& path, const std::string& what) { return Status::error(path + ": " + what); }

// Exactly k of the next n calls return true (selection sampling, Knuth's algorithm S).
struct Draw {
  int64_t n = 0, k = 0;
  bool take(SeedStream& rng) {
    if (n <= 0) return false;
    bool t = static_cast<double>(k) > rng.uniform() * static_cast<double>(n);
    --n;
    if (t) --k;
    return t;
  }
};

int perturbation_code(criticdrive::PerturbKind k) { return static_cast<int>(k) + 1; }

// Ego or expert route within a junction lane.
bool at_junction(const LaneMap& map, const FrameRecord& f) {
  if (map.lanes().empty()) return false;
  auto in_junction = [&](const Vec2& w) {
    LaneQuery q = map.nearest(w, LaneKind::Driving);
    if (!q.found()) return false;
    const Lane& l = map.lane(q.lane);
    return l.in_junction && q.proj.distance <= 0.5 * l.width;
  };
  if (in_junction(f.ego_pose.p)) return true;
  for (int i = kJunctionAheadStep - 1; i < kJunctionAhead; i += kJunctionAheadStep)
    if (in_junction(f.ego_pose.to_world(f.expert().route[i]))) return true;
  return false;
}

// The expert brakes to a stop from a moving start (standing still is not hard).
bool stopping(const FrameRecord& f) {
  const auto& w = f.expert().speed;
  double v10 = (w[kSpeedPoints - 1] - w[kSpeedPoints - 2]).norm() / criticdrive::kSpeedDt;
  return v10 < kStopSpeed && f.speed >= kStopFromSpeed;
}

// Columns of the sample table, gathered per shard and appended.
struct SampleRows {
  std::vector<int32_t> frame, critique;
  std::vector<uint8_t> kind, perturbation, risks, context, split;
  std::vector<float> rough_route, rough_speed, q, weight;
  void clear() { *this = SampleRows(); }
  size_t size() const { return frame.size(); }
};

struct Pools {
  Draw gt, mgs, epas;
};

}  // namespace

const char* to_string(Mix m) {
  switch (m) {
    case Mix::Base: return "base";
    case Mix::Full: return "full";
    case Mix::GtEpas: return "gt+epas";
  }
  return "?";
}

bool parse_mix(const std::string& s, Mix* out) {
  if (s == "base") *out = Mix::Base;
  else if (s == "full") *out = Mix::Full;
  else if (s == "gt+epas") *out = Mix::GtEpas;
  else return false;
  return true;
}

const char* perturbation_name(int code) {
  static const char* n[] = {"", "increase_speed", "reduce_speed", "forced_lane_change", "forced_collision"};
  return code >= 0 && code < kPerturbationCodes ? n[code] : "?";
}

const char* sample_perturbation(int code) {
  static const char* n[] = {"", "velocity_scaling", "velocity_scaling", "lane_deviation", "collision"};
  return code >= 0 && code < kPerturbationCodes ? n[code] : "?";
}

Split split_of(const std::string& unit, uint64_t seed, double val_fraction) {
  double u = static_cast<double>(splitmix64(seed ^ fnv1a64(unit)) >> 11) * (1.0 / 9007199254740992.0);
  return u < val_fraction ? Split::Val : Split::Train;
}

int fold_of(const std::string& unit, int folds) {
  return folds <= 1 ? 0 : static_cast<int>(splitmix64(fnv1a64("fold/" + unit)) % static_cast<uint64_t>(folds));
}

Result<std::vector<std::string>> list_shards(const std::vector<std::string>& inputs) {
  std::vector<std::string> out;
  if (inputs.empty()) return Status::error("--frames: no shard file or folder given");
  for (const auto& in : inputs) {
    std::error_code ec;
    if (fs::is_directory(in, ec)) {
      std::vector<std::string> here;
      for (const auto& e : fs::directory_iterator(in, ec))
        if (e.is_regular_file() && e.path().extension() == ".h5") here.push_back(e.path().string());
      if (ec) return Status::error(fmt::format("--frames {}: {}", in, ec.message()));
      std::sort(here.begin(), here.end());
      out.insert(out.end(), here.begin(), here.end());
    } else if (fs::is_regular_file(in, ec)) {
      out.push_back(in);
    } else {
      return Status::error(fmt::format("--frames {}: no such file or folder", in));
    }
  }
  if (out.empty()) return Status::error("--frames: no *.h5 shard found");
  return out;
}

Result<BuildSummary> build_dataset(const BuildOptions& opt) {
  auto t0 = std::chrono::steady_clock::now();
  if (opt.out.empty()) return Status::error("--out: missing");
  if (opt.epas_per_frame < 0 || opt.epas_per_frame > 1000)
    return Status::error(fmt::format("--epas-per-frame: {} is not in [0, 1000]", opt.epas_per_frame));
  if (!(opt.val_fraction >= 0.0 && opt.val_fraction < 1.0))
    return Status::error(fmt::format("--val-fraction: {} is not in [0, 1)", opt.val_fraction));
  if ((opt.mix == Mix::Base || opt.mix == Mix::Full) && !opt.stage1)
    return Status::error(fmt::format("--mix {} needs MGS samples: give --stage1 CKPT (or use --mix gt+epas)",
                                     to_string(opt.mix)));
  if (opt.mix == Mix::Full && opt.epas_per_frame == 0)
    return Status::error("--mix full needs EPAS samples: --epas-per-frame must be at least 1");
  if (!opt.stage1_folds.empty() && (!opt.stage1 || opt.stage1_folds.size() < 2))
    return Status::error("--stage1-folds: needs --stage1 (the deployed model, for validation routes) and at least 2 fold models");
  auto files = list_shards(opt.inputs);
  if (!files) return files.status();

  std::lock_guard<std::recursive_mutex> lock(h5::lock());
  // Pass 1: the shards' attributes (routes, frame counts, image size).
  struct Src {
    std::string path;
    ShardInfo info;
  };
  std::vector<Src> srcs;
  BuildSummary sum;
  std::unordered_map<std::string, std::string> key_file;
  int height = 0, width = 0;
  std::error_code same_ec;
  for (const auto& f : *files) {
    if (fs::exists(opt.out, same_ec) && fs::equivalent(f, opt.out, same_ec)) continue;  // an earlier build's output
    auto info = read_shard_info(f);
    if (!info) return info.status();
    ++sum.shards;
    if (info->frames == 0) {
      ++sum.empty_shards;
      continue;
    }
    if (height == 0) height = info->image_height, width = info->image_width;
    if (info->image_height != height || info->image_width != width)
      return bad(f, fmt::format("image size {}x{} differs from the first shard's {}x{}", info->image_height,
                                info->image_width, height, width));
    auto [it, fresh] = key_file.emplace(info->route_key, f);
    if (!fresh) return bad(f, fmt::format("route key {} is also in {}", info->route_key, it->second));
    sum.frames += info->frames;
    srcs.push_back({f, std::move(info).value()});
  }
  if (srcs.empty()) return Status::error("--frames: every shard is empty (no frames)");

  // The split, by route unit.
  std::map<std::string, Split> unit_split;
  for (const auto& s : srcs) unit_split[fmt::format("{}/{}", s.info.suite, s.info.route)] = Split::Train;
  for (auto& [unit, sp] : unit_split) sp = split_of(unit, opt.seed, opt.val_fraction);
  auto count_val = [&] {
    int64_t n = 0;
    for (const auto& [u, sp] : unit_split) n += sp == Split::Val;
    return n;
  };
  if (opt.val_fraction > 0 && unit_split.size() >= 2) {
    // At least one unit on each side: the unit with the smallest (largest) hash moves.
    auto rank = [&](const std::string& u) { return splitmix64(opt.seed ^ fnv1a64(u)); };
    if (count_val() == 0) {
      auto best = std::min_element(unit_split.begin(), unit_split.end(),
                                   [&](const auto& a, const auto& b) { return rank(a.first) < rank(b.first); });
      best->second = Split::Val;
    } else if (count_val() == static_cast<int64_t>(unit_split.size())) {
      auto best = std::max_element(unit_split.begin(), unit_split.end(),
                                   [&](const auto& a, const auto& b) { return rank(a.first) < rank(b.first); });
      best->second = Split::Train;
    }
  }

  // The draws: how many of each pool the file keeps.
  const int64_t F = sum.frames;
  const int64_t n_epas = F * opt.epas_per_frame;
  Pools pools;
  pools.gt.n = F;
  pools.mgs.n = opt.stage1 ? F : 0;
  pools.epas.n = n_epas;
  switch (opt.mix) {
    case Mix::GtEpas:
      pools.gt.k = F;
      pools.mgs.k = pools.mgs.n;  // MGS too when a Stage-1 model was given
      pools.epas.k = n_epas;
      break;
    case Mix::Base:
    case Mix::Full: {
      int64_t gt = std::min<int64_t>(F, std::llround(kBaseGtShare / (1.0 - kBaseGtShare) * static_cast<double>(F)));
      pools.mgs.k = F;
      pools.gt.k = gt;
      if (opt.mix == Mix::Base) {
        pools.epas.k = 0;
      } else {
        int64_t a = F + gt;
        if (n_epas >= a) {
          pools.epas.k = a;
        } else {  // fewer EPAS than MGS + GT: draw that pool down instead
          pools.epas.k = n_epas;
          pools.mgs.k = std::llround(static_cast<double>(n_epas) * F / a);
          pools.gt.k = n_epas - pools.mgs.k;
        }
      }
      break;
    }
  }

  // The output, under a temporary name.
  const std::string& path = opt.out;
  {
    std::error_code ec;
    fs::path parent = fs::path(path).parent_path();
    if (!parent.empty()) fs::create_directories(parent, ec);
  }
  const std::string tmp = fmt::format("{}.tmp.{}", path, ::getpid());
  std::remove(tmp.c_str());
  SeedStream draw_rng(derive_seed(opt.seed, "criticdrive.mix"));
  std::unordered_map<std::string, int32_t> critique_index;
  std::vector<std::string> critique_texts;
  std::vector<std::string> r_key, r_unit, r_type, r_source;
  std::vector<uint8_t> r_split;
  int64_t frame_base = 0, actor_base = 0;
  Status st;
  {
    auto file = h5::create_file(tmp);
    if (!file) return bad(path, "cannot create the temporary file " + tmp);
    hid_t root = file->get();
    auto fg = h5::create_group(root, "frames", path);
    auto ag = h5::create_group(root, "actors", path);
    auto sg = h5::create_group(root, "samples", path);
    auto rg = h5::create_group(root, "routes", path);
    auto cg = h5::create_group(root, "critiques", path);
    for (auto* g : {&fg, &ag, &sg, &rg, &cg})
      if (st && !*g) st = g->status();
    if (!st) {
      std::remove(tmp.c_str());
      return st;
    }
    const h5::Layout L{0, 4};
    auto c = [&](Status s) {
      if (st && !s) st = s;
    };
    c(detail::create_frame_columns(fg->get(), ag->get(), height, width, path));
    c(h5::create<int32_t>(fg->get(), "route", {}, L, path));
    c(h5::create<uint8_t>(fg->get(), "junction", {}, L, path));
    c(h5::create<uint8_t>(fg->get(), "stopping", {}, L, path));
    hid_t S = sg->get();
    c(h5::create<int32_t>(S, "frame", {}, L, path));
    c(h5::create<uint8_t>(S, "kind", {}, L, path));
    c(h5::create<uint8_t>(S, "perturbation", {}, L, path));
    c(h5::create<float>(S, "rough_route", {kRoutePoints, 2}, L, path));
    c(h5::create<float>(S, "rough_speed", {kSpeedPoints, 2}, L, path));
    c(h5::create<int32_t>(S, "critique", {}, L, path));
    c(h5::create<uint8_t>(S, "risks", {criticdrive::kRiskCount}, L, path));
    c(h5::create<uint8_t>(S, "context", {3}, L, path));
    c(h5::create<float>(S, "q", {}, L, path));
    c(h5::create<float>(S, "weight", {}, L, path));
    c(h5::create<uint8_t>(S, "split", {}, L, path));
    c(h5::set_attr(S, "kind_codes", std::string("0 gt, 1 mgs, 2 epas"), path));
    c(h5::set_attr(S, "perturbation_codes",
                   std::string("0 none, 1 increase_speed, 2 reduce_speed, 3 forced_lane_change, 4 forced_collision"),
                   path));
    c(h5::set_attr(S, "risk_columns", std::string("collision,speed,direction,pedestrian,stop_sign,traffic_light"), path));
    c(h5::set_attr(S, "context_columns", std::string("complex,adverse,rule_violation"), path));

    criticdrive::Critique crit;
    criticdrive::EpasOptions eopt;
    eopt.count = opt.epas_per_frame;
    SampleRows rows;
    for (size_t si = 0; st && si < srcs.size(); ++si) {
      auto shard = read_shard(srcs[si].path);
      if (!shard) {
        st = shard.status();
        break;
      }
      const ShardInfo& info = shard->info;
      const std::string unit = fmt::format("{}/{}", info.suite, info.route);
      const Split split = unit_split[unit];
      const int32_t route_row = static_cast<int32_t>(r_key.size());
      r_key.push_back(info.route_key);
      r_unit.push_back(unit);
      r_type.push_back(info.scenario_type);
      r_source.push_back(fs::path(srcs[si].path).filename().string());
      r_split.push_back(static_cast<uint8_t>(split));
      const LaneMap& map = shard->lane_map();
      std::vector<int32_t> f_route;
      std::vector<uint8_t> f_junction, f_stopping;
      rows.clear();
      for (size_t fi = 0; fi < shard->frames.size(); ++fi) {
        const FrameRecord& fr = shard->frames[fi];
        const int32_t frame_row = static_cast<int32_t>(frame_base + static_cast<int64_t>(fi));
        const bool junction = at_junction(map, fr), stop = stopping(fr);
        const bool recovering = fr.recovery >= 0 && fr.recovery <= kRecoveryWindow;
        f_route.push_back(route_row);
        f_junction.push_back(junction);
        f_stopping.push_back(stop);
        criticdrive::CriticInput in = fr.scene;
        in.expert = fr.expert();
        in.lanes = &map;
        in.lane_pose = fr.ego_pose;
        auto add = [&](criticdrive::SampleKind kind, int pcode, const Plan& rough) {
          in.rough = rough;
          criticdrive::annotate(in, &crit);
          rows.frame.push_back(frame_row);
          rows.kind.push_back(static_cast<uint8_t>(kind));
          rows.perturbation.push_back(static_cast<uint8_t>(pcode));
          float rr[kRoutePoints * 2], rs[kSpeedPoints * 2];
          detail::plan_to_floats(rough, rr, rs);
          rows.rough_route.insert(rows.rough_route.end(), rr, rr + kRoutePoints * 2);
          rows.rough_speed.insert(rows.rough_speed.end(), rs, rs + kSpeedPoints * 2);
          auto [it, fresh] = critique_index.emplace(crit.text, static_cast<int32_t>(critique_texts.size()));
          if (fresh) critique_texts.push_back(crit.text);
          rows.critique.push_back(it->second);
          bool any = false;
          for (int r = 0; r < criticdrive::kRiskCount; ++r) {
            rows.risks.push_back(crit.risks[r]);
            any = any || crit.risks[r];
          }
          rows.context.push_back(crit.complex);
          rows.context.push_back(crit.adverse);
          rows.context.push_back(crit.rule_violation);
          rows.q.push_back(static_cast<float>(crit.q));
          double w = 1.0 + (any ? kExtraRisk : 0.0) + (junction ? kExtraJunction : 0.0) +
                     (stop ? kExtraStopping : 0.0) + (recovering ? kExtraRecovery : 0.0);
          rows.weight.push_back(static_cast<float>(w));
          rows.split.push_back(static_cast<uint8_t>(split));
        };
        if (pools.gt.take(draw_rng)) add(criticdrive::SampleKind::GT, 0, fr.expert());
        if (opt.stage1 && pools.mgs.take(draw_rng)) {
          const Stage1Fn& gen = split == Split::Train && !opt.stage1_folds.empty()
                                    ? opt.stage1_folds[static_cast<size_t>(fold_of(unit, static_cast<int>(opt.stage1_folds.size())))]
                                    : opt.stage1;
          auto plan = gen(fr);
          if (!plan) {
            st = bad(srcs[si].path, fmt::format("frame {} (step {}): stage-1: {}", fi, fr.step, plan.message()));
            break;
          }
          add(criticdrive::SampleKind::MGS, 0, *plan);
        }
        if (opt.epas_per_frame > 0) {
          // Every frame's perturbations are made (the draw needs the pool's exact size); only the
          // drawn ones are annotated and kept.
          std::vector<criticdrive::AdjacentZone> zones =
              map.lanes().empty() ? std::vector<criticdrive::AdjacentZone>{}
                                  : criticdrive::find_adjacent_zones(map, fr.ego_pose);
          uint64_t seed = derive_seed(opt.seed ^ fnv1a64(info.route_key), fmt::format("epas/{}", fr.step));
          std::vector<criticdrive::Perturbation> ps = criticdrive::sample_perturbations(in, zones, seed, eopt);
          for (int j = 0; j < opt.epas_per_frame; ++j) {
            bool keep = pools.epas.take(draw_rng);
            if (keep && j < static_cast<int>(ps.size()))
              add(criticdrive::SampleKind::EPAS, perturbation_code(ps[j].kind), ps[j].action());
          }
        }
      }
      if (!st) break;
      c(detail::append_frames(fg->get(), ag->get(), shard->frames, actor_base, height, width, path));
      c(h5::append(fg->get(), "route", f_route.data(), f_route.size(), path));
      c(h5::append(fg->get(), "junction", f_junction.data(), f_junction.size(), path));
      c(h5::append(fg->get(), "stopping", f_stopping.data(), f_stopping.size(), path));
      const size_t n = rows.size();
      c(h5::append(S, "frame", rows.frame.data(), n, path));
      c(h5::append(S, "kind", rows.kind.data(), n, path));
      c(h5::append(S, "perturbation", rows.perturbation.data(), n, path));
      c(h5::append(S, "rough_route", rows.rough_route.data(), n, path));
      c(h5::append(S, "rough_speed", rows.rough_speed.data(), n, path));
      c(h5::append(S, "critique", rows.critique.data(), n, path));
      c(h5::append(S, "risks", rows.risks.data(), n, path));
      c(h5::append(S, "context", rows.context.data(), n, path));
      c(h5::append(S, "q", rows.q.data(), n, path));
      c(h5::append(S, "weight", rows.weight.data(), n, path));
      c(h5::append(S, "split", rows.split.data(), n, path));
      for (size_t k = 0; k < n; ++k) {
        ++sum.samples;
        if (rows.kind[k] == 0) ++sum.gt;
        if (rows.kind[k] == 1) ++sum.mgs;
        if (rows.kind[k] == 2) ++sum.epas;
        (split == Split::Val ? sum.val_samples : sum.train_samples) += 1;
      }
      frame_base += static_cast<int64_t>(shard->frames.size());
      for (const auto& f : shard->frames) actor_base += static_cast<int64_t>(f.scene.actors.size());
      if (opt.progress)
        opt.progress(fmt::format("{}/{} {}: {} frames, {} samples so far", si + 1, srcs.size(), info.route_key,
                                 shard->frames.size(), sum.samples));
    }
    if (st) {
      c(h5::write_strings(rg->get(), "key", r_key, L, path));
      c(h5::write_strings(rg->get(), "unit", r_unit, L, path));
      c(h5::write_strings(rg->get(), "scenario_type", r_type, L, path));
      c(h5::write_strings(rg->get(), "source", r_source, L, path));
      c(h5::write<uint8_t>(rg->get(), "split", {}, r_split, L, path));
      c(h5::write_strings(cg->get(), "text", critique_texts, L, path));
      for (uint8_t sp : r_split) (sp ? sum.val_routes : sum.train_routes) += 1;
      sum.routes = static_cast<int64_t>(r_key.size());
      c(h5::set_attr(root, "format", std::string(kDatasetFormat), path));
      c(h5::set_attr(root, "version", static_cast<int64_t>(kDatasetVersion), path));
      c(h5::set_attr(root, "code_version", std::string(git_version()), path));
      c(h5::set_attr(root, "project_version", std::string(version()), path));
      c(h5::set_attr(root, "mix", std::string(to_string(opt.mix)), path));
      c(h5::set_attr(root, "seed", static_cast<uint64_t>(opt.seed), path));
      std::set<std::string> suites;
      std::set<uint64_t> seeds;
      for (const auto& sr : srcs) suites.insert(sr.info.suite), seeds.insert(sr.info.seed);
      std::string suite_list, seed_list;
      for (const auto& x : suites) suite_list += (suite_list.empty() ? "" : ",") + x;
      for (uint64_t x : seeds) seed_list += (seed_list.empty() ? "" : ",") + std::to_string(x);
      c(h5::set_attr(root, "suites", suite_list, path));
      c(h5::set_attr(root, "collection_seeds", seed_list, path));
      c(h5::set_attr(root, "epas_per_frame", static_cast<int64_t>(opt.epas_per_frame), path));
      c(h5::set_attr(root, "val_fraction", opt.val_fraction, path));
      c(h5::set_attr(root, "stage1", opt.stage1 ? opt.stage1_name : std::string(), path));
      if (!opt.stage1_folds.empty()) {
        std::string names;
        for (const auto& n : opt.stage1_fold_names) names += (names.empty() ? "" : ",") + n;
        c(h5::set_attr(root, "stage1_folds", names, path));
      }
      c(h5::set_attr(root, "image_height", static_cast<int64_t>(height), path));
      c(h5::set_attr(root, "image_width", static_cast<int64_t>(width), path));
      c(h5::set_attr(root, "shards", sum.shards, path));
      c(h5::set_attr(root, "routes", sum.routes, path));
      c(h5::set_attr(root, "frames", frame_base, path));
      c(h5::set_attr(root, "actors", actor_base, path));
      c(h5::set_attr(root, "samples", sum.samples, path));
      c(h5::set_attr(root, "gt", sum.gt, path));
      c(h5::set_attr(root, "mgs", sum.mgs, path));
      c(h5::set_attr(root, "epas", sum.epas, path));
      c(h5::set_attr(root, "train_samples", sum.train_samples, path));
      c(h5::set_attr(root, "val_samples", sum.val_samples, path));
      c(h5::set_attr(root, "weights",
                     fmt::format("1 + {} if any risk + {} at a junction (ego or the expert route within {} m) + {} "
                                 "expert braking to a stop (v10 < {} m/s from >= {} m/s) + {} within {} s after a "
                                 "control perturbation",
                                 kExtraRisk, kExtraJunction, kJunctionAhead, kExtraStopping, kStopSpeed,
                                 kStopFromSpeed, kExtraRecovery, kRecoveryWindow),
                     path));
      c(h5::flush(root, path));
    }
  }  // closed
  if (!st) {
    std::remove(tmp.c_str());
    return st;
  }
  if (Status cs = detail::commit_file(tmp, path, {}); !cs) return cs;
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace cvla::dataset
