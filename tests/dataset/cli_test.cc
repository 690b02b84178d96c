// `criticvla dataset build|stats|show` through the binary: a build from synthetic shards, stats
// (text and JSON), a picture, and bad flags / inputs as one line on stderr with exit code 2.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "engine/dataset/shard.h"
#include "tests/cli_run.h"
#include "tests/dataset/dataset_test_util.h"

using namespace cvla;
using namespace cvla::dataset;
using namespace cvla::dataset::testing;

namespace {

using cvla::testing::CliRun;
CliRun run(const std::string& args) { return cvla::testing::run_cli(args); }

void expect_bad(const CliRun& r, const std::string& needle) {
  EXPECT_EQ(r.code, 2) << r.err;
  ASSERT_FALSE(r.err.empty());
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << r.err;  // exactly one line
  EXPECT_EQ(r.err.rfind("criticvla: ", 0), 0u) << r.err;
  EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
}

}  // namespace

TEST(DatasetCli, BuildStatsShow) {
  std::string dir = temp_dir("cli");
  for (int r = 0; r < 4; ++r) ASSERT_TRUE(write_shard(dir + "/" + shard_file_name("train", r, 0, ""), synthetic_shard(r, 0, 6)));
  std::string out = dir + "/ds.h5";
  CliRun b = run("dataset build --frames " + dir + " --out " + out + " --epas-per-frame 4 --seed 5 --quiet --json");
  ASSERT_EQ(b.code, 0) << b.err;
  auto j = nlohmann::json::parse(b.out);
  EXPECT_EQ(j["frames"], 24);
  EXPECT_EQ(j["gt"], 24);
  EXPECT_EQ(j["epas"], 96);
  EXPECT_EQ(j["mix"], "gt+epas");
  CliRun s = run("dataset stats " + out);
  ASSERT_EQ(s.code, 0) << s.err;
  EXPECT_NE(s.out.find("Risk share"), std::string::npos) << s.out;
  EXPECT_NE(s.out.find("Perturbation share in EPAS"), std::string::npos) << s.out;
  CliRun sj = run("dataset stats " + out + " --json");
  ASSERT_EQ(sj.code, 0) << sj.err;
  auto st = nlohmann::json::parse(sj.out);
  EXPECT_EQ(st["samples"], 120);
  EXPECT_EQ(st["frames"], 24);
  EXPECT_EQ(st["gt"]["samples"], 24);
  EXPECT_EQ(st["epas"]["samples"], 96);
  double shares = 0;
  for (auto& [k, v] : st["epas_perturbation_share"].items()) shares += v.get<double>();
  EXPECT_NEAR(shares, 1.0, 1e-9);
  EXPECT_TRUE(st["gt"]["risk_share"].contains("traffic_light"));
  std::string png = dir + "/s.png";
  CliRun sh = run("dataset show " + out + " --sample 7 --out " + png);
  ASSERT_EQ(sh.code, 0) << sh.err;
  ASSERT_TRUE(fs::exists(png));
  EXPECT_GT(fs::file_size(png), 10000u);
  fs::remove_all(dir);
}

TEST(DatasetCli, BadFlagsAndInputsAreOneLineErrorsWithExitTwo) {
  std::string dir = temp_dir("clibad");
  ASSERT_TRUE(write_shard(dir + "/a.h5", synthetic_shard(0, 0, 3)));
  expect_bad(run("dataset build --frames " + dir + "/none --out " + dir + "/x.h5"), "--frames " + dir + "/none");
  expect_bad(run("dataset build --frames " + dir + " --out " + dir + "/x.h5 --mix base"), "needs MGS samples");
  expect_bad(run("dataset build --frames " + dir + " --out " + dir + "/x.h5 --mix half"), "--mix 'half'");
  expect_bad(run("dataset build --frames " + dir + " --out " + dir + "/x.h5 --stage1 " + dir + "/no.ckpt"), "--stage1");
  expect_bad(run("dataset build --frames " + dir + " --out " + dir + "/x.h5 --val-fraction 2"), "--val-fraction");
  expect_bad(run("dataset build --frames " + dir + " --out " + dir + "/x.h5 --stage1-folds " + dir + "/no0.ckpt," + dir +
                 "/no1.ckpt"), "--stage1-folds " + dir + "/no0.ckpt");
  expect_bad(run("dataset build --out " + dir + "/x.h5"), "--frames");
  EXPECT_FALSE(fs::exists(dir + "/x.h5"));
  expect_bad(run("dataset stats " + dir + "/a.h5"), dir + "/a.h5: not a CriticDrive dataset");
  expect_bad(run("dataset stats " + dir + "/missing.h5"), dir + "/missing.h5");
  ASSERT_EQ(run("dataset build --quiet --frames " + dir + " --out " + dir + "/ok.h5 --epas-per-frame 1").code, 0);
  expect_bad(run("dataset show " + dir + "/ok.h5 --sample 6 --out " + dir + "/x.png"), "--sample 6: out of range (6 samples");
  fs::remove_all(dir);
}
