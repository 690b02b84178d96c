#include "core/comfort.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <stdexcept>

namespace cvla {
namespace {

// ---------------------------------------------------------------------------------------------
// Independent reference for the Savitzky-Golay semantics: a least-squares polynomial of order
// <= 2 through (t_k, y_k) built from orthogonal polynomials (Forsythe three-term recurrence),
// not from a QR solve as the implementation does.
double ref_fit(const std::vector<double>& y, const std::vector<double>& t, int order, double t0,
               int deriv) {
  const size_t m = t.size();
  std::vector<double> p0(m, 1.0), p1(m), p2(m);
  double st = 0;
  for (double v : t) st += v;
  const double a0 = st / m;
  for (size_t k = 0; k < m; ++k) p1[k] = t[k] - a0;
  double s11 = 0, st11 = 0;
  for (size_t k = 0; k < m; ++k) {
    s11 += p1[k] * p1[k];
    st11 += t[k] * p1[k] * p1[k];
  }
  const double a1 = st11 / s11, b1 = s11 / m;
  for (size_t k = 0; k < m; ++k) p2[k] = (t[k] - a1) * p1[k] - b1;
  auto proj = [&](const std::vector<double>& p) {
    double num = 0, den = 0;
    for (size_t k = 0; k < m; ++k) {
      num += y[k] * p[k];
      den += p[k] * p[k];
    }
    return num / den;
  };
  const double c0 = proj(p0), c1 = order >= 1 ? proj(p1) : 0.0, c2 = order >= 2 ? proj(p2) : 0.0;
  const double q1 = t0 - a0;
  if (deriv == 0) return c0 + c1 * q1 + c2 * ((t0 - a1) * q1 - b1);
  // d/dt of P1 = 1, of P2 = P1 + (t - a1).
  return c1 + c2 * (q1 + (t0 - a1));
}

// SciPy 'interp' layout: edge samples from the fit over the first/last `w` samples at their own
// positions; interior sample i from the window starting at i - (w-1)/2, evaluated at its centre
// (which is i + 0.5 for an even window).
std::vector<double> ref_savgol(const std::vector<double>& x, int w, int order, int deriv,
                               double delta) {
  const int n = static_cast<int>(x.size());
  const int h = w / 2;
  std::vector<double> out(n);
  std::vector<double> t(w);
  for (int k = 0; k < w; ++k) t[k] = k;
  for (int i = 0; i < n; ++i) {
    int start;
    double t0;
    if (i < h) {
      start = 0;
      t0 = i;
    } else if (i >= n - h) {
      start = n - w;
      t0 = i - start;
    } else {
      start = i - (w - 1) / 2;
      t0 = (w - 1) / 2.0;
    }
    std::vector<double> y(x.begin() + start, x.begin() + start + w);
    out[i] = ref_fit(y, t, order, t0, deriv) / (deriv ? delta : 1.0);
  }
  return out;
}

void expect_near_all(const std::vector<double>& got, const std::vector<double>& want,
                     double tol) {
  ASSERT_EQ(got.size(), want.size());
  for (size_t i = 0; i < got.size(); ++i) EXPECT_NEAR(got[i], want[i], tol) << "sample " << i;
}

// ---------------------------------------------------------------------------------------------
// savgol

TEST(Savgol, QuadraticIsReproducedExactlyIncludingEdges) {
  std::vector<double> x, dx;
  for (int i = 0; i < 12; ++i) {
    x.push_back(2.0 - 0.5 * i + 0.3 * i * i);
    dx.push_back((-0.5 + 0.6 * i) / 0.1);  // derivative per sample / spacing 0.1 s
  }
  expect_near_all(savgol(x, 7, 2, 0, 1.0), x, 1e-12);
  expect_near_all(savgol(x, 7, 2, 1, 0.1), dx, 1e-10);
  // The same holds for other windows (general least-squares weights). For an even window the
  // interior samples are the quadratic at i + 0.5 (SciPy's half-sample shift).
  auto q = [](double t) { return 2.0 - 0.5 * t + 0.3 * t * t; };
  for (int w : {3, 4, 5, 6, 9}) {
    SCOPED_TRACE("w=" + std::to_string(w));
    std::vector<double> want;
    for (int i = 0; i < 12; ++i) {
      const bool interior = i >= w / 2 && i < 12 - w / 2;
      want.push_back(q(i + ((w % 2 == 0 && interior) ? 0.5 : 0.0)));
    }
    expect_near_all(savgol(x, w, 2, 0, 1.0), want, 1e-10);
  }
}

TEST(Savgol, KnownShortSequenceHandValues) {
  const std::vector<double> x = {1, 4, 2, 8, 5, 7, 3, 9, 0, 6};
  const std::vector<double> s = savgol(x, 7, 2, 0, 1.0);
  const std::vector<double> d = savgol(x, 7, 2, 1, 0.1);
  // Interior: [-2,3,6,7,6,3,-2]/21 over x[0..6] -> 123/21.
  EXPECT_NEAR(s[3], 123.0 / 21.0, 1e-12);
  // Interior derivative: [-3..3]/(28*0.1) over x[0..6] -> 15/2.8.
  EXPECT_NEAR(d[3], 15.0 / 2.8, 1e-12);
  // First edge sample: the quadratic over x[0..6] evaluated at t = -3 relative to the centre;
  // weights (5t^2 - 9t - 8)/84 -> [32,15,3,-4,-6,-3,5]/42 -> 30/42.
  EXPECT_NEAR(s[0], 30.0 / 42.0, 1e-12);
  // Second edge sample, t = -2: weights [5,4,3,2,1,0,-1]/14 -> 45/14.
  EXPECT_NEAR(s[1], 45.0 / 14.0, 1e-12);
  // Last edge sample: quadratic over x[3..9] at t = +3: weights reversed [5,-3,-6,-4,3,15,32]/42.
  EXPECT_NEAR(s[9], (5 * 8 - 3 * 5 - 6 * 7 - 4 * 3 + 3 * 9 + 15 * 0 + 32 * 6) / 42.0, 1e-12);
  // Edge derivative at t = -3: sum x_k (t_k/28 + 2*(-3)(t_k^2-4)/84) / 0.1.
  double d0 = 0;
  for (int k = 0; k < 7; ++k) {
    const double tk = k - 3;
    d0 += x[k] * (tk / 28.0 - 6.0 * (tk * tk - 4.0) / 84.0);
  }
  EXPECT_NEAR(d[0], d0 / 0.1, 1e-11);
  // Everything against the independent reference.
  expect_near_all(s, ref_savgol(x, 7, 2, 0, 1.0), 1e-12);
  expect_near_all(d, ref_savgol(x, 7, 2, 1, 0.1), 1e-10);
}

TEST(Savgol, GeneralWindowsMatchIndependentLeastSquares) {
  const std::vector<double> base = {0.3, -1.2, 2.5, 0.7, 4.1, -0.6, 1.9, 3.3, -2.2, 0.4, 1.1, 2.8};
  for (int w : {3, 4, 5, 6, 7}) {
    for (size_t n : {static_cast<size_t>(w), static_cast<size_t>(w) + 5}) {
      std::vector<double> x(base.begin(), base.begin() + n);
      for (int order : {1, 2}) {
        if (order >= w) continue;
        SCOPED_TRACE("w=" + std::to_string(w) + " n=" + std::to_string(n) +
                     " order=" + std::to_string(order));
        expect_near_all(savgol(x, w, order, 0, 1.0), ref_savgol(x, w, order, 0, 1.0), 1e-10);
        expect_near_all(savgol(x, w, order, 1, 0.1), ref_savgol(x, w, order, 1, 0.1), 1e-9);
      }
    }
  }
}

TEST(Savgol, EvenWindowInteriorHasSciPysHalfSampleShift) {
  std::vector<double> x;
  for (int i = 0; i < 10; ++i) x.push_back(i);
  const std::vector<double> y = savgol(x, 4, 2, 0, 1.0);
  for (int i = 0; i < 10; ++i) {
    const double want = (i < 2 || i >= 8) ? i : i + 0.5;  // edges at their own positions
    EXPECT_NEAR(y[i], want, 1e-12) << i;
  }
  // With window == n (the comfort tool's only even case) there is no interior: one fit.
  const std::vector<double> z = savgol({1, 3, 2, 5}, 4, 2, 0, 1.0);
  expect_near_all(z, ref_savgol({1, 3, 2, 5}, 4, 2, 0, 1.0), 1e-12);
}

TEST(Savgol, DerivativeAboveOrderIsZeroAndBadArgumentsThrow) {
  const std::vector<double> x = {1, 2, 4, 8, 16, 32, 64};
  for (double v : savgol(x, 7, 2, 3, 0.1)) EXPECT_EQ(v, 0.0);
  EXPECT_THROW(savgol(x, 8, 2, 0, 1.0), std::invalid_argument);  // window > n
  EXPECT_THROW(savgol(x, 2, 2, 0, 1.0), std::invalid_argument);  // order >= window
  EXPECT_THROW(savgol(x, 0, 0, 0, 1.0), std::invalid_argument);
  EXPECT_THROW(savgol(x, 7, 2, 1, 0.0), std::invalid_argument);
  EXPECT_NO_THROW(savgol(x, 3, 2, 0, 1.0));
}

// ---------------------------------------------------------------------------------------------
// unwrap

TEST(Unwrap, JumpBeyondPiIsRemoved) {
  const std::vector<double> u = unwrap_2pi({0.0, 6.5, 6.6});
  EXPECT_DOUBLE_EQ(u[0], 0.0);
  EXPECT_NEAR(u[1], 6.5 - 2 * kPi, 1e-12);
  EXPECT_NEAR(u[2], 6.6 - 2 * kPi, 1e-12);
  const std::vector<double> v = unwrap_2pi({1.0, 1.0 - 6.5});
  EXPECT_NEAR(v[1], 1.0 - 6.5 + 2 * kPi, 1e-12);
  // Just below pi is kept, just above is wrapped.
  EXPECT_DOUBLE_EQ(unwrap_2pi({0.0, 3.14})[1], 3.14);
  EXPECT_NEAR(unwrap_2pi({0.0, 3.15})[1], 3.15 - 2 * kPi, 1e-12);
  // Multiple turns accumulate.
  EXPECT_NEAR(unwrap_2pi({0.0, 4 * kPi + 0.1})[1], 0.1, 1e-12);
}

TEST(Unwrap, TiesRoundHalfToEven) {
  // Preconditions: these steps divide to exact ties in double arithmetic.
  ASSERT_EQ(kPi / (2 * kPi), 0.5);
  ASSERT_EQ((3 * kPi) / (2 * kPi), 1.5);
  ASSERT_EQ((5 * kPi) / (2 * kPi), 2.5);
  // round(+-0.5) = 0: a step of exactly +-pi is left alone.
  EXPECT_EQ(unwrap_2pi({0.0, kPi})[1], kPi);
  EXPECT_EQ(unwrap_2pi({0.0, -kPi})[1], -kPi);
  // round(1.5) = 2: 3*pi becomes -pi (numpy.unwrap would give +pi); round(2.5) = 2: 5*pi -> pi.
  EXPECT_NEAR(unwrap_2pi({0.0, 3 * kPi})[1], -kPi, 1e-12);
  EXPECT_NEAR(unwrap_2pi({0.0, 5 * kPi})[1], kPi, 1e-12);
  EXPECT_NEAR(unwrap_2pi({0.0, -3 * kPi})[1], kPi, 1e-12);
  EXPECT_TRUE(unwrap_2pi({}).empty());
}

// ---------------------------------------------------------------------------------------------
// comfort

// Heading east: forward (1, 0), right (0, -1) (south).
MotionSample sample(double a_lon, double a_lat, double yaw_rate_deg_s) {
  MotionSample s;
  s.forward = Vec2(1.0, 0.0);
  s.right = Vec2(0.0, -1.0);
  s.acceleration = s.forward * a_lon + s.right * a_lat;
  s.yaw_rate_deg_s = yaw_rate_deg_s;
  return s;
}

std::vector<MotionSample> samples(size_t n, const std::function<MotionSample(size_t)>& f) {
  std::vector<MotionSample> v;
  for (size_t i = 0; i < n; ++i) v.push_back(f(i));
  return v;
}

std::vector<MotionSample> steady(size_t n) {
  return samples(n, [](size_t) { return sample(0.0, 0.0, 0.0); });
}

TEST(Comfort, BoundConstantsMatchSpec) {
  EXPECT_EQ(ComfortBounds::kMinLonAccel, -4.05);
  EXPECT_EQ(ComfortBounds::kMaxLonAccel, 2.40);
  EXPECT_EQ(ComfortBounds::kMaxAbsLatAccel, 4.89);
  EXPECT_EQ(ComfortBounds::kMaxAbsMagJerk, 8.37);
  EXPECT_EQ(ComfortBounds::kMaxAbsLonJerk, 4.13);
  EXPECT_EQ(ComfortBounds::kMaxAbsYawAccel, 1.93);
  EXPECT_EQ(ComfortBounds::kMaxAbsYawRate, 0.95);
  EXPECT_EQ(ComfortSmoothing::kWindow, 7);
  EXPECT_EQ(ComfortSmoothing::kOrder, 2);
  EXPECT_EQ(ComfortSmoothing::kDelta, 0.1);
  EXPECT_EQ(ComfortSmoothing::kBlockSamples, 20);
}

TEST(Comfort, ConstantSpeedStraightDrivePasses) {
  EXPECT_TRUE(comfort_block_passes(steady(20)));
  EXPECT_EQ(comfort_route_score(steady(200)), 1.0);
}

TEST(Comfort, LongitudinalAccelerationBounds) {
  auto constant = [](double a) { return samples(20, [a](size_t) { return sample(a, 0, 0); }); };
  EXPECT_TRUE(comfort_block_passes(constant(2.399)));
  EXPECT_FALSE(comfort_block_passes(constant(2.401)));
  EXPECT_FALSE(comfort_block_passes(constant(2.40)));  // strict
  EXPECT_TRUE(comfort_block_passes(constant(-4.049)));
  EXPECT_FALSE(comfort_block_passes(constant(-4.051)));
}

TEST(Comfort, LateralAccelerationBounds) {
  auto constant = [](double a) { return samples(20, [a](size_t) { return sample(0, a, 0); }); };
  EXPECT_TRUE(comfort_block_passes(constant(4.88)));
  EXPECT_FALSE(comfort_block_passes(constant(4.90)));
  EXPECT_TRUE(comfort_block_passes(constant(-4.88)));
  EXPECT_FALSE(comfort_block_passes(constant(-4.90)));
}

TEST(Comfort, YawRateBoundIsInDegPerSecond) {
  auto constant = [](double w) { return samples(20, [w](size_t) { return sample(0, 0, w); }); };
  EXPECT_TRUE(comfort_block_passes(constant(0.94)));
  EXPECT_FALSE(comfort_block_passes(constant(0.96)));
  EXPECT_TRUE(comfort_block_passes(constant(-0.94)));
  EXPECT_FALSE(comfort_block_passes(constant(-0.96)));
  // "Yaw acceleration" is the smoothed rate itself, not its derivative: a steady ramp of the
  // rate inside +-0.95 passes however steep it is per second.
  auto ramp = samples(20, [](size_t i) { return sample(0, 0, -0.9 + 0.09 * i); });
  EXPECT_TRUE(comfort_block_passes(ramp));
  EXPECT_NEAR(comfort_signals(ramp).yaw_acc[5], -0.9 + 0.45, 1e-12);
}

TEST(Comfort, YawRateIsUnwrappedWith2PiOnDegValues) {
  // A 2*pi jump in the deg/s values is removed by the unwrap, so the block passes...
  auto jump = samples(20, [](size_t i) { return sample(0, 0, i < 10 ? 0.5 : 0.5 + 2 * kPi); });
  EXPECT_TRUE(comfort_block_passes(jump));
  // ...but a 360 deg/s jump is not a multiple of 2*pi: 1.86 deg/s remains and fails.
  auto deg = samples(20, [](size_t i) { return sample(0, 0, i < 10 ? 0.5 : 360.5); });
  EXPECT_FALSE(comfort_block_passes(deg));
}

TEST(Comfort, LongitudinalJerkBoundUsesTenthOfSecondSpacing) {
  // a_lon rises by 0.41 (0.42) m/s² per sample; with the tool's 0.1 s spacing the smoothed
  // derivative is 4.1 (4.2) m/s³. Ten samples (one whole-route block); a_lon stays in bounds,
  // never crosses zero, and |a| jerk stays far below 8.37.
  auto ramp = [](double per_sample) {
    return samples(10, [per_sample](size_t i) { return sample(-4.0 + per_sample * i, 0, 0); });
  };
  const ComfortSignals s = comfort_signals(ramp(0.41));
  for (double j : s.lon_jerk) EXPECT_NEAR(j, 4.1, 1e-9);
  for (double j : s.mag_jerk) EXPECT_NEAR(j, -4.1, 1e-9);
  EXPECT_TRUE(comfort_block_passes(ramp(0.41)));
  EXPECT_FALSE(comfort_block_passes(ramp(0.42)));
  auto down = [](double per_sample) {
    return samples(10, [per_sample](size_t i) { return sample(-4.0 + per_sample * (9 - i), 0, 0); });
  };
  EXPECT_TRUE(comfort_block_passes(down(0.41)));
  EXPECT_FALSE(comfort_block_passes(down(0.42)));
}

TEST(Comfort, MagnitudeJerkBound) {
  // Lateral ramp over 5 samples (window 5): |a| jerk 8.3 vs 8.45, longitudinal jerk 0.
  auto ramp = [](double per_sample) {
    return samples(5, [per_sample](size_t i) { return sample(0, 1.0 + per_sample * i, 0); });
  };
  const ComfortSignals s = comfort_signals(ramp(0.83));
  for (double j : s.mag_jerk) EXPECT_NEAR(j, 8.3, 1e-9);
  for (double j : s.lon_jerk) EXPECT_NEAR(j, 0.0, 1e-9);
  EXPECT_TRUE(comfort_block_passes(ramp(0.83)));
  EXPECT_FALSE(comfort_block_passes(ramp(0.845)));
}

TEST(Comfort, NanFailsTheBlock) {
  auto v = steady(20);
  v[7].acceleration.x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(comfort_block_passes(v));
}

// A sample whose a_lon spike fails any block it is in.
MotionSample spike() { return sample(100.0, 0, 0); }

TEST(ComfortRoute, LastPartialBlockIsDropped) {
  auto v = steady(45);  // blocks [0,20) and [20,40); 40..44 dropped
  EXPECT_EQ(comfort_route_score(v), 1.0);
  for (size_t i = 40; i < 45; ++i) v[i] = spike();
  EXPECT_EQ(comfort_route_score(v), 1.0);
  v[25] = spike();
  EXPECT_EQ(comfort_route_score(v), 0.5);
  v[3] = spike();
  EXPECT_EQ(comfort_route_score(v), 0.0);
}

TEST(ComfortRoute, OneBadBlockOfTwoGivesHalf) {
  auto v = steady(40);
  v[5] = spike();
  EXPECT_EQ(comfort_route_score(v), 0.5);
  auto w = steady(60);
  w[59] = spike();
  EXPECT_DOUBLE_EQ(comfort_route_score(w), 2.0 / 3.0);
}

TEST(ComfortRoute, BlocksAreSmoothedSeparately) {
  // A spike just before the boundary does not leak into the next block.
  auto v = steady(40);
  v[19] = spike();
  EXPECT_EQ(comfort_route_score(v), 0.5);
}

TEST(ComfortRoute, ShortRoutesArePassFailAsAWhole) {
  auto v = steady(15);
  EXPECT_EQ(comfort_route_score(v), 1.0);
  v[14] = spike();
  EXPECT_EQ(comfort_route_score(v), 0.0);
  auto w = steady(20);  // n == 20: still whole
  w[19] = spike();
  EXPECT_EQ(comfort_route_score(w), 0.0);
  auto x = steady(21);  // n == 21: one block of 20, sample 20 dropped
  x[20] = spike();
  EXPECT_EQ(comfort_route_score(x), 1.0);
}

TEST(ComfortRoute, TinyRoutes) {
  EXPECT_EQ(comfort_route_score(steady(0)), -1.0);
  EXPECT_EQ(comfort_route_score(steady(1)), -1.0);
  EXPECT_EQ(comfort_route_score(steady(2)), -1.0);
  EXPECT_THROW(comfort_block_passes(steady(2)), std::invalid_argument);
  EXPECT_EQ(comfort_route_score(steady(3)), 1.0);  // window 3
  auto bad3 = steady(3);
  bad3[1] = spike();
  EXPECT_EQ(comfort_route_score(bad3), 0.0);
  EXPECT_EQ(comfort_route_score(steady(4)), 1.0);  // even window 4 (current SciPy)
  EXPECT_EQ(comfort_route_score(steady(6)), 1.0);
}

// ---------------------------------------------------------------------------------------------
// efficiency

TEST(Efficiency, DropsValuesAboveThousandAndAverages) {
  EXPECT_DOUBLE_EQ(efficiency_route_value({87.25, 1200.0, 92.75}), 90.0);
  EXPECT_DOUBLE_EQ(efficiency_route_value({1000.0, 0.0}), 500.0);  // 1000 itself is kept
  EXPECT_DOUBLE_EQ(efficiency_route_value({1000.01, 50.0}), 50.0);
  EXPECT_DOUBLE_EQ(efficiency_route_value({150.0}), 150.0);  // can exceed 100
  EXPECT_EQ(efficiency_route_value({1000.01, 5000.0}), -1.0);
  EXPECT_EQ(efficiency_route_value({}), -1.0);
}

TEST(Efficiency, ParsesMinSpeedMessages) {
  double v = -1;
  ASSERT_TRUE(parse_min_speed_percent("Average speed is 87.25% of the surrounding traffic's one", &v));
  EXPECT_DOUBLE_EQ(v, 87.25);
  ASSERT_TRUE(parse_min_speed_percent("Average speed is 100% of the surrounding traffic's one", &v));
  EXPECT_DOUBLE_EQ(v, 100.0);
  ASSERT_TRUE(parse_min_speed_percent("Average speed is 1234.5% of it", &v));
  EXPECT_DOUBLE_EQ(v, 1234.5);
  ASSERT_TRUE(parse_min_speed_percent("12.%", &v));
  EXPECT_DOUBLE_EQ(v, 12.0);
  // The first number followed by '%' wins; numbers without '%' are skipped.
  ASSERT_TRUE(parse_min_speed_percent("route 3 speed 45.5% then 60%", &v));
  EXPECT_DOUBLE_EQ(v, 45.5);
  // \b: no match may start inside a word; the sign is not part of the number.
  ASSERT_TRUE(parse_min_speed_percent("abc12.5%", &v));
  EXPECT_DOUBLE_EQ(v, 5.0);
  ASSERT_TRUE(parse_min_speed_percent("-7%", &v));
  EXPECT_DOUBLE_EQ(v, 7.0);
  v = -1;
  EXPECT_FALSE(parse_min_speed_percent("no number", &v));
  EXPECT_EQ(v, -1);
  EXPECT_FALSE(parse_min_speed_percent("87.25 % with a space", &v));
  EXPECT_FALSE(parse_min_speed_percent("x5%", &v));
  EXPECT_FALSE(parse_min_speed_percent("", &v));
}

}  // namespace
}  // namespace cvla
