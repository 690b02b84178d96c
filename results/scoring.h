// Bench2Drive scoring of stored route results, per route and per run, and statistics over seeds.
// Rules: /work/shared/spec/bench2drive_scoring.md sections 4, 5.2, 6 and 9 (items 16-18, 22).
//
// Contract:
// - score_run() scores one run against its PLANNED routes: Driving Score = sum of score_composed
//   over the planned routes that have a result / number of planned routes, Success Rate =
//   successes / planned (a fraction), and the run is flagged complete=false with the missing
//   route indices whenever a planned route has no result. It never divides by 220. Results for
//   routes the run did not plan, and second results for a route, are ignored and counted.
// - Efficiency = mean over routes of the per-route min-speed means (values > 1000 dropped, routes
//   without a value skipped); Comfortness = mean of the per-route comfort scores (routes without
//   one skipped); both report how many routes they average.
// - Abilities (spec 6.3, v0.0.4): each present route counts once in the denominator of every
//   ability its scenario type belongs to; missing routes count nowhere; a success adds 1 to the
//   numerator; a failed Traffic_Signs route adds 1 to Traffic_Signs only when its RC/100 >
//   (c + 8) / N strictly and it has no red_light and no stop_infraction (traffic_signs_credit()).
//   The ability mean averages the abilities that have routes (Bench2Drive's tool would divide by
//   zero otherwise); abilities_complete says whether all five had routes.
// - Infraction rates are per km driven, km = max(sum route_length/1000 x RC/100, 0.001);
//   outside_route_lanes is instead the km driven outside lanes (spec 5.2).
// - b2d_literal() is Bench2Drive's merge tool: sums over every record given, duplicates kept,
//   divided by 220 whatever ran — for parity checks only.
// - seed_stat(): mean, sample standard deviation (n - 1; 0 when n = 1) and n; NaN inputs are
//   skipped (a figure a run does not have, e.g. efficiency without min-speed entries).
#pragma once
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "results/abilities.h"
#include "results/figures.h"
#include "results/store.h"

namespace cvla {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr int kB2dRouteCount = 220;          // the divisor of merge_route_json.py
constexpr double kB2dMinKm = 0.001;          // floor of the driven distance in the global record
constexpr int kTrafficSignsExtraPoints = 8;  // jc = (c + 8) / N

// Traffic_Signs partial credit for a FAILED route (spec 6.3 step 4): known N and c, RC/100 >
// (c + 8) / N strictly, and no red_light and no stop_infraction entries.
bool traffic_signs_credit(const RouteFigures& r);

struct AbilityScore {
  int routes = 0;           // denominator
  int successes = 0;        // successful routes
  int partial_credits = 0;  // Traffic_Signs only: failed routes credited by the junction rule
  double value() const { return routes ? double(successes + partial_credits) / routes : kNaN; }
};

struct ScenarioScore {
  int routes = 0, successes = 0;
  double score_sum = 0;
  double success_rate() const { return routes ? double(successes) / routes : kNaN; }
  double driving_score() const { return routes ? score_sum / routes : kNaN; }
};

struct RunScore {
  int planned = 0;           // planned routes: the denominator of DS and SR
  int present = 0;           // planned routes with a result
  bool complete = false;     // present == planned
  std::vector<int> missing;  // planned routes without a result
  int unplanned = 0;         // results for routes not planned (ignored)
  int duplicates = 0;        // further results for a route already seen (ignored)
  double driving_score = 0;  // 0..100
  int successes = 0;
  double success_rate = 0;                   // fraction
  double route_completion = 0, penalty = 0;  // sums / planned, as the global record
  double efficiency = kNaN;                  // percent
  int efficiency_routes = 0;
  double comfort = kNaN;  // fraction
  int comfort_routes = 0;
  std::array<AbilityScore, kAbilities> abilities{};
  double ability_mean = kNaN;
  bool abilities_complete = false;
  // Failed Traffic_Signs routes without a red light or stop entry whose credit cannot be decided
  // because the record lacks N / c (imported CARLA records); they get no credit.
  int traffic_signs_unknown = 0;
  std::map<std::string, ScenarioScore> scenarios;  // by scenario type
  double km_driven = kB2dMinKm;
  std::array<int, kB2dInfractionKinds> counts{};
  std::array<double, kB2dInfractionKinds> per_km{};  // outside_route_lanes: km outside lanes
  double total_length = 0, duration_game = 0, duration_system = 0;
};

// `planned` empty means "the routes present" (e.g. a bare list of records).
RunScore score_run(const std::vector<RouteFigures>& results, const std::vector<int>& planned);

struct B2dLiteral {
  double driving_score = 0;  // sum score_composed / divisor
  double success_rate = 0;   // successes / divisor (fraction)
  int eval_num = 0;          // records given, duplicates included
};
B2dLiteral b2d_literal(const std::vector<RouteFigures>& records, int divisor = kB2dRouteCount);

struct SeedStat {
  double mean = kNaN;
  double std = 0;  // sample standard deviation, 0 when n == 1
  int n = 0;
};
SeedStat seed_stat(const std::vector<double>& values);

// Every figure of a run by a stable name: driving_score, success_rate, route_completion,
// penalty, efficiency, comfort, ability.<name> (5), ability.mean, scenario.<type>.success_rate,
// scenario.<type>.driving_score, infractions_per_km.<key> (12). Undefined figures are NaN.
std::vector<std::pair<std::string, double>> run_figures(const RunScore& s);

struct RunEntry {
  int64_t run_id = 0;
  std::string variant;
  uint64_t seed = 0;
  RunScore score;
};

struct VariantSummary {
  std::string variant;
  std::vector<int64_t> runs;
  std::vector<uint64_t> seeds;
  int incomplete_runs = 0;
  std::vector<std::pair<std::string, SeedStat>> figures;  // run_figures names, in that order
  SeedStat figure(const std::string& name) const;         // n == 0 when absent
};
// One summary per variant, in order of first appearance; every figure over the variant's runs.
std::vector<VariantSummary> summarize_variants(const std::vector<RunEntry>& runs);

// JSON (NaN -> null; numbers unrounded).
nlohmann::ordered_json run_score_json(const RunScore& s);
nlohmann::ordered_json variant_summary_json(const VariantSummary& v);

// A stored run, scored from the store's indexed columns.
Result<RunEntry> score_stored_run(Store& store, int64_t run_id);

}  // namespace cvla
