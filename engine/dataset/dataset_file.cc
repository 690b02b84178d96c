// Reading a built CriticDrive dataset (dataset_file.h).
#include "engine/dataset/dataset_file.h"

#include <fmt/format.h>

#include <algorithm>
#include <list>

#include "engine/dataset/frame_table.h"
#include "engine/dataset/h5.h"

namespace cvla::dataset {

namespace {

Status bad(const std::string& path, const std::string& what) { return Status::error(path + ": " + what); }

constexpr size_t kImageCache = 64;  // frames

}  // namespace

struct DatasetFile::Impl {
  h5::Handle file, frames, actors;
  detail::FrameTable table;
  // A small LRU of decoded images: EPAS samples of one frame sit next to each other.
  mutable std::list<std::pair<int64_t, Image>> cache;
};

DatasetFile::DatasetFile() : impl_(std::make_unique<Impl>()) {}
DatasetFile::~DatasetFile() {
  std::lock_guard<std::recursive_mutex> g(h5::lock());
  impl_.reset();
}

Result<std::unique_ptr<DatasetFile>> DatasetFile::open(const std::string& path) {
  std::lock_guard<std::recursive_mutex> g(h5::lock());
  std::unique_ptr<DatasetFile> d(new DatasetFile());
  auto file = h5::open_file(path);
  if (!file) return file.status();
  d->impl_->file = std::move(file).value();
  hid_t root = d->impl_->file.get();
  auto fmt_name = h5::attr_string(root, "format", path);
  if (!fmt_name) return bad(path, "not a CriticDrive dataset (no format attribute)");
  if (*fmt_name != kDatasetFormat)
    return bad(path, fmt::format("not a CriticDrive dataset (format '{}', expected '{}'){}", *fmt_name,
                                 kDatasetFormat,
                                 *fmt_name == kShardFormat ? ": a frames shard; build a dataset from it first" : ""));
  auto ver = h5::attr_int(root, "version", path);
  if (!ver) return ver.status();
  if (*ver != kDatasetVersion)
    return bad(path, fmt::format("{} version {} is not supported (this build reads version {})", kDatasetFormat, *ver,
                                 kDatasetVersion));
  Info& I = d->info_;
  I.path = path;
  Status st;
  auto s = [&](const char* n, std::string* out) {
    if (!st) return;
    auto v = h5::attr_string(root, n, path);
    if (v) *out = *v; else st = v.status();
  };
  auto i = [&](const char* n, auto* out) {
    if (!st) return;
    auto v = h5::attr_int(root, n, path);
    if (v) *out = static_cast<std::remove_pointer_t<decltype(out)>>(*v); else st = v.status();
  };
  s("mix", &I.mix);
  s("code_version", &I.code_version);
  s("stage1", &I.stage1);
  s("weights", &I.weights);
  s("suites", &I.suites);
  s("collection_seeds", &I.collection_seeds);
  if (st) {
    auto v = h5::attr_uint(root, "seed", path);
    if (v) I.seed = *v; else st = v.status();
  }
  if (st) {
    auto v = h5::attr_double(root, "val_fraction", path);
    if (v) I.val_fraction = *v; else st = v.status();
  }
  i("epas_per_frame", &I.epas_per_frame);
  i("image_height", &I.image_height);
  i("image_width", &I.image_width);
  i("shards", &I.shards);
  i("routes", &I.routes);
  i("frames", &I.frames);
  i("samples", &I.samples);
  if (!st) return st;
  if (I.image_height < 1 || I.image_width < 1 || I.image_height > 4096 || I.image_width > 4096)
    return bad(path, fmt::format("image size {}x{} out of range", I.image_height, I.image_width));

  // Routes.
  auto rg = h5::open_group(root, "routes", path);
  if (!rg) return rg.status();
  const int64_t R = I.routes;
  st = h5::read_all_strings(rg->get(), "key", R, &d->route_keys_, path);
  if (st) st = h5::read_all_strings(rg->get(), "unit", R, &d->route_units_, path);
  if (st) st = h5::read_all_strings(rg->get(), "scenario_type", R, &d->scenario_types_, path);
  if (st) st = h5::read_all<uint8_t>(rg->get(), "split", {}, R, &d->route_split_, path);
  if (!st) return st;

  // Frames.
  auto fg = h5::open_group(root, "frames", path);
  if (!fg) return fg.status();
  auto ag = h5::open_group(root, "actors", path);
  if (!ag) return ag.status();
  d->impl_->frames = std::move(fg).value();
  d->impl_->actors = std::move(ag).value();
  const int64_t F = I.frames;
  st = d->impl_->table.open(d->impl_->frames.get(), d->impl_->actors.get(), F, I.image_height, I.image_width, path);
  detail::FrameTable::Light light;
  if (st) st = d->impl_->table.read_light(&light);
  hid_t FG = d->impl_->frames.get();
  if (st) st = h5::read_all<int32_t>(FG, "route", {}, F, &d->frame_route_, path);
  if (st) st = h5::read_all<uint8_t>(FG, "junction", {}, F, &d->junction_, path);
  if (st) st = h5::read_all<uint8_t>(FG, "stopping", {}, F, &d->stopping_, path);
  if (!st) return st;
  d->frame_step_ = std::move(light.step);
  d->frame_speed_ = std::move(light.speed);
  d->frame_targets_ = std::move(light.target_points);
  d->expert_route_ = std::move(light.expert_route);
  d->expert_speed_ = std::move(light.expert_speed);
  for (int64_t f = 0; f < F; ++f)
    if (d->frame_route_[f] < 0 || d->frame_route_[f] >= R)
      return bad(path, fmt::format("frames/route[{}] = {} out of range ({} routes)", f, d->frame_route_[f], R));

  // Samples.
  auto sg = h5::open_group(root, "samples", path);
  if (!sg) return sg.status();
  auto cg = h5::open_group(root, "critiques", path);
  if (!cg) return cg.status();
  hid_t S = sg->get();
  const int64_t N = I.samples;
  st = h5::read_all<int32_t>(S, "frame", {}, N, &d->frame_, path);
  if (st) st = h5::read_all<uint8_t>(S, "kind", {}, N, &d->kind_, path);
  if (st) st = h5::read_all<uint8_t>(S, "perturbation", {}, N, &d->perturbation_, path);
  if (st) st = h5::read_all<float>(S, "rough_route", {kRoutePoints, 2}, N, &d->rough_route_, path);
  if (st) st = h5::read_all<float>(S, "rough_speed", {kSpeedPoints, 2}, N, &d->rough_speed_, path);
  if (st) st = h5::read_all<int32_t>(S, "critique", {}, N, &d->critique_, path);
  if (st) st = h5::read_all<uint8_t>(S, "risks", {criticdrive::kRiskCount}, N, &d->risks_, path);
  if (st) st = h5::read_all<uint8_t>(S, "context", {3}, N, &d->context_, path);
  if (st) st = h5::read_all<float>(S, "q", {}, N, &d->q_, path);
  if (st) st = h5::read_all<float>(S, "weight", {}, N, &d->weight_, path);
  if (st) st = h5::read_all<uint8_t>(S, "split", {}, N, &d->split_, path);
  if (st) st = h5::read_all_strings(cg->get(), "text", -1, &d->critiques_, path);
  if (!st) return st;
  const int64_t U = static_cast<int64_t>(d->critiques_.size());
  for (int64_t k = 0; k < N; ++k) {
    if (d->frame_[k] < 0 || d->frame_[k] >= F)
      return bad(path, fmt::format("samples/frame[{}] = {} out of range ({} frames)", k, d->frame_[k], F));
    if (d->kind_[k] > 2) return bad(path, fmt::format("samples/kind[{}] = {} (expected 0..2)", k, d->kind_[k]));
    if (d->perturbation_[k] >= kPerturbationCodes)
      return bad(path, fmt::format("samples/perturbation[{}] = {} (expected 0..{})", k, d->perturbation_[k],
                                   kPerturbationCodes - 1));
    if (d->critique_[k] < 0 || d->critique_[k] >= U)
      return bad(path, fmt::format("samples/critique[{}] = {} out of range ({} texts)", k, d->critique_[k], U));
    if (d->split_[k] > 1) return bad(path, fmt::format("samples/split[{}] = {} (expected 0 or 1)", k, d->split_[k]));
  }
  return d;
}

std::array<bool, 6> DatasetFile::risks(int64_t i) const {
  std::array<bool, 6> r{};
  for (int k = 0; k < 6; ++k) r[k] = risks_[i * 6 + k] != 0;
  return r;
}

std::array<bool, 3> DatasetFile::context(int64_t i) const {
  return {context_[i * 3] != 0, context_[i * 3 + 1] != 0, context_[i * 3 + 2] != 0};
}

Plan DatasetFile::rough(int64_t i) const {
  Plan p;
  detail::plan_from_floats(&rough_route_[i * kRoutePoints * 2], &rough_speed_[i * kSpeedPoints * 2], &p);
  return p;
}

Status DatasetFile::read(int64_t i, criticdrive::TrainSample* out) const {
  if (i < 0 || i >= size())
    return Status::error(fmt::format("{}: sample {} out of range ({} samples)", info_.path, i, size()));
  const int64_t f = frame_[i];
  {
    std::lock_guard<std::recursive_mutex> g(h5::lock());
    auto& cache = impl_->cache;
    auto it = std::find_if(cache.begin(), cache.end(), [&](const auto& e) { return e.first == f; });
    if (it == cache.end()) {
      Image img;
      if (Status st = impl_->table.read_image(f, &img); !st)
        return Status::error(fmt::format("sample {}: {}", i, st.message()));
      cache.emplace_front(f, std::move(img));
      if (cache.size() > kImageCache) cache.pop_back();
    } else if (it != cache.begin()) {
      cache.splice(cache.begin(), cache, it);
    }
    out->image = cache.front().second;
  }
  out->kind = kind(i);
  out->route_key = route_keys_[frame_route_[f]];
  out->step = frame_step_[f];
  out->speed = frame_speed_[f];
  past_speeds(f, &out->past_speed, &out->past_speed_known);
  out->target_points.clear();
  for (int k = 0; k < kTargetPoints; ++k)
    out->target_points.emplace_back(frame_targets_[f * 8 + 2 * k], frame_targets_[f * 8 + 2 * k + 1]);
  detail::plan_from_floats(&expert_route_[f * kRoutePoints * 2], &expert_speed_[f * kSpeedPoints * 2], &out->expert);
  out->rough = rough(i);
  out->critique = critiques_[critique_[i]];
  out->perturbation = sample_perturbation(perturbation_[i]);
  out->weight = weight_[i];
  return Status::ok();
}

void DatasetFile::past_speeds(int64_t f, std::array<double, 2>* speed, std::array<bool, 2>* known) const {
  // The route's frames are consecutive rows in step order, so the ones kPastSpeedTicks and twice
  // that earlier are the rows just before, when the collection kept them.
  for (int64_t k = 1; k <= 2; ++k) {
    const int64_t p = f - k;
    const bool is =
        p >= 0 && frame_route_[p] == frame_route_[f] && frame_step_[p] == frame_step_[f] - kPastSpeedTicks * k;
    (*known)[static_cast<size_t>(k - 1)] = is;
    (*speed)[static_cast<size_t>(k - 1)] = is ? frame_speed_[p] : 0.0;
  }
}

Status DatasetFile::read_frame(int64_t f, FrameRecord* out) const {
  if (f < 0 || f >= frames()) return Status::error(fmt::format("{}: frame {} out of range ({} frames)", info_.path, f, frames()));
  std::lock_guard<std::recursive_mutex> g(h5::lock());
  std::vector<FrameRecord> v;
  if (Status st = impl_->table.read(f, 1, &v); !st) return st;
  *out = std::move(v.front());
  return Status::ok();
}

namespace {

// A subset of a dataset's samples.
class SplitView : public criticdrive::SampleSource {
 public:
  SplitView(std::shared_ptr<DatasetFile> d, std::vector<int64_t> idx) : d_(std::move(d)), idx_(std::move(idx)) {}
  int64_t size() const override { return static_cast<int64_t>(idx_.size()); }
  Status read(int64_t i, criticdrive::TrainSample* out) const override {
    if (i < 0 || i >= size()) return Status::error(fmt::format("sample {}: out of range ({} in the split)", i, size()));
    return d_->read(idx_[i], out);
  }
  const std::string& route_key(int64_t i) const override { return d_->route_key(idx_[i]); }
  double weight(int64_t i) const override { return d_->weight(idx_[i]); }
  criticdrive::SampleKind kind(int64_t i) const override { return d_->kind(idx_[i]); }

 private:
  std::shared_ptr<DatasetFile> d_;
  std::vector<int64_t> idx_;
};

}  // namespace

Result<std::unique_ptr<criticdrive::SampleSource>> open_dataset(const std::string& path) {
  auto d = DatasetFile::open(path);
  if (!d) return d.status();
  return std::unique_ptr<criticdrive::SampleSource>(std::move(d).value());
}

Result<std::unique_ptr<criticdrive::SampleSource>> open_dataset_split(const std::string& path, Split split) {
  auto d = DatasetFile::open(path);
  if (!d) return d.status();
  std::shared_ptr<DatasetFile> shared(std::move(d).value());
  std::vector<int64_t> idx;
  for (int64_t i = 0; i < shared->size(); ++i)
    if (shared->split(i) == split) idx.push_back(i);
  return std::unique_ptr<criticdrive::SampleSource>(new SplitView(shared, std::move(idx)));
}

}  // namespace cvla::dataset
