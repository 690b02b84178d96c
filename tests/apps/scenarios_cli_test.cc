// `criticvla scenarios list|show|render|generate` as scripts see them: real processes, the stable
// JSON of `list --json`, one-line errors, and a generator that reproduces the committed files.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include "tests/cli_run.h"

namespace fs = std::filesystem;

namespace {

using CliResult = cvla::testing::CliRun;
CliResult cli(const std::string& args) { return cvla::testing::run_cli(args); }

std::string read(const fs::path& p) {
  std::ifstream f(p);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

const fs::path kData = fs::path(CVLA_SOURCE_DIR) / "scenarios" / "data";

}  // namespace

TEST(ScenariosCli, ListJsonIsTheStableTable) {
  CliResult r = cli("scenarios list --suite b2d220 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["suite"], "b2d220");
  ASSERT_EQ(j["routes"].size(), 220u);
  const auto& a = j["routes"][32];
  EXPECT_EQ(a["index"], 32);
  EXPECT_EQ(a["type"], "Accident");
  EXPECT_EQ(a["abilities"], nlohmann::json::array({"Overtaking"}));
  EXPECT_EQ(a["length"], 134.0);
  EXPECT_EQ(a["weather"], 6);
  EXPECT_TRUE(a.contains("weather_label"));
  EXPECT_EQ(j["routes"][0]["abilities"], nlohmann::json::array({"Emergency_Brake"}));
  for (const auto& e : j["routes"])
    for (const char* k : {"index", "type", "variant", "abilities", "length", "weather", "weather_label", "seed"})
      EXPECT_TRUE(e.contains(k)) << k;
}

TEST(ScenariosCli, Core44ListsItsBaseIndices) {
  CliResult r = cli("scenarios list --suite core44 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["routes"].size(), 44u);
  EXPECT_EQ(j["routes"][0]["base_index"], 2);
  EXPECT_EQ(j["routes"][0]["type"], "HazardAtSideLane");
  CliResult t = cli("scenarios list --suite core44");
  ASSERT_EQ(t.code, 0);
  EXPECT_NE(t.out.find("HazardAtSideLane (b2d220 2)"), std::string::npos);
}

TEST(ScenariosCli, ShowPrintsTheParametersWithTheirRanges) {
  CliResult r = cli("scenarios show --suite b2d220 --route 32 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["type"], "Accident");
  EXPECT_EQ(j["template"], "S-1W");
  bool distance = false;
  for (const auto& p : j["params"])
    if (p["name"] == "distance") {
      distance = true;
      EXPECT_GE(p["value"].get<double>(), 40);
      EXPECT_LE(p["value"].get<double>(), 44);
      EXPECT_EQ(p["range"], nlohmann::json::array({40.0, 44.0}));
    }
  EXPECT_TRUE(distance);
  CliResult t = cli("scenarios show --suite b2d220 --route 32");
  EXPECT_EQ(t.code, 0);
  EXPECT_NE(t.out.find("police car"), std::string::npos);
  CliResult bad = cli("scenarios show --suite b2d220 --route 999");
  EXPECT_EQ(bad.code, 2);
  EXPECT_EQ(bad.err.rfind("criticvla: ", 0), 0u);
}

TEST(ScenariosCli, GenerateReproducesTheCommittedFiles) {
  for (const std::string s : {"b2d220", "core44", "train"}) {
    fs::path out = fs::temp_directory_path() / ("cvla-gen-" + std::to_string(getpid()) + "-" + s + ".toml");
    CliResult r = cli("scenarios generate --suite " + s + " --out " + out.string());
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(read(out), read(kData / (s + ".toml"))) << s;
    fs::remove(out);
  }
  CliResult bad = cli("scenarios generate --suite nope --out /tmp/x.toml");
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.err.find("no generator for suite 'nope'"), std::string::npos);
}

TEST(ScenariosCli, RenderWritesTheBirdsEyeViewAtTheTrigger) {
  fs::path out = fs::temp_directory_path() / ("cvla-render-" + std::to_string(getpid()) + ".png");
  CliResult r = cli("scenarios render --suite b2d220 --route 32 --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  ASSERT_TRUE(fs::exists(out));
  EXPECT_GT(fs::file_size(out), 1000u);
  std::string head = read(out).substr(0, 8);
  EXPECT_EQ(head, std::string("\x89PNG\r\n\x1a\n", 8));
  fs::remove(out);
}
