// py_round / py_repr against values printed by CPython 3 (round(x, n), repr(x)).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/pyround.h"

using namespace cvla;

TEST(PyRound, HalfwayCasesFollowTheExactBinaryValue) {
  EXPECT_EQ(py_round(2.675, 2), 2.67);   // 2.67499999999999982236431605997495353221893310546875
  EXPECT_EQ(py_round(-2.675, 2), -2.67);
  EXPECT_EQ(py_round(1.005, 2), 1.0);    // 1.00499999999999989...
  EXPECT_EQ(py_round(99.995, 2), 100.0); // 99.99500000000000454...
  EXPECT_EQ(py_round(0.0005, 3), 0.001);
  EXPECT_EQ(py_round(0.0015, 3), 0.002);
}

TEST(PyRound, ExactTiesGoToEven) {
  EXPECT_EQ(py_round(0.125, 2), 0.12);
  EXPECT_EQ(py_round(0.375, 2), 0.38);
  EXPECT_EQ(py_round(2.5, 0), 2.0);
  EXPECT_EQ(py_round(3.5, 0), 4.0);
  EXPECT_EQ(py_round(0.5, 0), 0.0);
  double nz = py_round(-0.5, 0);
  EXPECT_EQ(nz, 0.0);
  EXPECT_TRUE(std::signbit(nz));  // Python: -0.0
}

TEST(PyRound, ScoresToSixDigits) {
  EXPECT_EQ(py_round(100.0 / 3.0 * 1.0000000000000002, 6), 33.333333);
  EXPECT_EQ(py_round(39.88075, 6), 39.88075);
  EXPECT_EQ(py_round(1.6844100000000002, 6), 1.68441);
  EXPECT_EQ(py_round(87.5349999, 2), 87.53);
}

TEST(PyRound, NegativeDigitsRoundToTens) {
  EXPECT_EQ(py_round(1234.5, -1), 1230.0);
  EXPECT_EQ(py_round(1235.0, -1), 1240.0);
  EXPECT_EQ(py_round(1225.0, -1), 1220.0);
  EXPECT_EQ(py_round(15.0, -1), 20.0);
  EXPECT_EQ(py_round(5.0, -1), 0.0);
  EXPECT_TRUE(std::signbit(py_round(-4.0, -1)));
  EXPECT_EQ(py_round(123.456, -2), 100.0);
  EXPECT_EQ(py_round(150.0, -2), 200.0);
  EXPECT_EQ(py_round(250.0, -2), 200.0);
  EXPECT_EQ(py_round(250.0001, -2), 300.0);
}

TEST(PyRound, SpecialValuesPassThrough) {
  EXPECT_TRUE(std::isnan(py_round(std::nan(""), 2)));
  EXPECT_EQ(py_round(std::numeric_limits<double>::infinity(), 2),
            std::numeric_limits<double>::infinity());
  EXPECT_EQ(py_round(1e300, 2), 1e300);
  EXPECT_EQ(py_round(0.1, 400), 0.1);
  EXPECT_EQ(py_round(12.0, 0), 12.0);
}

TEST(PyRepr, MatchesPython) {
  EXPECT_EQ(py_repr(1.0), "1.0");
  EXPECT_EQ(py_repr(100.0), "100.0");
  EXPECT_EQ(py_repr(0.1), "0.1");
  EXPECT_EQ(py_repr(87.53), "87.53");
  EXPECT_EQ(py_repr(-12.5), "-12.5");
  EXPECT_EQ(py_repr(1e-05), "1e-05");
  EXPECT_EQ(py_repr(0.0001), "0.0001");
  EXPECT_EQ(py_repr(1e16), "1e+16");
  EXPECT_EQ(py_repr(1.5e16), "1.5e+16");
  EXPECT_EQ(py_repr(123456789012345.0), "123456789012345.0");
  EXPECT_EQ(py_repr(1234567890123456.0), "1234567890123456.0");
  EXPECT_EQ(py_repr(-0.0), "-0.0");
  EXPECT_EQ(py_repr(0.0), "0.0");
  EXPECT_EQ(py_repr(0.1 + 0.2), "0.30000000000000004");
  EXPECT_EQ(py_repr(1e22), "1e+22");
  EXPECT_EQ(py_repr(5e-324), "5e-324");
  EXPECT_EQ(py_repr(std::ldexp(1.0, 60)), "1.152921504606847e+18");
  EXPECT_EQ(py_repr(std::numeric_limits<double>::infinity()), "inf");
  EXPECT_EQ(py_repr(std::nan("")), "nan");
  EXPECT_EQ(py_repr(py_round(2.675, 2)), "2.67");
}

TEST(FmtFixed, CorrectlyRoundedFixedDigits) {
  EXPECT_EQ(fmt_fixed(2.675, 2), "2.67");
  EXPECT_EQ(fmt_fixed(0.125, 2), "0.12");
  EXPECT_EQ(fmt_fixed(1.0, 3), "1.000");
  EXPECT_EQ(fmt_fixed(-0.0001, 3), "-0.000");
  EXPECT_EQ(fmt_coord(12.3456), "12.346");
  EXPECT_EQ(fmt_location(1.5, -2.0), "(x=1.5, y=-2.0, z=0.0)");
  EXPECT_EQ(fmt_coord(-0.0001), "-0.0");  // Python: repr(round(-0.0001, 3))
}
