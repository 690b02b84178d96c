// `criticvla results`, `export b2d` and `import b2d` as scripts see them: real processes, the
// stable JSON rows, the export -> import round trip, exit code 2 with one line on stderr for
// every bad input, and read commands that leave the database file byte for byte unchanged.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "tests/cli_run.h"

namespace fs = std::filesystem;

namespace {

using Cli = cvla::testing::CliRun;
Cli run(const std::string& args) { return cvla::testing::run_cli(args); }

void expect_bad_input(const Cli& r, const std::string& want) {
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_EQ(r.err.rfind("criticvla: ", 0), 0u) << r.err;
  ASSERT_FALSE(r.err.empty());
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "not one line: " << r.err;
  EXPECT_NE(r.err.find(want), std::string::npos) << r.err;
}

nlohmann::json real_record(int route) {
  char name[64];
  std::snprintf(name, sizeof name, "/tests/results/data/smoke_route_%02d.json", route);
  std::ifstream f(std::string(CVLA_SOURCE_DIR) + name);
  return nlohmann::json::parse(f);
}

using cvla::testing::slurp;

std::string fingerprint(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return "missing";
  return std::to_string(st.st_size) + "/" + std::to_string(st.st_mtim.tv_sec) + "." +
         std::to_string(st.st_mtim.tv_nsec) + "/" + std::to_string(std::hash<std::string>()(slurp(path)));
}

struct Dir {
  fs::path path = fs::temp_directory_path() / ("cvla-rcli-" + std::to_string(getpid()));
  Dir() {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~Dir() { fs::remove_all(path); }
  std::string file(const std::string& n) const { return (path / n).string(); }
};

}  // namespace

TEST(ResultsCli, ImportListExportRoundTripAndBadInput) {
  Dir d;
  // A merged.json of two real records (routes 7 and 11 of the smoke suite).
  nlohmann::json r7 = real_record(7), r11 = real_record(11);
  r7.erase("index");
  r11.erase("index");
  double ds = r7["scores"]["score_composed"].get<double>() + r11["scores"]["score_composed"].get<double>();
  nlohmann::json merged = {{"_checkpoint", {{"records", {r7, r11}}}},
                           {"driving score", ds / 220},
                           {"success rate", 0.0},
                           {"eval num", 2}};
  std::string in = d.file("smoke_merged.json"), db = d.file("r.db");
  std::ofstream(in) << merged.dump(4);

  Cli im = run("import b2d " + in + " --db " + db);
  ASSERT_EQ(im.code, 0) << im.err;
  EXPECT_NE(im.out.find("2 records (merged layout) as run 1 of campaign 1 'smoke_merged.json' (new)"),
            std::string::npos)
      << im.out;

  std::string before = fingerprint(db);
  Cli js = run("results --db " + db + " --json");
  ASSERT_EQ(js.code, 0) << js.err;
  auto rows = nlohmann::json::parse(js.out);
  ASSERT_TRUE(rows.is_array());
  ASSERT_EQ(rows.size(), 2u);
  for (const char* k :
       {"campaign",      "campaign_name",  "run",      "variant",       "seed",    "suite",
        "source",        "route_index",    "route_id", "scenario_type", "status",  "score_route",
        "score_penalty", "score_composed", "success",  "efficiency",    "comfort", "num_infractions",
        "infractions",   "attempt"})
    EXPECT_TRUE(rows[0].contains(k)) << k;
  EXPECT_EQ(rows[0]["route_index"], 7);
  EXPECT_EQ(rows[0]["status"], "Completed");
  EXPECT_EQ(rows[0]["infractions"]["red_light"], 1);
  EXPECT_EQ(rows[0]["infractions"].size(), 12u);
  EXPECT_EQ(rows[0]["score_composed"], r7["scores"]["score_composed"]);
  EXPECT_EQ(rows[0]["comfort"], r7["criticvla"]["comfort"]);
  EXPECT_EQ(rows[0]["source"], "import:" + in);
  EXPECT_EQ(rows[0]["suite"], "smoke");
  EXPECT_EQ(rows[1]["route_index"], 11);
  EXPECT_EQ(rows[1]["infractions"]["outside_route_lanes"], 1);
  EXPECT_EQ(rows[1]["success"], false);

  Cli table = run("results --db " + db);
  ASSERT_EQ(table.code, 0) << table.err;
  EXPECT_NE(table.out.find("per variant (mean ± sample std over seeds)"), std::string::npos) << table.out;
  EXPECT_NE(table.out.find("red=1"), std::string::npos) << table.out;
  Cli sum = run("results --db " + db + " --run 1 --json --summary");
  ASSERT_EQ(sum.code, 0) << sum.err;
  auto s = nlohmann::json::parse(sum.out);
  EXPECT_DOUBLE_EQ(s["runs"][0]["score"]["driving_score"].get<double>(), ds / 2);
  EXPECT_EQ(s["runs"][0]["score"]["complete"], true);
  // One summary object per run (results/scoring.h run_summary_json).
  EXPECT_DOUBLE_EQ(s["runs"][0]["ds"].get<double>(), ds / 2);
  EXPECT_DOUBLE_EQ(s["runs"][0]["ds_stored"].get<double>(), ds / 2);
  EXPECT_EQ(s["runs"][0]["routes_stored"], 2);
  EXPECT_EQ(s["runs"][0]["routes_missing"], 0);
  EXPECT_EQ(s["runs"][0]["source"], "smoke_merged.json");
  EXPECT_TRUE(s["runs"][0]["abilities"].is_object());
  EXPECT_EQ(s["variants"][0]["figures"]["driving_score"]["n"], 1);

  Cli ex = run("export b2d --db " + db + " --run 1 --layout merged");
  ASSERT_EQ(ex.code, 0) << ex.err;
  auto out = nlohmann::json::parse(ex.out);
  EXPECT_EQ(out["eval num"], 2);
  EXPECT_DOUBLE_EQ(out["driving score"].get<double>(), ds / 220);
  EXPECT_EQ(out["_checkpoint"]["records"][0]["route_id"], "RouteScenario_7_rep0");  // "7" > "1"
  EXPECT_EQ(out["_checkpoint"]["records"][0], r7);
  EXPECT_EQ(out["_checkpoint"]["records"][1], r11);
  std::string exported = d.file("again.json");
  ASSERT_EQ(run("export b2d --db " + db + " --run 1 --out " + exported).code, 0);  // checkpoint: the default
  EXPECT_EQ(nlohmann::json::parse(slurp(exported))["_checkpoint"]["records"][0]["index"], 7);
  EXPECT_EQ(before, fingerprint(db)) << "read commands modified the database";

  Cli im2 = run("import b2d " + exported + " --db " + db + " --campaign mine --variant v2 --seed 4");
  ASSERT_EQ(im2.code, 0) << im2.err;
  Cli js2 = run("results --db " + db + " --campaign mine --json");
  ASSERT_EQ(js2.code, 0) << js2.err;
  auto rows2 = nlohmann::json::parse(js2.out);
  ASSERT_EQ(rows2.size(), 2u);
  EXPECT_EQ(rows2[0]["seed"], 4);
  EXPECT_EQ(rows2[0]["variant"], "v2");
  for (int i = 0; i < 2; ++i)
    for (const char* k : {"score_route", "score_penalty", "score_composed", "efficiency", "comfort",
                          "infractions", "status", "success"})
      EXPECT_EQ(rows2[i][k], rows[i][k]) << k;

  // Bad input: one line, exit 2, database untouched.
  before = fingerprint(db);
  expect_bad_input(run("results --db " + d.file("none.db") + " --json"), "no such file");
  EXPECT_FALSE(fs::exists(d.file("none.db")));
  expect_bad_input(run("results --db " + db + " --run 99"), "unknown run 99");
  expect_bad_input(run("results --db " + db + " --campaign nosuch"), "unknown campaign 'nosuch'");
  expect_bad_input(run("results --db " + db + " --campaign 1 --run 2"), "run 2 is not in campaign");
  expect_bad_input(run("export b2d --db " + db + " --run 99"), "unknown run 99");
  expect_bad_input(run("import b2d " + d.file("absent.json") + " --db " + db), "cannot read the file");
  nlohmann::json broken = merged;
  broken["_checkpoint"]["records"][0].erase("scores");
  std::string bad = d.file("broken.json");
  std::ofstream(bad) << broken.dump();
  expect_bad_input(run("import b2d " + bad + " --db " + db), "field 'scores' is missing");
  EXPECT_EQ(before, fingerprint(db)) << "failed commands modified the database";
  // Nothing is created for a file that does not validate.
  expect_bad_input(run("import b2d " + bad + " --db " + d.file("fresh.db")), "field 'scores' is missing");
  EXPECT_FALSE(fs::exists(d.file("fresh.db")));

  std::string junk = d.file("junk.db");
  std::ofstream(junk) << std::string(8192, 'x');
  expect_bad_input(run("results --db " + junk), "not a readable SQLite database");
  // A newer schema: user_version is the big-endian int at byte 60 of the header.
  std::string newer = d.file("newer.db");
  fs::copy_file(db, newer);
  {
    std::fstream f(newer, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(60);
    const char v[4] = {0, 0, 0, 99};
    f.write(v, 4);
  }
  std::string nb = fingerprint(newer);
  expect_bad_input(run("results --db " + newer + " --json"), "schema version 99 is newer than this build's");
  expect_bad_input(run("import b2d " + in + " --db " + newer),
                   "schema version 99 is newer than this build's");
  EXPECT_EQ(nb, fingerprint(newer));
  EXPECT_EQ(run("results --help").code, 0);
  EXPECT_EQ(run("export b2d --help").code, 0);
  EXPECT_EQ(run("import b2d --help").code, 0);
}
