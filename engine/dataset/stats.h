// Statistics of a built CriticDrive dataset, in the shape of the paper's two tables: the share of
// each of the six risks among the MGS samples (and the same for GT and EPAS, which is the table to
// read while there is no MGS), and the share of each perturbation type among the EPAS samples.
#pragma once
#include <array>
#include <cstdint>
#include <map>
#include <string>

#include <nlohmann/json.hpp>

#include "engine/dataset/dataset_file.h"

namespace cvla::dataset {

struct KindStats {
  int64_t samples = 0, train = 0, val = 0;
  std::array<int64_t, 6> risks{};    // samples with each risk (collision .. traffic_light)
  std::array<int64_t, 3> context{};  // complex, adverse, rule_violation
  int64_t any_risk = 0;
  double q_sum = 0, weight_sum = 0;
};

struct DatasetStats {
  DatasetFile::Info info;
  int64_t routes = 0, train_routes = 0, val_routes = 0, frames = 0, samples = 0;
  int64_t distinct_critiques = 0;
  int64_t junction_frames = 0, stopping_frames = 0;
  KindStats gt, mgs, epas;
  std::array<int64_t, 5> perturbations{};  // EPAS by /samples/perturbation code (0 unused)
  std::map<std::string, int64_t> frames_by_scenario;
  int64_t hard = 0;  // samples with weight > 1
};

DatasetStats dataset_stats(const DatasetFile& d);
nlohmann::json to_json(const DatasetStats& s);
// Human-readable: totals, then the two tables.
std::string to_text(const DatasetStats& s);

}  // namespace cvla::dataset
