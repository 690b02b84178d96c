// The expert's intended path: the dense route around the ego, shifted sideways where the expert
// leaves its lane (lane shifts around obstacles, yielding to an emergency vehicle), with the
// route's per-point attributes and a curvature / speed-limit speed cap along it.
#pragma once
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/route.h"
#include "core/scene.h"

namespace cvla {
namespace expert {

// A lateral offset over a stretch of route (route arc length s): 0 before `start`, a cosine ramp
// to `offset` over `ramp_in` m, held until `hold_end`, a cosine ramp back over `ramp_out` m.
struct LateralShift {
  double offset = 0.0;  // m, left of the route positive
  double start = 0.0;
  double ramp_in = 10.0;
  double hold_end = 0.0;
  double ramp_out = 10.0;
  double at(double s) const;
  double end() const { return hold_end + ramp_out; }
};

// Where a box lies relative to a path: arc-length and signed lateral extents of its corners.
struct FrenetBox {
  double s_min = 0, s_max = 0;
  double lat_min = 0, lat_max = 0;
  double s_center = 0, lat_center = 0;
};

class LocalPath {
 public:
  // Dense points first..last (inclusive) of `route`, each moved by the sum of `shifts` at its
  // route arc length; padded with `extension` m straight ahead when `last` is the route's end.
  void build(const DenseRoute& route, size_t first, size_t last, const std::vector<LateralShift>& shifts,
             double extension);
  const Polyline& line() const { return line_; }
  size_t size() const { return line_.size(); }
  double length() const { return line_.length(); }
  double s(size_t i) const { return line_.cumulative()[i]; }
  double route_s(size_t i) const { return route_s_[i]; }
  bool in_junction(size_t i) const { return junction_[i]; }
  const std::string& lane_id(size_t i) const { return lane_[i]; }
  double speed_limit(size_t i) const { return limit_[i]; }
  // First vertex at or after arc length s.
  size_t index_at(double s) const;
  Pose2 pose_at(double s) const { return {line_.at(s), line_.heading_at(s)}; }
  // Path arc length of a route arc length (vertices map one to one to dense points).
  double path_s_of_route_s(double route_s) const;
  PolylineProjection project(const Vec2& p) const { return line_.project(p); }
  FrenetBox frenet(const OrientedBox& b) const;
  // Unsigned curvature at vertex i (heading change over +-kCurvatureWindow m).
  double curvature(size_t i) const;

 private:
  Polyline line_;
  std::vector<double> route_s_;
  std::vector<char> junction_;
  std::vector<std::string> lane_;
  std::vector<double> limit_;
};

// An upper bound on the planned speed along a path, sampled every metre of arc length: the
// cruise target, a slower speed through bends (lateral acceleration) and before them (a
// comfortable deceleration), the junction cap.
class SpeedCap {
 public:
  // `cruise(i)` is the cruise target at vertex i (before bends).
  void build(const LocalPath& path, const std::vector<double>& cruise_at_vertex, double lateral_accel,
             double approach_decel);
  double at(double s) const;

 private:
  std::vector<double> v_;  // at s = 0, 1, 2, ... m
  double approach_decel_ = 2.0;
};

}  // namespace expert
}  // namespace cvla
