#include "core/geometry.h"

#include <algorithm>
#include <limits>

namespace cvla {

double wrap_angle(double a) {
  a = std::fmod(a + kPi, 2.0 * kPi);
  if (a <= 0) a += 2.0 * kPi;
  return a - kPi;
}

double pymod(double a, double m) {
  double r = std::fmod(a, m);
  if (r < 0) r += m;
  if (r >= m) r -= m;
  return r;
}

Vec2 Pose2::to_world(const Vec2& l) const { return p + forward() * l.x() + left() * l.y(); }

Vec2 Pose2::to_local(const Vec2& w) const {
  Vec2 d = w - p;
  return Vec2(d.dot(forward()), d.dot(left()));
}

std::vector<Vec2> OrientedBox::corners() const {
  Vec2 f = heading_vec(yaw) * half_length;
  Vec2 l = Vec2(-std::sin(yaw), std::cos(yaw)) * half_width;
  return {center + f + l, center - f + l, center - f - l, center + f - l};
}

static void project_onto(const std::vector<Vec2>& c, const Vec2& axis, double& lo, double& hi) {
  lo = std::numeric_limits<double>::infinity();
  hi = -lo;
  for (const auto& p : c) {
    double v = p.dot(axis);
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
}

bool boxes_overlap(const OrientedBox& a, const OrientedBox& b) {
  const auto ca = a.corners();
  const auto cb = b.corners();
  const Vec2 axes[4] = {heading_vec(a.yaw), heading_vec(a.yaw + kPi / 2), heading_vec(b.yaw),
                        heading_vec(b.yaw + kPi / 2)};
  for (const auto& ax : axes) {
    double alo, ahi, blo, bhi;
    project_onto(ca, ax, alo, ahi);
    project_onto(cb, ax, blo, bhi);
    if (ahi < blo || bhi < alo) return false;
  }
  return true;
}

bool segments_intersect(const Vec2& p1, const Vec2& p2, const Vec2& q1, const Vec2& q2) {
  auto orient = [](const Vec2& a, const Vec2& b, const Vec2& c) { return cross2(b - a, c - a); };
  auto on_seg = [](const Vec2& a, const Vec2& b, const Vec2& c) {
    return std::min(a.x(), b.x()) - 1e-12 <= c.x() && c.x() <= std::max(a.x(), b.x()) + 1e-12 &&
           std::min(a.y(), b.y()) - 1e-12 <= c.y() && c.y() <= std::max(a.y(), b.y()) + 1e-12;
  };
  double d1 = orient(q1, q2, p1), d2 = orient(q1, q2, p2);
  double d3 = orient(p1, p2, q1), d4 = orient(p1, p2, q2);
  if (((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) && ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0)))
    return true;
  if (d1 == 0 && on_seg(q1, q2, p1)) return true;
  if (d2 == 0 && on_seg(q1, q2, p2)) return true;
  if (d3 == 0 && on_seg(p1, p2, q1)) return true;
  if (d4 == 0 && on_seg(p1, p2, q2)) return true;
  return false;
}

Polyline::Polyline(std::vector<Vec2> pts) : pts_(std::move(pts)) {
  cum_.resize(pts_.size(), 0.0);
  for (size_t i = 1; i < pts_.size(); ++i) cum_[i] = cum_[i - 1] + (pts_[i] - pts_[i - 1]).norm();
}

Vec2 Polyline::at(double s) const {
  if (pts_.empty()) return Vec2::Zero();
  if (pts_.size() == 1 || s <= 0) return pts_.front();
  if (s >= length()) return pts_.back();
  size_t i = std::upper_bound(cum_.begin(), cum_.end(), s) - cum_.begin();
  i = std::clamp<size_t>(i, 1, pts_.size() - 1);
  double seg = cum_[i] - cum_[i - 1];
  double t = seg > 0 ? (s - cum_[i - 1]) / seg : 0.0;
  return pts_[i - 1] + (pts_[i] - pts_[i - 1]) * t;
}

double Polyline::heading_at(double s) const {
  if (pts_.size() < 2) return 0.0;
  size_t i = std::upper_bound(cum_.begin(), cum_.end(), std::clamp(s, 0.0, length())) - cum_.begin();
  i = std::clamp<size_t>(i, 1, pts_.size() - 1);
  // Skip zero-length segments so the heading stays defined.
  size_t j = i;
  while (j < pts_.size() - 1 && (pts_[j] - pts_[j - 1]).norm() < 1e-9) ++j;
  Vec2 d = pts_[j] - pts_[j - 1];
  return std::atan2(d.y(), d.x());
}

PolylineProjection Polyline::project(const Vec2& p) const {
  PolylineProjection best;
  best.distance = std::numeric_limits<double>::infinity();
  if (pts_.empty()) return best;
  if (pts_.size() == 1) {
    best.point = pts_[0];
    best.distance = (p - pts_[0]).norm();
    return best;
  }
  for (size_t i = 0; i + 1 < pts_.size(); ++i) {
    Vec2 a = pts_[i], d = pts_[i + 1] - pts_[i];
    double len2 = d.squaredNorm();
    double t = len2 > 0 ? std::clamp((p - a).dot(d) / len2, 0.0, 1.0) : 0.0;
    Vec2 foot = a + d * t;
    double dist = (p - foot).norm();
    if (dist < best.distance) {
      best.distance = dist;
      best.segment = i;
      best.point = foot;
      best.s = cum_[i] + std::sqrt(len2) * t;
      best.heading = len2 > 0 ? std::atan2(d.y(), d.x()) : best.heading;
      best.lateral = len2 > 0 ? cross2(d, p - a) / std::sqrt(len2) : 0.0;
    }
  }
  return best;
}

Polyline Polyline::resampled(double step) const {
  std::vector<Vec2> out;
  if (pts_.empty()) return Polyline(out);
  double L = length();
  for (double s = 0.0; s < L - 1e-9; s += step) out.push_back(at(s));
  out.push_back(pts_.back());
  return Polyline(std::move(out));
}

}  // namespace cvla
