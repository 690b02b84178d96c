// Test helper: a theorem report in the layout of `criticvla analyze theorem --out` (TheoremReport::
// to_json, engine/train/theorem.h), small and with round numbers, for the store and the report.
#pragma once
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace cvla::testing {

inline nlohmann::json theorem_report(const std::string& model = "out/train/s2_full/last.ckpt") {
  auto summary = [](int n, double mean, double median, double p05, double p95, double max) {
    return nlohmann::json{{"n", n},           {"mean", mean},   {"p05", p05}, {"p25", median / 2},
                          {"median", median}, {"p75", p95 / 2}, {"p95", p95}, {"max", max}};
  };
  std::vector<int64_t> beta(40, 0), lq(40, 0), lc(40, 0);
  beta[0] = 17, beta[20] = 200, beta[30] = 40, beta[39] = 69;
  lq[0] = 259, lq[1] = 97, lq[5] = 60;
  lc[3] = 31, lc[9] = 48, lc[12] = 300;
  nlohmann::json held = nlohmann::json::array();
  held.push_back({{"route", "train/0/seed0"},
                  {"q0", 1.0},
                  {"q1", 0.8333},
                  {"q_star", 1.0},
                  {"rho0", 0.1},
                  {"d01", 6.1},
                  {"bound", 0.98},
                  {"holds", false}});
  return {{"model", model},
          {"data", "out/criticdrive_full.h5"},
          {"train_frames", 300},
          {"train_actions", 697},
          {"heldout_frames", 300},
          {"action_set", 312102},
          {"beta", summary(326, 0.185, 0.0, -0.75, 1.0, 1.0)},
          {"beta_positive_share", 0.2945},
          {"L_Q", summary(594, 0.0192, 0.0078, 0.0, 0.0854, 0.3608)},
          {"L_C", summary(594, 0.7613, 0.7648, 0.0778, 1.5887, 10.5679)},
          {"histograms",
           {{"beta", {{"lo", -1.0}, {"hi", 1.0}, {"counts", beta}}},
            {"L_Q", {{"lo", 0.0}, {"hi", 0.2187}, {"counts", lq}}},
            {"L_C", {{"lo", 0.0}, {"hi", 3.1732}, {"counts", lc}}}}},
          {"bound", {{"beta", 0.185}, {"L_Q", 0.0854}, {"L_C", 1.5887}}},
          {"heldout_summary", {{"frames", 300}, {"bound_holds", 258}, {"improved", 6}, {"same", 256}, {"worse", 38}}},
          {"heldout", held},
          {"seconds", 18.5}};
}

}  // namespace cvla::testing
