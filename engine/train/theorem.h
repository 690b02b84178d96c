// The paper's theorem check (its appendix, "The verification of the assumptions"), on our critic
// and our annotated trajectories (`criticvla analyze theorem`). No libtorch in this header.
//
// Definitions (the paper's, with our choices where it leaves them open):
//   A            an action: the 20 route + 10 speed waypoints, as one 60-vector (metres, ego frame)
//   d(A, B)      Euclidean norm of A - B over those 60 coordinates
//   Q(A)         the annotator's value: the fraction of the six risks NOT triggered (criticdrive.md)
//   C(A)         one language-critic refinement step of the model (greedy, constrained decoding)
//   Q*           sup over actions of Q for the frame: estimated as the largest Q seen on the frame
//                (the expert's, every training action's, and every refinement's)
//   T            the training actions: the rough plans of the dataset's training-split samples
//   rho(A)       min over T of d(A, .)
// Estimates on training frames (each frame: its training actions A_j and their C(A_j)):
//   beta_j  = (Q(C(A_j)) - Q(A_j)) / (Q* - Q(A_j))         for Q(A_j) < Q*   (Assumption 1)
//   L_Q(jk) = |Q(A_j) - Q(A_k)| / d(A_j, A_k)               pairs on one frame (Assumption 2)
//   L_C(jk) = d(C(A_j), C(A_k)) / d(A_j, A_k)
// Held-out check (validation-split frames): A0 = the model's Stage-1 plan, A1 = C(A0); Theorem 1's
// bound Q(A1) >= beta Q* + (1 - beta) Q(A0) - rho(A0) L_Q (1 - beta + L_C) with beta = the mean
// estimate and L_Q, L_C = a quantile of their samples (95th by default; the paper reads "obvious
// upper bounds" off the distributions). Reported: how often the bound holds, and how often
// refinement raised, kept or lowered Q.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/scene.h"
#include "core/status.h"
#include "engine/criticdrive/critic.h"
#include "engine/model/engine.h"

namespace cvla::train {

constexpr int kActionDims = 2 * (kRoutePoints + kSpeedPoints);

// One frame as the analysis needs it.
struct TheoremFrame {
  std::string route_key;
  SensorFrame input;               // what the model sees
  criticdrive::CriticInput scene;  // the annotator's input; scene.expert is A*
  std::vector<Plan> actions;       // training frames: the rough plans of its samples (may be empty)
};

// The 60-vector of an action (route then speed, x then y).
std::vector<float> action_vector(const Plan& a);
double action_distance(const Plan& a, const Plan& b);

// The training action set T, for nearest-neighbour distances.
class ActionSet {
 public:
  void add(const Plan& a);
  int64_t size() const { return static_cast<int64_t>(rows_.size() / kActionDims); }
  // rho(a) for each query: exact, brute force (blocked, Eigen).
  std::vector<double> distances(const std::vector<Plan>& queries) const;

 private:
  std::vector<float> rows_;
};

// Numbers for one training frame: Q and C of each action.
struct FrameEvidence {
  std::vector<Plan> a, c;
  std::vector<double> qa, qc;
  double q_star = 1.0;
};
// The per-frame samples of beta, L_Q and L_C (appended to the outputs). Pairs closer than 1e-6 m
// and actions already at Q* are skipped (the ratios are undefined there).
void estimate_constants(const FrameEvidence& f, std::vector<double>* beta, std::vector<double>* lq,
                        std::vector<double>* lc);
// Theorem 1's right-hand side.
double theorem1_bound(double beta, double q_star, double q0, double rho0, double lq, double lc);
// The q-quantile (0..1) of v by linear interpolation; 0 for an empty v.
double quantile(std::vector<double> v, double q);

struct TheoremOptions {
  double quantile = 0.95;  // of L_Q and L_C used in the bound
  model::EngineSettings settings;  // the critic step's decoding (mode is forced to language)
};

struct HeldOutCheck {
  std::string route_key;
  double q0 = 0, q1 = 0, q_star = 0, rho0 = 0, bound = 0, d01 = 0;
  bool holds = false;
};

struct TheoremReport {
  std::string model, data;
  int64_t train_frames = 0, train_actions = 0, heldout_frames = 0, action_set = 0;
  std::vector<double> beta, lq, lc;  // the samples
  double beta_mean = 0, lq_bound = 0, lc_bound = 0;
  std::vector<HeldOutCheck> heldout;
  int64_t holds = 0, improved = 0, same = 0, worse = 0;
  double seconds = 0;
  nlohmann::json to_json() const;  // summary, quantiles, histograms, per held-out frame
  std::string to_text() const;
};

// Runs the analysis. `train_frames` and `heldout_frames` are read through the callbacks
// (index -> frame) so the caller owns the dataset; `T` is the training action set.
Result<TheoremReport> analyze_theorem(model::Engine& engine, int64_t n_train,
                                      const std::function<Result<TheoremFrame>(int64_t)>& train_frame,
                                      int64_t n_heldout,
                                      const std::function<Result<TheoremFrame>(int64_t)>& heldout_frame,
                                      const ActionSet& T, const TheoremOptions& opt);

}  // namespace cvla::train
