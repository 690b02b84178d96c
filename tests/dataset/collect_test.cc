// Collection through run_route_job: the privileged expert on a real smoke route (SUMO, Box2D,
// camera) with sim.collect.* settings writes one shard whose frames are every `every`-th tick
// and whose plans are the plans the expert produced; the settings' errors are one line.
#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "engine/dataset/collector.h"
#include "engine/dataset/shard.h"
#include "scenarios/suite.h"
#include "tests/dataset/dataset_test_util.h"
#include "worker/route_job.h"

using namespace cvla;
using namespace cvla::dataset;
using namespace cvla::dataset::testing;

namespace {

int smoke_index(const std::string& name) {
  for (int i = 0; i < smoke_suite_size(); ++i)
    if (make_smoke_route(i, 0).meta.scenario_name == "smoke_" + name) return i;
  return -1;
}

RouteJob collect_job(const std::string& dir, int max_ticks, const std::string& every, const std::string& perturb) {
  RouteJob job;
  job.suite = "smoke";
  job.route = smoke_index("pedestrian_collision");
  job.seed = 2;
  job.agent = "expert";
  job.settings = {{"sim.collect.dir", dir}, {"sim.max_ticks", std::to_string(max_ticks)}, {"sim.collect.still_every", "0"}};
  if (!every.empty()) job.settings["sim.collect.every"] = every;
  if (!perturb.empty()) job.settings["sim.collect.perturb"] = perturb;
  return job;
}

}  // namespace

TEST(Collect, ExpertFramesEveryNTicksWithTheExpertsPlans) {
  std::string dir = temp_dir("collect");
  RouteJob job = collect_job(dir, 160, "", "");  // default every = 5
  ASSERT_GE(job.route, 0);
  std::map<int, Plan> plans;  // tick -> the plan the expert produced
  auto rec = run_route_job(job, [&](const World& w, const SensorFrame&, const AgentOutput* out) {
    if (out && out->plan) plans[w.tick()] = *out->plan;
  });
  ASSERT_TRUE(rec) << rec.message();
  ASSERT_GT(rec->ticks, 20);
  const int expected = (rec->ticks + 4) / 5;  // ticks 1, 6, 11, ...
  std::string found;
  for (const auto& e : fs::directory_iterator(dir)) found = e.path().string();
  ASSERT_FALSE(found.empty());
  EXPECT_EQ(rec->agent_stats.value("collect_file", std::string()), found);
  EXPECT_EQ(rec->agent_stats.value("collect_frames", -1), expected);
  auto shard = read_shard(found);
  ASSERT_TRUE(shard) << shard.message();
  EXPECT_EQ(static_cast<int>(shard->frames.size()), expected);
  EXPECT_EQ(shard->info.ticks, rec->ticks);
  EXPECT_EQ(shard->info.every, 5);
  EXPECT_EQ(shard->info.route_end, rec->status());
  EXPECT_EQ(shard->info.route_key.rfind("smoke/" + std::to_string(job.route) + "/seed2/", 0), 0u) << shard->info.route_key;
  EXPECT_EQ(shard->info.variant.size(), 8u);
  EXPECT_FALSE(shard->lanes.empty());
  EXPECT_EQ(shard->info.perturbations, 0);
  int with_actor = 0;
  for (size_t i = 0; i < shard->frames.size(); ++i) {
    const FrameRecord& f = shard->frames[i];
    EXPECT_EQ(f.step, 1 + 5 * static_cast<int>(i));
    EXPECT_EQ(f.image.height, 64);
    EXPECT_EQ(f.image.width, 128);
    ASSERT_TRUE(plans.count(f.step)) << f.step;
    FrameRecord want;
    want.scene.expert = plans[f.step];
    quantize_frame(&want);
    expect_plan_eq(f.expert(), want.scene.expert, "frame " + std::to_string(i));
    EXPECT_EQ(f.recovery, -1.0);
    EXPECT_EQ(f.target_points.size(), 4u);
    with_actor += !f.scene.actors.empty();
    // The image is a real render, not a blank.
    int lo = 255, hi = 0;
    for (uint8_t b : f.image.data) lo = std::min<int>(lo, b), hi = std::max<int>(hi, b);
    EXPECT_GT(hi - lo, 30);
  }
  EXPECT_GT(with_actor, 0);  // the walker
  // A rerun overwrites the same file atomically with the same content.
  auto rec2 = run_route_job(job);
  ASSERT_TRUE(rec2);
  auto shard2 = read_shard(found);
  ASSERT_TRUE(shard2);
  ASSERT_EQ(shard2->frames.size(), shard->frames.size());
  for (size_t i = 0; i < shard->frames.size(); ++i) {
    expect_plan_eq(shard->frames[i].expert(), shard2->frames[i].expert(), "rerun");
    EXPECT_EQ(shard->frames[i].image.data, shard2->frames[i].image.data);
  }
  fs::remove_all(dir);
}

TEST(Collect, PerturbationsDropFramesAndShowRecoveries) {
  std::string dir = temp_dir("perturb");
  RouteJob job = collect_job(dir, 240, "2", "1.5");
  auto rec = run_route_job(job);
  ASSERT_TRUE(rec) << rec.message();
  auto files = std::vector<std::string>();
  for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path().string());
  ASSERT_EQ(files.size(), 1u);
  auto shard = read_shard(files[0]);
  ASSERT_TRUE(shard) << shard.message();
  const int all = (rec->ticks + 1) / 2;
  EXPECT_GT(shard->info.perturbations, 0);
  EXPECT_LT(static_cast<int>(shard->frames.size()), all);
  int recovering = 0;
  for (const auto& f : shard->frames) {
    EXPECT_EQ((f.step - 1) % 2, 0);
    recovering += f.recovery >= 0;
  }
  EXPECT_GT(recovering, 0);
  fs::remove_all(dir);
}

TEST(Collect, StandingStillIsThinned) {
  // The expert waits at a light held red: after kStillGrace s standing, one frame per still_every.
  std::string dir = temp_dir("still");
  RouteJob job = collect_job(dir, 900, "5", "");
  job.route = smoke_index("red_light");
  ASSERT_GE(job.route, 0);
  job.settings["sim.collect.still_every"] = "40";
  int still_ticks = 0;
  auto rec = run_route_job(job, [&](const World& w, const SensorFrame&, const AgentOutput*) {
    still_ticks += w.ego().speed < kStillSpeed;
  });
  ASSERT_TRUE(rec) << rec.message();
  ASSERT_GT(still_ticks, 200) << "the expert did not wait";
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path().string());
  ASSERT_EQ(files.size(), 1u);
  auto shard = read_shard(files[0]);
  ASSERT_TRUE(shard) << shard.message();
  const int all = (rec->ticks + 4) / 5;
  EXPECT_LT(static_cast<int>(shard->frames.size()), all - still_ticks / 5 + still_ticks / 40 + 10);
  EXPECT_GT(static_cast<int>(shard->frames.size()), all - still_ticks / 5);
  EXPECT_EQ(shard->info.still_every, 40);
  fs::remove_all(dir);
}

TEST(Collect, AnotherDriverDrivesWhileTheExpertLabels) {
  // DAgger-style: cruise drives (the record is cruise's own drive), the expert labels the frames.
  std::string dir = temp_dir("driver");
  RouteJob job = collect_job(dir, 160, "", "");
  job.settings["sim.collect.driver"] = "cruise";
  std::map<int, double> speeds;  // tick -> the ego's speed in the drive
  int outputs_with_plan = 0;
  auto rec = run_route_job(job, [&](const World& w, const SensorFrame&, const AgentOutput* out) {
    speeds[w.tick()] = w.ego().speed;
    outputs_with_plan += out && out->plan;  // cruise's outputs carry no plan; the expert's do
  });
  ASSERT_TRUE(rec) << rec.message();
  EXPECT_EQ(outputs_with_plan, 0);
  RouteJob plain;
  plain.suite = job.suite;
  plain.route = job.route;
  plain.seed = job.seed;
  plain.agent = "cruise";
  plain.settings = {{"sim.max_ticks", "160"}};
  auto cruise = run_route_job(plain);
  ASSERT_TRUE(cruise) << cruise.message();
  EXPECT_EQ(rec->ticks, cruise->ticks);
  EXPECT_EQ(rec->status(), cruise->status());
  EXPECT_DOUBLE_EQ(rec->route_completion, cruise->route_completion);
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(dir)) files.push_back(e.path().string());
  ASSERT_EQ(files.size(), 1u);
  auto shard = read_shard(files[0]);
  ASSERT_TRUE(shard) << shard.message();
  EXPECT_EQ(shard->info.agent, "cruise");
  EXPECT_EQ(static_cast<int>(shard->frames.size()), (rec->ticks + 4) / 5);
  // The labels are the expert's: it plans to slow for the walker that cruise drives on towards
  // (its plan covers well under the distance cruise's speed would in 2.5 s).
  int slower = 0;
  for (const auto& f : shard->frames) {
    ASSERT_TRUE(speeds.count(f.step)) << f.step;
    EXPECT_NEAR(f.speed, speeds[f.step], 0.05);
    slower += f.speed > 2.0 && f.expert().speed[9].norm() < 0.5 * 2.5 * f.speed;
  }
  EXPECT_GT(slower, 0);
  // Not the file the expert's own collection of this route and seed writes.
  RouteJob expert = collect_job(dir, 20, "", "");
  auto erec = run_route_job(expert);
  ASSERT_TRUE(erec) << erec.message();
  EXPECT_NE(erec->agent_stats.value("collect_file", std::string()), files[0]);
  fs::remove_all(dir);
}

TEST(Collect, SettingErrorsAreOneLineBeforeTheRouteRuns) {
  std::string dir = temp_dir("errors");
  auto expect_error = [&](RouteJob job, const std::string& needle) {
    auto r = run_route_job(job);
    ASSERT_FALSE(r) << needle;
    EXPECT_EQ(r.message().find('\n'), std::string::npos) << r.message();
    EXPECT_NE(r.message().find(needle), std::string::npos) << r.message();
  };
  RouteJob job = collect_job(dir, 50, "", "");
  job.agent = "cruise";
  expect_error(job, "collection needs the privileged expert agent, not 'cruise'");
  job = collect_job(dir, 50, "0", "");
  expect_error(job, "sim.collect.every: 0 is outside [1, 1000]");
  job = collect_job(dir, 50, "", "-1");
  expect_error(job, "sim.collect.perturb: -1 is outside [0, 5]");
  job = collect_job(dir, 50, "", "");
  job.settings["sim.collect.nope"] = "1";
  expect_error(job, "sim.collect.nope: unknown setting of the world");
  job = collect_job(dir, 50, "", "");
  job.settings.erase("sim.collect.dir");
  job.settings["sim.collect.every"] = "5";
  expect_error(job, "sim.collect.dir is required");
  job = collect_job(dir, 50, "", "");
  job.settings["sim.collect.still_every"] = "12";
  expect_error(job, "sim.collect.still_every: 12 is not a multiple of sim.collect.every (5)");
  job = collect_job(dir, 50, "", "");
  job.settings["sim.collect.driver"] = "expert";
  expect_error(job, "sim.collect.driver: 'expert' is not another agent's name");
  job = collect_job(dir, 50, "", "");
  job.settings["sim.collect.driver"] = "nobody";
  expect_error(job, "sim.collect.driver: ");
  job = collect_job(dir, 50, "", "");
  job.settings["sim.collect.driver_model"] = "x.ckpt";
  expect_error(job, "sim.collect.driver_model needs sim.collect.driver");
  job = collect_job(dir, 50, "", "");
  job.settings["sim.camera"] = "off";
  expect_error(job, "needs the front camera");
  for (const auto& e : fs::directory_iterator(dir)) ADD_FAILURE() << "written: " << e.path();
  fs::remove_all(dir);
}
