// The `criticvla` binary as users and scripts see it: real processes, exit codes, one-line
// errors, the stable JSON record, and a suite run over worker processes that resumes.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include "tests/cli_run.h"
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <string>

namespace fs = std::filesystem;

namespace {

using cvla::testing::CliRun;
using cvla::testing::run_cli;

nlohmann::json strip_wall(nlohmann::json j) {
  j["meta"].erase("duration_system");
  j.erase("save_name");
  j["criticvla"].erase("wall_time");
  return j;
}

}  // namespace

TEST(Cli, HelpListsTheSubcommands) {
  CliRun r = run_cli("--help");
  EXPECT_EQ(r.code, 0);
  for (const char* c : {"route", "scenarios", "suite", "bench"}) EXPECT_NE(r.out.find(c), std::string::npos) << c;
  EXPECT_EQ(run_cli("route run --help").code, 0);
}

TEST(Cli, RouteRunPrintsTheBench2DriveRecord) {
  CliRun r = run_cli("route run --suite smoke --route 0 --agent cruise --seed 3 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["route_id"], "RouteScenario_0_rep0");
  EXPECT_EQ(j["status"], "Completed");
  EXPECT_EQ(j["scores"]["score_route"], 100);
  EXPECT_TRUE(j["scores"]["score_route"].is_number_integer());
  EXPECT_EQ(j["infractions"].size(), 12u);
  EXPECT_EQ(j["criticvla"]["seed"], 3);
  EXPECT_EQ(j["criticvla"]["agent"], "cruise");
  // Determinism across processes: the same record apart from wall times.
  CliRun again = run_cli("route run --suite smoke --route 0 --agent cruise --seed 3 --json");
  ASSERT_EQ(again.code, 0);
  EXPECT_EQ(strip_wall(j).dump(), strip_wall(nlohmann::json::parse(again.out)).dump());
}

TEST(Cli, BadInputIsOneLineAndNonZero) {
  for (const char* args : {"route run --suite nope --route 0", "route run --suite smoke --route 99",
                           "route run --suite smoke --route 0 --agent nobody",
                           "route run --suite smoke --route 0 --set bogus",
                           "route run --suite smoke --route 0 --set agent.speed=fast",
                           "route run --suite smoke --route x", "suite run --suite smoke --out /tmp/x --seeds 1,a",
                           "frobnicate"}) {
    CliRun r = run_cli(args);
    EXPECT_EQ(r.code, 2) << args << ": " << r.err;
    ASSERT_FALSE(r.err.empty()) << args;
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << args << ": " << r.err;  // exactly one line
    EXPECT_EQ(r.err.rfind("criticvla: ", 0), 0u) << r.err;
  }
}

TEST(Cli, SuiteRunUsesWorkerProcessesAndResumes) {
  fs::path out = fs::temp_directory_path() / ("cvla-suite-" + std::to_string(getpid()));
  fs::remove_all(out);
  CliRun r = run_cli("suite run --suite smoke --agent cruise --seeds 0 --workers 2 --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  int records = 0;
  for (const auto& e : fs::directory_iterator(out / "records")) records += e.path().extension() == ".json";
  EXPECT_EQ(records, 26);
  std::ifstream ck(out / "b2d" / "smoke_seed0.json");
  auto j = nlohmann::json::parse(ck);
  EXPECT_EQ(j["_checkpoint"]["records"].size(), 26u);
  EXPECT_EQ(j["_checkpoint"]["progress"][0], 26);
  EXPECT_EQ(j["entry_status"], "Finished");
  EXPECT_TRUE(fs::exists(out / "summary.txt"));
  // Resume: finished routes are kept; a lost (here: corrupted) record is driven again.
  fs::path victim = out / "records" / "smoke_005_seed0.json";
  std::string original;
  {
    std::ifstream f(victim);
    original.assign(std::istreambuf_iterator<char>(f), {});
  }
  { std::ofstream(victim) << "{ not json"; }
  CliRun again = run_cli("suite run --suite smoke --agent cruise --seeds 0 --workers 2 --out " + out.string());
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_NE(again.out.find("25 already done"), std::string::npos) << again.out;
  EXPECT_NE(again.out.find("[1/1] route   5"), std::string::npos) << again.out;
  std::ifstream f(victim);
  auto rec = nlohmann::json::parse(f);
  EXPECT_EQ(rec["status"], nlohmann::json::parse(original)["status"]);
  fs::remove_all(out);
}

TEST(Cli, BenchScenariosPrintsMeanMedianAndMax) {
  CliRun r = run_cli("bench scenarios --suite b2d220 --routes 2 --no-camera --json");
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["routes"], 2);
  EXPECT_EQ(j["agent"], "expert");
  EXPECT_GT(j["mean_s"].get<double>(), 0.0);
  EXPECT_LE(j["median_s"].get<double>(), j["max_s"].get<double>());
  EXPECT_LE(j["mean_s"].get<double>(), j["max_s"].get<double>());
  CliRun t = run_cli("bench scenarios --suite b2d220 --routes 1 --no-camera");
  ASSERT_EQ(t.code, 0) << t.err;
  for (const char* k : {"mean_s", "median_s", "max_s"}) EXPECT_NE(t.out.find(k), std::string::npos) << k;
  EXPECT_NE(run_cli("bench scenarios --suite nope").code, 0);
}

namespace cvla {
namespace {
// Every example campaign under campaigns/ stays runnable as shipped: the binary (with the model
// agents registered) plans it from the repository root, where the README runs them (their
// checkpoint paths are relative to it), and pins each model variant's checkpoint.
TEST(Cli, EveryShippedCampaignPlans) {
  const auto here = std::filesystem::current_path();
  std::filesystem::current_path(CVLA_SOURCE_DIR);
  int n = 0, pinned = 0;
  for (const auto& e : std::filesystem::directory_iterator("campaigns")) {
    if (e.path().extension() != ".toml") continue;
    CliRun r = run_cli("campaign plan " + e.path().string());
    EXPECT_EQ(r.code, 0) << e.path() << ": " << r.err;
    EXPECT_NE(r.out.find(" jobs"), std::string::npos) << e.path();
    pinned += r.out.find("agent.model_digest=fnv1a64:") != std::string::npos;
    ++n;
  }
  std::filesystem::current_path(here);
  EXPECT_GE(n, 6);
  EXPECT_GE(pinned, 5) << "the model campaigns (core44_main, core44_epochs, ...) name their weights";
}
}  // namespace
}  // namespace cvla

// One worker process drives route 52 and then route 53 (Stage-1): route 52 ends right after the
// ego was mirrored into SUMO (moveToXY), and libsumo kept that pending remote control across
// close() and load(); route 53's first step then touched the freed vehicle and the worker died
// (SIGSEGV / "pure virtual method called"), so its record depended on what the worker had run
// before. Now the second route's record equals a fresh process's.
TEST(Cli, ARouteAfterAnotherInOneWorkerEqualsAFreshRun) {
  fs::path dir = fs::temp_directory_path() / ("cvla-seq-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  {
    std::ofstream(dir / "seq.toml") << "name = \"seq\"\nsuite = \"b2d220\"\nroutes = [52, 53]\nseeds = [0]\n"
                                       "agent = \"stage1\"\nretries = 1\n";
  }
  CliRun c = run_cli("campaign run " + (dir / "seq.toml").string() + " --db " + (dir / "seq.db").string() +
                     " --workers 1 --progress lines --sync normal");
  ASSERT_EQ(c.code, 0) << c.out << c.err;
  EXPECT_NE(c.out.find("0 worker deaths"), std::string::npos) << c.out;
  CliRun fresh = run_cli("route run --suite b2d220 --route 53 --agent stage1 --seed 0 --json");
  ASSERT_EQ(fresh.code, 0) << fresh.err;
  auto j = nlohmann::json::parse(fresh.out);
  const std::string want = fmt::format("route  53: {}", j["status"].get<std::string>());
  const size_t at = c.out.find(want);
  ASSERT_NE(at, std::string::npos) << want << "\n" << c.out;
  const std::string line = c.out.substr(at, c.out.find('\n', at) - at);
  EXPECT_NE(line.find(fmt::format("DS {:6.2f}", j["scores"]["score_composed"].get<double>())), std::string::npos)
      << line;
  fs::remove_all(dir);
}
