// Allocation-free oriented-box overlap for the critic's hot path: a bounding-circle early-out, then
// the separating-axis test on the four face normals. Same semantics as core's boxes_overlap:
// touching counts as overlap.
#pragma once
#include <cmath>

#include "core/geometry.h"

namespace cvla::criticdrive {

struct FastBox {
  Vec2 c = Vec2::Zero();
  Vec2 u = Vec2(1, 0);  // unit axis along the length
  double hl = 0.0, hw = 0.0;
  double r = 0.0;  // bounding-circle radius

  FastBox() = default;
  FastBox(const Vec2& center, double yaw, double half_length, double half_width)
      : c(center), u(std::cos(yaw), std::sin(yaw)), hl(half_length), hw(half_width),
        r(std::sqrt(half_length * half_length + half_width * half_width)) {}
  FastBox(const Vec2& center, const Vec2& unit_axis, double half_length, double half_width)
      : c(center), u(unit_axis), hl(half_length), hw(half_width),
        r(std::sqrt(half_length * half_length + half_width * half_width)) {}
};

// True when the bounding circles are apart (then the boxes are too).
inline bool circles_apart(const FastBox& a, const FastBox& b) {
  double dx = b.c.x() - a.c.x(), dy = b.c.y() - a.c.y();
  double rr = a.r + b.r;
  return dx * dx + dy * dy > rr * rr;
}

// Separating-axis test, no early-out by circles.
inline bool sat_overlap(const FastBox& a, const FastBox& b) {
  const double dx = b.c.x() - a.c.x(), dy = b.c.y() - a.c.y();
  // a's axes: u = (ux, uy), v = (-uy, ux); b's likewise.
  const double aux = a.u.x(), auy = a.u.y(), bux = b.u.x(), buy = b.u.y();
  const double r00 = std::abs(aux * bux + auy * buy);   // ua . ub  (= va . vb)
  const double r01 = std::abs(-aux * buy + auy * bux);  // ua . vb  (= |va . ub|)
  if (std::abs(dx * aux + dy * auy) > a.hl + b.hl * r00 + b.hw * r01) return false;
  if (std::abs(-dx * auy + dy * aux) > a.hw + b.hl * r01 + b.hw * r00) return false;
  if (std::abs(dx * bux + dy * buy) > b.hl + a.hl * r00 + a.hw * r01) return false;
  if (std::abs(-dx * buy + dy * bux) > b.hw + a.hl * r01 + a.hw * r00) return false;
  return true;
}

inline bool fast_overlap(const FastBox& a, const FastBox& b) { return !circles_apart(a, b) && sat_overlap(a, b); }

}  // namespace cvla::criticdrive
