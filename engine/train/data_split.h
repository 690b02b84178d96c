// The trainer's view of a SampleSource: which samples a stage uses, the train/validation split by
// route, and the weighted bucket sampler that draws an epoch. No torch, no HDF5.
//
// Split: a route (SampleSource::route_key) is in validation iff
//   splitmix64(seed ^ fnv1a64(route_key)) / 2^64 < val_fraction,
// so the decision depends only on the key, the seed and the fraction: never on sample order, on
// how many samples a route has or on which kinds the stage reads. Stage-1, Stage-2 and
// `eval open-loop` therefore agree on the validation routes of a dataset for the same seed and
// fraction. When val_fraction > 0 and there are >= 2 routes, at least one route is on each side
// (the lowest-hash route is moved to validation, or the highest-hash one back to training).
// No route is ever on both sides.
//
// Sampling (Weighted Bucket Sampling, after SimLingo): samples are drawn with replacement; a draw
// first picks a group (sample kind) by its share, then a sample of that group with probability
// proportional to SampleSource::weight. The draws of epoch e are a pure function of (seed, e):
// nothing to save for a resume.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "engine/criticdrive/sample.h"

namespace cvla::train {

using criticdrive::SampleKind;
using criticdrive::SampleSource;

struct RouteSplit {
  std::vector<int64_t> train, val;       // sample indices, ascending
  std::vector<std::string> train_routes, val_routes;  // sorted
};

// Splits `indices` (all samples when null) by route as above.
RouteSplit split_by_route(const SampleSource& src, double val_fraction, uint64_t seed,
                          const std::vector<int64_t>* indices = nullptr);

// Group shares per kind (GT, MGS, EPAS), in SampleKind order.
using KindShares = std::array<double, 3>;
// Stage-1: GT frames only.
constexpr KindShares kStage1Shares = {1.0, 0.0, 0.0};
// Base CriticDrive: MGS plus 15 % GT (the paper's appendix).
constexpr double kBaseGtShare = 0.15;
constexpr KindShares kBaseShares = {kBaseGtShare, 1.0 - kBaseGtShare, 0.0};
// Full CriticDrive: (MGS + GT, as in Base) and EPAS drawn 1:1.
constexpr KindShares kFullShares = {0.5 * kBaseGtShare, 0.5 * (1.0 - kBaseGtShare), 0.5};

class WeightedSampler {
 public:
  // Shares of kinds absent from `indices` drop out and the rest are renormalised; an error when
  // no kind with a positive share has samples, or a weight is negative / not finite.
  static Result<WeightedSampler> create(const SampleSource& src, const std::vector<int64_t>& indices,
                                        const KindShares& shares);
  // `n` draws of epoch `epoch` (sample indices into the source).
  std::vector<int64_t> draw_epoch(uint64_t seed, int epoch, int64_t n) const;
  // The shares actually used (after renormalisation) and the group sizes.
  const KindShares& effective_shares() const { return shares_; }
  const std::array<int64_t, 3>& group_sizes() const { return sizes_; }
  // Probability that one draw is sample `pos` of group `kind` (for tests).
  double probability(int kind, size_t pos) const;
  const std::vector<int64_t>& group(int kind) const { return groups_[static_cast<size_t>(kind)]; }

 private:
  KindShares shares_{};
  std::array<int64_t, 3> sizes_{};
  std::array<std::vector<int64_t>, 3> groups_;
  std::array<std::vector<double>, 3> cum_;  // cumulative weights per group
};

// Samples of the given kinds, in index order, at most `max_samples` (0: all).
std::vector<int64_t> select_kinds(const SampleSource& src, const KindShares& shares, int64_t max_samples);

// Counts by kind and routes, for manifests: {"samples": n, "gt": .., "mgs": .., "epas": .., "routes": r}.
nlohmann::json count_samples(const SampleSource& src, const std::vector<int64_t>& indices);

// `n` evenly spaced elements of `v` (all when n <= 0 or n >= size), order kept.
std::vector<int64_t> evenly_spaced(const std::vector<int64_t>& v, int64_t n);

// Uniform double in [0, 1) from a 64-bit draw (the top 53 bits): the same on every platform.
inline double unit_double(uint64_t r) { return static_cast<double>(r >> 11) * 0x1.0p-53; }

}  // namespace cvla::train
