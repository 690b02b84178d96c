// PCHIP (core/pchip.h): through the knots, shape-preserving, exact on straight data, the end and
// extremum rules, the equal-spacing forms, and its one-line errors.
#include "core/pchip.h"

#include <gtest/gtest.h>

#include <cmath>

using namespace cvla;

TEST(Pchip, PassesThroughEveryKnot) {
  auto p = Pchip::make({0.0, 0.7, 1.0, 2.5, 4.0, 4.2}, {1.0, -2.0, 3.0, 3.0, 0.5, 7.0});
  ASSERT_TRUE(p) << p.message();
  const std::vector<double> x = {0.0, 0.7, 1.0, 2.5, 4.0, 4.2}, y = {1.0, -2.0, 3.0, 3.0, 0.5, 7.0};
  for (size_t k = 0; k < x.size(); ++k) EXPECT_NEAR((*p)(x[k]), y[k], 1e-12) << k;
}

TEST(Pchip, MonotoneDataStaysMonotoneWhereACubicSplineWouldOvershoot) {
  // A step: flat, a sharp rise, flat. Unequal spacing.
  const std::vector<double> x = {0.0, 1.0, 1.5, 2.0, 2.2, 4.0, 5.0};
  const std::vector<double> y = {0.0, 0.0, 0.1, 3.0, 3.05, 3.05, 3.1};
  auto p = Pchip::make(x, y);
  ASSERT_TRUE(p) << p.message();
  double prev = (*p)(0.0);
  for (double t = 0.001; t <= 5.0; t += 0.001) {
    const double v = (*p)(t);
    EXPECT_GE(v, prev - 1e-12) << "at " << t;
    EXPECT_GE(v, 0.0 - 1e-12);
    EXPECT_LE(v, 3.1 + 1e-12);  // no overshoot above the data
    prev = v;
  }
  // Decreasing data: decreasing curve.
  auto q = Pchip::make({0.0, 0.5, 2.0, 2.1}, {5.0, 4.0, 1.0, 0.0});
  ASSERT_TRUE(q);
  for (double t = 0.0; t < 2.1; t += 0.01) EXPECT_GE((*q)(t), (*q)(t + 0.01) - 1e-12) << t;
}

TEST(Pchip, StraightDataGivesTheStraightLine) {
  auto p = Pchip::make({-1.0, 0.3, 2.0, 5.5}, {-3.0, -0.4, 3.0, 10.0});  // y = 2x - 1
  ASSERT_TRUE(p);
  for (double t = -1.0; t <= 6.0; t += 0.05) EXPECT_NEAR((*p)(t), 2 * t - 1, 1e-12) << t;
  auto two = Pchip::make({0.0, 2.0}, {1.0, 5.0});  // two knots: the secant
  ASSERT_TRUE(two);
  EXPECT_NEAR((*two)(0.5), 2.0, 1e-12);
  EXPECT_NEAR(two->slopes()[0], 2.0, 1e-12);
}

TEST(Pchip, ExtremaOfTheDataAreFlatAndNotExceeded) {
  auto p = Pchip::make({0.0, 1.0, 2.0, 3.0}, {0.0, 2.0, 0.0, 2.0});
  ASSERT_TRUE(p);
  EXPECT_EQ(p->slopes()[1], 0.0);
  EXPECT_EQ(p->slopes()[2], 0.0);
  for (double t = 0.0; t <= 3.0; t += 0.01) {
    EXPECT_LE((*p)(t), 2.0 + 1e-12);
    EXPECT_GE((*p)(t), 0.0 - 1e-12);
  }
}

TEST(Pchip, EqualSpacingUsesTheHarmonicMeanAndTheThreePointEnds) {
  const double x[] = {0.0, 0.25, 0.5, 0.75}, y[] = {0.0, 1.0, 3.0, 3.5};
  double d[4];
  pchip_slopes(x, y, 4, d);
  const double a = 4.0, b = 8.0, c = 2.0;  // the secants
  EXPECT_EQ(d[1], 2.0 / (1.0 / a + 1.0 / b));
  EXPECT_EQ(d[2], 2.0 / (1.0 / b + 1.0 / c));
  EXPECT_EQ(d[0], (3.0 * a - b) / 2.0);
  EXPECT_EQ(d[3], (3.0 * c - b) / 2.0 > 0 ? (3.0 * c - b) / 2.0 : 0.0);  // (6 - 8) / 2 < 0: sign differs -> 0
  EXPECT_EQ(d[3], 0.0);
}

TEST(Pchip, BadKnotsAreOneLineErrors) {
  auto e1 = Pchip::make({0.0, 1.0, 1.0}, {0.0, 1.0, 2.0});
  ASSERT_FALSE(e1);
  EXPECT_NE(e1.message().find("not strictly increasing at knot 2"), std::string::npos) << e1.message();
  auto e2 = Pchip::make({0.0}, {0.0});
  ASSERT_FALSE(e2);
  EXPECT_NE(e2.message().find("at least 2 knots"), std::string::npos);
  auto e3 = Pchip::make({0.0, 1.0}, {0.0, NAN});
  ASSERT_FALSE(e3);
  EXPECT_NE(e3.message().find("knot 1 is not finite"), std::string::npos);
  auto e4 = Pchip::make({0.0, 1.0}, {0.0});
  ASSERT_FALSE(e4);
  EXPECT_EQ(e4.message().find('\n'), std::string::npos);
}
