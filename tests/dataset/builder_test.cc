// The dataset builder and reader on synthetic shards: GT samples, the EPAS mixture, the Base and
// Full mixes, the split by route, weights, open_dataset, and bad options.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <set>

#include "engine/criticdrive/critic.h"
#include "engine/criticdrive/perturb.h"
#include "engine/dataset/dataset_file.h"
#include "engine/dataset/h5.h"
#include "engine/dataset/stats.h"
#include "tests/dataset/dataset_test_util.h"

using namespace cvla;
using namespace cvla::dataset;
using namespace cvla::dataset::testing;

namespace {

constexpr int kRoutes = 8, kFrames = 12;

// Shards of kRoutes routes (two seeds of route 0, to check that a route's seeds share a split).
std::string make_shards(const std::string& name) {
  std::string dir = temp_dir(name);
  for (int r = 0; r < kRoutes; ++r) EXPECT_TRUE(write_shard(dir + "/" + shard_file_name("train", r, 0, ""), synthetic_shard(r, 0, kFrames)));
  EXPECT_TRUE(write_shard(dir + "/" + shard_file_name("train", 0, 1, ""), synthetic_shard(0, 1, kFrames)));
  EXPECT_TRUE(write_shard(dir + "/" + shard_file_name("train", 99, 0, ""), synthetic_shard(99, 0, 0)));  // empty
  return dir;
}

constexpr int64_t kTotalFrames = (kRoutes + 1) * kFrames;

// A stand-in Stage-1 model: the expert route bent 1.5 m to the left at the end and 20 % faster.
Result<Plan> fake_stage1(const FrameRecord& f) {
  Plan p = f.expert();
  for (int i = 0; i < kRoutePoints; ++i) p.route[i].y() += 1.5 * (i + 1) / kRoutePoints;
  for (auto& q : p.speed) q *= 1.2;
  return p;
}

std::unique_ptr<DatasetFile> open_or_die(const std::string& path) {
  auto d = DatasetFile::open(path);
  EXPECT_TRUE(d) << d.message();
  return d ? std::move(d).value() : nullptr;
}

}  // namespace

TEST(Builder, GtPlusEpasKeepsEveryGtAndEpasSample) {
  std::string dir = make_shards("gtepas");
  BuildOptions o;
  o.inputs = {dir};
  o.out = dir + "/out/ds.h5";
  o.seed = 3;
  auto sum = build_dataset(o);
  ASSERT_TRUE(sum) << sum.message();
  EXPECT_EQ(sum->shards, kRoutes + 2);
  EXPECT_EQ(sum->empty_shards, 1);
  EXPECT_EQ(sum->frames, kTotalFrames);
  EXPECT_EQ(sum->gt, kTotalFrames);
  EXPECT_EQ(sum->mgs, 0);
  EXPECT_EQ(sum->epas, 10 * kTotalFrames);
  EXPECT_EQ(sum->samples, 11 * kTotalFrames);
  auto d = open_or_die(o.out);
  ASSERT_TRUE(d);
  EXPECT_EQ(d->size(), 11 * kTotalFrames);
  EXPECT_EQ(d->info().mix, "gt+epas");
  EXPECT_EQ(d->frames(), kTotalFrames);
  EXPECT_EQ(d->routes(), kRoutes + 1);

  // GT: rough == expert, the annotator's critique of it (no direction or speed-deviation risk).
  int gt = 0;
  for (int64_t i = 0; i < d->size(); ++i) {
    if (d->kind(i) != criticdrive::SampleKind::GT) continue;
    ++gt;
    criticdrive::TrainSample s;
    ASSERT_TRUE(d->read(i, &s));
    expect_plan_eq(s.rough, s.expert, "gt sample " + std::to_string(i));
    EXPECT_EQ(s.perturbation, "");
    auto r = d->risks(i);
    EXPECT_FALSE(r[criticdrive::kDirection]) << s.critique;
    FrameRecord fr;
    ASSERT_TRUE(d->read_frame(d->frame_of(i), &fr));
    bool over_limit = fr.scene.ego_speed > criticdrive::kSpeedLimitMargin * fr.scene.speed_limit;
    EXPECT_EQ(r[criticdrive::kSpeed], over_limit) << s.critique;
    EXPECT_EQ(r[criticdrive::kTrafficLight], fr.scene.traffic_light == criticdrive::LightColor::Red);
    EXPECT_EQ(r[criticdrive::kStopSign], fr.scene.stop_sign);
    EXPECT_NE(s.critique.find("direction=False"), std::string::npos) << s.critique;
    if (!r[criticdrive::kCollision]) {
      EXPECT_NE(s.critique.find("; maintain direction"), std::string::npos) << s.critique;
    }
    if (!r[criticdrive::kSpeed]) {
      EXPECT_NE(s.critique.find("action: maintain speed at"), std::string::npos) << s.critique;
    }
    // The stored critique is the annotator's text for (rough, expert, scene).
    criticdrive::CriticInput in = fr.scene;
    in.rough = s.rough;
    in.expert = s.expert;
    EXPECT_EQ(criticdrive::annotate(in).text, s.critique);
  }
  EXPECT_EQ(gt, kTotalFrames);

  // EPAS shares follow the default mixture (every kind is possible on these frames but a
  // collision the annotator cannot confirm; its weight then goes to the others).
  std::array<int64_t, 5> by{};
  int64_t epas = 0;
  for (int64_t i = 0; i < d->size(); ++i)
    if (d->kind(i) == criticdrive::SampleKind::EPAS) ++epas, ++by[d->perturbation(i)];
  ASSERT_EQ(epas, 10 * kTotalFrames);
  EXPECT_EQ(by[0], 0);
  double inc = double(by[1]) / epas, red = double(by[2]) / epas, lane = double(by[3]) / epas, col = double(by[4]) / epas;
  // Tolerances: 4 binomial standard deviations at this sample size (deterministic for the seed).
  auto tol = [](double p, double n) { return 4.0 * std::sqrt(p * (1 - p) / n); };
  EXPECT_NEAR(lane, criticdrive::kMixLane, tol(criticdrive::kMixLane, epas) + 0.01);
  EXPECT_GT(col, 0.5 * criticdrive::kMixCollision);
  EXPECT_LE(col, criticdrive::kMixCollision + tol(criticdrive::kMixCollision, epas));
  // Velocity scaling takes up what collisions could not, in its own 36.88 : 37.18 proportion.
  const double half = criticdrive::kMixIncrease / (criticdrive::kMixIncrease + criticdrive::kMixReduce);
  EXPECT_NEAR(inc / (inc + red), half, tol(half, double(by[1] + by[2])));
  EXPECT_NEAR(inc + red + lane + col, 1.0, 1e-12);

  // TrainSample perturbation names (sample.h).
  std::set<std::string> names;
  for (int64_t i = 0; i < d->size(); ++i) {
    if (d->kind(i) != criticdrive::SampleKind::EPAS || names.size() == 3) continue;
    criticdrive::TrainSample s;
    ASSERT_TRUE(d->read(i, &s));
    names.insert(s.perturbation);
  }
  EXPECT_EQ(names, (std::set<std::string>{"velocity_scaling", "lane_deviation", "collision"}));

  // Split by route unit: a unit (all seeds of a route) is on one side only; both sides exist.
  std::map<std::string, std::set<int>> unit_splits;
  for (int64_t i = 0; i < d->size(); ++i) {
    const std::string& key = d->route_key(i);
    std::string unit = key.substr(0, key.rfind('/'));
    unit_splits[unit].insert(static_cast<int>(d->split(i)));
  }
  int val_units = 0;
  for (const auto& [u, s] : unit_splits) {
    EXPECT_EQ(s.size(), 1u) << u << " in both splits";
    val_units += s.count(1);
  }
  EXPECT_GE(val_units, 1);
  EXPECT_LT(val_units, static_cast<int>(unit_splits.size()));
  EXPECT_EQ(unit_splits.count("train/0"), 1u);

  // Weights: 1 plus the buckets; any risk at least 2.
  for (int64_t i = 0; i < d->size(); ++i) {
    auto r = d->risks(i);
    bool any = std::any_of(r.begin(), r.end(), [](bool b) { return b; });
    EXPECT_GE(d->weight(i), any ? 2.0 : 1.0);
    EXPECT_LE(d->weight(i), 1.0 + kExtraRisk + kExtraJunction + kExtraStopping + kExtraRecovery + 1e-6);
  }
  fs::remove_all(dir);
}

TEST(Builder, OpenDatasetReadsSamplesWithImagesAndSplits) {
  std::string dir = make_shards("open");
  BuildOptions o;
  o.inputs = {dir};
  o.out = dir + "/ds.h5";
  o.epas_per_frame = 2;
  ASSERT_TRUE(build_dataset(o));
  auto src = open_dataset(o.out);
  ASSERT_TRUE(src) << src.message();
  EXPECT_EQ((*src)->size(), 3 * kTotalFrames);
  // Every sample: the image of its frame as the shard stored it, target points, a critique.
  auto shard = read_shard(dir + "/" + shard_file_name("train", 0, 0, ""));
  ASSERT_TRUE(shard);
  int matched = 0;
  for (int64_t i = 0; i < (*src)->size(); ++i) {
    criticdrive::TrainSample s;
    ASSERT_TRUE((*src)->read(i, &s)) << i;
    EXPECT_EQ(s.image.height, 64);
    EXPECT_EQ(s.image.width, 128);
    EXPECT_EQ(s.image.data.size(), 64u * 128 * 3);
    EXPECT_EQ(s.target_points.size(), 4u);
    EXPECT_EQ(s.critique.rfind("risk: collision=", 0), 0u);
    EXPECT_EQ(s.route_key, (*src)->route_key(i));
    EXPECT_EQ(s.weight, (*src)->weight(i));
    if (s.route_key == "train/0/seed0") {
      for (const auto& f : shard->frames)
        if (f.step == s.step) {
          EXPECT_EQ(f.image.data, s.image.data);
          expect_plan_eq(f.expert(), s.expert, "expert");
          ++matched;
        }
      // The ego's speed 0.25 s and 0.5 s before: the route's frames 5 and 10 ticks earlier (the
      // shard's frames are 5 ticks apart); unknown before the route's first frame.
      for (size_t k = 0; k < 2; ++k) {
        const int want = s.step - 5 * static_cast<int>(k + 1);
        bool found = false;
        for (const auto& f : shard->frames)
          if (f.step == want) {
            found = true;
            EXPECT_EQ(s.past_speed[k], static_cast<double>(static_cast<float>(f.speed)));
          }
        EXPECT_EQ(s.past_speed_known[k], found) << s.step << " " << k;
        if (!found) {
          EXPECT_EQ(s.past_speed[k], 0.0);
        }
      }
    }
  }
  EXPECT_EQ(matched, 3 * kFrames);
  criticdrive::TrainSample s;
  Status bad = (*src)->read((*src)->size(), &s);
  EXPECT_FALSE(bad);
  auto train = open_dataset_split(o.out, Split::Train), val = open_dataset_split(o.out, Split::Val);
  ASSERT_TRUE(train && val);
  EXPECT_EQ((*train)->size() + (*val)->size(), (*src)->size());
  EXPECT_GT((*val)->size(), 0);
  std::set<std::string> tk, vk;
  for (int64_t i = 0; i < (*train)->size(); ++i) tk.insert((*train)->route_key(i));
  for (int64_t i = 0; i < (*val)->size(); ++i) vk.insert((*val)->route_key(i));
  for (const auto& k : vk) EXPECT_EQ(tk.count(k), 0u) << k;
  fs::remove_all(dir);
}

TEST(Builder, BaseIsMgsPlusFifteenPercentGt) {
  std::string dir = make_shards("base");
  BuildOptions o;
  o.inputs = {dir};
  o.out = dir + "/base.h5";
  o.mix = Mix::Base;
  o.stage1 = fake_stage1;
  o.stage1_name = "fake";
  auto sum = build_dataset(o);
  ASSERT_TRUE(sum) << sum.message();
  EXPECT_EQ(sum->mgs, kTotalFrames);
  EXPECT_EQ(sum->epas, 0);
  EXPECT_EQ(sum->gt, std::llround(0.15 / 0.85 * kTotalFrames));
  EXPECT_NEAR(double(sum->gt) / sum->samples, kBaseGtShare, 0.5 / sum->samples + 1e-9);
  auto d = open_or_die(o.out);
  ASSERT_TRUE(d);
  EXPECT_EQ(d->info().stage1, "fake");
  // MGS samples carry the model's plan and the critique of it: the bend is a direction risk.
  int direction = 0, mgs = 0;
  for (int64_t i = 0; i < d->size(); ++i) {
    if (d->kind(i) != criticdrive::SampleKind::MGS) continue;
    ++mgs;
    criticdrive::TrainSample s;
    ASSERT_TRUE(d->read(i, &s));
    FrameRecord fr;
    ASSERT_TRUE(d->read_frame(d->frame_of(i), &fr));
    auto want = fake_stage1(fr);
    for (int k = 0; k < kRoutePoints; ++k) EXPECT_NEAR(s.rough.route[k].y(), want->route[k].y(), 1e-5);
    direction += d->risks(i)[criticdrive::kDirection];
  }
  EXPECT_EQ(mgs, kTotalFrames);
  EXPECT_GT(direction, 0);
  DatasetStats st = dataset_stats(*d);
  EXPECT_EQ(st.mgs.samples, kTotalFrames);
  EXPECT_EQ(st.mgs.risks[criticdrive::kDirection], direction);
  fs::remove_all(dir);
}

TEST(Builder, FullDrawsEpasOneToOneWithMgsPlusGt) {
  std::string dir = make_shards("full"), out = temp_dir("full-out");
  BuildOptions o;
  o.inputs = {dir};
  o.out = out + "/full.h5";
  o.mix = Mix::Full;
  o.stage1 = fake_stage1;
  auto sum = build_dataset(o);
  ASSERT_TRUE(sum) << sum.message();
  int64_t gt = std::llround(0.15 / 0.85 * kTotalFrames);
  EXPECT_EQ(sum->mgs, kTotalFrames);
  EXPECT_EQ(sum->gt, gt);
  EXPECT_EQ(sum->epas, kTotalFrames + gt);
  // Few EPAS per frame: the MGS + GT pool is drawn down to the EPAS pool instead.
  o.out = out + "/full1.h5";
  o.epas_per_frame = 1;
  sum = build_dataset(o);
  ASSERT_TRUE(sum) << sum.message();
  EXPECT_EQ(sum->epas, kTotalFrames);
  EXPECT_EQ(sum->mgs + sum->gt, kTotalFrames);
  // The same options make the same file contents.
  o.out = out + "/full1b.h5";
  auto again = build_dataset(o);
  ASSERT_TRUE(again);
  auto a = open_or_die(out + "/full1.h5"), b = open_or_die(out + "/full1b.h5");
  ASSERT_EQ(a->size(), b->size());
  for (int64_t i = 0; i < a->size(); ++i) {
    ASSERT_EQ(a->frame_of(i), b->frame_of(i));
    ASSERT_EQ(a->critique(i), b->critique(i));
    ASSERT_EQ(a->weight(i), b->weight(i));
  }
  fs::remove_all(dir);
  fs::remove_all(out);
}

TEST(Builder, BadOptionsAndInputsAreOneLineErrors) {
  std::string dir = make_shards("bad");
  auto expect_error = [](const BuildOptions& o, const std::string& needle) {
    auto r = build_dataset(o);
    ASSERT_FALSE(r) << needle;
    EXPECT_EQ(r.message().find('\n'), std::string::npos) << r.message();
    EXPECT_NE(r.message().find(needle), std::string::npos) << r.message();
  };
  BuildOptions o;
  o.inputs = {dir};
  o.out = dir + "/x.h5";
  o.mix = Mix::Base;
  expect_error(o, "--mix base needs MGS samples");
  o.mix = Mix::GtEpas;
  o.epas_per_frame = -1;
  expect_error(o, "--epas-per-frame");
  o.epas_per_frame = 10;
  o.val_fraction = 1.0;
  expect_error(o, "--val-fraction");
  o.val_fraction = 0.1;
  o.inputs = {dir + "/nope"};
  expect_error(o, "--frames " + dir + "/nope: no such file or folder");
  std::string empty = temp_dir("empty");
  o.inputs = {empty};
  expect_error(o, "no *.h5 shard found");
  // The same route key twice.
  ASSERT_TRUE(write_shard(empty + "/copy.h5", synthetic_shard(3, 0, 2)));
  o.inputs = {dir, empty + "/copy.h5"};
  expect_error(o, "route key train/3/seed0 is also in");
  // A shard that is not one.
  std::ofstream(empty + "/copy.h5") << "x";
  o.inputs = {empty + "/copy.h5"};
  expect_error(o, empty + "/copy.h5: not an HDF5 file");
  EXPECT_FALSE(fs::exists(dir + "/x.h5"));
  // The reader checks the dataset's format version and shapes, naming the file in one line.
  {
    BuildOptions ok;
    ok.inputs = {dir};
    ok.out = empty + "/ok.h5";
    ok.epas_per_frame = 1;
    ASSERT_TRUE(build_dataset(ok));
    std::string v2 = empty + "/v2.h5", shape = empty + "/shape.h5";
    fs::copy_file(ok.out, v2);
    fs::copy_file(ok.out, shape);
    {
      std::lock_guard<std::recursive_mutex> g(h5::lock());
      hid_t f = H5Fopen(v2.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
      ASSERT_TRUE(h5::set_attr(f, "version", static_cast<int64_t>(2), v2));
      H5Fclose(f);
      f = H5Fopen(shape.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
      ASSERT_GE(H5Ldelete(f, "samples/risks", H5P_DEFAULT), 0);
      std::vector<uint8_t> five(5 * 10, 0);
      ASSERT_TRUE(h5::write<uint8_t>(f, "samples/risks", {5}, five, h5::Layout{}, shape));
      H5Fclose(f);
    }
    auto r = DatasetFile::open(v2);
    ASSERT_FALSE(r);
    EXPECT_EQ(r.message(), v2 + ": criticdrive-dataset version 2 is not supported (this build reads version 1)");
    r = DatasetFile::open(shape);
    ASSERT_FALSE(r);
    EXPECT_EQ(r.message().find('\n'), std::string::npos);
    EXPECT_EQ(r.message().rfind(shape + ": samples/risks: shape [10, 5] (expected", 0), 0u) << r.message();
  }
  // The reader refuses a shard as a dataset, naming the file.
  auto d = DatasetFile::open(dir + "/" + shard_file_name("train", 1, 0, ""));
  ASSERT_FALSE(d);
  EXPECT_NE(d.message().find("not a CriticDrive dataset"), std::string::npos) << d.message();
  EXPECT_NE(d.message().find("a frames shard"), std::string::npos) << d.message();
  fs::remove_all(dir);
  fs::remove_all(empty);
}

// Cross-fitted MGS: a training route of fold K gets its MGS from fold model K (a model that never
// saw it), a validation route from the deployed Stage-1; the fold is a fixed hash of the route
// unit, so every seed of a route is in the same fold.
TEST(Builder, CrossFittedMgsComeFromTheModelThatLeftTheRoutesFoldOut) {
  std::string dir = make_shards("folds");
  auto shifted = [](double dy) {
    return Stage1Fn([dy](const FrameRecord& f) -> Result<Plan> {
      Plan p = f.expert();
      for (auto& q : p.route) q.y() += dy;
      return p;
    });
  };
  BuildOptions o;
  o.inputs = {dir};
  o.out = dir + "/folds.h5";
  o.mix = Mix::Base;
  o.val_fraction = 0.3;
  o.stage1 = shifted(0.0);
  o.stage1_folds = {shifted(1.0), shifted(2.0)};
  o.stage1_fold_names = {"f0", "f1"};
  auto sum = build_dataset(o);
  ASSERT_TRUE(sum) << sum.message();
  auto d = open_or_die(o.out);
  ASSERT_TRUE(d);
  std::set<int> folds_seen;
  int val_mgs = 0;
  for (int64_t i = 0; i < d->size(); ++i) {
    if (d->kind(i) != criticdrive::SampleKind::MGS) continue;
    criticdrive::TrainSample s;
    ASSERT_TRUE(d->read(i, &s));
    FrameRecord fr;
    ASSERT_TRUE(d->read_frame(d->frame_of(i), &fr));
    const std::string& unit = d->route_unit_at(d->frame_route(d->frame_of(i)));
    const double dy = s.rough.route[0].y() - fr.expert().route[0].y();
    if (d->split(i) == Split::Val) {
      EXPECT_NEAR(dy, 0.0, 1e-5) << unit;
      ++val_mgs;
    } else {
      const int k = fold_of(unit, 2);
      folds_seen.insert(k);
      EXPECT_NEAR(dy, 1.0 + k, 1e-5) << unit;
    }
  }
  EXPECT_GT(val_mgs, 0);
  EXPECT_EQ(folds_seen, (std::set<int>{0, 1}));
  // One fold model is not cross-fitting; fold models without the deployed one are refused.
  o.stage1_folds = {shifted(1.0)};
  EXPECT_FALSE(build_dataset(o));
  o.stage1_folds = {shifted(1.0), shifted(2.0)};
  o.stage1 = nullptr;
  EXPECT_FALSE(build_dataset(o));
  fs::remove_all(dir);
}

TEST(Builder, FoldOfIsAFixedHashOfTheUnitInRange) {
  std::map<int, int> count;
  for (int r = 0; r < 400; ++r) {
    const std::string unit = "train/" + std::to_string(r);
    const int k = fold_of(unit, 3);
    ASSERT_GE(k, 0);
    ASSERT_LT(k, 3);
    EXPECT_EQ(k, fold_of(unit, 3));
    ++count[k];
  }
  for (int k = 0; k < 3; ++k) EXPECT_GT(count[k], 100) << k;  // roughly even
  EXPECT_EQ(fold_of("train/7", 1), 0);
}
