// One training sample as the trainer sees it, and the source it reads samples from. This is the
// seam between the dataset (engine/dataset: HDF5 files of CriticDrive) and the trainer
// (engine/train): neither knows the other's internals. No torch, no HDF5 here.
//
// Contract:
// - `image` is the front camera at the model's input size, BGR, 8 bits, row-major HxWx3
//   (`image.width/height` say the size; the trainer resizes if its config differs).
// - Plans are in the ego frame at the sample's instant (core/scene.h): `expert` is A*, `rough` is
//   A0 (for GT samples rough == expert), `critique` is the canonical critique text of
//   criticdrive.md for (rough, expert, scene) as the annotator wrote it.
// - `route_key` names the route a sample came from ("train/17/seed3"); the train/validation split
//   is by route_key, never by sample.
// - `weight` is the sampling weight of the sample's bucket (hard situations > 1), 1 by default.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/scene.h"
#include "core/status.h"

namespace cvla::criticdrive {

enum class SampleKind { GT, MGS, EPAS };
inline const char* to_string(SampleKind k) {
  return k == SampleKind::GT ? "gt" : k == SampleKind::MGS ? "mgs" : "epas";
}

struct TrainSample {
  SampleKind kind = SampleKind::GT;
  std::string route_key;
  int step = 0;  // simulation step of the frame
  Image image;
  double speed = 0.0;
  std::vector<Vec2> target_points;  // ego frame, nearest first
  // The ego's speed 0.25 s and 0.5 s before the frame, where the route's frames have it
  // (SensorFrame::past_speed).
  std::array<double, 2> past_speed{};
  std::array<bool, 2> past_speed_known{};
  Plan expert;
  Plan rough;
  std::string critique;
  std::string perturbation;  // EPAS: "velocity_scaling" | "lane_deviation" | "collision"; else ""
  double weight = 1.0;
};

// Random access to a set of samples (a dataset file, a split of one, or memory in tests).
class SampleSource {
 public:
  virtual ~SampleSource() = default;
  virtual int64_t size() const = 0;
  // Fills *out with sample i (0 <= i < size()); an unreadable sample is an error naming it.
  virtual Status read(int64_t i, TrainSample* out) const = 0;
  // Cheap per-sample facts for splitting and sampling without decoding images.
  virtual const std::string& route_key(int64_t i) const = 0;
  virtual double weight(int64_t i) const = 0;
  virtual SampleKind kind(int64_t i) const = 0;
};

// Samples held in memory (tests, small sets).
class MemorySampleSource : public SampleSource {
 public:
  explicit MemorySampleSource(std::vector<TrainSample> samples) : samples_(std::move(samples)) {}
  int64_t size() const override { return static_cast<int64_t>(samples_.size()); }
  Status read(int64_t i, TrainSample* out) const override {
    if (i < 0 || i >= size()) return Status::error("sample " + std::to_string(i) + ": out of range");
    *out = samples_[static_cast<size_t>(i)];
    return Status::ok();
  }
  const std::string& route_key(int64_t i) const override { return samples_[static_cast<size_t>(i)].route_key; }
  double weight(int64_t i) const override { return samples_[static_cast<size_t>(i)].weight; }
  SampleKind kind(int64_t i) const override { return samples_[static_cast<size_t>(i)].kind; }

 private:
  std::vector<TrainSample> samples_;
};

}  // namespace cvla::criticdrive
