// The separating-axis test of the critic (and core's) against two independent polygon checks on
// thousands of random rotated box pairs: Sutherland-Hodgman clipping area, and edge crossings plus
// containment.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "core/geometry.h"
#include "engine/criticdrive/box_test.h"
#include "engine/criticdrive/perturb.h"

using namespace cvla;
using namespace cvla::criticdrive;

namespace {

using Poly = std::vector<Vec2>;

// Sutherland-Hodgman: `subject` clipped by the convex, counter-clockwise `clip`.
Poly clip_polygon(const Poly& subject, const Poly& clip) {
  Poly out = subject;
  for (size_t i = 0; i < clip.size() && !out.empty(); ++i) {
    Vec2 a = clip[i], b = clip[(i + 1) % clip.size()];
    auto inside = [&](const Vec2& p) { return cross2(b - a, p - a) >= 0; };
    auto intersect = [&](const Vec2& p, const Vec2& q) {
      Vec2 r = q - p, s = b - a;
      double t = cross2(a - p, s) / cross2(r, s);
      return Vec2(p + r * t);
    };
    Poly in = out;
    out.clear();
    for (size_t j = 0; j < in.size(); ++j) {
      Vec2 p = in[j], q = in[(j + 1) % in.size()];
      bool pi = inside(p), qi = inside(q);
      if (pi && qi) out.push_back(q);
      else if (pi && !qi) out.push_back(intersect(p, q));
      else if (!pi && qi) out.push_back(intersect(p, q)), out.push_back(q);
    }
  }
  return out;
}

double area(const Poly& p) {
  double a = 0;
  for (size_t i = 0; i < p.size(); ++i) a += cross2(p[i], p[(i + 1) % p.size()]);
  return 0.5 * a;
}

bool point_in_convex(const Vec2& p, const Poly& c) {
  for (size_t i = 0; i < c.size(); ++i)
    if (cross2(c[(i + 1) % c.size()] - c[i], p - c[i]) < 0) return false;
  return true;
}

bool edges_or_containment(const Poly& a, const Poly& b) {
  for (size_t i = 0; i < a.size(); ++i)
    for (size_t j = 0; j < b.size(); ++j)
      if (segments_intersect(a[i], a[(i + 1) % a.size()], b[j], b[(j + 1) % b.size()])) return true;
  return point_in_convex(a[0], b) || point_in_convex(b[0], a);
}

}  // namespace

TEST(CriticSat, AgreesWithPolygonClippingOnRandomRotatedBoxes) {
  SeedStream rng(20240611);
  int overlaps = 0, separate = 0, skipped = 0;
  constexpr int kPairs = 20000;
  for (int n = 0; n < kPairs; ++n) {
    OrientedBox a{Vec2(rng.uniform(-4, 4), rng.uniform(-4, 4)), rng.uniform(-kPi, kPi), rng.uniform(0.1, 3.0),
                  rng.uniform(0.1, 1.5)};
    OrientedBox b{Vec2(rng.uniform(-4, 4), rng.uniform(-4, 4)), rng.uniform(-kPi, kPi), rng.uniform(0.1, 3.0),
                  rng.uniform(0.1, 1.5)};
    Poly pa = a.corners(), pb = b.corners();
    double inter = std::abs(area(clip_polygon(pa, pb)));
    bool by_edges = edges_or_containment(pa, pb);
    FastBox fa(a.center, a.yaw, a.half_length, a.half_width), fb(b.center, b.yaw, b.half_length, b.half_width);
    bool sat = fast_overlap(fa, fb);
    if (inter > 0 && inter < 1e-9) {  // grazing contact: the three tests may round differently
      ++skipped;
      continue;
    }
    bool clip = inter > 0;
    ASSERT_EQ(sat, clip) << "pair " << n << " area " << inter;
    ASSERT_EQ(sat, by_edges) << "pair " << n;
    ASSERT_EQ(sat, sat_overlap(fa, fb)) << "the circle early-out changed the answer, pair " << n;
    ASSERT_EQ(sat, boxes_overlap(a, b)) << "core disagrees, pair " << n;
    (sat ? overlaps : separate)++;
  }
  EXPECT_GT(overlaps, kPairs / 5);
  EXPECT_GT(separate, kPairs / 5);
  EXPECT_LT(skipped, 10);
}

TEST(CriticSat, TouchingCountsAsOverlap) {
  FastBox a(Vec2(0, 0), 0.0, 2.0, 1.0);
  EXPECT_TRUE(fast_overlap(a, FastBox(Vec2(4.0, 0), 0.0, 2.0, 1.0)));
  EXPECT_FALSE(fast_overlap(a, FastBox(Vec2(4.0 + 1e-9, 0), 0.0, 2.0, 1.0)));
  // Rotated 45 degrees: the corner reaches down to y = 3 - sqrt(2).
  EXPECT_FALSE(fast_overlap(a, FastBox(Vec2(0, 3.0), kPi / 4, 1, 1)));
  EXPECT_TRUE(fast_overlap(a, FastBox(Vec2(0, 2.3), kPi / 4, 1, 1)));
  // Bounding circles apart implies no overlap; circles overlapping does not imply it.
  FastBox far(Vec2(10, 0), 0.3, 2.0, 1.0);
  EXPECT_TRUE(circles_apart(a, far));
  FastBox corner(Vec2(2.4, 1.4), kPi / 4, 0.5, 0.5);  // its edge x + y = 3.09 passes (2, 1)
  EXPECT_FALSE(circles_apart(a, corner));
  EXPECT_FALSE(sat_overlap(a, corner));
}
