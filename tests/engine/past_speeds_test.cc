// PastSpeeds: the ego's recent speeds as a speed_history critic reads them, on both sides of the
// standing rule's grace.
#include <gtest/gtest.h>

#include <vector>

#include "engine/past_speeds.h"

using namespace cvla;

namespace {

// Ticks of 1/16 s, so times are exact and kStillGrace (2 s) is exactly 32 ticks.
SensorFrame tick(int step, double speed) {
  SensorFrame f;
  f.step = step;
  f.time = step / 16.0;
  f.speed = speed;
  return f;
}

TEST(PastSpeeds, AreTheRememberedSpeedsFiveAndTenTicksBack) {
  PastSpeeds p;
  for (int s = 1; s <= 11; ++s) p.remember(tick(s, 3.0 + s));
  SensorFrame f = p.fill(tick(11, 14.0));
  EXPECT_TRUE(f.past_speed_known[0] && f.past_speed_known[1]);
  EXPECT_DOUBLE_EQ(f.past_speed[0], 9.0);  // step 6
  EXPECT_DOUBLE_EQ(f.past_speed[1], 4.0);  // step 1
  // The route's start: nothing that far back.
  PastSpeeds q;
  for (int s = 1; s <= 7; ++s) q.remember(tick(s, 1.0));
  SensorFrame g = q.fill(tick(7, 1.0));
  EXPECT_TRUE(g.past_speed_known[1] == false && g.past_speed[1] == 0.0);
  EXPECT_TRUE(g.past_speed_known[0]);
  q.clear();
  EXPECT_FALSE(q.fill(tick(7, 1.0)).past_speed_known[0]);
}

// Steps 1..speeds.size() with those speeds, remembered and filled step by step as the agent does.
std::vector<SensorFrame> drive(PastSpeeds& p, const std::vector<double>& speeds) {
  std::vector<SensorFrame> out(speeds.size() + 1);
  for (size_t s = 1; s <= speeds.size(); ++s) {
    SensorFrame f = tick(static_cast<int>(s), speeds[s - 1]);
    p.remember(f);
    out[s] = p.fill(f);
  }
  return out;
}

// Standing from step 100: a tick stood for 2.0 s (step 132) is still known, one stood for 2.0625 s
// (step 133) is not, as the dataset has it; agent.standing_history=known keeps them all; moving
// again from step 144 makes the new ticks known.
TEST(PastSpeeds, ATickAfterMoreThanTheGraceOfStandingIsUnknownAsInTheDataset) {
  std::vector<double> speeds(99, 5.0);
  speeds.resize(143, 0.05);  // below kStillSpeed from step 100
  speeds.resize(149, 0.5);
  for (bool standing_known : {false, true}) {
    SCOPED_TRACE(standing_known);
    PastSpeeds p(standing_known);
    auto f = drive(p, speeds);
    EXPECT_TRUE(f[137].past_speed_known[0] && f[137].past_speed_known[1]);  // back to 132 (2.0 s), 127
    EXPECT_DOUBLE_EQ(f[137].past_speed[0], 0.05);
    EXPECT_EQ(f[138].past_speed_known[0], standing_known);  // 133: 2.0625 s
    EXPECT_TRUE(f[138].past_speed_known[1]);                // 128
    EXPECT_EQ(f[143].past_speed_known[0], standing_known);  // 138
    EXPECT_EQ(f[143].past_speed_known[1], standing_known);  // 133
    if (!standing_known) {
      EXPECT_EQ(f[143].past_speed[0], 0.0);
    }
    EXPECT_TRUE(f[149].past_speed_known[0]);  // 144: moving
    EXPECT_DOUBLE_EQ(f[149].past_speed[0], 0.5);
    EXPECT_EQ(f[149].past_speed_known[1], standing_known);  // 139: standing > 2 s
  }
}

// A short stop (kStillGrace or less) keeps every tick known: the dataset kept those frames.
TEST(PastSpeeds, AShortStopStaysKnown) {
  std::vector<double> speeds(10, 4.0);
  speeds.resize(42, 0.0);  // stood from step 11: 1.9375 s at step 42
  speeds.resize(52, 2.0);
  PastSpeeds p;
  auto f = drive(p, speeds);
  for (int at = 11; at <= 52; ++at) EXPECT_TRUE(f[at].past_speed_known[0] && f[at].past_speed_known[1]) << at;
}

}  // namespace
