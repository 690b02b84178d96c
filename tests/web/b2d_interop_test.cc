// Bench2Drive interoperability end to end (issue 26): our export of a core44 and a b2d220 run
// read by Bench2Drive's merge and efficiency/smoothness rules (tests/results/b2d_tools_check.py,
// a reimplementation from their documented behaviour, with Debian's SciPy), and a leaderboard
// run imported through the CLI, scored as Bench2Drive scores it and shown beside ours.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "results/store.h"
#include "tests/cli_run.h"
#include "tests/results/leaderboard.h"
#include "tests/results/records.h"

namespace cvla {
namespace {

namespace fs = std::filesystem;
using testing::Ran;
using testing::run_cmd;
using testing::slurp;
using testing::TempDir;

std::string q(const std::string& s) { return "'" + s + "'"; }

Ran cli(const std::string& args) {
  return run_cmd(fmt::format("CRITICVLA_DATA_DIR={}/scenarios/data {} {}", CVLA_SOURCE_DIR, CVLA_BINARY, args));
}

bool have_scipy() { return run_cmd("/usr/bin/python3 -c 'import scipy.signal'").rc == 0; }

// A two-route campaign of `suite` with the cruise agent, 200 ticks per route (cheap, real).
void run_campaign(const TempDir& t, const std::string& name, const std::string& suite, const std::string& db) {
  std::string spec = t.file(name + ".toml");
  std::ofstream(spec) << fmt::format(
      "name = \"{}\"\nsuite = \"{}\"\nroutes = [0, 1]\nseeds = [0]\nagent = \"cruise\"\nretries = 1\n"
      "job_timeout_s = 300\n[settings]\n\"sim.max_ticks\" = 200\n\"sim.camera\" = \"off\"\n",
      name, suite);
  Ran r = cli(fmt::format("campaign run {} --db {} --workers 1", q(spec), q(db)));
  ASSERT_EQ(r.rc, 0) << r.out;
}

TEST(B2dInterop, ExportReadByBench2DriveRulesGivesOurFigures) {
  if (!have_scipy()) GTEST_SKIP() << "python3-scipy is not installed (scripts/install_deps.sh)";
  TempDir t;
  setenv("CRITICVLA_CACHE", t.file("cache").c_str(), 0);
  std::string db = t.file("r.db");
  run_campaign(t, "interop_core44", "core44", db);
  run_campaign(t, "interop_b2d220", "b2d220", db);
  Ran sum = cli("results --db " + q(db) + " --summary --json");
  ASSERT_EQ(sum.rc, 0) << sum.out;
  auto runs = nlohmann::json::parse(sum.out)["runs"];
  ASSERT_EQ(runs.size(), 2u);
  for (const auto& run : runs) {
    int id = run["run"];
    std::string folder = t.file(fmt::format("ckpt{}", id)), metrics = t.file(fmt::format("metrics{}", id));
    fs::create_directories(folder);
    Ran ex = cli(fmt::format("export b2d --db {} --run {} --out {}/run.json --metric-dir {}", q(db), id, q(folder),
                             q(metrics)));
    ASSERT_EQ(ex.rc, 0) << ex.out;
    auto ck = nlohmann::ordered_json::parse(slurp(folder + "/run.json"));
    // The leaderboard's checkpoint layout: records with "index" first, progress over the suite.
    EXPECT_EQ(ck.begin().key(), "_checkpoint");
    EXPECT_EQ(ck["_checkpoint"]["progress"][1].get<int>(), run["suite_size"].get<int>());
    EXPECT_EQ(ck["_checkpoint"]["records"][0].begin().key(), "index");
    Ran py = run_cmd(fmt::format("/usr/bin/python3 {}/tests/results/b2d_tools_check.py {} {}", CVLA_SOURCE_DIR,
                                 q(folder), q(metrics)));
    ASSERT_EQ(py.rc, 0) << py.out;
    auto b2d = nlohmann::json::parse(py.out);
    EXPECT_EQ(b2d["eval_num"], run["routes_stored"]);
    // The merge rule divides by 220; ours by the suite (44 or the planned routes).
    double scale = 220.0 / run["suite_size"].get<double>();
    EXPECT_NEAR(b2d["driving_score"].get<double>() * scale, run["ds"].get<double>(), 1e-6) << run["suite"];
    EXPECT_NEAR(b2d["success_rate"].get<double>() * scale, run["sr"].get<double>(), 1e-6);
    EXPECT_NEAR(b2d["efficiency"].get<double>(), run["efficiency"].get<double>(), 1e-6);
    EXPECT_NEAR(b2d["comfort"].get<double>(), run["comfort"].get<double>(), 1e-6);
  }
  // An imported run has no drive to repeat for its metric files.
  Ran im = cli(fmt::format("import b2d {}/run.json --db {}", q(t.file("ckpt2")), q(db)));
  ASSERT_EQ(im.rc, 0) << im.out;
  Ran bad = cli(fmt::format("export b2d --db {} --run 3 --metric-dir {}", q(db), q(t.file("m3"))));
  EXPECT_EQ(bad.rc, 2);
  EXPECT_NE(bad.out.find("there is no drive to repeat"), std::string::npos) << bad.out;
  EXPECT_FALSE(fs::exists(t.file("m3")));
}

TEST(B2dInterop, ImportedLeaderboardRunScoredAndShownBesideOurs) {
  TempDir t;
  std::string db = t.file("r.db");
  {
    auto s = Store::open(db, Store::Mode::ReadWrite);
    ASSERT_TRUE(s) << s.message();
    CampaignInfo c;
    c.name = "ours";
    c.started = "2026-12-01T00:00:00Z";
    int64_t cid = *(*s)->create_campaign(c);
    RunInfo r;
    r.campaign_id = cid;
    r.variant = "full";
    r.variant_config = {{"agent", "cruise"}};
    r.suite = "unit";
    r.routes = {1, 2};
    int64_t run = *(*s)->add_run(r);
    testing::Rec a;
    a.route = 1;
    a.type = "Accident";
    testing::Rec b;
    b.route = 2;
    b.type = "T_Junction";
    ASSERT_TRUE((*s)->put_result(run, 1, testing::record(a), 1));
    ASSERT_TRUE((*s)->put_result(run, 2, testing::record(b), 1));
  }
  testing::Leaderboard lb = testing::leaderboard_run();
  std::string file = t.file("lb.json"), jc = t.file("jc.json");
  std::ofstream(file) << testing::leaderboard_file(lb).dump(4);
  std::ofstream(jc) << testing::jc_json(lb.jc).dump();
  double sum = 0;
  for (const auto& r : lb.records) sum += r["scores"]["score_composed"].get<double>();

  // Bad input: one line, exit 2, nothing stored.
  auto bad_jc = testing::jc_json(lb.jc);
  bad_jc["12"] = 0.5;
  std::ofstream(t.file("bad_jc.json")) << bad_jc.dump();
  Ran b1 = cli(fmt::format("import b2d {} --db {} --junction-completion {}", q(file), q(db), q(t.file("bad_jc.json"))));
  EXPECT_EQ(b1.rc, 2);
  EXPECT_EQ(std::count(b1.out.begin(), b1.out.end(), '\n'), 1) << b1.out;
  EXPECT_NE(b1.out.find("route 12 is not a route of the imported file"), std::string::npos) << b1.out;
  Ran b2 = cli(fmt::format("import b2d {} --db {} --suite-size 44", q(file), q(db)));
  EXPECT_EQ(b2.rc, 2);
  EXPECT_NE(b2.out.find("records of another suite size"), std::string::npos) << b2.out;
  EXPECT_EQ(nlohmann::json::parse(cli("results --db " + q(db) + " --summary --json").out)["runs"].size(), 1u);

  Ran im = cli(fmt::format("import b2d {} --db {}", q(file), q(db)));
  ASSERT_EQ(im.rc, 0) << im.out;
  EXPECT_NE(im.out.find(fmt::format("DS {:.3f}", sum / 220)), std::string::npos) << im.out;
  EXPECT_NE(im.out.find("(184 routes missing, counted 0)"), std::string::npos) << im.out;
  EXPECT_NE(im.out.find("Traffic_Signs=needs-CARLA-map"), std::string::npos) << im.out;
  Ran im2 = cli(fmt::format("import b2d {} --db {} --variant exact --junction-completion {}", q(file), q(db), q(jc)));
  ASSERT_EQ(im2.rc, 0) << im2.out;
  EXPECT_EQ(im2.out.find("needs-CARLA-map"), std::string::npos) << im2.out;

  auto runs = nlohmann::json::parse(cli("results --db " + q(db) + " --summary --json").out)["runs"];
  ASSERT_EQ(runs.size(), 3u);
  EXPECT_EQ(runs[0]["source"], "simulated");
  EXPECT_EQ(runs[1]["source"], "lb.json");
  EXPECT_NEAR(runs[1]["ds"].get<double>(), sum / 220, 1e-9);
  EXPECT_NEAR(runs[1]["ds_stored"].get<double>(), sum / 36, 1e-9);
  EXPECT_EQ(runs[1]["routes_stored"], 36);
  EXPECT_EQ(runs[1]["routes_missing"], 184);
  EXPECT_TRUE(runs[1]["abilities"]["Traffic_Signs"].is_null());
  EXPECT_TRUE(runs[1]["comfort"].is_null());
  EXPECT_EQ(runs[1]["ability_mean_partial"], true);
  EXPECT_TRUE(runs[2]["abilities"]["Traffic_Signs"].is_number());
  EXPECT_EQ(runs[2]["ability_mean_partial"], false);

  Ran rep = cli(fmt::format("report --db {} --out {}", q(db), q(t.file("site"))));
  ASSERT_EQ(rep.rc, 0) << rep.out;
  std::string ours = slurp(t.file("site") + "/campaign-1.html");
  EXPECT_NE(ours.find("id=\"scenario-table\""), std::string::npos);
  EXPECT_NE(ours.find("CARLA: lb.json (run 2)"), std::string::npos) << "imported run beside ours";
  EXPECT_NE(ours.find("<td>T_Junction</td>"), std::string::npos);
  std::string imported = slurp(t.file("site") + "/campaign-2.html");
  EXPECT_NE(imported.find("CARLA (imported: lb.json)"), std::string::npos);
  EXPECT_NE(imported.find("needs CARLA map"), std::string::npos);
  EXPECT_NE(imported.find("partial"), std::string::npos);
  EXPECT_NE(imported.find(fmt::format("{:.2f} ± 0.00", sum / 220)), std::string::npos) << "DS over 220";
  EXPECT_NE(imported.find(fmt::format("{:.2f} ± 0.00", sum / 36)), std::string::npos) << "stored mean beside";
  EXPECT_NE(imported.find("184 of 220"), std::string::npos);
  EXPECT_NE(imported.find("RouteScenario_3000_rep0"), std::string::npos) << "Bench2Drive's route id kept";
}

}  // namespace
}  // namespace cvla
