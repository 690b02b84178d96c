// The theorem check (engine/train/theorem.h): the estimates on hand-made numbers, the exact
// nearest-neighbour distance against brute force, and the whole analysis on a tiny model.
#include <gtest/gtest.h>

#include <random>

#include "engine/criticdrive/synthetic.h"
#include "engine/model/engine.h"
#include "engine/train/theorem.h"
#include "tests/tiny_model.h"

namespace cvla::train {
namespace {

Plan straight(double v, double lateral = 0.0) {
  Plan p;
  for (int i = 0; i < kRoutePoints; ++i) p.route[static_cast<size_t>(i)] = Vec2(i + 1.0, lateral);
  for (int i = 0; i < kSpeedPoints; ++i) p.speed[static_cast<size_t>(i)] = Vec2(v * 0.25 * (i + 1), lateral);
  return p;
}

TEST(Theorem, DistanceIsTheEuclideanNormOverSixtyCoordinates) {
  // A 1 m lateral shift moves all 30 points by 1 m: sqrt(30).
  EXPECT_NEAR(action_distance(straight(5), straight(5, 1.0)), std::sqrt(30.0), 1e-12);
  EXPECT_EQ(action_distance(straight(5), straight(5)), 0.0);
  EXPECT_EQ(action_vector(straight(5)).size(), static_cast<size_t>(kActionDims));
}

TEST(Theorem, ConstantsFromOneFrame) {
  FrameEvidence f;
  f.a = {straight(5), straight(5, 1.0), straight(5, 1.0)};  // the last two coincide: no pair
  f.c = {straight(5), straight(5, 0.5), straight(5, 0.5)};
  f.qa = {1.0, 4.0 / 6, 4.0 / 6};
  f.qc = {1.0, 5.0 / 6, 4.0 / 6};
  f.q_star = 1.0;
  std::vector<double> beta, lq, lc;
  estimate_constants(f, &beta, &lq, &lc);
  // beta only where Q(A) < Q*: (5/6 - 4/6) / (1 - 4/6) = 0.5, and 0 for the unimproved one.
  ASSERT_EQ(beta.size(), 2u);
  EXPECT_NEAR(beta[0], 0.5, 1e-12);
  EXPECT_NEAR(beta[1], 0.0, 1e-12);
  // Pairs (0,1) and (0,2): |dQ| = 1/3 over sqrt(30); the critic halves the distance.
  ASSERT_EQ(lq.size(), 2u);
  EXPECT_NEAR(lq[0], (1.0 / 3) / std::sqrt(30.0), 1e-12);
  EXPECT_NEAR(lc[0], 0.5, 1e-12);
}

TEST(Theorem, BoundAndQuantile) {
  // beta Q* + (1 - beta) Q0 - rho L_Q (1 - beta + L_C)
  EXPECT_NEAR(theorem1_bound(0.1, 1.0, 0.5, 2.0, 0.05, 0.8), 0.1 + 0.45 - 2.0 * 0.05 * 1.7, 1e-12);
  EXPECT_NEAR(theorem1_bound(0.1, 1.0, 0.5, 0.0, 0.05, 0.8), 0.55, 1e-12);  // on T: no penalty
  EXPECT_EQ(quantile({}, 0.5), 0.0);
  EXPECT_NEAR(quantile({3, 1, 2, 4}, 0.5), 2.5, 1e-12);
  EXPECT_NEAR(quantile({3, 1, 2, 4}, 1.0), 4.0, 1e-12);
  EXPECT_NEAR(quantile({3, 1, 2, 4}, 0.0), 1.0, 1e-12);
}

TEST(Theorem, NearestTrainingActionEqualsBruteForce) {
  std::mt19937_64 rng(4);
  std::normal_distribution<double> g(0.0, 3.0);
  auto random_plan = [&] {
    Plan p;
    for (auto& v : p.route) v = Vec2(g(rng), g(rng));
    for (auto& v : p.speed) v = Vec2(g(rng), g(rng));
    return p;
  };
  ActionSet T;
  std::vector<Plan> rows;
  for (int i = 0; i < 9000; ++i) rows.push_back(random_plan()), T.add(rows.back());  // more than one block
  std::vector<Plan> q = {random_plan(), random_plan(), rows[8500]};
  auto d = T.distances(q);
  ASSERT_EQ(d.size(), 3u);
  for (size_t j = 0; j < q.size(); ++j) {
    double best = 1e300;
    for (const auto& r : rows) best = std::min(best, action_distance(q[j], r));
    EXPECT_NEAR(d[j], best, 1e-4) << j;
  }
  EXPECT_NEAR(d[2], 0.0, 1e-6);  // a training action is on T
}

TEST(Theorem, WholeAnalysisOnATinyModel) {
  auto engine = model::Engine::create(cvla::testing::tiny_model_config(), 3);
  ASSERT_TRUE(engine);
  auto frame = [](int64_t i, bool with_actions) -> Result<TheoremFrame> {
    TheoremFrame f;
    f.route_key = "synthetic/" + std::to_string(i);
    f.scene = criticdrive::synthetic_frame(100 + static_cast<uint64_t>(i), 6);
    f.input.step = static_cast<int>(i);
    f.input.front.width = 64, f.input.front.height = 32, f.input.front.channels = 3;
    f.input.front.data.assign(64 * 32 * 3, static_cast<uint8_t>(40 + i));
    f.input.speed = f.scene.ego_speed;
    f.input.target_points = {Vec2(20, 0), Vec2(40, 0)};
    if (with_actions) f.actions = {f.scene.expert, f.scene.rough, straight(f.scene.ego_speed * 1.5)};
    return f;
  };
  ActionSet T;
  for (int i = 0; i < 5; ++i) T.add(frame(i, true)->scene.rough);
  auto rep = analyze_theorem(
      *engine, 5, [&](int64_t i) { return frame(i, true); }, 4, [&](int64_t i) { return frame(50 + i, false); }, T,
      TheoremOptions{});
  ASSERT_TRUE(rep) << rep.message();
  EXPECT_EQ(rep->train_frames, 5);
  EXPECT_EQ(rep->train_actions, 15);
  EXPECT_EQ(rep->lq.size(), rep->lc.size());
  EXPECT_GT(rep->lq.size(), 0u);
  ASSERT_EQ(rep->heldout.size(), 4u);
  EXPECT_EQ(rep->improved + rep->same + rep->worse, 4);
  int64_t holds = 0;
  for (const auto& h : rep->heldout) {
    EXPECT_GE(h.q_star, std::max(h.q0, h.q1));
    EXPECT_GT(h.rho0, 0.0);
    EXPECT_NEAR(h.bound, theorem1_bound(rep->beta_mean, h.q_star, h.q0, h.rho0, rep->lq_bound, rep->lc_bound), 1e-12);
    EXPECT_EQ(h.holds, h.q1 >= h.bound - 1e-12);
    holds += h.holds;
  }
  EXPECT_EQ(holds, rep->holds);
  auto j = rep->to_json();
  EXPECT_EQ(j["heldout_summary"]["frames"], 4);
  EXPECT_EQ(j["histograms"]["L_Q"]["counts"].size(), 40u);
  EXPECT_NE(rep->to_text().find("bound holds"), std::string::npos);
  // A stage-1 failure reading a frame is an error naming it, not a crash.
  auto bad = analyze_theorem(
      *engine, 1, [](int64_t) -> Result<TheoremFrame> { return Status::error("frame 7: unreadable"); }, 0,
      [&](int64_t i) { return frame(i, false); }, T, TheoremOptions{});
  ASSERT_FALSE(bad);
  EXPECT_NE(bad.message().find("frame 7"), std::string::npos);
}

}  // namespace
}  // namespace cvla::train
