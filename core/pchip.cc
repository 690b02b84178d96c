#include "core/pchip.h"

#include <cmath>
#include <string>

namespace cvla {

namespace {

// The end slope from the end interval's secant d0 (width h0) and the next one's d1 (width h1).
double end_slope(double d0, double d1, double h0, double h1) {
  const double d = h0 == h1 ? (3.0 * d0 - d1) / 2.0 : ((2.0 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
  if ((d > 0) != (d0 > 0) || d0 == 0) return 0.0;
  if ((d0 > 0) != (d1 > 0) && std::abs(d) > 3.0 * std::abs(d0)) return 3.0 * d0;
  return d;
}

}  // namespace

void pchip_slopes(const double* x, const double* y, int n, double* d) {
  if (n == 2) {
    d[0] = d[1] = (y[1] - y[0]) / (x[1] - x[0]);
    return;
  }
  std::vector<double> h(static_cast<size_t>(n - 1)), del(static_cast<size_t>(n - 1));
  for (int k = 0; k + 1 < n; ++k) {
    h[k] = x[k + 1] - x[k];
    del[k] = (y[k + 1] - y[k]) / h[k];
  }
  for (int k = 1; k + 1 < n; ++k) {
    const double a = del[k - 1], b = del[k];
    if (a * b <= 0) {
      d[k] = 0.0;
    } else if (h[k - 1] == h[k]) {
      d[k] = 2.0 / (1.0 / a + 1.0 / b);
    } else {
      const double w1 = 2.0 * h[k] + h[k - 1], w2 = h[k] + 2.0 * h[k - 1];
      d[k] = (w1 + w2) / (w1 / a + w2 / b);
    }
  }
  d[0] = end_slope(del[0], del[1], h[0], h[1]);
  d[n - 1] = end_slope(del[n - 2], del[n - 3], h[n - 2], h[n - 3]);
}

double hermite(double x0, double x1, double y0, double y1, double d0, double d1, double x) {
  const double h = x1 - x0, t = (x - x0) / h;
  const double m0 = d0 * h, m1 = d1 * h;
  const double c2 = 3 * (y1 - y0) - 2 * m0 - m1, c3 = 2 * (y0 - y1) + m0 + m1;
  return y0 + t * (m0 + t * (c2 + t * c3));
}

Result<Pchip> Pchip::make(std::vector<double> x, std::vector<double> y) {
  if (x.size() != y.size()) return Status::error("pchip: " + std::to_string(x.size()) + " x values but " +
                                                 std::to_string(y.size()) + " y values");
  if (x.size() < 2) return Status::error("pchip: needs at least 2 knots, got " + std::to_string(x.size()));
  for (size_t k = 0; k < x.size(); ++k) {
    if (!std::isfinite(x[k]) || !std::isfinite(y[k])) return Status::error("pchip: knot " + std::to_string(k) + " is not finite");
    if (k > 0 && !(x[k] > x[k - 1])) return Status::error("pchip: x is not strictly increasing at knot " + std::to_string(k));
  }
  Pchip p;
  p.d_.resize(x.size());
  pchip_slopes(x.data(), y.data(), static_cast<int>(x.size()), p.d_.data());
  p.x_ = std::move(x);
  p.y_ = std::move(y);
  return p;
}

double Pchip::operator()(double x) const {
  const size_t n = x_.size();
  if (x <= x_[0]) return y_[0] + d_[0] * (x - x_[0]);
  if (x >= x_[n - 1]) return y_[n - 1] + d_[n - 1] * (x - x_[n - 1]);
  size_t lo = 0, hi = n - 1;  // x_[lo] <= x < x_[hi]
  while (hi - lo > 1) {
    const size_t mid = (lo + hi) / 2;
    (x_[mid] <= x ? lo : hi) = mid;
  }
  return hermite(x_[lo], x_[hi], y_[lo], y_[hi], d_[lo], d_[hi], x);
}

}  // namespace cvla
