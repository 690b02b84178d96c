// The dense route: the ego's intended path at 1 m spacing, the way Bench2Drive densifies keypoints.
#pragma once
#include <string>
#include <vector>

#include "core/geometry.h"

namespace cvla {

struct DensePoint {
  Vec2 p = Vec2::Zero();
  Vec2 forward = Vec2(1, 0);  // unit
  bool in_junction = false;
  double speed_limit = 13.89;  // m/s of the lane under the point
  std::string lane_id;
};

class DenseRoute {
 public:
  DenseRoute() = default;
  explicit DenseRoute(std::vector<DensePoint> pts);
  const std::vector<DensePoint>& points() const { return pts_; }
  const DensePoint& operator[](size_t i) const { return pts_[i]; }
  size_t size() const { return pts_.size(); }
  bool empty() const { return pts_.empty(); }
  // cum[i]: length from point 0 to point i.
  const std::vector<double>& cumulative() const { return cum_; }
  double length() const { return cum_.empty() ? 0.0 : cum_.back(); }
  // True when `p` lies ahead of dense point i's normal plane (Bench2Drive's "passed" test).
  bool passed(size_t i, const Vec2& p) const { return (p - pts_[i].p).dot(pts_[i].forward) > 0; }
  // Index of the first point inside a junction, or -1.
  int first_junction_index() const;
  Polyline polyline() const;

 private:
  std::vector<DensePoint> pts_;
  std::vector<double> cum_;
};

}  // namespace cvla
