#include "results/scoring.h"

#include <algorithm>
#include <set>

namespace cvla {

bool traffic_signs_credit(const RouteFigures& r) {
  if (r.route_points <= 0 || r.first_junction_point < 1) return false;
  if (r.counts[kRedLight] > 0 || r.counts[kStopInfraction] > 0) return false;
  double jc = static_cast<double>(r.first_junction_point + kTrafficSignsExtraPoints) /
              static_cast<double>(r.route_points);
  return r.route_completion / 100.0 > jc;
}

RunScore score_run(const std::vector<RouteFigures>& results, const std::vector<int>& planned_in) {
  RunScore s;
  std::vector<int> planned = planned_in;
  if (planned.empty())
    for (const auto& r : results) planned.push_back(r.route_index);
  std::set<int> plan(planned.begin(), planned.end());
  s.planned = static_cast<int>(plan.size());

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
  s.complete = s.present == s.planned;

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
        if (traffic_signs_credit(r))
          ++ab.partial_credits;
        else if ((r.route_points <= 0 || r.first_junction_point < 1) && r.counts[kRedLight] == 0 &&
                 r.counts[kStopInfraction] == 0)
          ++s.traffic_signs_unknown;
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
  if (s.planned > 0) {
    s.driving_score = score_sum / s.planned;
    s.success_rate = double(s.successes) / s.planned;
    s.route_completion = rc_sum / s.planned;
    s.penalty = p_sum / s.planned;
  }
  if (s.efficiency_routes) s.efficiency = eff_sum / s.efficiency_routes;
  if (s.comfort_routes) s.comfort = comfort_sum / s.comfort_routes;
  double mean = 0;
  int with = 0;
  for (const auto& ab : s.abilities)
    if (ab.routes) {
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
  j["present"] = s.present;
  j["complete"] = s.complete;
  j["missing"] = s.missing;
  j["unplanned"] = s.unplanned;
  j["duplicates"] = s.duplicates;
  j["driving_score"] = s.driving_score;
  j["success_rate"] = s.success_rate;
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
                           {"partial_credits", x.partial_credits}};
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

Result<RunEntry> score_stored_run(Store& store, int64_t run_id) {
  auto run = store.run(run_id);
  if (!run) return run.status();
  auto figs = store.figures(run_id);
  if (!figs) return figs.status();
  RunEntry e;
  e.run_id = run_id;
  e.variant = run->variant;
  e.seed = run->seed;
  e.score = score_run(*figs, run->routes);
  // A run that planned nothing (never the coordinator's) is scored over what it holds.
  return e;
}

}  // namespace cvla
