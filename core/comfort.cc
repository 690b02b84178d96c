#include "core/comfort.h"

#include <Eigen/Dense>
#include <algorithm>
#include <charconv>
#include <cmath>
#include <stdexcept>

namespace cvla {

namespace {

double factorial(int k) {
  double f = 1.0;
  for (int i = 2; i <= k; ++i) f *= i;
  return f;
}

// Least-squares polynomial (ascending coefficients) of `order` through (t_k, y_k). Columns are
// scaled to unit norm before the QR solve, as numpy.polyfit does.
Eigen::VectorXd fit_poly(const Eigen::VectorXd& t, const Eigen::VectorXd& y, int order) {
  const Eigen::Index m = t.size();
  Eigen::MatrixXd a(m, order + 1);
  for (Eigen::Index k = 0; k < m; ++k) {
    double p = 1.0;
    for (int j = 0; j <= order; ++j) {
      a(k, j) = p;
      p *= t(k);
    }
  }
  Eigen::VectorXd scale = a.colwise().norm().transpose();
  for (int j = 0; j <= order; ++j)
    if (scale(j) == 0.0) scale(j) = 1.0;
  Eigen::MatrixXd as = a * scale.cwiseInverse().asDiagonal();
  Eigen::VectorXd c = as.colPivHouseholderQr().solve(y);
  return c.cwiseQuotient(scale);
}

// deriv-th derivative of the ascending polynomial c at t.
double poly_deriv_at(const Eigen::VectorXd& c, int deriv, double t) {
  double v = 0.0;
  for (Eigen::Index j = c.size() - 1; j >= deriv; --j) {
    double coef = c(j);
    for (int q = 0; q < deriv; ++q) coef *= static_cast<double>(j - q);
    v = v * t + coef;
  }
  return v;
}

// Correlation weights g: out[i] = sum_k g[k] * x[i - (window - 1) / 2 + k].
std::vector<double> interior_weights(int window, int order, int deriv, double delta) {
  std::vector<double> g(window, 0.0);
  if (window == 7 && order == 2 && deriv == 0) {
    const double w[7] = {-2, 3, 6, 7, 6, 3, -2};
    for (int k = 0; k < 7; ++k) g[k] = w[k] / 21.0;
    return g;
  }
  if (window == 7 && order == 2 && deriv == 1) {
    for (int k = 0; k < 7; ++k) g[k] = (k - 3) / (28.0 * delta);
    return g;
  }
  // savgol_coeffs: the design matrix over positions relative to the window's centre.
  const double pos = (window - 1) / 2.0;
  Eigen::MatrixXd a(window, order + 1);
  for (int k = 0; k < window; ++k) {
    double p = 1.0;
    for (int j = 0; j <= order; ++j) {
      a(k, j) = p;
      p *= (k - pos);
    }
  }
  Eigen::MatrixXd pinv =
      a.colPivHouseholderQr().solve(Eigen::MatrixXd::Identity(window, window));
  const double s = factorial(deriv) / std::pow(delta, deriv);
  for (int k = 0; k < window; ++k) g[k] = pinv(deriv, k) * s;
  return g;
}

// Fits the polynomial over x[start .. start + window) (positions 0 .. window - 1) and writes its
// deriv-th derivative / delta^deriv at the positions of y[from .. to).
void fit_edge(const std::vector<double>& x, size_t start, int window, int order, int deriv,
              double delta, size_t from, size_t to, std::vector<double>& y) {
  Eigen::VectorXd t(window), v(window);
  for (int k = 0; k < window; ++k) {
    t(k) = k;
    v(k) = x[start + k];
  }
  Eigen::VectorXd c = fit_poly(t, v, order);
  const double d = std::pow(delta, deriv);
  for (size_t i = from; i < to; ++i)
    y[i] = poly_deriv_at(c, deriv, static_cast<double>(i - start)) / d;
}

bool within(const std::vector<double>& v, double lo, double hi) {
  for (double e : v)
    if (!(e > lo && e < hi)) return false;
  return true;
}

bool is_word_byte(unsigned char c) {
  return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
         c == '_' || c >= 0x80;
}

bool is_digit(char c) { return c >= '0' && c <= '9'; }

}  // namespace

std::vector<double> savgol(const std::vector<double>& x, int window, int order, int deriv,
                           double delta) {
  if (window < 1) throw std::invalid_argument("savgol: window must be positive");
  if (order < 0) throw std::invalid_argument("savgol: order must be non-negative");
  if (order >= window) throw std::invalid_argument("savgol: order must be less than window");
  if (deriv < 0) throw std::invalid_argument("savgol: deriv must be non-negative");
  if (static_cast<size_t>(window) > x.size())
    throw std::invalid_argument("savgol: window must not exceed the sequence length");
  if (deriv > 0 && delta == 0.0) throw std::invalid_argument("savgol: delta must be non-zero");

  const size_t n = x.size();
  std::vector<double> y(n, 0.0);
  if (deriv > order) return y;

  const size_t half = static_cast<size_t>(window / 2);
  const size_t lead = static_cast<size_t>((window - 1) / 2);
  const std::vector<double> g = interior_weights(window, order, deriv, delta);
  for (size_t i = half; i + half < n; ++i) {
    double s = 0.0;
    const size_t base = i - lead;
    for (int k = 0; k < window; ++k) s += g[k] * x[base + k];
    y[i] = s;
  }
  if (half > 0) {
    fit_edge(x, 0, window, order, deriv, delta, 0, half, y);
    fit_edge(x, n - window, window, order, deriv, delta, n - half, n, y);
  }
  return y;
}

std::vector<double> unwrap_2pi(const std::vector<double>& w) {
  const double two_pi = 2.0 * kPi;
  std::vector<double> out(w.size());
  double adjustment = 0.0;
  for (size_t k = 0; k < w.size(); ++k) {
    if (k > 0) adjustment += std::nearbyint((w[k] - w[k - 1]) / two_pi);  // ties to even
    out[k] = w[k] - two_pi * adjustment;
  }
  return out;
}

ComfortSignals comfort_signals(const std::vector<MotionSample>& block) {
  const int n = static_cast<int>(block.size());
  const int window = std::min(ComfortSmoothing::kWindow, n);
  const int order = ComfortSmoothing::kOrder;
  if (!(order < window))
    throw std::invalid_argument("comfort: polynomial order must be less than the window");
  std::vector<double> w(n), lon(n), lat(n), mag(n);
  for (int i = 0; i < n; ++i) {
    const MotionSample& s = block[i];
    w[i] = s.yaw_rate_deg_s;
    lon[i] = s.acceleration.x() * s.forward.x() + s.acceleration.y() * s.forward.y();
    lat[i] = s.acceleration.x() * s.right.x() + s.acceleration.y() * s.right.y();
    mag[i] = std::hypot(s.acceleration.x(), s.acceleration.y());
  }
  const std::vector<double> unwrapped = unwrap_2pi(w);
  ComfortSignals sig;
  sig.yaw_acc = savgol(unwrapped, window, order, 0, 1.0);
  sig.yaw_rate = sig.yaw_acc;
  sig.lon_acc = savgol(lon, window, order, 0, 1.0);
  sig.lat_acc = savgol(lat, window, order, 0, 1.0);
  const std::vector<double> mag_s = savgol(mag, window, order, 0, 1.0);
  sig.mag_jerk = savgol(mag_s, window, order, 1, ComfortSmoothing::kDelta);
  sig.lon_jerk = savgol(sig.lon_acc, window, order, 1, ComfortSmoothing::kDelta);
  return sig;
}

bool comfort_block_passes(const std::vector<MotionSample>& block) {
  const ComfortSignals s = comfort_signals(block);
  using B = ComfortBounds;
  return within(s.lon_acc, B::kMinLonAccel, B::kMaxLonAccel) &&
         within(s.lat_acc, -B::kMaxAbsLatAccel, B::kMaxAbsLatAccel) &&
         within(s.mag_jerk, -B::kMaxAbsMagJerk, B::kMaxAbsMagJerk) &&
         within(s.lon_jerk, -B::kMaxAbsLonJerk, B::kMaxAbsLonJerk) &&
         within(s.yaw_acc, -B::kMaxAbsYawAccel, B::kMaxAbsYawAccel) &&
         within(s.yaw_rate, -B::kMaxAbsYawRate, B::kMaxAbsYawRate);
}

double comfort_route_score(const std::vector<MotionSample>& samples) {
  const size_t n = samples.size();
  if (n <= 2) return -1.0;
  const size_t per = static_cast<size_t>(ComfortSmoothing::kBlockSamples);
  if (n <= per) return comfort_block_passes(samples) ? 1.0 : 0.0;
  const size_t blocks = n / per;
  size_t passing = 0;
  for (size_t b = 0; b < blocks; ++b) {
    std::vector<MotionSample> block(samples.begin() + b * per, samples.begin() + (b + 1) * per);
    if (comfort_block_passes(block)) ++passing;
  }
  return static_cast<double>(passing) / static_cast<double>(blocks);
}

double efficiency_route_value(const std::vector<double>& checkpoint_percent) {
  double sum = 0.0;
  size_t count = 0;
  for (double v : checkpoint_percent) {
    if (v > 1000.0) continue;
    sum += v;
    ++count;
  }
  if (count == 0) return -1.0;
  return sum / static_cast<double>(count);
}

bool parse_min_speed_percent(const std::string& message, double* value) {
  const size_t n = message.size();
  for (size_t i = 0; i < n; ++i) {
    if (!is_digit(message[i])) continue;
    if (i > 0 && is_word_byte(static_cast<unsigned char>(message[i - 1]))) continue;  // \b
    size_t j = i;
    while (j < n && is_digit(message[j])) ++j;
    if (j < n && message[j] == '.') {
      ++j;
      while (j < n && is_digit(message[j])) ++j;
    }
    if (j < n && message[j] == '%') {
      double v = 0.0;
      auto r = std::from_chars(message.data() + i, message.data() + j, v);
      if (r.ec == std::errc::result_out_of_range) {
        // Python's float() overflows to inf (dropped later as > 1000) and underflows to 0.
        bool nonzero_int = false;
        for (size_t k = i; k < j && is_digit(message[k]); ++k) nonzero_int |= message[k] != '0';
        v = nonzero_int ? HUGE_VAL : 0.0;
      } else if (r.ec != std::errc()) {
        return false;
      }
      if (value) *value = v;
      return true;
    }
  }
  return false;
}

}  // namespace cvla
