#include <gtest/gtest.h>

#include "core/geometry.h"

using namespace cvla;

TEST(Geometry, BoxesOverlapSeparatingAxis) {
  OrientedBox a{{0, 0}, 0, 2, 1};
  OrientedBox b{{3.9, 0}, 0, 2, 1};
  OrientedBox c{{4.1, 0}, 0, 2, 1};
  EXPECT_TRUE(boxes_overlap(a, b));
  EXPECT_FALSE(boxes_overlap(a, c));
  // Rotated 45 degrees: corner reaches 2*sqrt(2)*... check separation on the rotated axis.
  OrientedBox d{{0, 3.0}, kPi / 4, 1, 1};  // reaches down to y = 3 - sqrt(2) = 1.586
  EXPECT_FALSE(boxes_overlap(a, d));
  OrientedBox e{{0, 2.3}, kPi / 4, 1, 1};  // reaches y = 0.886 < 1
  EXPECT_TRUE(boxes_overlap(a, e));
}

TEST(Geometry, PolylineProjectionSignedLateral) {
  Polyline pl({{0, 0}, {10, 0}, {10, 10}});
  EXPECT_DOUBLE_EQ(pl.length(), 20.0);
  auto pr = pl.project({5, 2});
  EXPECT_NEAR(pr.s, 5.0, 1e-12);
  EXPECT_NEAR(pr.lateral, 2.0, 1e-12);
  auto pr2 = pl.project({12, 5});
  EXPECT_NEAR(pr2.lateral, -2.0, 1e-12);
  EXPECT_NEAR(pr2.s, 15.0, 1e-12);
  auto rs = pl.resampled(1.0);
  EXPECT_EQ(rs.size(), 21u);
}

TEST(Geometry, WrapAndPymod) {
  EXPECT_NEAR(wrap_angle(3 * kPi / 2), -kPi / 2, 1e-12);
  EXPECT_NEAR(pymod(-30, 360), 330, 1e-12);
}
