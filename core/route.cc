#include "core/route.h"

namespace cvla {

DenseRoute::DenseRoute(std::vector<DensePoint> pts) : pts_(std::move(pts)) {
  cum_.assign(pts_.size(), 0.0);
  for (size_t i = 1; i < pts_.size(); ++i) cum_[i] = cum_[i - 1] + (pts_[i].p - pts_[i - 1].p).norm();
}

int DenseRoute::first_junction_index() const {
  for (size_t i = 0; i < pts_.size(); ++i)
    if (pts_[i].in_junction) return static_cast<int>(i);
  return -1;
}

Polyline DenseRoute::polyline() const {
  std::vector<Vec2> v;
  v.reserve(pts_.size());
  for (const auto& d : pts_) v.push_back(d.p);
  return Polyline(std::move(v));
}

}  // namespace cvla
