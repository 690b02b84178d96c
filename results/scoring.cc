#include "results/scoring.h"

#include <algorithm>
#include <set>

namespace cvla {

bool traffic_signs_credit(const RouteFigures& r) {
  if (r.counts[kRedLight] > 0 || r.counts[kStopInfraction] > 0) return false;
  double jc;
  if (r.junction_completion >= 0)
    jc = r.junction_completion;
  else if (r.route_points > 0 && r.first_junction_point >= 1)
    jc = static_cast<double>(r.first_junction_point + kTrafficSignsExtraPoints) /
         static_cast<double>(r.route_points);
  else
    return false;  // unknown, or our route has no junction
  return r.route_completion / 100.0 > jc;
}

bool traffic_signs_decidable(const RouteFigures& r) {
  return r.counts[kRedLight] > 0 || r.counts[kStopInfraction] > 0 || r.junction_completion >= 0 ||
         r.route_points > 0;
}

RunScore score_run(const std::vector<RouteFigures>& results, const std::vector<int>& planned_in,
                   int suite_size) {
  RunScore s;
  std::vector<int> planned = planned_in;
  if (planned.empty())
    for (const auto& r : results) planned.push_back(r.route_index);
  std::set<int> plan(planned.begin(), planned.end());
  s.planned = static_cast<int>(plan.size());
  s.suite_size = std::max(s.planned, suite_size);

  std::map<int, const RouteFigures*> first;  // route -> first result
  for (const auto& r : results) {
    if (!plan.count(r.route_index)) {
      ++s.unplanned;
      continue;
    }
    if (first.count(r.route_index)) {
      ++s.duplicates;
      continue;
    }
    first[r.route_index] = &r;
  }
  for (int i : plan)
    if (!first.count(i)) s.missing.push_back(i);
  s.present = static_cast<int>(first.size());
  s.routes_missing = s.suite_size - s.present;
  s.complete = s.routes_missing == 0;

  double score_sum = 0, rc_sum = 0, p_sum = 0, eff_sum = 0, comfort_sum = 0, km = 0;
  double outside_km = 0;
  for (const auto& [idx, rp] : first) {
    const RouteFigures& r = *rp;
    score_sum += r.score;
    rc_sum += r.route_completion;
    p_sum += r.penalty;
    s.successes += r.success;
    if (r.efficiency >= 0) {
      eff_sum += r.efficiency;
      ++s.efficiency_routes;
    }
    if (r.comfort >= 0) {
      comfort_sum += r.comfort;
      ++s.comfort_routes;
    }
    for (Ability a : abilities_of(r.scenario_type)) {
      AbilityScore& ab = s.abilities[static_cast<int>(a)];
      ++ab.routes;
      if (r.success) {
        ++ab.successes;
      } else if (a == Ability::TrafficSigns) {
        if (!traffic_signs_decidable(r)) {
          ++s.traffic_signs_unknown;
          ab.needs_map = true;
        } else if (traffic_signs_credit(r)) {
          ++ab.partial_credits;
        }
      }
    }
    ScenarioScore& sc = s.scenarios[r.scenario_type];
    ++sc.routes;
    sc.successes += r.success;
    sc.score_sum += r.score;
    km += r.route_length / 1000.0 * r.route_completion / 100.0;
    outside_km += r.outside_lanes_m / 1000.0;
    for (int k = 0; k < kB2dInfractionKinds; ++k) s.counts[k] += r.counts[k];
    s.total_length += r.route_length;
    s.duration_game += r.duration_game;
    s.duration_system += r.duration_system;
  }
  if (s.suite_size > 0) {
    s.driving_score = score_sum / s.suite_size;
    s.success_rate = double(s.successes) / s.suite_size;
    s.route_completion = rc_sum / s.suite_size;
    s.penalty = p_sum / s.suite_size;
  }
  if (s.present > 0) {
    s.driving_score_stored = score_sum / s.present;
    s.success_rate_stored = double(s.successes) / s.present;
  }
  if (s.efficiency_routes) s.efficiency = eff_sum / s.efficiency_routes;
  if (s.comfort_routes) s.comfort = comfort_sum / s.comfort_routes;
  double mean = 0;
  int with = 0;
  for (const auto& ab : s.abilities)
    if (!std::isnan(ab.value())) {
      mean += ab.value();
      ++with;
    }
  if (with) s.ability_mean = mean / with;
  s.abilities_complete = with == kAbilities;
  s.km_driven = std::max(km, kB2dMinKm);
  for (int k = 0; k < kB2dInfractionKinds; ++k)
    s.per_km[k] = k == kOutsideRouteLanes ? outside_km : s.counts[k] / s.km_driven;
  return s;
}

B2dLiteral b2d_literal(const std::vector<RouteFigures>& records, int divisor) {
  B2dLiteral l;
  double sum = 0;
  int ok = 0;
  for (const auto& r : records) {
    sum += r.score;
    ok += r.success;
  }
  l.eval_num = static_cast<int>(records.size());
  l.driving_score = sum / divisor;
  l.success_rate = double(ok) / divisor;
  return l;
}

SeedStat seed_stat(const std::vector<double>& values) {
  SeedStat st;
  double sum = 0;
  for (double v : values)
    if (!std::isnan(v)) {
      sum += v;
      ++st.n;
    }
  if (st.n == 0) return st;
  st.mean = sum / st.n;
  if (st.n > 1) {
    double ss = 0;
    for (double v : values)
      if (!std::isnan(v)) ss += (v - st.mean) * (v - st.mean);
    st.std = std::sqrt(ss / (st.n - 1));
  }
  return st;
}

std::vector<std::pair<std::string, double>> run_figures(const RunScore& s) {
  std::vector<std::pair<std::string, double>> f = {{"driving_score", s.driving_score},
                                                   {"success_rate", s.success_rate},
                                                   {"driving_score_stored", s.driving_score_stored},
                                                   {"success_rate_stored", s.success_rate_stored},
                                                   {"route_completion", s.route_completion},
                                                   {"penalty", s.penalty},
                                                   {"efficiency", s.efficiency},
                                                   {"comfort", s.comfort}};
  for (Ability a : kAllAbilities)
    f.emplace_back(std::string("ability.") + ability_name(a),
                   s.abilities[static_cast<int>(a)].value());
  f.emplace_back("ability.mean", s.ability_mean);
  for (const auto& [type, sc] : s.scenarios) {
    f.emplace_back("scenario." + type + ".success_rate", sc.success_rate());
    f.emplace_back("scenario." + type + ".driving_score", sc.driving_score());
  }
  for (int k = 0; k < kB2dInfractionKinds; ++k)
    f.emplace_back(std::string("infractions_per_km.") + kB2dInfractionKeys[k], s.per_km[k]);
  return f;
}

SeedStat VariantSummary::figure(const std::string& name) const {
  for (const auto& [n, st] : figures)
    if (n == name) return st;
  return SeedStat();
}

std::vector<VariantSummary> summarize_variants(const std::vector<RunEntry>& runs) {
  std::vector<VariantSummary> out;
  std::vector<std::vector<const RunEntry*>> members;
  for (const auto& r : runs) {
    size_t i = 0;
    while (i < out.size() && out[i].variant != r.variant) ++i;
    if (i == out.size()) {
      out.emplace_back();
      out.back().variant = r.variant;
      members.emplace_back();
    }
    members[i].push_back(&r);
    out[i].runs.push_back(r.run_id);
    out[i].seeds.push_back(r.seed);
    out[i].incomplete_runs += !r.score.complete;
  }
  for (size_t i = 0; i < out.size(); ++i) {
    // Figure names in first-seen order over the variant's runs (scenario types may differ).
    std::vector<std::string> names;
    std::map<std::string, std::vector<double>> values;
    for (const RunEntry* r : members[i])
      for (const auto& [name, v] : run_figures(r->score)) {
        if (!values.count(name)) names.push_back(name);
        values[name].push_back(v);
      }
    for (const auto& n : names) out[i].figures.emplace_back(n, seed_stat(values[n]));
  }
  return out;
}

namespace {
nlohmann::ordered_json num_or_null(double v) {
  return std::isnan(v) ? nlohmann::ordered_json(nullptr) : nlohmann::ordered_json(v);
}
}  // namespace

nlohmann::ordered_json run_score_json(const RunScore& s) {
  using oj = nlohmann::ordered_json;
  oj j;
  j["planned"] = s.planned;
  j["suite_size"] = s.suite_size;
  j["present"] = s.present;
  j["routes_missing"] = s.routes_missing;
  j["complete"] = s.complete;
  j["missing"] = s.missing;
  j["unplanned"] = s.unplanned;
  j["duplicates"] = s.duplicates;
  j["driving_score"] = s.driving_score;
  j["success_rate"] = s.success_rate;
  j["driving_score_stored"] = num_or_null(s.driving_score_stored);
  j["success_rate_stored"] = num_or_null(s.success_rate_stored);
  j["successes"] = s.successes;
  j["route_completion"] = s.route_completion;
  j["penalty"] = s.penalty;
  j["efficiency"] = num_or_null(s.efficiency);
  j["efficiency_routes"] = s.efficiency_routes;
  j["comfort"] = num_or_null(s.comfort);
  j["comfort_routes"] = s.comfort_routes;
  oj ab = oj::object();
  for (Ability a : kAllAbilities) {
    const AbilityScore& x = s.abilities[static_cast<int>(a)];
    ab[ability_name(a)] = {{"value", num_or_null(x.value())},
                           {"routes", x.routes},
                           {"successes", x.successes},
                           {"partial_credits", x.partial_credits},
                           {"needs_map", x.needs_map}};
  }
  j["abilities"] = ab;
  j["ability_mean"] = num_or_null(s.ability_mean);
  j["abilities_complete"] = s.abilities_complete;
  j["traffic_signs_unknown"] = s.traffic_signs_unknown;
  oj sc = oj::object();
  for (const auto& [type, x] : s.scenarios)
    sc[type] = {{"routes", x.routes},
                {"successes", x.successes},
                {"success_rate", num_or_null(x.success_rate())},
                {"driving_score", num_or_null(x.driving_score())}};
  j["scenarios"] = sc;
  j["km_driven"] = s.km_driven;
  oj counts = oj::object(), rates = oj::object();
  for (int k = 0; k < kB2dInfractionKinds; ++k) {
    counts[kB2dInfractionKeys[k]] = s.counts[k];
    rates[kB2dInfractionKeys[k]] = s.per_km[k];
  }
  j["infraction_counts"] = counts;
  j["infractions_per_km"] = rates;
  j["total_length"] = s.total_length;
  j["duration_game"] = s.duration_game;
  return j;
}

nlohmann::ordered_json variant_summary_json(const VariantSummary& v) {
  using oj = nlohmann::ordered_json;
  oj j;
  j["variant"] = v.variant;
  j["runs"] = v.runs;
  j["seeds"] = v.seeds;
  j["incomplete_runs"] = v.incomplete_runs;
  oj f = oj::object();
  for (const auto& [name, st] : v.figures)
    f[name] = {
        {"mean", num_or_null(st.mean)}, {"std", st.n ? oj(st.std) : oj(nullptr)}, {"n", st.n}};
  j["figures"] = f;
  return j;
}

bool is_imported(const RunInfo& run) {
  return run.source.rfind("import:", 0) == 0;
}

std::string run_source(const RunInfo& run) {
  if (!is_imported(run)) return "simulated";
  std::string file = run.source.substr(7);
  size_t slash = file.find_last_of('/');
  return slash == std::string::npos ? file : file.substr(slash + 1);
}

nlohmann::ordered_json run_summary_json(const RunInfo& run, const RunScore& s) {
  using oj = nlohmann::ordered_json;
  oj j;
  j["run"] = run.id;
  j["campaign"] = run.campaign_id;
  j["variant"] = run.variant;
  j["seed"] = run.seed;
  j["suite"] = run.suite;
  j["source"] = run_source(run);
  j["ds"] = s.driving_score;
  j["sr"] = s.success_rate;
  j["ds_stored"] = num_or_null(s.driving_score_stored);
  j["sr_stored"] = num_or_null(s.success_rate_stored);
  j["routes_stored"] = s.present;
  j["routes_missing"] = s.routes_missing;
  j["suite_size"] = s.suite_size;
  j["efficiency"] = num_or_null(s.efficiency);
  j["comfort"] = num_or_null(s.comfort);
  oj ab = oj::object();
  bool needs_map = false;
  for (Ability a : kAllAbilities) {
    ab[ability_name(a)] = num_or_null(s.abilities[static_cast<int>(a)].value());
    needs_map |= s.abilities[static_cast<int>(a)].needs_map;
  }
  j["abilities"] = ab;
  j["ability_mean"] = num_or_null(s.ability_mean);
  j["ability_mean_partial"] = !s.abilities_complete;
  j["traffic_signs_needs_map"] = needs_map;
  j["score"] = run_score_json(s);
  return j;
}

int run_suite_size(const RunInfo& run) {
  const nlohmann::json& c = run.variant_config;
  if (c.is_object())
    if (auto it = c.find("suite_size"); it != c.end() && it->is_number_integer())
      return std::max(0, it->get<int>());
  return 0;
}

void apply_junction_completion(const RunInfo& run, std::vector<RouteFigures>* figures) {
  const nlohmann::json& c = run.variant_config;
  if (!c.is_object()) return;
  auto it = c.find("junction_completion");
  if (it == c.end() || !it->is_object()) return;
  for (RouteFigures& f : *figures)
    if (auto v = it->find(std::to_string(f.route_index)); v != it->end() && v->is_number())
      f.junction_completion = v->get<double>();
}

Result<RunEntry> score_stored_run(Store& store, const RunInfo& run) {
  auto figs = store.figures(run.id);
  if (!figs) return figs.status();
  apply_junction_completion(run, &*figs);
  RunEntry e;
  e.run_id = run.id;
  e.variant = run.variant;
  e.seed = run.seed;
  // A run that planned nothing (never the coordinator's) is scored over what it holds.
  e.score = score_run(*figs, run.routes, run_suite_size(run));
  return e;
}

Result<RunEntry> score_stored_run(Store& store, int64_t run_id) {
  auto run = store.run(run_id);
  if (!run) return run.status();
  return score_stored_run(store, *run);
}

}  // namespace cvla
