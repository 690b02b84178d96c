// The static report site: `criticvla report --db F --out DIR`.
//
// Contract:
// - build_site() reads the store (the caller opens it ReadOnly) and writes plain files under
//   out_dir: index.html (campaign list), campaign-<id>.html (Table 1 shaped leaderboard with
//   mean ± std over seeds, n and an "incomplete" marker; Table 3 shaped multi-ability table; a
//   per-scenario success bar chart as inline SVG; reference rows from paper_results.json labelled
//   "CARLA (paper)"), route-<run>-<route>.html (status, infraction timeline SVG from
//   criticvla.events, key figures, speed profile and bird's-eye keyframes from the route's stored
//   keyframe log, web/drilldown.h), nightly.html (campaigns tagged "nightly") and
//   reproduction.html (the paper's experimental section from the study campaigns,
//   web/reproduction.h), both linked from index.html.
// - No scripts, no external resources: every page works from file:// without network. All text
//   from the database or the paper file goes through html_escape().
// - A missing or unreadable paper file only drops the reference rows (noted on the page).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "core/status.h"
#include "results/store.h"

namespace cvla::web {

// & < > " ' -> entities.
std::string html_escape(const std::string& s);

struct SiteOptions {
  std::string paper_results = "/work/shared/data/paper_results.json";
  bool route_pages = true;
  // The b2d220 index of each core44 route, for reproduction.html's core-route restriction
  // (web/reproduction.h ReproductionOptions); empty skips it.
  std::vector<int> core_indices;
};

struct SiteStats {
  int campaigns = 0, runs = 0, routes = 0, pages = 0;
};

Result<SiteStats> build_site(Store& store, const std::string& out_dir, const SiteOptions& opt = {});

// Welch's two-sample t-test: two-sided p-value for mean(a) != mean(b) (needs n >= 2 in both;
// returns 1 otherwise, and 0 / 1 for zero variance with different / equal means).
double welch_p_value(const std::vector<double>& a, const std::vector<double>& b);

// The nightly regression rule: per-seed values of the previous and the newest campaign;
// a regression is a drop (newest mean below previous mean, for higher-is-better metrics) with
// Welch p < alpha AND drop > max(std(prev), std(new)).
struct Comparison {
  double prev_mean = 0, new_mean = 0, prev_std = 0, new_std = 0, p = 1;
  int prev_n = 0, new_n = 0;
  bool regression = false;
};
Comparison compare_seeds(const std::vector<double>& prev, const std::vector<double>& now,
                         double alpha = 0.05);

// Per-seed values of a metric (run_figures name, e.g. "driving_score") over a campaign's runs,
// all variants pooled (one value per run).
Result<std::vector<double>> campaign_metric(Store& store, int64_t campaign_id,
                                            const std::string& metric);

}  // namespace cvla::web
