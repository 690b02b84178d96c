// Fitting the polish adaptor (ModelConfig::polish_targets, `criticvla train polish`), after
// Stage-2 and on the critic's own outputs. No libtorch in this header.
//
// Why a separate fit: the refinement is trained reading the annotator's critique and runs on its
// own, and on the model's own plans (MGS) its greedy step moves them further from the expert. The
// polish adaptor learns that remaining error where it arises: for every sample of the fit set one
// critic step exactly as the agents run it (greedy, constrained, no polish) gives A1, and the
// adaptor learns A* - A1 from (A1, A0, the frame's polish_features: target points, speed, recent
// speed changes). It reads no image and no critique text, so the fit needs one critic step per
// sample and then only the small MLP: minutes, where the same number of passes through the
// Stage-2 trainer would take hours. Every other weight stays bitwise as loaded.
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "engine/criticdrive/sample.h"
#include "engine/model/engine.h"

namespace cvla::train {

struct PolishOptions {
  int targets = 4;       // ModelConfig::polish_targets of the adaptor (1..kMaxPolishTargets)
  int epochs = 30;       // passes over the fit set
  int batch = 200;       // rows per Adam step
  double lr = 1e-3;      // Adam, decaying linearly to zero over the fit
  uint64_t seed = 1;     // the order of the rows in each epoch
  // The share of its speed correction the fitted adaptor applies (its speed MLP's last layer is
  // scaled by it after the fit; the route part is applied whole). Why: in closed loop the fully
  // fitted speed part drives into more vehicles than the step alone (core44 x 3 seeds: 155 vehicle
  // collisions against 100), while half of it still brings the model's own speed plans below A0.
  double speed_share = 1.0;
  // What each part minimises against the expert plan: "mse", the mean squared error per coordinate,
  // or "l2", the mean Euclidean distance per point (the waypoint L2 `eval open-loop` reports). Why
  // l2: under mse the few samples with metres of error (the model's own closed-loop states) outweigh
  // the many it nearly gets right, and the mean distance the report measures is not what is fitted.
  std::string loss = "mse";
  nlohmann::json to_json() const;
};

// Route / speed L2 (m, mean over points and samples) of the step's A1 and of A1 polished, per
// sample kind (gt, mgs, epas, all).
struct PolishErrors {
  std::array<int64_t, 4> n{};
  std::array<double, 4> a1_route{}, a1_speed{}, route{}, speed{};
  nlohmann::json to_json() const;
};

struct PolishReport {
  int64_t fit_samples = 0, val_samples = 0;
  std::vector<double> train_loss;     // per epoch: the route + speed loss (PolishOptions::loss; m^2 or m)
  std::vector<PolishErrors> val;      // per epoch, on the validation samples (empty without any)
  PolishErrors val_final;             // on the validation samples with speed_share applied
  double step_seconds = 0, fit_seconds = 0;  // the critic steps, the adaptor's fit
  nlohmann::json to_json() const;
};

// Grows `engine` a polish adaptor of o.targets target points (Engine::Impl::set_polish_targets)
// and fits it on the samples `fit` of `data`, reporting on `val` after every epoch. The engine
// must hold a Stage-2 critic (language unless `implicit`) without a polish adaptor. `progress`
// (may be empty) gets one line per phase and per epoch. On an error the engine may hold the grown,
// unfitted adaptor: it is not to be saved.
Result<PolishReport> fit_polish(model::Engine& engine, const criticdrive::SampleSource& data,
                                const std::vector<int64_t>& fit, const std::vector<int64_t>& val, bool implicit,
                                const PolishOptions& o, const std::function<void(const std::string&)>& progress = {});

}  // namespace cvla::train
