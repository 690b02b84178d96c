// Bench2Drive's Efficiency and Comfortness ("Driving Smoothness") metrics, reproduced from
// tools/efficiency_smoothness_benchmark.py as the scoring spec describes them (§6.4, §6.5 and
// §9 items 19-22). The tool's quirks are kept on purpose, for parity:
//  * the yaw-rate samples are CARLA's deg/s values, used as they are, against bounds that the
//    tool labels rad/s and rad/s² (item 19);
//  * "yaw acceleration" is the smoothed yaw rate, with no derivative, so its 1.93 bound can never
//    bind once the 0.95 yaw-rate bound holds (item 19);
//  * derivatives use a spacing of 0.1 s although samples come every 0.05 s (item 20);
//  * routes are cut into blocks of 20 samples that are smoothed separately, and the last partial
//    block is dropped (item 21);
//  * efficiency drops checkpoint values above 1000 % (item 22).
#pragma once
#include <string>
#include <vector>

#include "core/geometry.h"

namespace cvla {

// One agent step's motion sample, as Bench2Drive's metric_info.json stores it: the xy parts of
// the world-frame acceleration (m/s²), forward vector and right vector (the xy parts of the 3-D
// unit vectors, not renormalised), and the z component of the angular velocity in deg/s (CARLA
// units, reproduced literally).
struct MotionSample {
  Vec2 acceleration = Vec2::Zero();
  Vec2 forward = Vec2::Zero();
  Vec2 right = Vec2::Zero();
  double yaw_rate_deg_s = 0.0;
};

// The six strict bounds of §6.5: a smoothed value passes only when it lies strictly inside.
struct ComfortBounds {
  static constexpr double kMinLonAccel = -4.05;    // m/s², longitudinal acceleration lower bound
  static constexpr double kMaxLonAccel = 2.40;     // m/s², longitudinal acceleration upper bound
  static constexpr double kMaxAbsLatAccel = 4.89;  // m/s², |lateral acceleration|
  static constexpr double kMaxAbsMagJerk = 8.37;   // m/s³, |jerk of acceleration magnitude|
  static constexpr double kMaxAbsLonJerk = 4.13;   // m/s³, |longitudinal jerk|
  static constexpr double kMaxAbsYawAccel = 1.93;  // labelled rad/s²; really the smoothed deg/s rate
  static constexpr double kMaxAbsYawRate = 0.95;   // labelled rad/s; the samples are deg/s
};

// The tool's smoothing and segmentation constants.
struct ComfortSmoothing {
  static constexpr int kWindow = 7;        // Savitzky-Golay window (min(7, n) for short routes)
  static constexpr int kOrder = 2;         // polynomial order
  static constexpr double kDelta = 0.1;    // s, derivative spacing assumed by the tool (item 20)
  static constexpr int kBlockSamples = 20; // samples per evaluated block
};

// Savitzky-Golay filter with SciPy's savgol_filter semantics in its default 'interp' edge mode.
// Output sample i (for window // 2 <= i < n - window // 2) is the least-squares polynomial of
// `order` over the window around i, evaluated (deriv 0) or differentiated `deriv` times
// (divided by delta^deriv) at the window's centre. The first and last window // 2 samples
// instead use one polynomial fitted to the first (last) `window` samples, evaluated at their own
// positions. Window 7, order 2 uses the exact weights [-2,3,6,7,6,3,-2]/21 and
// [-3,-2,-1,0,1,2,3]/(28*delta); other windows get their weights by least squares
// (savgol_coeffs).
// Even windows follow current SciPy (which accepts them; older SciPy raised): the window of
// interior sample i is i - window/2 + 1 .. i + window/2 and the fit is evaluated at its centre,
// i.e. at position i + 0.5 (SciPy's half-sample shift, kept as is), while the edge samples are
// evaluated at their own positions. When window == n (the only way the comfort tool reaches an
// even window) every sample comes from the single fit over the whole sequence.
// deriv > order gives zeros, as SciPy. Throws std::invalid_argument when window < 1,
// order < 0, order >= window, deriv < 0, window > x.size(), or deriv > 0 with delta == 0.
std::vector<double> savgol(const std::vector<double>& x, int window, int order, int deriv,
                           double delta);

// The comfort tool's _phase_unwrap with period 2*pi, applied to raw values:
// w'[k] = w[k] - 2*pi * sum_{1<=i<=k} round((w[i] - w[i-1]) / (2*pi)), rounding half to even
// like numpy.round. Note this is the tool's own helper, not numpy.unwrap: the two agree except
// at exact ties beyond +-pi (a step of exactly 3*pi becomes -pi here, +pi in numpy.unwrap); a
// step of exactly +-pi is left alone by both.
std::vector<double> unwrap_2pi(const std::vector<double>& w);

// The six signals the tool bounds, for one block (window = min(7, n)).
struct ComfortSignals {
  std::vector<double> yaw_acc;   // S(w'), no derivative (item 19)
  std::vector<double> yaw_rate;  // S(w')
  std::vector<double> lon_acc;   // S(a . f)
  std::vector<double> lat_acc;   // S(a . r)
  std::vector<double> mag_jerk;  // D(S(|a|)), spacing 0.1 s
  std::vector<double> lon_jerk;  // D(S(a . f)), spacing 0.1 s
};
// Throws std::invalid_argument for blocks of 2 samples or fewer (the tool raises there).
ComfortSignals comfort_signals(const std::vector<MotionSample>& block);

// Evaluates one block (window = min(7, n) for short sequences as the tool does). True when all
// six signals stay strictly inside their bounds at every sample; a NaN anywhere fails the block.
// Throws std::invalid_argument for n <= 2, where the tool crashes.
bool comfort_block_passes(const std::vector<MotionSample>& block);

// Route score: n <= 20 -> whole sequence pass/fail (1.0 or 0.0); else consecutive blocks of 20,
// the last partial block dropped, passing / evaluated. Returns -1 for n <= 2 (the tool crashes
// there: our record says "no value").
double comfort_route_score(const std::vector<MotionSample>& samples);

// Efficiency of one route from its min-speed checkpoint values (percent): the mean of the
// values <= 1000, in order; -1 when none remain (the tool divides by zero there) or none given.
double efficiency_route_value(const std::vector<double>& checkpoint_percent);

// Parses the number before '%' in a min-speed message the way the tool does
// (re.search(r"\b\d+\.?\d*%")): the first run of ASCII digits that starts at a word boundary,
// optionally followed by '.' and more digits, and then directly by '%'. No sign is taken, and
// "abc12.5%" gives 5 (the boundary falls after the '.'). Bytes >= 0x80 count as word characters
// (Python's \w for letters; ASCII messages are the real input). A number too large for a double
// gives +inf (Python's float() does the same; efficiency then drops it). Returns false if none
// matches.
bool parse_min_speed_percent(const std::string& message, double* value);

}  // namespace cvla
