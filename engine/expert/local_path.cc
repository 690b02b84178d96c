#include "engine/expert/local_path.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "engine/expert/expert_config.h"

namespace cvla {
namespace expert {

namespace {
double cosine_ramp(double x) {  // 0 at x <= 0, 1 at x >= 1, smooth in between
  if (x <= 0) return 0.0;
  if (x >= 1) return 1.0;
  return 0.5 * (1.0 - std::cos(kPi * x));
}
}  // namespace

double LateralShift::at(double s) const {
  if (s <= start || s >= end()) return 0.0;
  if (s < start + ramp_in) return offset * cosine_ramp((s - start) / std::max(ramp_in, 1e-6));
  if (s <= hold_end) return offset;
  return offset * (1.0 - cosine_ramp((s - hold_end) / std::max(ramp_out, 1e-6)));
}

void LocalPath::build(const DenseRoute& route, size_t first, size_t last, const std::vector<LateralShift>& shifts,
                      double extension) {
  std::vector<Vec2> pts;
  route_s_.clear();
  junction_.clear();
  lane_.clear();
  limit_.clear();
  const auto& cum = route.cumulative();
  last = std::min(last, route.size() - 1);
  for (size_t i = first; i <= last; ++i) {
    const DensePoint& d = route[i];
    double off = 0.0;
    for (const auto& sh : shifts) off += sh.at(cum[i]);
    Vec2 left(-d.forward.y(), d.forward.x());
    Vec2 p = d.p + left * off;
    if (!pts.empty() && (p - pts.back()).norm() < 1e-3) continue;
    pts.push_back(p);
    route_s_.push_back(cum[i]);
    junction_.push_back(d.in_junction);
    lane_.push_back(d.lane_id);
    limit_.push_back(d.speed_limit);
  }
  if (last + 1 == route.size() && extension > 0 && !pts.empty()) {
    const DensePoint& d = route[last];
    Vec2 base = pts.back();
    for (double x = 1.0; x <= extension + 1e-9; x += 1.0) {
      pts.push_back(base + d.forward * x);
      route_s_.push_back(cum[last] + x);
      junction_.push_back(false);
      lane_.push_back(d.lane_id);
      limit_.push_back(d.speed_limit);
    }
  }
  if (pts.size() == 1) {  // a path needs two vertices
    pts.push_back(pts[0] + route[last].forward);
    route_s_.push_back(route_s_[0] + 1.0);
    junction_.push_back(junction_[0]);
    lane_.push_back(lane_[0]);
    limit_.push_back(limit_[0]);
  }
  line_ = Polyline(std::move(pts));
}

size_t LocalPath::index_at(double s) const {
  const auto& c = line_.cumulative();
  size_t i = std::lower_bound(c.begin(), c.end(), s) - c.begin();
  return std::min(i, c.size() - 1);
}

double LocalPath::path_s_of_route_s(double rs) const {
  if (route_s_.empty()) return 0.0;
  if (rs <= route_s_.front()) return rs - route_s_.front();
  if (rs >= route_s_.back()) return s(route_s_.size() - 1) + (rs - route_s_.back());
  size_t i = std::upper_bound(route_s_.begin(), route_s_.end(), rs) - route_s_.begin();
  double t = (rs - route_s_[i - 1]) / std::max(route_s_[i] - route_s_[i - 1], 1e-9);
  return s(i - 1) + t * (s(i) - s(i - 1));
}

FrenetBox LocalPath::frenet(const OrientedBox& b) const {
  FrenetBox f;
  f.s_min = f.lat_min = std::numeric_limits<double>::infinity();
  f.s_max = f.lat_max = -std::numeric_limits<double>::infinity();
  for (const Vec2& c : b.corners()) {
    auto pr = line_.project(c);
    f.s_min = std::min(f.s_min, pr.s);
    f.s_max = std::max(f.s_max, pr.s);
    f.lat_min = std::min(f.lat_min, pr.lateral);
    f.lat_max = std::max(f.lat_max, pr.lateral);
  }
  auto pc = line_.project(b.center);
  f.s_center = pc.s;
  f.lat_center = pc.lateral;
  return f;
}

double LocalPath::curvature(size_t i) const {
  const auto& c = line_.cumulative();
  const double s0 = std::max(0.0, c[i] - kCurvatureWindow), s1 = std::min(length(), c[i] + kCurvatureWindow);
  if (s1 - s0 < 1e-3) return 0.0;
  return std::abs(wrap_angle(line_.heading_at(s1 - 1e-6) - line_.heading_at(s0 + 1e-6))) / (s1 - s0);
}

void SpeedCap::build(const LocalPath& path, const std::vector<double>& cruise, double lateral_accel,
                     double approach_decel) {
  approach_decel_ = approach_decel;
  const int n = static_cast<int>(std::ceil(path.length())) + 1;
  v_.assign(std::max(n, 1), 0.0);
  for (int k = 0; k < n; ++k) {
    size_t i = path.index_at(k);
    double v = cruise[i];
    double kappa = path.curvature(i);
    if (kappa > 1e-6) v = std::min(v, std::max(kMinCurveSpeed, std::sqrt(lateral_accel / kappa)));
    v_[k] = v;
  }
  for (int k = n - 2; k >= 0; --k) v_[k] = std::min(v_[k], std::sqrt(v_[k + 1] * v_[k + 1] + 2.0 * approach_decel));
}

double SpeedCap::at(double s) const {
  if (v_.empty()) return 0.0;
  if (s <= 0) return v_.front();
  size_t k = static_cast<size_t>(s);
  if (k + 1 >= v_.size()) return v_.back();
  double t = s - k;
  return v_[k] + (v_[k + 1] - v_[k]) * t;
}

}  // namespace expert
}  // namespace cvla
