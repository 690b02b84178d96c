// Bench2Drive scoring of stored route results, per route and per run, and statistics over seeds.
// Rules: /work/shared/spec/bench2drive_scoring.md sections 4, 5.2, 6 and 9 (items 16-18, 22).
//
// Contract:
// - score_run() scores one run against its PLANNED routes and its suite divisor (the larger of
//   the planned count and `suite_size`): Driving Score = sum of score_composed over the planned
//   routes that have a result / divisor, Success Rate = successes / divisor (a fraction), so a
//   route without a result counts 0, as Bench2Drive's merge tool does with its fixed 220. The run
//   is complete only when every one of the divisor's routes has a result; routes_missing counts
//   them (missing lists the planned ones by index; an imported run cannot name the others). The
//   mean over the stored records (ds_stored, sr_stored) is kept beside, for labelled display.
//   Results for routes the run did not plan, and second results for a route, are ignored and
//   counted.
// - Efficiency = mean over routes of the per-route min-speed means (values > 1000 dropped, routes
//   without a value skipped); Comfortness = mean of the per-route comfort scores (routes without
//   one skipped); both report how many routes they average.
// - Abilities (spec 6.3, v0.0.4): each present route counts once in the denominator of every
//   ability its scenario type belongs to; missing routes count nowhere; a success adds 1 to the
//   numerator; a failed Traffic_Signs route adds 1 to Traffic_Signs only when its RC/100 > jc
//   strictly and it has no red_light and no stop_infraction (traffic_signs_credit()), where jc is
//   the record's junction_completion when given, else (c + 8) / N from our route (a route of ours
//   without a junction gets no credit; Bench2Drive's tool raises there). When a failed
//   Traffic_Signs route without red light or stop entries has neither (an imported CARLA record
//   and no junction-completion file), Traffic_Signs is not computable: its value is NaN and
//   needs_map is set ("needs CARLA map"); it is never a number computed without the rule.
//   The ability mean averages the abilities that have a value (Bench2Drive's tool would divide by
//   zero otherwise); abilities_complete says whether all five had one (else the mean is partial).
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

// Traffic_Signs partial credit for a FAILED route (spec 6.3 step 4): RC/100 > jc strictly (jc =
// junction_completion, else (c + 8) / N), and no red_light and no stop_infraction entries.
bool traffic_signs_credit(const RouteFigures& r);
// Whether the credit of a failed route can be decided: it has a red light or stop entry, a given
// junction_completion, or our route's N (route_points > 0).
bool traffic_signs_decidable(const RouteFigures& r);

struct AbilityScore {
  int routes = 0;           // denominator
  int successes = 0;        // successful routes
  int partial_credits = 0;  // Traffic_Signs only: failed routes credited by the junction rule
  bool needs_map = false;   // Traffic_Signs only: a credit could not be decided (value NaN)
  double value() const {
    return routes && !needs_map ? double(successes + partial_credits) / routes : kNaN;
  }
};

struct ScenarioScore {
  int routes = 0, successes = 0;
  double score_sum = 0;
  double success_rate() const { return routes ? double(successes) / routes : kNaN; }
  double driving_score() const { return routes ? score_sum / routes : kNaN; }
};

struct RunScore {
  int planned = 0;           // planned routes
  int suite_size = 0;        // the denominator of DS and SR: max(planned, the suite_size given)
  int present = 0;           // planned routes with a result (routes_stored)
  int routes_missing = 0;    // suite_size - present
  bool complete = false;     // present == suite_size
  std::vector<int> missing;  // planned routes without a result
  int unplanned = 0;         // results for routes not planned (ignored)
  int duplicates = 0;        // further results for a route already seen (ignored)
  double driving_score = 0;  // 0..100, over suite_size
  int successes = 0;
  double success_rate = 0;                   // fraction, over suite_size
  double driving_score_stored = kNaN;        // the same over the stored records (present)
  double success_rate_stored = kNaN;
  double route_completion = 0, penalty = 0;  // sums / planned, as the global record
  double efficiency = kNaN;                  // percent
  int efficiency_routes = 0;
  double comfort = kNaN;  // fraction
  int comfort_routes = 0;
  std::array<AbilityScore, kAbilities> abilities{};
  double ability_mean = kNaN;
  bool abilities_complete = false;
  // Failed Traffic_Signs routes without a red light or stop entry whose credit cannot be decided
  // (imported CARLA records without a junction completion): Traffic_Signs then needs_map.
  int traffic_signs_unknown = 0;
  std::map<std::string, ScenarioScore> scenarios;  // by scenario type
  double km_driven = kB2dMinKm;
  std::array<int, kB2dInfractionKinds> counts{};
  std::array<double, kB2dInfractionKinds> per_km{};  // outside_route_lanes: km outside lanes
  double total_length = 0, duration_game = 0, duration_system = 0;
};

// `planned` empty means "the routes present" (e.g. a bare list of records); suite_size <= the
// planned count means "divide by the planned count".
RunScore score_run(const std::vector<RouteFigures>& results, const std::vector<int>& planned,
                   int suite_size = 0);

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

// Every figure of a run by a stable name: driving_score, success_rate, driving_score_stored,
// success_rate_stored, route_completion,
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

// What an imported run keeps in its variant_config beyond its routes (results/b2d_io.h): the
// suite divisor ("suite_size") and the per-route junction completions ("junction_completion",
// route id -> fraction). Our own runs have neither.
int run_suite_size(const RunInfo& run);
// Sets junction_completion on the figures whose route the run's map names.
void apply_junction_completion(const RunInfo& run, std::vector<RouteFigures>* figures);

// "simulated" for our runs; the imported file's name (without its folder) for imported ones.
std::string run_source(const RunInfo& run);
bool is_imported(const RunInfo& run);

// The one summary of a run that `results --summary --json`, the report and the nightly show:
// run, campaign, variant, seed, suite, source (run_source), ds and sr over the suite divisor
// (missing routes 0; sr a fraction), ds_stored and sr_stored (the mean over the stored records;
// null with none), routes_stored, routes_missing, suite_size, efficiency and comfort (null where
// not computable), abilities (name -> fraction, null where not computable, e.g. Traffic_Signs of
// an import without junction completions), ability_mean (over those with a value) with
// ability_mean_partial, traffic_signs_needs_map, and "score" (run_score_json).
nlohmann::ordered_json run_summary_json(const RunInfo& run, const RunScore& s);

// A stored run, scored from the store's indexed columns, with its suite divisor and junction
// completions applied.
Result<RunEntry> score_stored_run(Store& store, int64_t run_id);
Result<RunEntry> score_stored_run(Store& store, const RunInfo& run);

}  // namespace cvla
