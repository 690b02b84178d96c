// Piecewise cubic Hermite interpolation with Fritsch-Carlson slopes (PCHIP, as scipy's
// PchipInterpolator and MATLAB's pchip): a C1 curve through every knot that keeps the data's
// shape: on an interval where the data rise (fall) it rises (falls), and it has no extremum
// between knots other than the data's own (a slope is 0 at a local extremum of the data).
//
// Slopes, for knots x_0 < ... < x_(n-1) with secants del_k = (y_(k+1) - y_k) / h_k:
//   interior k: 0 when del_(k-1) and del_k differ in sign or one is 0; otherwise the weighted
//     harmonic mean (w1 + w2) / (w1 / del_(k-1) + w2 / del_k), w1 = 2 h_k + h_(k-1),
//     w2 = h_k + 2 h_(k-1) (the plain harmonic mean 2 / (1/a + 1/b) when h_(k-1) == h_k);
//   ends: the three-point formula ((2 h_0 + h_1) del_0 - h_0 del_1) / (h_0 + h_1) ((3 del_0 -
//     del_1) / 2 for equal spacing), set to 0 when its sign differs from del_0's, and to 3 del_0
//     when del_0 and del_1 differ in sign and it exceeds 3 |del_0|;
//   two knots: both slopes are the secant (a straight line).
// Equal spacing takes the equal-spacing forms literally, so the engine's speed reference
// (engine/criticdrive/kinematics.h) computes bit for bit what it computed before this helper.
#pragma once
#include <vector>

#include "core/status.h"

namespace cvla {

// The Fritsch-Carlson slopes dy/dx at the n knots (n >= 2, x strictly increasing; unchecked:
// the callers' invariant) into d[0..n-1].
void pchip_slopes(const double* x, const double* y, int n, double* d);

// The Hermite cubic on [x0, x1] through (x0, y0) and (x1, y1) with slopes d0, d1, at x.
double hermite(double x0, double x1, double y0, double y1, double d0, double d1, double x);

// A PCHIP interpolant of (x_k, y_k). Outside [x_0, x_(n-1)] it continues along the end tangent.
class Pchip {
 public:
  // x strictly increasing, x.size() == y.size() >= 2, all finite; else a one-line error.
  static Result<Pchip> make(std::vector<double> x, std::vector<double> y);
  double operator()(double x) const;
  const std::vector<double>& x() const { return x_; }
  const std::vector<double>& slopes() const { return d_; }

 private:
  std::vector<double> x_, y_, d_;
};

}  // namespace cvla
