// EPAS perturbations: scaling factors in their ranges, lane deviations reach their offset, forced
// collisions overlap the chosen actor at t_crash according to the annotator, every perturbed
// trajectory within the bicycle's limits, the mixture and the seed.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>

#include "core/lane_map.h"
#include "engine/criticdrive/perturb.h"
#include "engine/criticdrive/synthetic.h"
#include "tests/engine/criticdrive_test_util.h"

using namespace cvla;
using namespace cvla::criticdrive;
using namespace cvla::criticdrive::testing;

namespace {

// The road of the critic tests: ego lane along +x at y = 0 (3.5 m), same-direction lane at
// y = 3.5, opposite lane at y = 7, parking lane at y = -3 (2.5 m), sidewalk at y = -5.25 (2 m).
LaneMap test_road() {
  LaneMap m;
  auto add = [&](const char* id, LaneKind k, double y, double w, bool reverse) {
    Lane l;
    l.id = id;
    l.edge_id = id;
    l.kind = k;
    l.width = w;
    std::vector<Vec2> pts = {Vec2(-50, y), Vec2(100, y)};
    if (reverse) std::swap(pts[0], pts[1]);
    l.shape = Polyline(pts);
    m.add(l);
  };
  add("ego", LaneKind::Driving, 0.0, 3.5, false);
  add("left", LaneKind::Driving, 3.5, 3.5, false);
  add("opposite", LaneKind::Driving, 7.0, 3.5, true);
  add("parking", LaneKind::Parking, -3.0, 2.5, false);
  add("bike", LaneKind::Bike, -4.75, 1.0, false);  // ignored by the zone search
  add("sidewalk", LaneKind::Sidewalk, -6.25, 2.0, false);
  m.build();
  return m;
}

double menger_curvature(const Vec2& a, const Vec2& b, const Vec2& c) {
  double den = (b - a).norm() * (c - b).norm() * (c - a).norm();
  return den > 0 ? 2.0 * std::abs(cross2(b - a, c - a)) / den : 0.0;
}

// Checks a perturbed action against the bicycle's limits, from its statistics and from its points.
void expect_feasible(const Perturbation& p, double v0, const std::string& what) {
  const Retracked& r = p.track;
  EXPECT_LE(r.max_abs_curvature, kMaxCurvature + 1e-12) << what;
  EXPECT_LE(r.max_lateral_accel, kMaxLateralAccel + 1e-9) << what;
  EXPECT_LE(r.max_accel, kMaxAccel + 1e-12) << what;
  EXPECT_GE(r.min_accel, -kMaxDecel - 1e-12) << what;
  // From the points themselves: curvature of consecutive route points (origin first) ...
  Vec2 prev2 = Vec2::Zero(), prev1 = r.plan.route[0];
  for (int i = 1; i < kRoutePoints; ++i) {
    double k = menger_curvature(prev2, prev1, r.plan.route[i]);
    EXPECT_LE(k, kMaxCurvature * 1.02 + 1e-3) << what << " point " << i;
    prev2 = prev1;
    prev1 = r.plan.route[i];
  }
  // ... and accelerations between consecutive speed intervals.
  auto v = speed_profile(r.plan.speed);
  for (int k = 0; k + 1 < kSpeedPoints; ++k) {
    double a = (v[k + 1] - v[k]) / kSpeedDt;
    EXPECT_LE(a, kMaxAccel + 0.3) << what << " interval " << k;
    EXPECT_GE(a, -kMaxDecel - 0.3) << what << " interval " << k;
  }
  (void)v0;
}

}  // namespace

TEST(CriticPerturb, VelocityScalingFactorsInsideTheirRanges) {
  std::vector<AdjacentZone> no_zones;
  int inc = 0, red = 0;
  for (uint64_t f = 0; f < 60; ++f) {
    CriticInput in = synthetic_frame(f, 0);
    for (const auto& p : sample_perturbations(in, no_zones, f)) {
      if (p.kind == PerturbKind::IncreaseSpeed) {
        ++inc;
        EXPECT_GE(p.gamma, kAggressiveGammaMin);
        EXPECT_LT(p.gamma, kAggressiveGammaMax);
      } else {
        ASSERT_EQ(p.kind, PerturbKind::ReduceSpeed);  // no zones, no actors: speed only
        ++red;
        EXPECT_GE(p.gamma, kCautiousGammaMin);
        EXPECT_LT(p.gamma, kCautiousGammaMax);
      }
    }
  }
  EXPECT_GT(inc, 200);
  EXPECT_GT(red, 200);
  // The re-tracked distance follows the factor (after the transient from the current speed).
  CriticInput in = base_input(8.0);
  double expert_s = in.expert.speed[9].x();
  EXPECT_GT(scale_speed(in, 1.4).track.driven_at_horizon, 1.25 * expert_s);
  EXPECT_LT(scale_speed(in, 0.5).track.driven_at_horizon, 0.65 * expert_s);
  // The route stays the expert's.
  Perturbation p = scale_speed(in, 1.3);
  for (int i = 0; i < kRoutePoints; ++i) EXPECT_NEAR(p.action().route[i].y(), 0.0, 1e-9);
}

TEST(CriticPerturb, AdjacentZonesFromTheLaneMap) {
  LaneMap road = test_road();
  auto zones = find_adjacent_zones(road, Pose2{Vec2(10, 0.3), 0.05});
  ASSERT_EQ(zones.size(), 4u);
  EXPECT_EQ(zones[0].kind, ZoneKind::SameDirectionLane);
  EXPECT_NEAR(zones[0].offset, 3.5, 1e-9);
  EXPECT_EQ(zones[1].kind, ZoneKind::OppositeLane);
  EXPECT_NEAR(zones[1].offset, 7.0, 1e-9);
  EXPECT_EQ(zones[2].kind, ZoneKind::ParkingLane);
  EXPECT_NEAR(zones[2].offset, -3.0, 1e-9);
  EXPECT_EQ(zones[3].kind, ZoneKind::Sidewalk);
  EXPECT_NEAR(zones[3].offset, -6.25, 1e-9);
  // From the opposite lane (heading -x) the ego's own lane is the opposite one, on its left.
  auto back = find_adjacent_zones(road, Pose2{Vec2(10, 7.0), kPi});
  ASSERT_GE(back.size(), 2u);
  EXPECT_EQ(back[0].kind, ZoneKind::OppositeLane);
  EXPECT_NEAR(back[0].offset, 3.5, 1e-9);
  EXPECT_EQ(back[1].kind, ZoneKind::OppositeLane);
  EXPECT_NEAR(back[1].offset, 7.0, 1e-9);
}

TEST(CriticPerturb, LaneDeviationReachesTheTargetOffsetAfterItsTransition) {
  LaneMap road = test_road();
  auto zones = find_adjacent_zones(road, Pose2{Vec2(0, 0), 0.0});
  ASSERT_EQ(zones.size(), 4u);
  int checked = 0, checked_end = 0;
  for (double v : {3.0, 6.0, 8.0, 12.0}) {
    CriticInput in = base_input(v);
    for (const auto& z : zones)
      for (int ks : {0, 2, 4, 8})
        for (int lt : {4, 7, 10}) {
          Perturbation p = deviate_lane(in, z, ks, lt);
          std::string what = fmt::format("v {} zone {} k_start {} L {}", v, to_string(z.kind), ks, lt);
          expect_feasible(p, v, what);
          // The bicycle needs some metres after the transition, more at speed (ours: 3 m plus 0.6 s
          // of travel), and the transition cannot be shorter than its shortest S-curve for this
          // offset (two arcs of the smallest radius allowed at this speed). From there on the route
          // is at the target offset, within max(0.5 m, 25 % of it): pure pursuit under the
          // steering-rate and curvature limits overshoots an abrupt swerve of several metres. It
          // never overshoots by more than a quarter of the offset.
          const double radius = std::max(1.0 / kMaxCurvature, v * v / kMaxLateralAccel);
          const double theta = std::acos(std::max(-1.0, 1.0 - std::abs(z.offset) / (2 * radius)));
          const int trans = std::max(lt, static_cast<int>(std::ceil(2 * radius * std::sin(theta))));
          const int settle = 3 + static_cast<int>(std::ceil(0.6 * v));
          const double tol = std::max(0.5, 0.25 * std::abs(z.offset));
          for (int i = 0; i < kRoutePoints; ++i) {
            double y = p.action().route[i].y();
            EXPECT_LE(std::abs(y), 1.25 * std::abs(z.offset) + 0.1) << what << " point " << i;
            if (i + 1 >= ks + trans + settle) {
              ++checked;
              EXPECT_NEAR(y, z.offset, tol) << what << " point " << i;
            }
          }
          if (ks + trans + settle <= 17) {
            ++checked_end;
            EXPECT_NEAR(p.action().route[kRoutePoints - 1].y(), z.offset, tol) << what;
          }
          // The annotator sees the deviation; entering a forbidden zone is a rule violation.
          CriticInput a = in;
          a.rough = p.action();
          a.lanes = &road;
          Critique c = annotate(a);
          EXPECT_EQ(c.rule_violation, forbidden(z.kind)) << what;
        }
  }
  EXPECT_GT(checked, 250);  // the settled points checked are not a handful
  EXPECT_GT(checked_end, 15);
  std::printf("lane deviation: %d settled points, %d route ends checked\n", checked, checked_end);
}

TEST(CriticPerturb, ForcedCollisionOverlapsTheChosenActorAtTCrash) {
  // A car standing ahead, slightly off the path.
  CriticInput in = base_input(6.0);
  in.actors.push_back(standing_actor("car", ActorClass::Vehicle, 18.0, 1.0));
  auto p = force_collision(in, 0, 7);
  ASSERT_TRUE(p.has_value());
  EXPECT_TRUE(annotator_overlaps(in, p->action(), 0, 7));
  EXPECT_NEAR(p->delta_nominal, 2.45 + 2.25, 1e-12);
  EXPECT_LE(p->delta_used, p->delta_nominal);
  EXPECT_NEAR(p->v_crash, (std::hypot(18.0, 1.0) - p->delta_used) / 2.0, 1e-9);
  expect_feasible(*p, 6.0, "standing car");
  CriticInput a = in;
  a.rough = p->action();
  EXPECT_TRUE(annotate(a).risks[kCollision]);

  // Random scenes: every synthesised collision overlaps its actor at its t_crash.
  int tried = 0, made = 0;
  for (uint64_t f = 0; f < 150; ++f) {
    CriticInput s = synthetic_frame(f, 10);
    auto cands = collision_candidates(s);
    for (size_t i = 0; i < cands.size(); i += std::max<size_t>(1, cands.size() / 4)) {
      ++tried;
      auto q = force_collision(s, cands[i].actor, cands[i].step);
      if (!q) continue;
      ++made;
      EXPECT_EQ(q->actor, cands[i].actor);
      EXPECT_EQ(q->crash_step, cands[i].step);
      CollisionDetail d;
      check_collisions(s, q->action(), &d);
      OrientedBox eb = ego_box(s, d, q->crash_step), ab = actor_box(s.actors[q->actor], q->crash_step);
      EXPECT_TRUE(boxes_overlap(eb, ab)) << "frame " << f << " candidate " << i;
      EXPECT_TRUE(d.hit);
      expect_feasible(*q, s.ego_speed, fmt::format("frame {} candidate {}", f, i));
    }
  }
  std::printf("forced collision: %d of %d candidates confirmed by the annotator\n", made, tried);
  EXPECT_GT(tried, 100);
  EXPECT_GT(made, tried / 2) << made << " of " << tried;
}

TEST(CriticPerturb, EveryPerturbedTrajectoryRespectsTheBicycleLimits) {
  LaneMap road = test_road();
  auto zones = find_adjacent_zones(road, Pose2{Vec2(0, 0), 0.0});
  for (uint64_t f = 0; f < 80; ++f) {
    CriticInput in = synthetic_frame(f, 10);
    for (const auto& p : sample_perturbations(in, zones, 1000 + f))
      expect_feasible(p, in.ego_speed, fmt::format("frame {} {}", f, to_string(p.kind)));
  }
}

TEST(CriticPerturb, DefaultMixtureAndSeeds) {
  LaneMap road = test_road();
  auto zones = find_adjacent_zones(road, Pose2{Vec2(0, 0), 0.0});
  std::map<PerturbKind, int> count;
  int total = 0;
  for (uint64_t f = 0; f < 300; ++f) {
    CriticInput in = base_input(6.0);
    in.actors.push_back(standing_actor("car", ActorClass::Vehicle, 14.0 + f % 7, 0.5 * (f % 3)));
    auto ps = sample_perturbations(in, zones, f);
    ASSERT_EQ(ps.size(), static_cast<size_t>(kPerturbationsPerFrame));
    for (const auto& p : ps) ++count[p.kind], ++total;
  }
  auto share = [&](PerturbKind k) { return static_cast<double>(count[k]) / total; };
  EXPECT_NEAR(share(PerturbKind::IncreaseSpeed), kMixIncrease, 0.03);
  EXPECT_NEAR(share(PerturbKind::ReduceSpeed), kMixReduce, 0.03);
  EXPECT_NEAR(share(PerturbKind::LaneDeviation), kMixLane, 0.02);
  EXPECT_NEAR(share(PerturbKind::Collision), kMixCollision, 0.025);
  // The same seed gives the same perturbations; another seed others.
  CriticInput in = synthetic_frame(5, 10);
  auto a = sample_perturbations(in, zones, 77), b = sample_perturbations(in, zones, 77),
       c = sample_perturbations(in, zones, 78);
  ASSERT_EQ(a.size(), b.size());
  bool differs = false;
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].kind, b[i].kind);
    EXPECT_EQ(a[i].gamma, b[i].gamma);
    EXPECT_EQ(a[i].action().route[19], b[i].action().route[19]);
    if (i < c.size() && (a[i].kind != c[i].kind || a[i].gamma != c[i].gamma)) differs = true;
  }
  EXPECT_TRUE(differs);
  // Lane deviation parameters in their ranges.
  for (const auto& p : a)
    if (p.kind == PerturbKind::LaneDeviation) {
      EXPECT_GE(p.k_start, 0);
      EXPECT_LE(p.k_start, kLaneStartMax);
      EXPECT_GE(p.l_trans, kLaneTransMin);
      EXPECT_LE(p.l_trans, kLaneTransMax);
    }
}
