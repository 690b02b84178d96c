// The worker's keyframe log on a real route: the layout of worker/keyframes.h, sampled as stated.
#include <gtest/gtest.h>

#include "sim/world.h"
#include "worker/keyframes.h"
#include "worker/route_job.h"

namespace cvla {
namespace {

TEST(Keyframes, RealRouteGivesTheDocumentedLayout) {
  RouteJob job;
  job.suite = "smoke";
  job.route = 0;
  job.seed = 0;
  job.agent = "expert";
  KeyframeLog log(20);
  int ticks = 0;
  auto rec = run_route_job(job, [&](const World& w, const SensorFrame& f, const AgentOutput* out) {
    ++ticks;
    log.on_tick(w, f, out);
  });
  ASSERT_TRUE(rec) << rec.message();
  nlohmann::json j = log.to_json();
  EXPECT_EQ(j["version"], 1);
  ASSERT_GT(ticks, 40);
  EXPECT_EQ(j["speed"].size(), size_t(ticks / KeyframeLog::kSpeedEveryTicks));
  size_t expect = std::min<size_t>((ticks + 19) / 20, KeyframeLog::kMaxKeyframes);
  EXPECT_LE(j["keyframes"].size(), expect);
  EXPECT_GE(j["keyframes"].size(), std::min<size_t>(expect, KeyframeLog::kMaxKeyframes / 2));
  EXPECT_GE(j["route"].size(), 2u);
  const auto& k = j["keyframes"][0];
  EXPECT_EQ(k["t"], 0.05);
  ASSERT_EQ(k["ego"].size(), 5u);
  ASSERT_TRUE(k["plan"].is_object()) << "the expert plans";
  EXPECT_EQ(k["plan"]["route"].size(), 20u);
  EXPECT_EQ(k["plan"]["speed"].size(), 10u);
  for (const auto& a : k["actors"]) EXPECT_EQ(a.size(), 7u);
  EXPECT_LT(j.dump().size(), 200000u) << "kept compact";
}

}  // namespace
}  // namespace cvla
