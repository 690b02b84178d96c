#include "web/reproduction.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <set>

#include "results/abilities.h"
#include "results/analyses.h"
#include "web/ablation.h"
#include "web/site.h"

namespace cvla::web {

const std::vector<StudyCampaign>& study_campaigns() {
  static const std::vector<StudyCampaign> s = {
      {"b2d220_main", "Tables 1 and 3, Table 2's Stage-1 and Full rows, per-scenario gains", "table1_main", ""},
      {"b2d220_critic_ablation", "Table 2's implicit and Base rows (critic ablation)", "table2_critic_ablation", ""},
      {"core44_steps", "Table 4 (refinement steps)", "table4_refinement_steps_core44", "agent.steps"},
      {"core44_noise", "Table 5 (noise on A0)", "table5_quality_of_A0_core44", "agent.noise"},
      {"core44_epochs", "Table 6 (critic epochs)", "table6_critic_epochs_core44", "agent.checkpoint_epoch"}};
  return s;
}

const char* verdict_text(Verdict v) {
  switch (v) {
    case Verdict::Holds:
      return "holds";
    case Verdict::DoesNotHold:
      return "does not hold";
    case Verdict::Inconclusive:
      return "inconclusive at this seed spread";
    case Verdict::NotRun:
      return "not run";
  }
  return "?";
}

const char* const kVerdictRule =
    "A difference between two sides is clear when it passes the nightly regression rule on the "
    "per-seed values: Welch's t-test gives p < 0.05 AND the difference is larger than max(std a, "
    "std b). A claim that one side is above (below) the other holds when the difference is clear "
    "in that direction, does not hold when it is clear in the other, and is inconclusive at this "
    "seed spread otherwise. A claim that a side adds little holds when the difference is within "
    "max(std a, std b), does not hold when it is clear, else is inconclusive. A side with one seed "
    "is inconclusive; a side without results, or read from an incomplete campaign, is not run.";

Verdict verdict(Claim claim, const std::vector<double>& a, const std::vector<double>& b) {
  SeedStat sa = seed_stat(a), sb = seed_stat(b);
  if (sa.n == 0 || sb.n == 0) return Verdict::NotRun;
  if (sa.n < 2 || sb.n < 2) return Verdict::Inconclusive;
  // compare_seeds(prev, now).regression: prev's mean is clearly above now's.
  const bool a_above = compare_seeds(a, b).regression, a_below = compare_seeds(b, a).regression;
  switch (claim) {
    case Claim::Above:
      return a_above ? Verdict::Holds : a_below ? Verdict::DoesNotHold : Verdict::Inconclusive;
    case Claim::Below:
      return a_below ? Verdict::Holds : a_above ? Verdict::DoesNotHold : Verdict::Inconclusive;
    case Claim::Close:
      if (std::fabs(sa.mean - sb.mean) <= std::max(sa.std, sb.std)) return Verdict::Holds;
      return a_above || a_below ? Verdict::DoesNotHold : Verdict::Inconclusive;
  }
  return Verdict::Inconclusive;
}

std::string Finding::evidence() const {
  std::string s = claim + " — " + metric + ", " + source + ": ";
  if (a.n && b.n)
    s += fmt::format("{} vs {} (n {} / {}), Welch p = {}", mean_pm(a, 1), mean_pm(b, 1), a.n, b.n, num(p, 3));
  else
    s += "no results";
  if (!std::isnan(paper_a) && !std::isnan(paper_b)) s += "; paper " + num(paper_a) + " vs " + num(paper_b);
  if (!note.empty()) s += " (" + note + ")";
  return s;
}

std::string Finding::line() const { return evidence() + " — " + verdict_text(verdict); }

std::string CampaignState::status() const {
  if (!found || runs == 0) return "not run";
  if (routes_done < routes_planned) return fmt::format("incomplete: {} of {} routes", routes_done, routes_planned);
  return "";
}

namespace {

// ---- data -------------------------------------------------------------------------------------

struct Loaded {
  CampaignState state;
  std::vector<RunInfo> runs;
  std::vector<RunEntry> entries;
  std::vector<VariantSummary> variants;
  bool complete() const { return state.found && state.status().empty(); }
  const VariantSummary* variant(const std::string& name) const {
    for (const auto& v : variants)
      if (v.variant == name) return &v;
    return nullptr;
  }
};

Result<Loaded> load_study(Store& store, const StudyCampaign& sc) {
  Loaded l;
  l.state.name = sc.name;
  auto c = store.find_campaign(sc.name);
  if (!c) return c.status();
  if (!*c) return l;
  l.state.found = true;
  l.state.id = (*c)->id;
  l.state.started = (*c)->started;
  auto rs = store.runs(l.state.id);
  if (!rs) return rs.status();
  l.runs = std::move(*rs);
  for (const auto& r : l.runs) {
    auto e = score_stored_run(store, r.id);
    if (!e) return e.status();
    l.entries.push_back(std::move(*e));
  }
  l.variants = summarize_variants(l.entries);
  auto js = store.jobs(l.state.id);
  if (!js) return js.status();
  l.state.runs = static_cast<int>(l.runs.size());
  l.state.routes_planned = static_cast<int>(js->size());
  for (const auto& j : *js) l.state.routes_done += j.done;
  return l;
}

// The per-run values of a run_figures metric of one variant, times `scale` (NaN skipped).
std::vector<double> seed_values(const Loaded& l, const std::string& variant, const std::string& metric, double scale) {
  std::vector<double> out;
  for (const auto& e : l.entries) {
    if (e.variant != variant) continue;
    for (const auto& [k, v] : run_figures(e.score))
      if (k == metric && !std::isnan(v)) out.push_back(v * scale);
  }
  return out;
}

// The variant whose axis value is `value` ("" when none).
std::string variant_at(const Loaded& l, const std::string& axis, double value) {
  for (const auto& row : axis_rows(l.runs, l.variants, axis))
    if (!std::isnan(row.number) && std::fabs(row.number - value) < 1e-9) return row.variant->variant;
  return "";
}

std::string run_status(const VariantSummary& v) {
  return v.incomplete_runs ? fmt::format("incomplete ({} of {} runs)", v.incomplete_runs, v.runs.size()) : "complete";
}

// ---- the paper file ---------------------------------------------------------------------------

using Paper = PaperFile;

int column(const nlohmann::json& t, const std::string& name) {
  if (!t.contains("columns") || !t["columns"].is_array()) return -1;
  for (size_t i = 0; i < t["columns"].size(); ++i)
    if (t["columns"][i] == name) return static_cast<int>(i);
  return -1;
}

double number_at(const nlohmann::json& row, int i) {
  if (i < 0 || !row.is_array() || static_cast<size_t>(i) >= row.size() || !row[i].is_number()) return kNaN;
  return row[i].get<double>();
}

std::string text_at(const nlohmann::json& row, int i) {
  if (i < 0 || !row.is_array() || static_cast<size_t>(i) >= row.size()) return "-";
  const auto& v = row[i];
  if (v.is_number_integer()) return std::to_string(v.get<int64_t>());
  if (v.is_number()) return num(v.get<double>());
  if (v.is_string()) return v.get<std::string>();
  return "-";
}

// A paper cell, with "± x" when the paper prints a spread for it.
std::string paper_pm(const nlohmann::json& row, int i, double spread) {
  std::string s = text_at(row, i);
  if (s != "-" && !std::isnan(spread)) s += " ± " + num(spread);
  return s;
}

// The row whose first cell is `key`: a label, or a number written as text ("13", "1.0").
const nlohmann::json* paper_row(const nlohmann::json* t, const std::string& key) {
  if (!t) return nullptr;
  for (const auto& row : (*t)["rows"]) {
    if (!row.is_array() || row.empty()) continue;
    if (row[0].is_string() && row[0] == key) return &row;
    if (row[0].is_number()) {
      char* end = nullptr;
      double x = std::strtod(key.c_str(), &end);
      if (!key.empty() && !*end && std::fabs(row[0].get<double>() - x) < 1e-9) return &row;
    }
  }
  return nullptr;
}

double paper_value(const Paper& p, const std::string& table, const std::string& row, const std::string& col) {
  const nlohmann::json* t = p.table(table);
  const nlohmann::json* r = paper_row(t, row);
  return r ? number_at(*r, column(*t, col)) : kNaN;
}

// The paper's rows sorted by their first cell when every one is a number (Table 5 prints 1.0 first).
std::vector<nlohmann::json> sorted_rows(const nlohmann::json& t) {
  std::vector<nlohmann::json> rows;
  bool numeric = true;
  for (const auto& r : t["rows"])
    if (r.is_array() && !r.empty()) {
      rows.push_back(r);
      numeric = numeric && r[0].is_number();
    }
  if (numeric)
    std::stable_sort(rows.begin(), rows.end(), [](const nlohmann::json& a, const nlohmann::json& b) {
      return a[0].get<double>() < b[0].get<double>();
    });
  return rows;
}

// ---- sections ---------------------------------------------------------------------------------

Section open_section(const std::string& id, const std::string& title, const Loaded& l) {
  Section s;
  s.id = id;
  s.title = title;
  s.campaign = l.state.name;
  s.status = l.state.status();
  if (s.status.rfind("incomplete", 0) == 0)
    s.notes.push_back("A run's missing routes count as 0 in its DS and SR (the denominator is the planned routes).");
  return s;
}

const std::vector<std::pair<const char*, const char*>> kAbilityColumns = {{"Merging", "Merging"},
                                                                          {"Overtaking", "Overtaking"},
                                                                          {"Emergency_Brake", "Emergency Brake"},
                                                                          {"Give_Way", "Give Way"},
                                                                          {"Traffic_Signs", "Traffic Signs"}};

Section main_section(const Loaded& l, const Paper& paper) {
  Section s = open_section("main", "Main results (Table 1 and Table 3 shape, b2d220)", l);
  s.notes.push_back("Our rows: mean ± sample std over the runs (seeds) of each variant of " + l.state.name +
                    "; n = runs. DS and Efficiency as in Bench2Drive; SR and Comfortness in %.");
  Table t;
  t.id = "table1";
  t.caption = "Table 1 shape: DS, SR, Efficiency, Comfortness";
  t.columns = {"Method / variant", "Source", "DS", "SR (%)", "Efficiency", "Comfortness (%)", "n", "Status"};
  for (const auto& v : l.variants)
    t.rows.push_back({false,
                      {v.variant, "criticvla (sim)", mean_pm(v.figure("driving_score"), 1),
                       mean_pm(v.figure("success_rate"), 100), mean_pm(v.figure("efficiency"), 1),
                       mean_pm(v.figure("comfort"), 100), std::to_string(v.runs.size()), run_status(v)}});
  if (const nlohmann::json* pt = paper.table("table1_main")) {
    const nlohmann::json spread = pt->contains("criticvla_pm") ? (*pt)["criticvla_pm"] : nlohmann::json::object();
    for (const auto& row : (*pt)["rows"]) {
      bool ours = text_at(row, 0) == "CriticVLA";
      auto sp = [&](const char* k) {
        return ours && spread.contains(k) && spread[k].is_number() ? spread[k].get<double>() : kNaN;
      };
      t.rows.push_back(
          {true,
           {text_at(row, 0), "CARLA (paper)", paper_pm(row, column(*pt, "DS"), sp("DS")),
            paper_pm(row, column(*pt, "SR"), sp("SR")), paper_pm(row, column(*pt, "Efficiency"), sp("Efficiency")),
            paper_pm(row, column(*pt, "Comfortness"), sp("Comfortness")), "3", "reference"}});
    }
  }
  s.tables.push_back(std::move(t));

  Table a;
  a.id = "table3";
  a.caption = "Table 3 shape: multi-ability success (%)";
  a.columns = {"Method / variant", "Source"};
  for (const auto& [key, label] : kAbilityColumns) a.columns.push_back(label);
  a.columns.push_back("Mean");
  a.columns.push_back("n");
  for (const auto& v : l.variants) {
    TableRow r{false, {v.variant, "criticvla (sim)"}};
    for (const auto& [key, label] : kAbilityColumns)
      r.cells.push_back(mean_pm(v.figure(std::string("ability.") + key), 100));
    r.cells.push_back(mean_pm(v.figure("ability.mean"), 100));
    r.cells.push_back(std::to_string(v.runs.size()));
    a.rows.push_back(std::move(r));
  }
  if (const nlohmann::json* pt = paper.table("table3_multi_ability")) {
    const nlohmann::json spread = pt->contains("criticvla_pm") ? (*pt)["criticvla_pm"] : nlohmann::json::object();
    for (const auto& row : (*pt)["rows"]) {
      bool ours = text_at(row, 0) == "CriticVLA";
      TableRow r{true, {text_at(row, 0), "CARLA (paper)"}};
      for (const auto& [key, label] : kAbilityColumns) {
        double sp = ours && spread.contains(key) && spread[key].is_number() ? spread[key].get<double>() : kNaN;
        r.cells.push_back(paper_pm(row, column(*pt, key), sp));
      }
      double sp = ours && spread.contains("Mean") && spread["Mean"].is_number() ? spread["Mean"].get<double>() : kNaN;
      r.cells.push_back(paper_pm(row, column(*pt, "Mean"), sp));
      r.cells.push_back("3");
      a.rows.push_back(std::move(r));
    }
  }
  s.tables.push_back(std::move(a));
  return s;
}

// The rows of Table 2: the ablation campaign adds the implicit and Base-critic rows; the Stage-1
// and Full rows are b2d220_main's runs (campaigns/b2d220_critic_ablation.toml).
struct AblationRow {
  const char* campaign;
  const char* variant;
  const char* paper_row;
};
const AblationRow kAblationRows[] = {{"b2d220_main", "stage1", "Stage-1 only"},
                                     {"b2d220_critic_ablation", "implicit", "Implicit critic"},
                                     {"b2d220_critic_ablation", "criticvla_base", "CriticVLA (Base CriticDrive)"},
                                     {"b2d220_main", "criticvla", "CriticVLA (Full CriticDrive)"}};

// A section that reads several campaigns: "not run" when none ran, "" when all are complete,
// else "<name>: <status>" of each that is not.
std::string combined_status(const std::vector<const Loaded*>& ls) {
  bool none = true;
  std::string out;
  for (const Loaded* l : ls) {
    std::string st = l->state.status();
    none = none && st == "not run";
    if (!st.empty()) out += (out.empty() ? "" : "; ") + l->state.name + ": " + st;
  }
  return none ? "not run" : out;
}

Section ablation_section(const Loaded& ablation, const Loaded& main, const Paper& paper) {
  Section s;
  s.id = "critic-ablation";
  s.title = "Critic ablation (Table 2 shape, b2d220)";
  s.campaign = ablation.state.name + ", " + main.state.name;
  s.status = combined_status({&ablation, &main});
  s.notes.push_back("The Stage-1 and Full rows are " + main.state.name +
                    "'s stage1 and criticvla runs (the same agents, "
                    "model and seeds); " +
                    ablation.state.name + " adds the implicit critic and the Base-trained critic.");
  Table t;
  t.id = "table2";
  t.caption = "Table 2 shape: what the critic contributes";
  t.columns = {"Variant", "Campaign", "Source", "DS", "SR (%)", "n", "Status"};
  auto add = [&](const Loaded& l, const VariantSummary& v, const std::string& label) {
    t.rows.push_back({false,
                      {label, l.state.name, "criticvla (sim)", mean_pm(v.figure("driving_score"), 1),
                       mean_pm(v.figure("success_rate"), 100), std::to_string(v.runs.size()), run_status(v)}});
  };
  for (const auto& row : kAblationRows) {
    const Loaded& l = row.campaign == main.state.name ? main : ablation;
    if (const VariantSummary* v = l.variant(row.variant))
      add(l, *v, std::string(row.variant) + " (" + row.paper_row + ")");
  }
  for (const auto& v : ablation.variants) {  // any further variant of the ablation campaign
    bool listed = false;
    for (const auto& row : kAblationRows)
      listed = listed || (row.campaign == ablation.state.name && v.variant == row.variant);
    if (!listed) add(ablation, v, v.variant);
  }
  if (const nlohmann::json* pt = paper.table("table2_critic_ablation"))
    for (const auto& row : (*pt)["rows"])
      t.rows.push_back({true,
                        {text_at(row, 0), "", "CARLA (paper)",
                         paper_pm(row, column(*pt, "DS"), number_at(row, column(*pt, "DS_pm"))),
                         paper_pm(row, column(*pt, "SR"), number_at(row, column(*pt, "SR_pm"))), "3", "reference"}});
  s.tables.push_back(std::move(t));
  return s;
}

struct AxisSectionSpec {
  const char* campaign;
  const char* id;
  const char* title;
  const char* table_id;
  const char* axis_label;
};
const AxisSectionSpec kAxisSections[] = {
    {"core44_steps", "refinement-steps", "Refinement steps (Table 4 shape, core44)", "table4", "Refinement steps"},
    {"core44_noise", "noise", "Quality of A0: noise on the rough plan (Table 5 shape, core44)", "table5",
     "Noise sigma (m)"},
    {"core44_epochs", "critic-epochs", "Critic training epochs (Table 6 shape, core44)", "table6", "Critic epochs"}};

Section axis_section(const AxisSectionSpec& spec, const StudyCampaign& sc, const Loaded& l, const Paper& paper) {
  Section s = open_section(spec.id, spec.title, l);
  s.notes.push_back(std::string("Variants of ") + sc.name + " along its sweep axis " + sc.axis +
                    " (web/ablation.h axis_rows); mean ± std over seeds.");
  Table t;
  t.id = spec.table_id;
  t.caption = std::string(spec.title).substr(0, std::string(spec.title).find(" ("));
  t.columns = {spec.axis_label, "Variant", "Source", "DS", "SR (%)", "n", "Status"};
  for (const auto& row : axis_rows(l.runs, l.variants, sc.axis)) {
    const VariantSummary& v = *row.variant;
    t.rows.push_back({false,
                      {row.value.empty() ? "(default)" : row.value, v.variant, "criticvla (sim)",
                       mean_pm(v.figure("driving_score"), 1), mean_pm(v.figure("success_rate"), 100),
                       std::to_string(v.runs.size()), run_status(v)}});
  }
  if (const nlohmann::json* pt = paper.table(sc.paper))
    for (const auto& row : sorted_rows(*pt))
      t.rows.push_back({true,
                        {row[0].is_number() ? row[0].dump() : text_at(row, 0), "", "CARLA (paper)",
                         text_at(row, column(*pt, "DS")), text_at(row, column(*pt, "SR")), "-", "reference"}});
  s.tables.push_back(std::move(t));
  return s;
}

Result<Section> core_proxy_section(Store& store, const Loaded& main, const Loaded& steps, const Paper& paper,
                                   const std::vector<int>& core_indices) {
  Section s;
  s.id = "core-proxy";
  s.title = "The core set as a proxy for the full suite";
  s.campaign = main.state.name + ", " + steps.state.name;
  s.status = combined_status({&main, &steps});
  Table t;
  t.id = "core-proxy-table";
  t.caption = "SR of CriticVLA (one refinement step): core44 vs b2d220";
  t.columns = {"Measure", "Source", "SR (%)", "n", "Reads"};
  std::string one_step = steps.state.found ? variant_at(steps, "agent.steps", 1) : "";
  SeedStat core =
      seed_stat(one_step.empty() ? std::vector<double>{} : seed_values(steps, one_step, "success_rate", 100));
  SeedStat full = seed_stat(seed_values(main, "criticvla", "success_rate", 100));
  auto reads = [](const Loaded& l, const std::string& what) {
    std::string st = l.state.status();
    return l.state.name + " " + what + (st.empty() ? "" : " (" + st + ")");
  };
  t.rows.push_back({false,
                    {"core44", "criticvla (sim)", mean_pm(core, 1), std::to_string(core.n),
                     reads(steps, one_step.empty() ? "steps = 1" : one_step)}});
  t.rows.push_back(
      {false, {"b2d220", "criticvla (sim)", mean_pm(full, 1), std::to_string(full.n), reads(main, "criticvla")}});
  // The b2d220 runs restricted to the 44 core routes, scored by the same score_run.
  std::vector<double> restricted;
  std::string note;
  if (core_indices.empty()) {
    note = "not computed: no core-set mapping given";
  } else {
    const std::set<int> core_set(core_indices.begin(), core_indices.end());
    size_t fewest = core_set.size();
    for (const auto& r : main.runs) {
      if (r.variant != "criticvla") continue;
      if (r.suite != "b2d220") {
        note = "not computed: run " + std::to_string(r.id) + " is of suite " + r.suite + ", not b2d220";
        restricted.clear();
        break;
      }
      std::vector<int> planned;
      for (int i : r.routes)
        if (core_set.count(i)) planned.push_back(i);
      if (planned.empty()) continue;
      fewest = std::min(fewest, planned.size());
      auto figs = store.figures(r.id);
      if (!figs) return figs.status();
      std::vector<RouteFigures> kept;
      for (auto& f : *figs)
        if (core_set.count(f.route_index)) kept.push_back(std::move(f));
      restricted.push_back(score_run(kept, planned).success_rate * 100);
    }
    if (note.empty() && fewest < core_set.size())
      note = fmt::format("a run planned only {} of the {} core routes", fewest, core_set.size());
  }
  SeedStat rs = seed_stat(restricted);
  t.rows.push_back({false,
                    {"b2d220 restricted to the 44 core routes", "criticvla (sim)", mean_pm(rs, 1), std::to_string(rs.n),
                     reads(main, "criticvla") + (note.empty() ? "" : "; " + note)}});
  double p_core = kNaN, p_full = kNaN;
  if (paper.j.is_object() && paper.j.contains("core_set_proxy") && paper.j["core_set_proxy"].is_object()) {
    const auto& c = paper.j["core_set_proxy"];
    if (c.contains("SR_core44") && c["SR_core44"].is_number()) p_core = c["SR_core44"].get<double>();
    if (c.contains("SR_full220") && c["SR_full220"].is_number()) p_full = c["SR_full220"].get<double>();
    t.rows.push_back({true, {"core44", "CARLA (paper)", num(p_core), "3", "reference"}});
    t.rows.push_back({true, {"b2d220", "CARLA (paper)", num(p_full), "3", "reference"}});
  }
  s.tables.push_back(std::move(t));
  if (core.n && full.n)
    s.notes.push_back(
        fmt::format("core44 − b2d220: ours {} pp, paper {} pp.", num(core.mean - full.mean), num(p_core - p_full)));
  return s;
}

Section gains_section(const Loaded& l) {
  Section s = open_section("scenario-gains", "Per-scenario gains: Stage-1 vs CriticVLA (b2d220)", l);
  const VariantSummary* s1 = l.variant("stage1");
  const VariantSummary* cv = l.variant("criticvla");
  if (!s1 || !cv) {
    if (l.state.found) s.notes.push_back("needs both variants stage1 and criticvla in " + l.state.name + ".");
    return s;
  }
  std::set<std::string> types;
  for (const VariantSummary* v : {s1, cv})
    for (const auto& [name, st] : v->figures)
      if (name.rfind("scenario.", 0) == 0 && name.size() > 22 &&
          name.compare(name.size() - 13, 13, ".success_rate") == 0)
        types.insert(name.substr(9, name.size() - 9 - 13));
  struct Gain {
    std::string type;
    SeedStat a, b;
    double gain;
  };
  std::vector<Gain> gains;
  for (const auto& type : types) {
    Gain g{type, s1->figure("scenario." + type + ".success_rate"), cv->figure("scenario." + type + ".success_rate"),
           kNaN};
    if (g.a.n && g.b.n) g.gain = (g.b.mean - g.a.mean) * 100;
    gains.push_back(g);
  }
  std::stable_sort(gains.begin(), gains.end(), [](const Gain& x, const Gain& y) {
    if (std::isnan(x.gain) != std::isnan(y.gain)) return std::isnan(y.gain);
    return !std::isnan(x.gain) && x.gain > y.gain;
  });
  s.notes.push_back(
      "Success rate per scenario type, mean over seeds; sorted by CriticVLA's gain over Stage-1 "
      "(percentage points). The paper publishes no per-scenario numbers.");
  Table t;
  t.id = "scenario-gains-table";
  t.caption = "Success rate by scenario type (%)";
  t.columns = {"Scenario type", "stage1", "criticvla", "Gain (pp)"};
  BarChart c;
  c.id = "gain-chart";
  c.title = "success rate (%), mean over seeds, by gain";
  c.aria_label = "Per-scenario success rate, Stage-1 vs CriticVLA";
  c.series = {"stage1", "criticvla"};
  for (const auto& g : gains) {
    t.rows.push_back(
        {false,
         {g.type, mean_pm(g.a, 100), mean_pm(g.b, 100), std::isnan(g.gain) ? "-" : fmt::format("{:+.2f}", g.gain)}});
    c.groups.push_back(g.type);
    c.values.push_back({g.a.n ? g.a.mean * 100 : kNaN, g.b.n ? g.b.mean * 100 : kNaN});
  }
  s.tables.push_back(std::move(t));
  if (!gains.empty()) s.charts.push_back(std::move(c));
  return s;
}

Result<Section> theorem_section(Store& store, const Paper& paper) {
  Section s;
  s.id = "theorem";
  s.title = "Theorem check (the paper's appendix)";
  auto a = store.newest_analysis(kTheoremAnalysis);
  if (!a) return a.status();
  if (!*a) {
    s.status = "not run";
    s.notes.push_back("Store one with: criticvla analyze theorem --data D --model M --db F (or --from-json FILE).");
    return s;
  }
  const nlohmann::json& j = (*a)->json;
  if (Status st = check_theorem_json(j); !st) {
    s.status = "stored analysis " + std::to_string((*a)->id) + " is unreadable: " + st.message();
    return s;
  }
  auto str = [&](const char* k) {
    return j.contains(k) && j[k].is_string() ? j[k].get<std::string>() : std::string("-");
  };
  auto cnt = [&](const char* k) {
    return j.contains(k) && j[k].is_number() ? num(j[k].get<double>(), 0) : std::string("-");
  };
  s.notes.push_back(
      fmt::format("Analysis {} stored {}: model {}, data {}; {} training frames with {} actions, "
                  "training action set T of {} actions.",
                  (*a)->id, (*a)->created_utc, str("model"), str("data"), cnt("train_frames"), cnt("train_actions"),
                  cnt("action_set")));
  Table k;
  k.id = "theorem-constants";
  k.caption = "beta, L_Q and L_C on training frames";
  k.columns = {"Quantity", "n", "mean", "median", "p05", "p95", "max", "used in the bound"};
  for (const char* q : {"beta", "L_Q", "L_C"}) {
    const auto& v = j[q];
    k.rows.push_back(
        {false,
         {q, num(v["n"].get<double>(), 0), num(v["mean"].get<double>(), 3), num(v["median"].get<double>(), 3),
          num(v["p05"].get<double>(), 3), num(v["p95"].get<double>(), 3), num(v["max"].get<double>(), 3),
          num(j["bound"][q].get<double>(), 3)}});
  }
  s.tables.push_back(std::move(k));
  Table b;
  b.id = "theorem-beta";
  b.caption = "beta (Assumption 1): ours beside the paper's estimate";
  b.columns = {"beta", "Source", "Value"};
  b.rows.push_back({false, {"mean estimate", "criticvla (sim)", num(j["beta"]["mean"].get<double>(), 3)}});
  if (j.contains("beta_positive_share") && j["beta_positive_share"].is_number())
    b.rows.push_back(
        {false,
         {"share of samples > 0", "criticvla (sim)", num(j["beta_positive_share"].get<double>() * 100, 1) + " %"}});
  double paper_beta = paper.j.is_object() && paper.j.contains("beta_estimate") && paper.j["beta_estimate"].is_number()
                          ? paper.j["beta_estimate"].get<double>()
                          : kNaN;
  if (!std::isnan(paper_beta)) b.rows.push_back({true, {"estimate", "CARLA (paper)", num(paper_beta, 3)}});
  s.tables.push_back(std::move(b));
  const auto& h = j["heldout_summary"];
  const double frames = h["frames"].get<double>();
  auto share = [&](const char* key) {
    return frames > 0 ? num(100 * h[key].get<double>() / frames, 1) : std::string("-");
  };
  Table t;
  t.id = "theorem-heldout";
  t.caption = "Theorem 1's bound on held-out frames (A0 = Stage-1, A1 = C(A0))";
  t.columns = {"Held-out frames", "Bound holds", "Holds (%)", "Q raised", "Q kept", "Q lowered"};
  t.rows.push_back({false,
                    {num(frames, 0), num(h["bound_holds"].get<double>(), 0), share("bound_holds"),
                     num(h["improved"].get<double>(), 0) + " (" + share("improved") + " %)",
                     num(h["same"].get<double>(), 0) + " (" + share("same") + " %)",
                     num(h["worse"].get<double>(), 0) + " (" + share("worse") + " %)"}});
  s.tables.push_back(std::move(t));
  for (const char* q : {"L_Q", "L_C", "beta"}) {
    const auto& hj = j["histograms"][q];
    Histogram hist;
    hist.id = std::string("hist-") + q;
    hist.name = std::string(q) + " (training frames)";
    hist.lo = hj["lo"].get<double>();
    hist.hi = hj["hi"].get<double>();
    for (const auto& c : hj["counts"]) hist.counts.push_back(c.get<int64_t>());
    if (std::string(q) == "beta") {
      hist.markers.push_back({j["bound"]["beta"].get<double>(), "ours " + num(j["bound"]["beta"].get<double>(), 3)});
      if (!std::isnan(paper_beta)) hist.markers.push_back({paper_beta, "paper " + num(paper_beta, 3)});
    } else {
      hist.markers.push_back({j["bound"][q].get<double>(), "bound " + num(j["bound"][q].get<double>(), 3)});
    }
    s.histograms.push_back(std::move(hist));
  }
  return s;
}

// ---- findings ---------------------------------------------------------------------------------

struct SideSpec {
  const char* campaign;
  const char* variant;  // a named variant, or nullptr: the variant at axis_value
  double axis_value;
  const char* paper_table;
  const char* paper_row;
};
struct FindingSpec {
  const char* claim;
  Claim kind;
  SideSpec a, b;
  bool trend;  // also describe the trend along the axis
};

const FindingSpec kFindings[] = {
    {"Refinement beats Stage-1",
     Claim::Above,
     {"b2d220_main", "criticvla", 0, "table2_critic_ablation", "CriticVLA (Full CriticDrive)"},
     {"b2d220_main", "stage1", 0, "table2_critic_ablation", "Stage-1 only"},
     false},
    // Table 2's Full row is b2d220_main's criticvla (see kAblationRows).
    {"The language critic beats the implicit one",
     Claim::Above,
     {"b2d220_main", "criticvla", 0, "table2_critic_ablation", "CriticVLA (Full CriticDrive)"},
     {"b2d220_critic_ablation", "implicit", 0, "table2_critic_ablation", "Implicit critic"},
     false},
    {"Full CriticDrive beats Base",
     Claim::Above,
     {"b2d220_main", "criticvla", 0, "table2_critic_ablation", "CriticVLA (Full CriticDrive)"},
     {"b2d220_critic_ablation", "criticvla_base", 0, "table2_critic_ablation", "CriticVLA (Base CriticDrive)"},
     false},
    {"More critic epochs help",
     Claim::Above,
     {"core44_epochs", nullptr, 13, "table6_critic_epochs_core44", "13"},
     {"core44_epochs", nullptr, 0, "table6_critic_epochs_core44", "0"},
     true},
    {"A second refinement step adds little",
     Claim::Close,
     {"core44_steps", nullptr, 2, "table4_refinement_steps_core44", "2"},
     {"core44_steps", nullptr, 1, "table4_refinement_steps_core44", "1"},
     false},
    {"A third refinement step can hurt",
     Claim::Below,
     {"core44_steps", nullptr, 3, "table4_refinement_steps_core44", "3"},
     {"core44_steps", nullptr, 2, "table4_refinement_steps_core44", "2"},
     false},
    {"Noise on A0 hurts",
     Claim::Below,
     {"core44_noise", nullptr, 1.0, "table5_quality_of_A0_core44", "1.0"},
     {"core44_noise", nullptr, 0, "table5_quality_of_A0_core44", "0.0"},
     false}};

struct Metric {
  const char* name;   // run_figures name
  const char* label;  // display
  double scale;
  const char* paper;  // paper column
};
const Metric kMetrics[] = {{"driving_score", "DS", 1, "DS"}, {"success_rate", "SR (%)", 100, "SR"}};

std::string axis_of(const std::string& campaign) {
  for (const auto& sc : study_campaigns())
    if (campaign == sc.name) return sc.axis;
  return "";
}

std::string side_label(const SideSpec& s) {
  if (s.variant) return s.variant;
  return fmt::format("{} = {}", axis_of(s.campaign),
                     num(s.axis_value, s.axis_value == std::floor(s.axis_value) ? 0 : 1));
}

std::vector<Finding> findings(const std::map<std::string, Loaded>& loaded, const Paper& paper) {
  std::vector<Finding> out;
  for (const auto& spec : kFindings) {
    const Loaded& la = loaded.at(spec.a.campaign);
    const Loaded& lb = loaded.at(spec.b.campaign);
    auto resolve = [](const Loaded& l, const SideSpec& s) {
      return s.variant ? std::string(l.variant(s.variant) ? s.variant : "")
                       : variant_at(l, axis_of(s.campaign), s.axis_value);
    };
    std::string va = resolve(la, spec.a), vb = resolve(lb, spec.b);
    std::string why;
    for (const Loaded* l : {&la, &lb}) {
      if (!why.empty()) break;
      std::string st = l->state.status();
      if (!st.empty()) why = l->state.name + " " + st;
    }
    if (why.empty() && va.empty()) why = "no variant " + side_label(spec.a) + " in " + la.state.name;
    if (why.empty() && vb.empty()) why = "no variant " + side_label(spec.b) + " in " + lb.state.name;
    for (const auto& m : kMetrics) {
      Finding f;
      f.claim = spec.claim;
      f.metric = m.label;
      f.kind = spec.kind;
      f.source = la.state.name == lb.state.name
                     ? la.state.name + ": " + side_label(spec.a) + " vs " + side_label(spec.b)
                     : la.state.name + " " + side_label(spec.a) + " vs " + lb.state.name + " " + side_label(spec.b);
      f.paper_a = paper_value(paper, spec.a.paper_table, spec.a.paper_row, m.paper);
      f.paper_b = paper_value(paper, spec.b.paper_table, spec.b.paper_row, m.paper);
      std::vector<double> a = va.empty() ? std::vector<double>{} : seed_values(la, va, m.name, m.scale);
      std::vector<double> b = vb.empty() ? std::vector<double>{} : seed_values(lb, vb, m.name, m.scale);
      f.a = seed_stat(a);
      f.b = seed_stat(b);
      f.p = welch_p_value(a, b);
      // An incomplete campaign's numbers are shown but not judged.
      f.verdict = why.empty() ? verdict(spec.kind, a, b) : Verdict::NotRun;
      f.note = why;
      if (why.empty() && f.verdict == Verdict::NotRun) f.note = std::string("no results for ") + m.label;
      if (spec.trend && !va.empty()) {
        std::string means, axis = axis_of(spec.a.campaign);
        bool rising = true;
        double prev = kNaN;
        std::vector<std::string> values;
        for (const auto& row : axis_rows(la.runs, la.variants, axis)) {
          SeedStat st = row.variant->figure(m.name);
          double x = st.n ? st.mean * m.scale : kNaN;
          rising = rising && !std::isnan(x) && (std::isnan(prev) || x > prev);
          prev = x;
          means += (means.empty() ? "" : " → ") + num(x);
          values.push_back(row.value);
        }
        std::string at;
        for (const auto& v : values) at += (at.empty() ? "" : " / ") + v;
        std::string trend =
            "trend over " + at + ": " + means + (rising ? ", rising at every step" : ", not rising at every step");
        f.note = f.note.empty() ? trend : f.note + "; " + trend;
      }
      out.push_back(std::move(f));
    }
  }
  return out;
}

// ---- rendering --------------------------------------------------------------------------------

const char* verdict_class(Verdict v) {
  switch (v) {
    case Verdict::Holds:
      return "holds";
    case Verdict::DoesNotHold:
      return "fails";
    case Verdict::Inconclusive:
      return "unclear";
    case Verdict::NotRun:
      return "notrun";
  }
  return "notrun";
}

std::string table_html(const Table& t) {
  std::string b =
      "<h3>" + html_escape(t.caption) + "</h3><div class=\"wrap\"><table id=\"" + html_escape(t.id) + "\"><thead><tr>";
  for (const auto& c : t.columns) b += "<th>" + html_escape(c) + "</th>";
  b += "</tr></thead><tbody>";
  for (const auto& r : t.rows) {
    b += r.paper ? "<tr class=\"ref\">" : "<tr class=\"ours\">";
    for (const auto& c : r.cells) b += "<td>" + html_escape(c) + "</td>";
    b += "</tr>";
  }
  if (t.rows.empty())
    b += fmt::format("<tr><td colspan=\"{}\">no rows</td></tr>", std::max<size_t>(1, t.columns.size()));
  return b + "</tbody></table></div>";
}

std::string histogram_svg(const Histogram& h) {
  const int L = 50, T = 24, W = 400, Hh = 120;
  int64_t top = 1;
  for (int64_t c : h.counts) top = std::max(top, c);
  const double n = std::max<size_t>(1, h.counts.size());
  std::string s = fmt::format(
      "<svg id=\"{}\" class=\"histogram\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {} {}\" width=\"{}\" "
      "height=\"{}\" role=\"img\" aria-label=\"Histogram of {}\"><text x=\"{}\" y=\"14\" font-size=\"12\">{}</text>"
      "<text x=\"4\" y=\"{}\" font-size=\"10\">{}</text><text x=\"4\" y=\"{}\" font-size=\"10\">0</text>",
      html_escape(h.id), L + W + 20, T + Hh + 40, L + W + 20, T + Hh + 40, html_escape(h.name), L, html_escape(h.name),
      T + 8, top, T + Hh);
  for (size_t i = 0; i < h.counts.size(); ++i) {
    double bh = double(Hh) * double(h.counts[i]) / double(top);
    double x = L + W * double(i) / n;
    s += fmt::format(
        "<rect class=\"bin\" x=\"{:.1f}\" y=\"{:.1f}\" width=\"{:.1f}\" height=\"{:.1f}\" fill=\"#1f77b4\">"
        "<title>{} .. {}: {}</title></rect>",
        x, T + Hh - bh, std::max(0.5, W / n - 1), bh, num(h.lo + (h.hi - h.lo) * double(i) / n, 3),
        num(h.lo + (h.hi - h.lo) * double(i + 1) / n, 3), h.counts[i]);
  }
  s += fmt::format("<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"#444\"/>", L, T + Hh, L + W, T + Hh);
  s += fmt::format("<text x=\"{}\" y=\"{}\" font-size=\"10\">{}</text>", L, T + Hh + 14, num(h.lo, 3));
  s += fmt::format("<text x=\"{}\" y=\"{}\" font-size=\"10\" text-anchor=\"end\">{}</text>", L + W, T + Hh + 14,
                   num(h.hi, 3));
  int k = 0;
  for (const auto& m : h.markers) {
    double x = L + W * std::clamp((m.at - h.lo) / (h.hi - h.lo), 0.0, 1.0);
    const char* color = k == 0 ? "#d62728" : "#2ca02c";
    s += fmt::format(
        "<line class=\"marker\" x1=\"{:.1f}\" y1=\"{}\" x2=\"{:.1f}\" y2=\"{}\" stroke=\"{}\" stroke-width=\"2\"{}/>"
        "<text x=\"{:.1f}\" y=\"{}\" font-size=\"10\" fill=\"{}\">{}</text>",
        x, T, x, T + Hh, color, k == 0 ? "" : " stroke-dasharray=\"4 3\"", x + 3, T + Hh + 26 + 10 * k, color,
        html_escape(m.label));
    ++k;
  }
  return s + "</svg>";
}

// Markdown: & < > as entities keep a hostile name inert where the Markdown is rendered; | would
// split a cell.
std::string md(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '&')
      o += "&amp;";
    else if (c == '<')
      o += "&lt;";
    else if (c == '>')
      o += "&gt;";
    else if (c == '|')
      o += "\\|";
    else
      o += c;
  }
  return o;
}

std::string table_markdown(const Table& t) {
  std::string b = "**" + md(t.caption) + "**\n\n|";
  for (const auto& c : t.columns) b += " " + md(c) + " |";
  b += "\n|";
  for (size_t i = 0; i < t.columns.size(); ++i) b += i == 0 ? " :-- |" : " --: |";
  b += "\n";
  for (const auto& r : t.rows) {
    b += "|";
    for (const auto& c : r.cells) b += " " + md(c) + " |";
    b += "\n";
  }
  if (t.rows.empty()) {
    b += "| no rows |";
    for (size_t i = 1; i < t.columns.size(); ++i) b += " |";
    b += "\n";
  }
  return b + "\n";
}

std::string campaign_status_text(const CampaignState& c) {
  std::string st = c.status();
  return st.empty() ? "complete" : st;
}

}  // namespace

Result<Reproduction> compute_reproduction(Store& store, const ReproductionOptions& opt) {
  Reproduction r;
  Paper paper = read_paper_file(opt.paper_results);
  r.paper_note = paper.note;
  std::map<std::string, Loaded> loaded;
  for (const auto& sc : study_campaigns()) {
    auto l = load_study(store, sc);
    if (!l) return l.status();
    r.campaigns.push_back(l->state);
    loaded.emplace(sc.name, std::move(*l));
  }
  auto study = [&](const char* name) -> const StudyCampaign& {
    for (const auto& sc : study_campaigns())
      if (std::string(sc.name) == name) return sc;
    return study_campaigns().front();  // not reached: every name below is in the table
  };
  const Loaded& main = loaded.at("b2d220_main");
  r.sections.push_back(main_section(main, paper));
  r.sections.push_back(ablation_section(loaded.at("b2d220_critic_ablation"), main, paper));
  for (const auto& spec : kAxisSections)
    r.sections.push_back(axis_section(spec, study(spec.campaign), loaded.at(spec.campaign), paper));
  auto proxy = core_proxy_section(store, main, loaded.at("core44_steps"), paper, opt.core_indices);
  if (!proxy) return proxy.status();
  r.sections.push_back(std::move(*proxy));
  r.sections.push_back(gains_section(main));
  auto theorem = theorem_section(store, paper);
  if (!theorem) return theorem.status();
  r.sections.push_back(std::move(*theorem));
  r.findings = findings(loaded, paper);
  return r;
}

std::string reproduction_html(const Reproduction& r) {
  std::string b =
      "<p><a href=\"index.html\">All campaigns</a></p><h1>Reproduction of the CriticVLA paper</h1>"
      "<p>The paper's experimental section rebuilt from the study's campaigns in this database "
      "(campaigns/*.toml), each table beside the paper's published numbers: rows &quot;CARLA (paper)&quot; "
      "were measured in CARLA 0.9.15, ours (&quot;criticvla (sim)&quot;) in this project's SUMO/Box2D simulator, "
      "so the comparison is of shape and direction, not of absolute values.</p>";
  if (!r.paper_note.empty()) b += "<p>" + html_escape(r.paper_note) + "</p>";
  b += "<h2>Study campaigns</h2><div class=\"wrap\"><table id=\"study-campaigns\"><thead><tr><th>Campaign</th>"
       "<th>Reproduces</th><th>Id</th><th>Started</th><th>Runs</th><th>Routes</th><th>Status</th></tr></thead><tbody>";
  for (size_t i = 0; i < r.campaigns.size(); ++i) {
    const CampaignState& c = r.campaigns[i];
    std::string st = c.status();
    b += fmt::format(
        "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
        c.found ? fmt::format("<a href=\"campaign-{}.html\">{}</a>", c.id, html_escape(c.name)) : html_escape(c.name),
        html_escape(i < study_campaigns().size() ? study_campaigns()[i].table : ""),
        c.found ? std::to_string(c.id) : "-", html_escape(c.found ? c.started : "-"), c.runs,
        c.found ? fmt::format("{} of {}", c.routes_done, c.routes_planned) : "-",
        st.empty() ? "complete" : "<span class=\"inc\">" + html_escape(st) + "</span>");
  }
  b += "</tbody></table></div>";
  b += "<h2 id=\"findings-heading\">Findings</h2><p id=\"verdict-rule\">Verdict rule: " + html_escape(kVerdictRule) +
       "</p><ul id=\"findings\">";
  for (const auto& f : r.findings)
    b += fmt::format("<li class=\"finding\"><span class=\"{}\">{}</span> — {}</li>", verdict_class(f.verdict),
                     html_escape(verdict_text(f.verdict)), html_escape(f.evidence()));
  b += "</ul>";
  for (const auto& s : r.sections) {
    b += "<section id=\"" + html_escape(s.id) + "\"><h2>" + html_escape(s.title) + "</h2>";
    if (!s.campaign.empty()) b += "<p>Campaign: " + html_escape(s.campaign) + "</p>";
    if (!s.status.empty()) b += "<p class=\"inc status\">" + html_escape(s.status) + "</p>";
    for (const auto& n : s.notes) b += "<p>" + html_escape(n) + "</p>";
    for (const auto& t : s.tables) b += table_html(t);
    for (const auto& c : s.charts) b += "<div class=\"wrap\">" + bar_chart(c) + "</div>";
    for (const auto& h : s.histograms) b += "<div class=\"wrap\">" + histogram_svg(h) + "</div>";
    b += "</section>";
  }
  return b;
}

std::string reproduction_markdown(const Reproduction& r) {
  std::string b =
      "## Reproduction of the CriticVLA paper\n\n"
      "Generated by `criticvla report reproduction --db F --markdown` (the same numbers as the "
      "report's reproduction.html). Rows \"CARLA (paper)\" are the paper's, measured in CARLA 0.9.15; "
      "ours are \"criticvla (sim)\".\n\n";
  if (!r.paper_note.empty()) b += md(r.paper_note) + "\n\n";
  b += "| Campaign | Reproduces | Runs | Routes | Status |\n| :-- | :-- | --: | --: | :-- |\n";
  for (size_t i = 0; i < r.campaigns.size(); ++i) {
    const CampaignState& c = r.campaigns[i];
    b += fmt::format(
        "| {} | {} | {} | {} | {} |\n", md(c.name), md(i < study_campaigns().size() ? study_campaigns()[i].table : ""),
        c.runs, c.found ? fmt::format("{} of {}", c.routes_done, c.routes_planned) : "-", md(campaign_status_text(c)));
  }
  b += "\n### Findings\n\n" + md(std::string("Verdict rule: ") + kVerdictRule) + "\n\n";
  for (const auto& f : r.findings) b += "- **" + md(verdict_text(f.verdict)) + "** — " + md(f.evidence()) + "\n";
  for (const auto& s : r.sections) {
    b += "\n### " + md(s.title) + "\n\n";
    if (!s.campaign.empty()) b += "Campaign: " + md(s.campaign) + "\n\n";
    if (!s.status.empty()) b += "_" + md(s.status) + "_\n\n";
    for (const auto& n : s.notes) b += md(n) + "\n\n";
    for (const auto& t : s.tables) b += table_markdown(t);
  }
  return b;
}

std::string reproduction_text(const Reproduction& r) {
  std::string b;
  for (const auto& c : r.campaigns) b += fmt::format("campaign {}: {}\n", c.name, campaign_status_text(c));
  for (const auto& f : r.findings) b += f.line() + "\n";
  return b;
}

}  // namespace cvla::web
