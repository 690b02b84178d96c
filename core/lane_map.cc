#include "core/lane_map.h"

#include <algorithm>
#include <limits>

namespace cvla {

const char* to_string(LaneKind k) {
  switch (k) {
    case LaneKind::Driving: return "driving";
    case LaneKind::Sidewalk: return "sidewalk";
    case LaneKind::Parking: return "parking";
    case LaneKind::Bike: return "bike";
  }
  return "?";
}

void LaneMap::add(Lane lane) {
  by_id_[lane.id] = static_cast<int>(lanes_.size());
  lanes_.push_back(std::move(lane));
}

void LaneMap::build() {
  bounds_.clear();
  double inf = std::numeric_limits<double>::infinity();
  lo_ = Vec2(inf, inf);
  hi_ = Vec2(-inf, -inf);
  for (const auto& l : lanes_) {
    Vec2 lo(inf, inf), hi(-inf, -inf);
    for (const auto& p : l.shape.points()) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    bounds_.emplace_back(lo, hi);
    lo_ = lo_.cwiseMin(lo);
    hi_ = hi_.cwiseMax(hi);
  }
  if (lanes_.empty()) lo_ = hi_ = Vec2::Zero();
}

int LaneMap::find(const std::string& id) const {
  auto it = by_id_.find(id);
  return it == by_id_.end() ? -1 : it->second;
}

static double box_distance(const Vec2& p, const std::pair<Vec2, Vec2>& b) {
  double dx = std::max({b.first.x() - p.x(), 0.0, p.x() - b.second.x()});
  double dy = std::max({b.first.y() - p.y(), 0.0, p.y() - b.second.y()});
  return std::hypot(dx, dy);
}

LaneQuery LaneMap::nearest(const Vec2& p, LaneKind kind) const {
  LaneQuery best;
  double best_d = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < lanes_.size(); ++i) {
    if (lanes_[i].kind != kind) continue;
    if (box_distance(p, bounds_[i]) > best_d) continue;
    auto pr = lanes_[i].shape.project(p);
    if (pr.distance < best_d) {
      best_d = pr.distance;
      best.lane = static_cast<int>(i);
      best.proj = pr;
    }
  }
  return best;
}

LaneQuery LaneMap::nearest_aligned(const Vec2& p, double yaw, double max_diff) const {
  LaneQuery best;
  double best_d = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < lanes_.size(); ++i) {
    if (lanes_[i].kind != LaneKind::Driving) continue;
    if (box_distance(p, bounds_[i]) > best_d) continue;
    auto pr = lanes_[i].shape.project(p);
    if (std::abs(wrap_angle(pr.heading - yaw)) > max_diff) continue;
    if (pr.distance < best_d) {
      best_d = pr.distance;
      best.lane = static_cast<int>(i);
      best.proj = pr;
    }
  }
  return best;
}

}  // namespace cvla
