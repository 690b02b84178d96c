// The reproduction page (web/reproduction.h): a store holding hand-made study campaigns
// (tests/results/records.h) and a small paper file; every table's numbers, the verdict rule on
// each side of each boundary, "not run" / "incomplete", the page and its link, the Markdown twin,
// the stored theorem analysis (put through the Store and through `analyze theorem --from-json`),
// and escaping.
#include "web/reproduction.h"

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "tests/cli_run.h"
#include <sqlite3.h>
#include <sys/wait.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>

#include "results/store.h"
#include "tests/results/records.h"
#include "tests/results/theorem_report.h"
#include "web/site.h"

namespace cvla {
namespace {

using testing::Rec;
using testing::TempDir;
using web::Claim;
using web::Verdict;
namespace fs = std::filesystem;

using testing::Ran;
using testing::run_cmd;
using testing::slurp;

std::string q(const std::string& s) { return "'" + s + "'"; }

bool has(const std::string& hay, const std::string& needle) { return hay.find(needle) != std::string::npos; }

// ---- the verdict rule -------------------------------------------------------------------------

std::vector<double> alternating(int n, double lo, double hi, double offset = 0) {
  std::vector<double> v;
  for (int i = 0; i < n; ++i) v.push_back((i % 2 ? hi : lo) + offset);
  return v;
}

TEST(Reproduction, VerdictNotRunAndOneSeed) {
  EXPECT_EQ(web::verdict(Claim::Above, {}, {1, 2, 3}), Verdict::NotRun);
  EXPECT_EQ(web::verdict(Claim::Below, {1, 2, 3}, {}), Verdict::NotRun);
  EXPECT_EQ(web::verdict(Claim::Close, {}, {}), Verdict::NotRun);
  EXPECT_EQ(web::verdict(Claim::Above, {kNaN, kNaN}, {1, 2}), Verdict::NotRun) << "NaN values are no values";
  EXPECT_EQ(web::verdict(Claim::Above, {100}, {1, 2, 3}), Verdict::Inconclusive) << "one seed: no spread";
  EXPECT_EQ(web::verdict(Claim::Close, {1, 2, 3}, {2}), Verdict::Inconclusive);
}

TEST(Reproduction, VerdictAboveAndBelowOnEachSideOfTheSpread) {
  // n = 3, std 1 on both sides: clearly apart, and the mirror.
  EXPECT_EQ(web::verdict(Claim::Above, {10, 11, 12}, {1, 2, 3}), Verdict::Holds);
  EXPECT_EQ(web::verdict(Claim::Above, {1, 2, 3}, {10, 11, 12}), Verdict::DoesNotHold);
  EXPECT_EQ(web::verdict(Claim::Below, {1, 2, 3}, {10, 11, 12}), Verdict::Holds);
  EXPECT_EQ(web::verdict(Claim::Below, {10, 11, 12}, {1, 2, 3}), Verdict::DoesNotHold);
  // Within the spread (0.9 < 1): inconclusive both ways.
  EXPECT_EQ(web::verdict(Claim::Above, {10, 11, 12}, {9.1, 10.1, 11.1}), Verdict::Inconclusive);
  EXPECT_EQ(web::verdict(Claim::Below, {9.1, 10.1, 11.1}, {10, 11, 12}), Verdict::Inconclusive);
  // Beyond the spread (1.2 > 1) but Welch p ~ 0.2: still inconclusive.
  EXPECT_GT(web::welch_p_value({10, 11, 12}, {8.8, 9.8, 10.8}), 0.05);
  EXPECT_EQ(web::verdict(Claim::Above, {10, 11, 12}, {8.8, 9.8, 10.8}), Verdict::Inconclusive);
  // 50 seeds, std 1.0102 on both sides: a difference of 1.02 is beyond the spread and p is tiny;
  // 1.00 is within it although p < 0.05.
  std::vector<double> b = alternating(50, 0, 2);
  EXPECT_EQ(web::verdict(Claim::Above, alternating(50, 0, 2, 1.02), b), Verdict::Holds);
  EXPECT_EQ(web::verdict(Claim::Below, b, alternating(50, 0, 2, 1.02)), Verdict::Holds);
  EXPECT_LT(web::welch_p_value(alternating(50, 0, 2, 1.00), b), 0.05);
  EXPECT_EQ(web::verdict(Claim::Above, alternating(50, 0, 2, 1.00), b), Verdict::Inconclusive);
  EXPECT_EQ(web::verdict(Claim::Above, alternating(50, 0, 2, -1.02), b), Verdict::DoesNotHold);
  EXPECT_EQ(web::verdict(Claim::Above, alternating(50, 0, 2, -1.00), b), Verdict::Inconclusive);
  // No spread at all: any difference is clear, none is not.
  EXPECT_EQ(web::verdict(Claim::Above, {2, 2}, {1, 1}), Verdict::Holds);
  EXPECT_EQ(web::verdict(Claim::Above, {1, 1}, {1, 1}), Verdict::Inconclusive);
}

TEST(Reproduction, VerdictCloseOnEachSideOfTheSpread) {
  EXPECT_EQ(web::verdict(Claim::Close, {10, 11, 12}, {10.5, 11.5, 12.5}), Verdict::Holds);
  EXPECT_EQ(web::verdict(Claim::Close, {10, 11, 12}, {11, 12, 13}), Verdict::Holds) << "exactly the spread";
  EXPECT_EQ(web::verdict(Claim::Close, {10, 11, 12}, {11.5, 12.5, 13.5}), Verdict::Inconclusive)
      << "beyond the spread, not clear";
  EXPECT_EQ(web::verdict(Claim::Close, {10, 11, 12}, {20, 21, 22}), Verdict::DoesNotHold);
  EXPECT_EQ(web::verdict(Claim::Close, {20, 21, 22}, {10, 11, 12}), Verdict::DoesNotHold);
  EXPECT_EQ(web::verdict(Claim::Close, {1, 1}, {1, 1}), Verdict::Holds);
  EXPECT_STREQ(web::verdict_text(Verdict::Inconclusive), "inconclusive at this seed spread");
  EXPECT_STREQ(web::verdict_text(Verdict::DoesNotHold), "does not hold");
}

// ---- a study store ----------------------------------------------------------------------------

const double kMissing = -1;  // no result for this route

std::string type_of(const std::string& suite, int route) {
  if (suite == "core44") return route == 0 ? "Accident" : "ParkingCutIn";
  switch (route) {
    case 2:
      return "Accident";
    case 4:
      return "ParkingCutIn";
    case 5:
      return "HardBreakRoute";
    default:
      return "ControlLoss";
  }
}

struct VariantRuns {
  std::string name;
  nlohmann::json settings;              // the variant's settings (agent.* keys -> text)
  std::vector<std::vector<double>> rc;  // per seed, per route: RC (100 = success), kMissing
};

int64_t add_campaign(Store& s, const std::string& name, const std::string& suite, const std::vector<int>& routes,
                     const std::vector<VariantRuns>& variants) {
  CampaignInfo c;
  c.name = name;
  c.code_version = "test";
  c.host = "h";
  c.tags = {"study"};
  c.started = "2026-12-01T00:00:00Z";
  auto cid = s.create_campaign(c);
  EXPECT_TRUE(cid) << cid.message();
  for (const auto& v : variants)
    for (size_t seed = 0; seed < v.rc.size(); ++seed) {
      RunInfo r;
      r.campaign_id = *cid;
      r.variant = v.name;
      r.variant_config = {{"agent", "criticvla"}, {"settings", v.settings}};
      r.config_hash = "0123456789abcdef";
      r.seed = seed;
      r.suite = suite;
      r.routes = routes;
      auto rid = s.add_run(r);
      EXPECT_TRUE(rid) << rid.message();
      for (size_t k = 0; k < routes.size(); ++k) {
        if (v.rc[seed][k] == kMissing) continue;
        Rec rec;
        rec.route = routes[k];
        rec.type = type_of(suite, routes[k]);
        rec.rc = v.rc[seed][k];
        auto ok = s.put_result(*rid, routes[k], testing::record(rec), 1);
        EXPECT_TRUE(ok) << ok.message();
      }
    }
  EXPECT_TRUE(s.finish_campaign(*cid));
  return *cid;
}

nlohmann::json steps(int k) { return {{"agent.steps", std::to_string(k)}}; }

// Numbers (DS = mean RC over the routes; SR = share of RC 100):
//   b2d220_main, routes 2 4 5 6: stage1 DS 55 55 70 (60.00 ± 8.66), SR 25 25 50 (33.33 ± 14.43);
//     criticvla DS 85 (85.00 ± 0.00), SR 75 (75.00 ± 0.00) in every seed; cruise one seed DS 40.
//   b2d220_critic_ablation (Table 2's implicit and Base rows; Stage-1 and Full are b2d220_main's),
//     routes 2 4 5 6: implicit DS 100 SR 100 (± 0), criticvla_base DS 85 85 100 (90.00 ± 8.66).
//   core44_steps, routes 0 1 (route 0 always succeeds): DS 70 / 86 / 86.5 / 81 (± 0 / 1 / 1 / 1),
//     SR 50 everywhere.
//   core44_noise, route 0: sigma 0 DS 82 ± 2, 0.5 DS 70 ± 0, 1 one seed DS 50.
//   core44_epochs: epoch 13 lacks a result (incomplete: 3 of 4 routes).
void fill_study(Store& s) {
  add_campaign(s, "b2d220_main", "b2d220", {2, 4, 5, 6},
               {{"cruise", nlohmann::json::object(), {{40, 40, 40, 40}}},
                {"stage1", nlohmann::json::object(), {{100, 40, 40, 40}, {100, 40, 40, 40}, {100, 100, 40, 40}}},
                {"criticvla", steps(1), {{100, 100, 100, 40}, {100, 100, 100, 40}, {100, 100, 100, 40}}}});
  add_campaign(
      s, "b2d220_critic_ablation", "b2d220", {2, 4, 5, 6},
      {{"implicit", {{"agent.mode", "implicit"}}, {{100, 100, 100, 100}, {100, 100, 100, 100}, {100, 100, 100, 100}}},
       {"criticvla_base",
        {{"agent.model", "models/criticvla_base.ckpt"}},
        {{100, 100, 100, 40}, {100, 100, 100, 40}, {100, 100, 100, 100}}}});
  add_campaign(s, "core44_steps", "core44", {0, 1},
               {{"steps=0", steps(0), {{100, 40}, {100, 40}, {100, 40}}},
                {"steps=1", steps(1), {{100, 70}, {100, 72}, {100, 74}}},
                {"steps=2", steps(2), {{100, 71}, {100, 73}, {100, 75}}},
                {"steps=3", steps(3), {{100, 60}, {100, 62}, {100, 64}}}});
  add_campaign(s, "core44_noise", "core44", {0},
               {{"noise=0", {{"agent.noise", "0"}}, {{80}, {82}, {84}}},
                {"noise=0.5", {{"agent.noise", "0.5"}}, {{70}, {70}, {70}}},
                {"noise=1", {{"agent.noise", "1"}}, {{50}}}});
  add_campaign(s, "core44_epochs", "core44", {0, 1},
               {{"checkpoint_epoch=0", {{"agent.checkpoint_epoch", "0"}}, {{40, 100}}},
                {"checkpoint_epoch=13", {{"agent.checkpoint_epoch", "13"}}, {{100, kMissing}}}});
}

// The paper file: the layout of paper_results.json, a few rows each.
std::string write_paper(const TempDir& t) {
  nlohmann::json p = {
      {"table1_main",
       {{"columns", {"method", "modality", "venue", "DS", "SR", "Efficiency", "Comfortness"}},
        {"rows",
         {{"SimLingo", "C", "CVPR'25", 85.07, 67.27, 259.23, 33.67},
          {"CriticVLA", "C", "-", 88.02, 73.33, 269.24, 36.45}}},
        {"criticvla_pm", {{"DS", 0.17}, {"SR", 0.27}, {"Efficiency", 2.59}, {"Comfortness", 0.50}}}}},
      {"table3_multi_ability",
       {{"columns", {"method", "Merging", "Overtaking", "Emergency_Brake", "Give_Way", "Traffic_Signs", "Mean"}},
        {"rows", {{"CriticVLA", 61.28, 76.30, 88.33, 50.00, 81.06, 71.39}}},
        {"criticvla_pm",
         {{"Merging", 1.30},
          {"Overtaking", 1.28},
          {"Emergency_Brake", 0.0},
          {"Give_Way", 0.0},
          {"Traffic_Signs", 0.91},
          {"Mean", 0.26}}}}},
      {"table2_critic_ablation",
       {{"columns", {"variant", "DS", "DS_pm", "SR", "SR_pm"}},
        {"rows",
         {{"Stage-1 only", 87.48, 0.72, 70.6, 1.45},
          {"Implicit critic", 87.49, 0.54, 71.06, 0.53},
          {"CriticVLA (Base CriticDrive)", 87.97, 0.29, 72.27, 0.46},
          {"CriticVLA (Full CriticDrive)", 88.02, 0.17, 73.33, 0.27}}}}},
      {"table4_refinement_steps_core44",
       {{"columns", {"steps", "DS", "SR"}},
        {"rows", {{0, 82.58, 61.36}, {1, 88.24, 72.73}, {2, 88.75, 75.00}, {3, 88.13, 70.45}}}}},
      {"table5_quality_of_A0_core44",
       {{"columns", {"sigma", "DS", "SR"}}, {"rows", {{1.0, 85.18, 62.79}, {0.5, 86.57, 70.45}, {0.0, 88.24, 72.73}}}}},
      {"table6_critic_epochs_core44",
       {{"columns", {"epochs", "DS", "SR"}},
        {"rows", {{0, 82.58, 61.36}, {5, 84.04, 65.91}, {9, 86.43, 70.45}, {13, 88.24, 72.73}}}}},
      {"core_set_proxy", {{"SR_core44", 72.73}, {"SR_full220", 73.33}}},
      {"beta_estimate", 0.1}};
  std::string path = t.file("paper.json");
  std::ofstream(path) << p.dump(1);
  return path;
}

std::string study_db(const TempDir& t) {
  std::string db = t.file("study.db");
  auto s = Store::open(db, Store::Mode::ReadWrite);
  EXPECT_TRUE(s) << s.message();
  fill_study(**s);
  return db;
}

web::ReproductionOptions options(const TempDir& t) {
  web::ReproductionOptions o;
  o.paper_results = write_paper(t);
  o.core_indices = {2, 6, 10};  // route 10 is not planned by the test's runs
  return o;
}

const web::Section& section(const web::Reproduction& r, const std::string& id) {
  for (const auto& s : r.sections)
    if (s.id == id) return s;
  ADD_FAILURE() << "no section " << id;
  static web::Section none;
  return none;
}

const web::Table& table(const web::Section& s, const std::string& id) {
  for (const auto& t : s.tables)
    if (t.id == id) return t;
  ADD_FAILURE() << "no table " << id << " in " << s.id;
  static web::Table none;
  return none;
}

// The row whose first cell is `label` (ours, or the paper's with paper = true).
std::vector<std::string> row(const web::Table& t, const std::string& label, bool paper = false) {
  for (const auto& r : t.rows)
    if (r.paper == paper && !r.cells.empty() && r.cells[0] == label) return r.cells;
  ADD_FAILURE() << "no row " << label << " in " << t.id;
  return std::vector<std::string>(12, "");
}

const web::Finding& finding(const web::Reproduction& r, const std::string& claim, const std::string& metric) {
  for (const auto& f : r.findings)
    if (f.claim == claim && f.metric == metric) return f;
  ADD_FAILURE() << "no finding " << claim << " / " << metric;
  static web::Finding none;
  return none;
}

web::Reproduction computed(const TempDir& t, const std::string& db) {
  auto s = Store::open(db, Store::Mode::ReadOnly);
  EXPECT_TRUE(s) << s.message();
  auto r = web::compute_reproduction(**s, options(t));
  EXPECT_TRUE(r) << r.message();
  return r ? *r : web::Reproduction();
}

TEST(Reproduction, StudyNamesAreThoseOfTheShippedSpecs) {
  ASSERT_EQ(web::study_campaigns().size(), 5u);
  for (const auto& sc : web::study_campaigns()) {
    std::string spec = slurp(fmt::format("{}/campaigns/{}.toml", CVLA_SOURCE_DIR, sc.name));
    ASSERT_FALSE(spec.empty()) << sc.name;
    EXPECT_TRUE(has(spec, fmt::format("name = \"{}\"", sc.name))) << sc.name;
    std::string axis = sc.axis;
    if (axis.empty()) {
      EXPECT_TRUE(has(spec, "[[variant]]")) << sc.name;
    } else {
      ASSERT_EQ(axis.rfind("agent.", 0), 0u);
      EXPECT_TRUE(std::regex_search(spec, std::regex("\\[sweep\\]\\s*\\n" + axis.substr(6) + " = \\[")))
          << sc.name << " sweeps " << axis;
    }
  }
  // The named variants the page reads (Tables 1-3, the findings, the per-scenario gains).
  std::string main = slurp(fmt::format("{}/campaigns/b2d220_main.toml", CVLA_SOURCE_DIR));
  for (const char* v : {"cruise", "expert", "stage1", "criticvla"})
    EXPECT_TRUE(has(main, fmt::format("name = \"{}\"", v))) << v;
  std::string ablation = slurp(fmt::format("{}/campaigns/b2d220_critic_ablation.toml", CVLA_SOURCE_DIR));
  for (const char* v : {"implicit", "criticvla_base"}) EXPECT_TRUE(has(ablation, fmt::format("name = \"{}\"", v))) << v;
}

TEST(Reproduction, TablesFromTheStudyCampaigns) {
  TempDir t;
  web::Reproduction r = computed(t, study_db(t));
  ASSERT_EQ(r.campaigns.size(), 5u);
  EXPECT_EQ(r.campaigns[0].status(), "");
  EXPECT_EQ(r.campaigns[4].status(), "incomplete: 3 of 4 routes");
  EXPECT_EQ(r.paper_note, "");

  const auto& main = section(r, "main");
  EXPECT_EQ(main.status, "");
  const auto& t1 = table(main, "table1");
  auto s1 = row(t1, "stage1"), cv = row(t1, "criticvla");
  EXPECT_EQ(s1[2], "60.00 ± 8.66");
  EXPECT_EQ(s1[3], "33.33 ± 14.43");
  EXPECT_EQ(s1[4], "95.00 ± 0.00") << "efficiency: the min-speed mean of every route";
  EXPECT_EQ(s1[6], "3");
  EXPECT_EQ(cv[2], "85.00 ± 0.00");
  EXPECT_EQ(cv[3], "75.00 ± 0.00");
  EXPECT_EQ(cv[7], "complete");
  EXPECT_EQ(row(t1, "cruise")[2], "40.00 ± 0.00");
  auto paper_cv = row(t1, "CriticVLA", true);
  EXPECT_EQ(paper_cv[1], "CARLA (paper)");
  EXPECT_EQ(paper_cv[2], "88.02 ± 0.17");
  EXPECT_EQ(paper_cv[3], "73.33 ± 0.27");
  EXPECT_EQ(row(t1, "SimLingo", true)[2], "85.07") << "no spread printed for the baselines";

  const auto& t3 = table(main, "table3");
  EXPECT_EQ(t3.columns[4], "Emergency Brake");
  auto cv3 = row(t3, "criticvla");
  EXPECT_EQ(cv3.size(), 9u);
  EXPECT_EQ(row(t3, "CriticVLA", true)[2], "61.28 ± 1.30");

  const auto& ablation = section(r, "critic-ablation");
  EXPECT_EQ(ablation.status, "");
  const auto& t2 = table(ablation, "table2");
  ASSERT_GE(t2.rows.size(), 4u);
  EXPECT_EQ(t2.rows[0].cells[0], "stage1 (Stage-1 only)") << "in the paper's row order";
  EXPECT_EQ(t2.rows[0].cells[1], "b2d220_main");
  EXPECT_EQ(t2.rows[0].cells[3], "60.00 ± 8.66");
  EXPECT_EQ(row(t2, "implicit (Implicit critic)")[1], "b2d220_critic_ablation");
  EXPECT_EQ(row(t2, "implicit (Implicit critic)")[3], "100.00 ± 0.00");
  EXPECT_EQ(row(t2, "criticvla_base (CriticVLA (Base CriticDrive))")[3], "90.00 ± 8.66");
  EXPECT_EQ(t2.rows[3].cells[0], "criticvla (CriticVLA (Full CriticDrive))");
  EXPECT_EQ(t2.rows[3].cells[4], "75.00 ± 0.00");
  EXPECT_EQ(row(t2, "Stage-1 only", true)[3], "87.48 ± 0.72");
  EXPECT_EQ(row(t2, "Stage-1 only", true)[4], "70.60 ± 1.45");

  const auto& t4 = table(section(r, "refinement-steps"), "table4");
  ASSERT_GE(t4.rows.size(), 8u);
  EXPECT_EQ(t4.rows[0].cells[0], "0") << "ordered by the axis value";
  EXPECT_EQ(row(t4, "0")[3], "70.00 ± 0.00");
  EXPECT_EQ(row(t4, "1")[3], "86.00 ± 1.00");
  EXPECT_EQ(row(t4, "2")[3], "86.50 ± 1.00");
  EXPECT_EQ(row(t4, "3")[3], "81.00 ± 1.00");
  EXPECT_EQ(row(t4, "3")[4], "50.00 ± 0.00");
  EXPECT_EQ(row(t4, "2", true)[4], "75.00");

  const auto& t5 = table(section(r, "noise"), "table5");
  EXPECT_EQ(row(t5, "0")[3], "82.00 ± 2.00");
  EXPECT_EQ(row(t5, "1")[5], "1") << "one seed";
  std::vector<std::string> paper_order;
  for (const auto& x : t5.rows)
    if (x.paper) paper_order.push_back(x.cells[0]);
  EXPECT_EQ(paper_order, (std::vector<std::string>{"0.0", "0.5", "1.0"})) << "sorted like ours";

  const auto& epochs = section(r, "critic-epochs");
  EXPECT_EQ(epochs.status, "incomplete: 3 of 4 routes");
  EXPECT_EQ(row(table(epochs, "table6"), "13")[6], "incomplete (1 of 1 runs)");

  const auto& proxy = table(section(r, "core-proxy"), "core-proxy-table");
  EXPECT_EQ(row(proxy, "core44")[2], "50.00 ± 0.00");
  EXPECT_EQ(row(proxy, "b2d220")[2], "75.00 ± 0.00");
  // Restricted to the core routes 2 (a success) and 6 (a failure) in every seed.
  auto restricted = row(proxy, "b2d220 restricted to the 44 core routes");
  EXPECT_EQ(restricted[2], "50.00 ± 0.00");
  EXPECT_TRUE(has(restricted[4], "planned only 2 of the 3 core routes")) << restricted[4];
  EXPECT_EQ(row(proxy, "core44", true)[2], "72.73");
  EXPECT_EQ(row(proxy, "b2d220", true)[2], "73.33");
  EXPECT_TRUE(has(section(r, "core-proxy").notes.at(0), "ours -25.00 pp, paper -0.60 pp"));

  const auto& gains = section(r, "scenario-gains");
  const auto& g = table(gains, "scenario-gains-table");
  ASSERT_EQ(g.rows.size(), 4u);
  EXPECT_EQ(g.rows[0].cells, (std::vector<std::string>{"HardBreakRoute", "0.00 ± 0.00", "100.00 ± 0.00", "+100.00"}));
  EXPECT_EQ(g.rows[1].cells[0], "ParkingCutIn");
  EXPECT_EQ(g.rows[1].cells[3], "+66.67");
  EXPECT_EQ(g.rows[2].cells[0], "Accident") << "equal gains in name order";
  EXPECT_EQ(g.rows[2].cells[3], "+0.00");
  EXPECT_EQ(g.rows[3].cells[0], "ControlLoss");
  EXPECT_EQ(g.rows[3].cells[1], "0.00 ± 0.00");
  ASSERT_EQ(gains.charts.size(), 1u);
  EXPECT_EQ(gains.charts[0].groups[0], "HardBreakRoute") << "the chart in the table's order";

  EXPECT_EQ(section(r, "theorem").status, "not run");
}

TEST(Reproduction, FindingsHaveVerdictsWithTheirNumbers) {
  TempDir t;
  web::Reproduction r = computed(t, study_db(t));
  ASSERT_EQ(r.findings.size(), 14u) << "seven findings, DS and SR each";
  const auto& ds = finding(r, "Refinement beats Stage-1", "DS");
  EXPECT_EQ(ds.verdict, Verdict::Holds);
  EXPECT_NEAR(ds.a.mean, 85, 1e-9);
  EXPECT_NEAR(ds.b.mean, 60, 1e-9);
  EXPECT_NEAR(ds.paper_a, 88.02, 1e-9);
  EXPECT_NEAR(ds.paper_b, 87.48, 1e-9);
  EXPECT_EQ(ds.line(),
            "Refinement beats Stage-1 — DS, b2d220_main: criticvla vs stage1: 85.00 ± 0.00 vs 60.00 ± 8.66 (n 3 / 3), "
            "Welch p = " +
                fmt::format("{:.3f}", ds.p) + "; paper 88.02 vs 87.48 — holds");
  EXPECT_LT(ds.p, 0.05);
  EXPECT_EQ(finding(r, "Refinement beats Stage-1", "SR (%)").verdict, Verdict::Holds);
  const auto& language = finding(r, "The language critic beats the implicit one", "DS");
  EXPECT_EQ(language.verdict, Verdict::DoesNotHold);
  EXPECT_EQ(language.source, "b2d220_main criticvla vs b2d220_critic_ablation implicit");
  EXPECT_NEAR(language.paper_b, 87.49, 1e-9);
  EXPECT_EQ(finding(r, "The language critic beats the implicit one", "SR (%)").verdict, Verdict::DoesNotHold);
  EXPECT_EQ(finding(r, "Full CriticDrive beats Base", "DS").verdict, Verdict::Inconclusive) << "85 vs 90 ± 8.66";
  EXPECT_NEAR(finding(r, "Full CriticDrive beats Base", "SR (%)").paper_b, 72.27, 1e-9);
  const auto& epochs = finding(r, "More critic epochs help", "DS");
  EXPECT_EQ(epochs.verdict, Verdict::NotRun);
  EXPECT_TRUE(has(epochs.note, "core44_epochs incomplete: 3 of 4 routes")) << epochs.note;
  EXPECT_TRUE(has(epochs.note, "trend over 0 / 13: 70.00 → 50.00, not rising at every step")) << epochs.note;
  EXPECT_EQ(finding(r, "A second refinement step adds little", "DS").verdict, Verdict::Holds);
  EXPECT_EQ(finding(r, "A second refinement step adds little", "SR (%)").verdict, Verdict::Holds);
  const auto& third = finding(r, "A third refinement step can hurt", "DS");
  EXPECT_EQ(third.verdict, Verdict::Holds);
  EXPECT_EQ(third.source, "core44_steps: agent.steps = 3 vs agent.steps = 2");
  EXPECT_NEAR(third.paper_a, 88.13, 1e-9);
  EXPECT_EQ(finding(r, "A third refinement step can hurt", "SR (%)").verdict, Verdict::Inconclusive);
  const auto& noise = finding(r, "Noise on A0 hurts", "DS");
  EXPECT_EQ(noise.verdict, Verdict::Inconclusive) << "one seed at sigma 1";
  EXPECT_NEAR(noise.paper_a, 85.18, 1e-9);
  EXPECT_NEAR(noise.paper_b, 88.24, 1e-9);
}

TEST(Reproduction, PageIsWrittenAndLinkedFromTheIndex) {
  TempDir t;
  std::string db = study_db(t);
  std::string out = t.file("site");
  Ran run =
      run_cmd(fmt::format("{} report --db {} --out {} --paper {}", CVLA_BINARY, q(db), q(out), q(write_paper(t))));
  ASSERT_EQ(run.rc, 0) << run.out;
  EXPECT_TRUE(has(slurp(out + "/index.html"), "href=\"reproduction.html\""));
  std::string p = slurp(out + "/reproduction.html");
  for (const char* id : {"table1", "table3", "table2", "table4", "table5", "table6", "core-proxy-table",
                         "scenario-gains-table", "findings", "verdict-rule", "study-campaigns"})
    EXPECT_TRUE(has(p, fmt::format("id=\"{}\"", id))) << id;
  EXPECT_TRUE(has(p, "<svg id=\"gain-chart\"")) << "the per-scenario chart, drawn by the site's bar chart";
  EXPECT_TRUE(has(p, "<rect class=\"bar\""));
  EXPECT_TRUE(has(p, "<tr class=\"ref\"><td>CriticVLA</td><td>CARLA (paper)</td><td>88.02 ± 0.17</td>"));
  EXPECT_TRUE(has(p, "<td>60.00 ± 8.66</td>"));
  EXPECT_TRUE(has(p, "<span class=\"holds\">holds</span> — Refinement beats Stage-1 — DS"));
  EXPECT_TRUE(has(p, "<span class=\"fails\">does not hold</span> — The language critic beats the implicit one"));
  EXPECT_TRUE(has(p, "incomplete: 3 of 4 routes"));
  EXPECT_TRUE(has(p, "Welch"));
  EXPECT_TRUE(has(p, "href=\"campaign-1.html\"")) << "study campaigns link to their pages";
  EXPECT_EQ(p.find("<script"), std::string::npos);
  EXPECT_EQ(p.find("http://"), p.find("http://www.w3.org/2000/svg")) << "no external resources";
  // The core44 mapping of the app: the restricted row is computed from the real indices (2 is one).
  EXPECT_TRUE(has(p, "b2d220 restricted to the 44 core routes"));
  EXPECT_TRUE(has(p, "planned only 2 of the 44 core routes")) << "routes 2 and 4 of the test runs are core routes";
}

TEST(Reproduction, AnEmptyStoreSaysNotRunEverywhere) {
  TempDir t;
  std::string db = t.file("empty.db");
  {
    auto s = Store::open(db, Store::Mode::ReadWrite);
    ASSERT_TRUE(s) << s.message();
  }
  std::string out = t.file("site");
  Ran run =
      run_cmd(fmt::format("{} report --db {} --out {} --paper {}", CVLA_BINARY, q(db), q(out), q(write_paper(t))));
  ASSERT_EQ(run.rc, 0) << run.out;
  std::string p = slurp(out + "/reproduction.html");
  ASSERT_FALSE(p.empty());
  web::Reproduction r = computed(t, db);
  for (const auto& s : r.sections) EXPECT_EQ(s.status, "not run") << s.id;
  for (const auto& f : r.findings) EXPECT_EQ(f.verdict, Verdict::NotRun) << f.claim;
  EXPECT_EQ(r.findings[0].note, "b2d220_main not run");
  EXPECT_TRUE(has(p, "<p class=\"inc status\">not run</p>"));
  EXPECT_TRUE(has(p, "88.02 ± 0.17")) << "the paper's rows are shown without ours";
  Ran text = run_cmd(fmt::format("{} report reproduction --db {} --paper {}", CVLA_BINARY, q(db), q(write_paper(t))));
  ASSERT_EQ(text.rc, 0) << text.out;
  EXPECT_TRUE(has(text.out, "campaign b2d220_main: not run\n"));
  EXPECT_EQ(std::count(text.out.begin(), text.out.end(), '\n'), 5 + 14) << text.out;
  // A missing paper file drops the reference rows only.
  auto s = Store::open(db, Store::Mode::ReadOnly);
  web::ReproductionOptions o;
  o.paper_results = t.file("none.json");
  auto nopaper = web::compute_reproduction(**s, o);
  ASSERT_TRUE(nopaper) << nopaper.message();
  EXPECT_TRUE(has(nopaper->paper_note, "reference rows unavailable"));
  for (const auto& sec : nopaper->sections)
    for (const auto& tab : sec.tables)
      for (const auto& x : tab.rows) EXPECT_FALSE(x.paper) << tab.id;
}

TEST(Reproduction, MarkdownComesFromTheSameNumbers) {
  TempDir t;
  std::string db = study_db(t);
  web::Reproduction r = computed(t, db);
  std::string md = web::reproduction_markdown(r);
  EXPECT_TRUE(has(md, "## Reproduction of the CriticVLA paper"));
  EXPECT_TRUE(has(md, "| stage1 | criticvla (sim) | 60.00 ± 8.66 | 33.33 ± 14.43 |"));
  EXPECT_TRUE(has(md, "| CriticVLA | CARLA (paper) | 88.02 ± 0.17 |"));
  EXPECT_TRUE(has(md, "- **holds** — Refinement beats Stage-1 — DS"));
  EXPECT_TRUE(has(md, "_incomplete: 3 of 4 routes_"));
  for (const auto& f : r.findings) EXPECT_TRUE(has(md, f.evidence())) << f.evidence();
  // The command prints the same findings (its core-route mapping is the real one, so compare those).
  Ran cli = run_cmd(
      fmt::format("{} report reproduction --db {} --paper {} --markdown", CVLA_BINARY, q(db), q(write_paper(t))));
  ASSERT_EQ(cli.rc, 0) << cli.out;
  for (const auto& f : r.findings) EXPECT_TRUE(has(cli.out, f.evidence())) << f.evidence();
  EXPECT_TRUE(has(cli.out, "| HardBreakRoute | 0.00 ± 0.00 | 100.00 ± 0.00 | +100.00 |"));
  Ran text = run_cmd(fmt::format("{} report reproduction --db {} --paper {}", CVLA_BINARY, q(db), q(write_paper(t))));
  ASSERT_EQ(text.rc, 0) << text.out;
  for (const auto& f : r.findings) EXPECT_TRUE(has(text.out, f.line() + "\n")) << f.line();
  EXPECT_TRUE(has(text.out, "campaign core44_epochs: incomplete: 3 of 4 routes\n"));
  // Bad input: one line, exit 2.
  Ran bad = run_cmd(fmt::format("{} report reproduction --db {}", CVLA_BINARY, q(t.file("none.db"))));
  EXPECT_EQ(bad.rc, 2);
  EXPECT_EQ(bad.out.rfind("criticvla: ", 0), 0u) << bad.out;
  EXPECT_EQ(std::count(bad.out.begin(), bad.out.end(), '\n'), 1) << bad.out;
}

TEST(Reproduction, ReportKeepsItsCommandLine) {
  TempDir t;
  Ran no_db = run_cmd(fmt::format("{} report --out {}", CVLA_BINARY, q(t.file("o"))));
  EXPECT_EQ(no_db.rc, 2) << no_db.out;
  EXPECT_TRUE(has(no_db.out, "--db is required")) << no_db.out;
  Ran no_out = run_cmd(fmt::format("{} report --db {}", CVLA_BINARY, q(t.file("x.db"))));
  EXPECT_EQ(no_out.rc, 2) << no_out.out;
  EXPECT_TRUE(has(no_out.out, "--out is required")) << no_out.out;
  EXPECT_EQ(run_cmd(fmt::format("{} report --help", CVLA_BINARY)).rc, 0);
  EXPECT_EQ(run_cmd(fmt::format("{} report reproduction --help", CVLA_BINARY)).rc, 0);
}

// ---- the theorem analysis ---------------------------------------------------------------------

TEST(Reproduction, TheStoredTheoremReportIsShownAndPlotted) {
  TempDir t;
  std::string db = study_db(t);
  {
    auto s = Store::open(db, Store::Mode::ReadWrite);
    ASSERT_TRUE(s) << s.message();
    ASSERT_TRUE((*s)->put_analysis({0, "theorem", "old.ckpt", "", testing::theorem_report("old.ckpt")}));
    ASSERT_TRUE((*s)->put_analysis({0, "theorem", "new.ckpt", "", testing::theorem_report("new.ckpt")}));
  }
  web::Reproduction r = computed(t, db);
  const auto& th = section(r, "theorem");
  EXPECT_EQ(th.status, "");
  EXPECT_TRUE(has(th.notes.at(0), "model new.ckpt")) << "the newest";
  auto beta = row(table(th, "theorem-constants"), "beta");
  EXPECT_EQ(beta[1], "326");
  EXPECT_EQ(beta[2], "0.185");
  EXPECT_EQ(row(table(th, "theorem-constants"), "L_C")[7], "1.589");
  EXPECT_EQ(row(table(th, "theorem-beta"), "estimate", true)[2], "0.100");
  auto held = row(table(th, "theorem-heldout"), "300");
  EXPECT_EQ(held[1], "258");
  EXPECT_EQ(held[2], "86.0");
  EXPECT_EQ(held[5], "38 (12.7 %)");
  ASSERT_EQ(th.histograms.size(), 3u);
  EXPECT_EQ(th.histograms[2].markers.size(), 2u) << "ours and the paper's beta";
  std::string p = web::reproduction_html(r);
  for (const char* id : {"hist-L_Q", "hist-L_C", "hist-beta"})
    EXPECT_TRUE(has(p, fmt::format("<svg id=\"{}\"", id))) << id;
  EXPECT_TRUE(has(p, "<rect class=\"bin\""));
  EXPECT_TRUE(has(p, "paper 0.100"));
  // A row that bypassed the store's validation is named, not drawn.
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open(db.c_str(), &raw), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(raw,
                         "INSERT INTO analyses(kind, name, created_utc, json) "
                         "VALUES('theorem', 'x', '2026-01-01T00:00:00Z', '{\"beta\": 1}')",
                         nullptr, nullptr, nullptr),
            SQLITE_OK);
  sqlite3_close(raw);
  web::Reproduction bad = computed(t, db);
  EXPECT_TRUE(has(section(bad, "theorem").status, "is unreadable: field 'beta' is missing or not an object"))
      << section(bad, "theorem").status;
  EXPECT_TRUE(section(bad, "theorem").histograms.empty());
}

TEST(Reproduction, AnalyzeTheoremStoresAReportFromJson) {
  TempDir t;
  std::string db = study_db(t);
  std::string good = t.file("theorem.json");
  std::ofstream(good) << testing::theorem_report("from-cli.ckpt").dump(1);
  Ran ok = run_cmd(fmt::format("{} analyze theorem --from-json {} --db {}", CVLA_BINARY, q(good), q(db)));
  ASSERT_EQ(ok.rc, 0) << ok.out;
  EXPECT_TRUE(has(ok.out, "stored as analysis 1")) << ok.out;
  std::string out = t.file("site");
  Ran site = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(db), q(out)));
  ASSERT_EQ(site.rc, 0) << site.out;
  std::string p = slurp(out + "/reproduction.html");
  EXPECT_TRUE(has(p, "model from-cli.ckpt"));
  EXPECT_TRUE(has(p, "<svg id=\"hist-beta\""));

  auto expect_bad = [&](const std::string& args, const std::string& why) {
    Ran r = run_cmd(fmt::format("{} analyze theorem {}", CVLA_BINARY, args));
    EXPECT_EQ(r.rc, 2) << args << ": " << r.out;
    EXPECT_EQ(r.out.rfind("criticvla: ", 0), 0u) << r.out;
    EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
    EXPECT_TRUE(has(r.out, why)) << r.out;
  };
  std::string not_json = t.file("not.json");
  std::ofstream(not_json) << "{ beta: ";
  expect_bad("--from-json " + q(not_json) + " --db " + q(db), "not JSON");
  std::string wrong = t.file("wrong.json");
  nlohmann::json j = testing::theorem_report();
  j["heldout_summary"].erase("worse");
  std::ofstream(wrong) << j.dump();
  expect_bad("--from-json " + q(wrong) + " --db " + q(db), "field 'heldout_summary.worse'");
  expect_bad("--from-json " + q(good), "--from-json needs --db");
  expect_bad("--db " + q(db), "--data is required");
  auto s = Store::open(db, Store::Mode::ReadOnly);
  auto newest = (*s)->newest_analysis("theorem");
  ASSERT_TRUE(newest && newest->has_value());
  EXPECT_EQ((*newest)->id, 1) << "failed commands stored nothing";
  EXPECT_EQ((*newest)->name, "from-cli.ckpt");
}

TEST(Reproduction, HostileTextIsEscaped) {
  TempDir t;
  std::string db = t.file("h.db");
  {
    auto s = Store::open(db, Store::Mode::ReadWrite);
    ASSERT_TRUE(s) << s.message();
    add_campaign(**s, "b2d220_main", "b2d220", {2},
                 {{"<script>alert(1)</script>|x", nlohmann::json::object(), {{100}, {40}}}});
    ASSERT_TRUE((*s)->put_analysis({0, "theorem", "<b>m</b>", "", testing::theorem_report("<img src=x>")}));
  }
  web::Reproduction r = computed(t, db);
  std::string p = web::reproduction_html(r);
  EXPECT_EQ(p.find("<script"), std::string::npos);
  EXPECT_EQ(p.find("<img"), std::string::npos);
  EXPECT_TRUE(has(p, "&lt;script&gt;alert(1)&lt;/script&gt;|x"));
  EXPECT_TRUE(has(p, "&lt;img src=x&gt;"));
  std::string md = web::reproduction_markdown(r);
  EXPECT_EQ(md.find("<script"), std::string::npos);
  EXPECT_TRUE(has(md, "&lt;script&gt;alert(1)&lt;/script&gt;\\|x")) << "a | in a cell does not split it";
}

}  // namespace
}  // namespace cvla
