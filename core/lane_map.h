// The lane-level map: every lane of the network as a centreline with width, kind and direction.
// Queries are nearest-lane projections, the way CARLA's map.get_waypoint answers them.
#pragma once
#include <string>
#include <unordered_map>
#include <vector>

#include "core/geometry.h"

namespace cvla {

enum class LaneKind { Driving, Sidewalk, Parking, Bike };
const char* to_string(LaneKind k);

struct Lane {
  std::string id;       // e.g. "E0_1"
  std::string edge_id;  // road id
  int index = 0;        // lane index on the edge (0 = rightmost)
  LaneKind kind = LaneKind::Driving;
  bool in_junction = false;  // an internal lane inside a junction
  double width = 3.2;
  double speed_limit = 13.89;  // m/s
  Polyline shape;              // in the direction of travel
};

struct LaneQuery {
  int lane = -1;  // index into LaneMap::lanes(), -1 when no lane of that kind exists
  PolylineProjection proj;
  bool found() const { return lane >= 0; }
};

class LaneMap {
 public:
  // Adds a lane; call build() after the last one.
  void add(Lane lane);
  void build();
  const std::vector<Lane>& lanes() const { return lanes_; }
  const Lane& lane(int i) const { return lanes_[i]; }
  int find(const std::string& id) const;
  // Nearest lane of the given kind to p (by distance to its centreline).
  LaneQuery nearest(const Vec2& p, LaneKind kind) const;
  // Nearest driving lane whose heading at the foot point is within max_heading_diff of yaw.
  LaneQuery nearest_aligned(const Vec2& p, double yaw, double max_heading_diff) const;
  // Axis-aligned bounds of all lanes.
  Vec2 min_corner() const { return lo_; }
  Vec2 max_corner() const { return hi_; }

 private:
  std::vector<Lane> lanes_;
  std::unordered_map<std::string, int> by_id_;
  // Per-lane bounding boxes: a lane whose box is farther than the best hit is skipped.
  std::vector<std::pair<Vec2, Vec2>> bounds_;
  Vec2 lo_ = Vec2::Zero(), hi_ = Vec2::Zero();
};

}  // namespace cvla
