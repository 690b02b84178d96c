// Settings are checked when a campaign is planned, never first on a worker: every kind of bad
// setting makes `campaign plan` / `campaign run` exit 2 with one line naming the spec's file and
// line, the key and the reason, and nothing is stored. `agents show` prints each agent's
// declarations.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "tests/cli_run.h"

namespace fs = std::filesystem;

namespace {

using cvla::testing::CliRun;
using cvla::testing::run_cli;

class SettingsCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("cvla_settings_cli_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string spec(const std::string& body) {
    std::string path = (dir_ / "spec.toml").string();
    std::ofstream(path) << body;
    return path;
  }
  fs::path dir_;
};

const char* kHead = "name = \"bad\"\nsuite = \"smoke\"\nroutes = [0]\nseeds = [0]\n";

struct Case {
  std::string agent, body, want;
};

TEST_F(SettingsCli, EveryKindOfBadSettingIsRefusedAtPlanTimeWithItsLine) {
  const std::vector<Case> cases = {
      // unknown key, with the closest known one (line 7: the key's own line)
      {"cruise", "[settings]\n\"agent.speedd\" = 3\n",
       ":7: agent.speedd: unknown setting of agent 'cruise'; did you mean agent.speed?"},
      {"criticvla", "[settings]\n\"agent.stepz\" = 1\n",
       ":7: agent.stepz: unknown setting of agent 'criticvla'; did you mean agent.steps?"},
      // wrong type
      {"criticvla", "[settings]\n\"agent.steps\" = \"two\"\n", ":7: agent.steps: 'two' is not an integer"},
      {"expert", "[settings]\n\"agent.target_ratio\" = \"fast\"\n", ":7: agent.target_ratio: 'fast' is not a number"},
      // out of range, both sides
      {"criticvla", "[settings]\n\"agent.steps\" = 17\n", ":7: agent.steps: 17 is outside [0, 16]"},
      {"cruise", "[settings]\n\"agent.speed\" = -1\n", ":7: agent.speed: -1 is outside [0, 40]"},
      {"stage1", "[settings]\n\"agent.plan_every\" = 0\n", ":7: agent.plan_every: 0 is outside [1, 20]"},
      // bad choice
      {"expert", "[settings]\n\"agent.forecast\" = \"maybe\"\n", ":7: agent.forecast: 'maybe' is not one of on, off"},
      {"stage1", "[settings]\n\"agent.mode\" = \"critic\"\n", ":7: agent.mode: 'critic' is not one of stage1"},
      // the world's sim.* keys
      {"cruise", "[settings]\n\"sim.max_tick\" = 10\n",
       ":7: sim.max_tick: unknown setting of the world; did you mean sim.max_ticks?"},
      {"cruise", "[settings]\n\"sim.max_ticks\" = 4001\n", ":7: sim.max_ticks: 4001 is outside [1, 4000]"},
      {"cruise", "[settings]\n\"sim.camera\" = \"yes\"\n", ":7: sim.camera: 'yes' is not one of on, off"},
      // a sweep axis over an unknown key: the axis's line
      {"cruise", "[sweep]\nspeed = [6, 8]\nspeeed = [1]\n",
       ":8: agent.speeed: unknown setting of agent 'cruise'; did you mean agent.speed?"},
      // a variant's own settings
      {"cruise", "[[variant]]\nname = \"a\"\n[[variant]]\nname = \"b\"\nsettings = { \"agent.ofset\" = 1 }\n",
       ":10: agent.ofset: unknown setting of agent 'cruise'; did you mean agent.offset?"},
  };
  for (const auto& c : cases) {
    std::string path = spec(std::string(kHead) + "agent = \"" + c.agent + "\"\n" + c.body);
    std::string db = (dir_ / "x.db").string();
    for (const std::string cmd : {"campaign plan " + path, "campaign run " + path + " --db " + db + " --workers 1"}) {
      CliRun r = run_cli(cmd);
      EXPECT_EQ(r.code, 2) << cmd << "\n" << c.body;
      EXPECT_NE(r.err.find(path + c.want), std::string::npos) << "got: " << r.err << "want: " << c.want;
      EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;  // one line
    }
    EXPECT_FALSE(fs::exists(db)) << "nothing stored for " << c.body;
  }
}

TEST_F(SettingsCli, RouteRunAndSuiteRunRefuseBadSettingsBeforeRunning) {
  CliRun r = run_cli("route run --suite smoke --route 0 --agent cruise --set agent.speedd=3 --json");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("agent.speedd: unknown setting of agent 'cruise'; did you mean agent.speed?"), std::string::npos)
      << r.err;
  EXPECT_TRUE(r.out.empty());
  CliRun s = run_cli("suite run --suite smoke --agent cruise --seeds 0 --set sim.max_ticks=0 --out " +
                     (dir_ / "out").string());
  EXPECT_EQ(s.code, 2);
  EXPECT_NE(s.err.find("sim.max_ticks: 0 is outside [1, 4000]"), std::string::npos) << s.err;
  EXPECT_FALSE(fs::exists(dir_ / "out" / "records"));
}

TEST_F(SettingsCli, EqualConfigsWrittenDifferentlyPlanWithOneHash) {
  auto hash_of = [&](const std::string& settings) {
    std::string path = spec(std::string(kHead) + "agent = \"cruise\"\n[settings]\n" + settings);
    CliRun r = run_cli("campaign plan " + path + " --json");
    EXPECT_EQ(r.code, 0) << r.err;
    auto j = nlohmann::json::parse(r.out, nullptr, false);
    EXPECT_FALSE(j.is_discarded()) << r.out;
    return j.is_discarded() ? std::string() : j["variants"][0]["config_hash"].get<std::string>();
  };
  const std::string six = hash_of("\"agent.speed\" = 6\n");
  EXPECT_EQ(hash_of("\"agent.speed\" = 6.0\n"), six);
  EXPECT_EQ(hash_of("\"agent.speed\" = \"6e0\"\n"), six);
  EXPECT_NE(hash_of("\"agent.speed\" = 7\n"), six);
  // A default given explicitly is the default.
  EXPECT_EQ(hash_of("\"agent.speed\" = 8\n"), hash_of("\"sim.camera\" = \"on\"\n"));
}

TEST_F(SettingsCli, AgentsListsAndShowsEveryAgentsSettings) {
  CliRun list = run_cli("agents");
  ASSERT_EQ(list.code, 0) << list.err;
  for (const char* name : {"cruise", "expert", "stage1", "criticvla", "remote", "world"})
    EXPECT_NE(list.out.find(name), std::string::npos) << name;
  for (const std::string name : {"cruise", "expert", "stage1", "criticvla", "remote", "world"}) {
    CliRun show = run_cli("agents show " + name + " --json");
    ASSERT_EQ(show.code, 0) << name << ": " << show.err;
    auto j = nlohmann::json::parse(show.out);
    ASSERT_TRUE(j["settings"].is_array());
    EXPECT_GE(j["settings"].size(), 5u) << name;
    for (const auto& d : j["settings"]) {
      EXPECT_FALSE(d["doc"].get<std::string>().empty()) << name << " " << d["key"];
      EXPECT_TRUE(d.contains("type") && d.contains("default"));
    }
    CliRun text = run_cli("agents show " + name);
    EXPECT_EQ(text.code, 0);
  }
  auto cruise = nlohmann::json::parse(run_cli("agents show cruise --json").out);
  EXPECT_EQ(cruise["settings"][0]["key"], "agent.speed");
  EXPECT_EQ(cruise["settings"][0]["default"], "8");
  CliRun bad = run_cli("agents show nobody");
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.err.find("nobody"), std::string::npos);
}

}  // namespace
