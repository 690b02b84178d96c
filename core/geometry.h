// Planar geometry in the world frame: x east, y north, yaw counter-clockwise from +x, radians.
// The world is flat; every height is 0.
#pragma once
#include <Eigen/Core>
#include <cmath>
#include <vector>

namespace cvla {

using Vec2 = Eigen::Vector2d;

constexpr double kPi = 3.14159265358979323846;

inline double deg2rad(double d) { return d * kPi / 180.0; }
inline double rad2deg(double r) { return r * 180.0 / kPi; }
// Wraps an angle to (-pi, pi].
double wrap_angle(double a);
// Python-style modulo into [0, m).
double pymod(double a, double m);
inline Vec2 heading_vec(double yaw) { return Vec2(std::cos(yaw), std::sin(yaw)); }
inline double cross2(const Vec2& a, const Vec2& b) { return a.x() * b.y() - a.y() * b.x(); }

struct Pose2 {
  Vec2 p = Vec2::Zero();
  double yaw = 0.0;
  Vec2 forward() const { return heading_vec(yaw); }
  Vec2 left() const { return Vec2(-std::sin(yaw), std::cos(yaw)); }
  // Maps a point from this pose's local frame (x forward, y left) to the world.
  Vec2 to_world(const Vec2& local) const;
  // Maps a world point into this pose's local frame.
  Vec2 to_local(const Vec2& world) const;
};

// An oriented rectangle: centre, yaw, half length (along yaw) and half width.
struct OrientedBox {
  Vec2 center = Vec2::Zero();
  double yaw = 0.0;
  double half_length = 0.0;
  double half_width = 0.0;
  // Corners counter-clockwise starting at front-left.
  std::vector<Vec2> corners() const;
};

// Separating-axis test: true when the two boxes overlap (touching counts as overlap).
bool boxes_overlap(const OrientedBox& a, const OrientedBox& b);

// Proper 2-D segment intersection (endpoints touching counts).
bool segments_intersect(const Vec2& a0, const Vec2& a1, const Vec2& b0, const Vec2& b1);

// Projection of a point onto a polyline.
struct PolylineProjection {
  size_t segment = 0;    // index of the segment's first vertex
  double s = 0.0;        // arc length of the foot point
  Vec2 point = Vec2::Zero();
  double distance = 0.0;  // unsigned distance point -> foot
  double lateral = 0.0;   // signed, left of the direction of travel positive
  double heading = 0.0;   // heading of the segment
};

// An open polyline with cached arc lengths.
class Polyline {
 public:
  Polyline() = default;
  explicit Polyline(std::vector<Vec2> pts);
  const std::vector<Vec2>& points() const { return pts_; }
  size_t size() const { return pts_.size(); }
  bool empty() const { return pts_.empty(); }
  double length() const { return cum_.empty() ? 0.0 : cum_.back(); }
  const std::vector<double>& cumulative() const { return cum_; }
  // Point and heading at arc length s (clamped to [0, length]).
  Vec2 at(double s) const;
  double heading_at(double s) const;
  PolylineProjection project(const Vec2& p) const;
  // Points every `step` metres from 0, the last point included if not already on the grid.
  Polyline resampled(double step) const;

 private:
  std::vector<Vec2> pts_;
  std::vector<double> cum_;
};

}  // namespace cvla
