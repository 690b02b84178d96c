#include "engine/train/data_split.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>

#include "core/hash.h"

namespace cvla::train {

namespace {
uint64_t route_hash(const std::string& key, uint64_t seed) { return splitmix64(seed ^ fnv1a64(key)); }
}  // namespace

RouteSplit split_by_route(const SampleSource& src, double val_fraction, uint64_t seed,
                          const std::vector<int64_t>* indices) {
  std::vector<int64_t> all;
  if (!indices) {
    all.resize(static_cast<size_t>(src.size()));
    for (int64_t i = 0; i < src.size(); ++i) all[static_cast<size_t>(i)] = i;
    indices = &all;
  }
  std::map<std::string, bool> is_val;  // route -> validation
  for (int64_t i : *indices) is_val.emplace(src.route_key(i), false);
  const double scale = 0x1.0p-64;
  std::vector<std::pair<uint64_t, std::string>> hashed;
  for (auto& [k, v] : is_val) {
    uint64_t h = route_hash(k, seed);
    v = static_cast<double>(h) * scale < val_fraction;
    hashed.emplace_back(h, k);
  }
  std::sort(hashed.begin(), hashed.end());
  if (val_fraction > 0 && hashed.size() >= 2) {
    bool any_val = false, any_train = false;
    for (auto& [k, v] : is_val) (v ? any_val : any_train) = true;
    if (!any_val) is_val[hashed.front().second] = true;
    if (!any_train) is_val[hashed.back().second] = false;
  }
  RouteSplit out;
  for (int64_t i : *indices) (is_val[src.route_key(i)] ? out.val : out.train).push_back(i);
  std::sort(out.train.begin(), out.train.end());
  std::sort(out.val.begin(), out.val.end());
  for (auto& [k, v] : is_val) (v ? out.val_routes : out.train_routes).push_back(k);
  return out;
}

Result<WeightedSampler> WeightedSampler::create(const SampleSource& src, const std::vector<int64_t>& indices,
                                                const KindShares& shares) {
  WeightedSampler s;
  for (int64_t i : indices) {
    int k = static_cast<int>(src.kind(i));
    if (shares[static_cast<size_t>(k)] <= 0) continue;
    double w = src.weight(i);
    if (!std::isfinite(w) || w < 0)
      return Status::error(fmt::format("sample {} ({}): weight {} is not a finite number >= 0", i, src.route_key(i), w));
    auto& g = s.groups_[static_cast<size_t>(k)];
    auto& c = s.cum_[static_cast<size_t>(k)];
    g.push_back(i);
    c.push_back((c.empty() ? 0.0 : c.back()) + w);
  }
  double total = 0;
  for (int k = 0; k < 3; ++k) {
    s.sizes_[static_cast<size_t>(k)] = static_cast<int64_t>(s.groups_[static_cast<size_t>(k)].size());
    bool usable = !s.cum_[static_cast<size_t>(k)].empty() && s.cum_[static_cast<size_t>(k)].back() > 0;
    s.shares_[static_cast<size_t>(k)] = usable ? shares[static_cast<size_t>(k)] : 0.0;
    total += s.shares_[static_cast<size_t>(k)];
  }
  if (total <= 0) {
    std::string want;
    for (int k = 0; k < 3; ++k)
      if (shares[static_cast<size_t>(k)] > 0)
        want += (want.empty() ? "" : "/") + std::string(criticdrive::to_string(static_cast<SampleKind>(k)));
    return Status::error(fmt::format("no {} samples with a positive weight to train on", want));
  }
  for (auto& v : s.shares_) v /= total;
  return s;
}

double WeightedSampler::probability(int kind, size_t pos) const {
  const auto& c = cum_[static_cast<size_t>(kind)];
  if (c.empty() || c.back() <= 0) return 0.0;
  double w = c[pos] - (pos ? c[pos - 1] : 0.0);
  return shares_[static_cast<size_t>(kind)] * w / c.back();
}

std::vector<int64_t> WeightedSampler::draw_epoch(uint64_t seed, int epoch, int64_t n) const {
  std::mt19937_64 rng(derive_seed(seed ^ splitmix64(static_cast<uint64_t>(epoch)), "epoch-draws"));
  std::vector<int64_t> out;
  out.reserve(static_cast<size_t>(std::max<int64_t>(n, 0)));
  for (int64_t d = 0; d < n; ++d) {
    double u = unit_double(rng());
    int k = 0;
    double acc = 0;
    for (k = 0; k < 3; ++k) {
      acc += shares_[static_cast<size_t>(k)];
      if (u < acc && shares_[static_cast<size_t>(k)] > 0) break;
    }
    if (k == 3)  // rounding: the last group with a share
      for (k = 2; k > 0 && shares_[static_cast<size_t>(k)] <= 0; --k) {
      }
    const auto& c = cum_[static_cast<size_t>(k)];
    double x = unit_double(rng()) * c.back();
    size_t pos = static_cast<size_t>(std::upper_bound(c.begin(), c.end(), x) - c.begin());
    pos = std::min(pos, c.size() - 1);
    out.push_back(groups_[static_cast<size_t>(k)][pos]);
  }
  return out;
}

std::vector<int64_t> select_kinds(const SampleSource& src, const KindShares& shares, int64_t max_samples) {
  std::vector<int64_t> out;
  for (int64_t i = 0; i < src.size(); ++i) {
    if (shares[static_cast<size_t>(src.kind(i))] <= 0) continue;
    out.push_back(i);
    if (max_samples > 0 && static_cast<int64_t>(out.size()) >= max_samples) break;
  }
  return out;
}

nlohmann::json count_samples(const SampleSource& src, const std::vector<int64_t>& indices) {
  int64_t n[3] = {0, 0, 0};
  std::set<std::string> routes;
  for (int64_t i : indices) {
    ++n[static_cast<int>(src.kind(i))];
    routes.insert(src.route_key(i));
  }
  return {{"samples", static_cast<int64_t>(indices.size())}, {"gt", n[0]}, {"mgs", n[1]}, {"epas", n[2]},
          {"routes", static_cast<int64_t>(routes.size())}};
}

std::vector<int64_t> evenly_spaced(const std::vector<int64_t>& v, int64_t n) {
  if (n <= 0 || n >= static_cast<int64_t>(v.size())) return v;
  std::vector<int64_t> out;
  out.reserve(static_cast<size_t>(n));
  const double step = static_cast<double>(v.size()) / static_cast<double>(n);
  for (int64_t i = 0; i < n; ++i) out.push_back(v[static_cast<size_t>(std::floor(i * step))]);
  return out;
}

}  // namespace cvla::train
