#include "engine/criticdrive/zones.h"

#include <algorithm>
#include <cmath>
#include <set>

#include "engine/criticdrive/constants.h"

namespace cvla::criticdrive {

const char* to_string(ZoneKind k) {
  switch (k) {
    case ZoneKind::SameDirectionLane: return "same_direction_lane";
    case ZoneKind::OppositeLane: return "opposite_lane";
    case ZoneKind::ParkingLane: return "parking_lane";
    case ZoneKind::Sidewalk: return "sidewalk";
  }
  return "?";
}

namespace {
bool contains(const LaneMap& map, const LaneQuery& q) {
  return q.found() && q.proj.distance <= 0.5 * map.lane(q.lane).width;
}
}  // namespace

std::optional<ZoneHit> zone_at(const LaneMap& map, const Vec2& p, double heading) {
  LaneQuery q = map.nearest_aligned(p, heading, deg2rad(kLaneHeadingOppositeDeg));
  if (contains(map, q)) return ZoneHit{q.lane, ZoneKind::SameDirectionLane, q.proj};
  for (auto [lk, zk] : {std::pair{LaneKind::Sidewalk, ZoneKind::Sidewalk},
                        std::pair{LaneKind::Parking, ZoneKind::ParkingLane}}) {
    q = map.nearest(p, lk);
    if (contains(map, q)) return ZoneHit{q.lane, zk, q.proj};
  }
  q = map.nearest(p, LaneKind::Driving);
  if (contains(map, q) && !map.lane(q.lane).in_junction) {
    // Not aligned (that was tried first), so it runs the other way.
    return ZoneHit{q.lane, ZoneKind::OppositeLane, q.proj};
  }
  return std::nullopt;
}

std::vector<AdjacentZone> find_adjacent_zones(const LaneMap& map, const Pose2& ego) {
  std::vector<AdjacentZone> out;
  LaneQuery eq = map.nearest_aligned(ego.p, ego.yaw, deg2rad(kEgoLaneHeadingDeg));
  if (!eq.found()) return out;
  const Lane& ego_lane = map.lane(eq.lane);
  const Vec2 f0 = eq.proj.point;
  const double h0 = eq.proj.heading;
  const Vec2 n(-std::sin(h0), std::cos(h0));
  // Offsets are measured in the ego's frame: lateral of the zone centre relative to the ego lane
  // centre along the lane normal, which is the ego's left when the ego is aligned with its lane.
  std::set<int> seen{eq.lane};
  for (int side : {+1, -1}) {
    double d = 0.5 * ego_lane.width + kZoneProbeStep;
    while (d <= kZoneSearchWidth) {
      Vec2 q = f0 + n * (side * d);
      auto hit = zone_at(map, q, h0);
      if (!hit || map.lane(hit->lane).in_junction || seen.count(hit->lane)) {
        d += kZoneProbeStep;
        continue;
      }
      seen.insert(hit->lane);
      const Lane& l = map.lane(hit->lane);
      AdjacentZone z;
      z.kind = hit->kind;
      z.offset = (hit->proj.point - f0).dot(n);
      z.width = l.width;
      z.lane_id = l.id;
      out.push_back(z);
      d = std::max(d + kZoneProbeStep, std::abs(z.offset) + 0.5 * l.width + kZoneProbeStep);
    }
  }
  return out;
}

}  // namespace cvla::criticdrive
