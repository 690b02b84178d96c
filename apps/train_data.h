// --data for `train` and `eval`: a CriticDrive dataset file or "synthetic:N" (cmd_train.cc).
#pragma once
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "engine/criticdrive/sample.h"

namespace cvla::app {

// Opens --data. `info` gets what a checkpoint manifest records about the data (path, size,
// modification time, the file's attributes); for a dataset file, `val_of` gets the split the file
// records (by route unit, all seeds of a route on one side) and `fold_of` (may be null) a
// sample's cross-fitting fold among N (dataset::fold_of of its route unit).
Result<std::unique_ptr<criticdrive::SampleSource>> open_train_data(const std::string& spec, nlohmann::json* info,
                                                                   std::function<bool(int64_t)>* val_of,
                                                                   std::function<int(int64_t, int)>* fold_of = nullptr);

// The samples of `which` ("train", "val" or "all") of `data` under the split the checkpoint whose
// manifest is `manifest` was trained with: the dataset file's own (`val_of`, may be empty) unless
// the checkpoint recorded another one or val_fraction / seed (>= 0) override it, routes by key hash
// (train::split_by_route) otherwise. `described` gets how the split was made, for reports.
std::vector<int64_t> checkpoint_split(const criticdrive::SampleSource& data, const std::function<bool(int64_t)>& val_of,
                                      const nlohmann::json& manifest, const std::string& which, double val_fraction,
                                      int64_t seed, std::string* described);

}  // namespace cvla::app
