// Road zones from the lane map, relative to a direction of travel: the same-direction lanes, the
// opposite lanes, parking lanes and sidewalks. Used by the critic's rule-violation flag (a rough
// path entering a forbidden zone) and by the forced lane deviation (the adjacent zones to drive
// into).
#pragma once
#include <optional>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/lane_map.h"

namespace cvla::criticdrive {

enum class ZoneKind { SameDirectionLane, OppositeLane, ParkingLane, Sidewalk };
constexpr int kZoneKinds = 4;
// "same_direction_lane", "opposite_lane", "parking_lane", "sidewalk".
const char* to_string(ZoneKind k);
// Opposite lane, parking lane and sidewalk are forbidden to drive in.
inline bool forbidden(ZoneKind k) { return k != ZoneKind::SameDirectionLane; }

struct ZoneHit {
  int lane = -1;  // index into LaneMap::lanes()
  ZoneKind kind = ZoneKind::SameDirectionLane;
  PolylineProjection proj;
};

// The zone that contains world point p (within half a lane width of the centreline) for travel
// heading `heading`: a driving lane within 90 degrees of it is same-direction (junction lanes
// included); else a sidewalk or parking lane; else a driving lane outside junctions is opposite.
// Bike lanes and points off every lane give nothing; so does a crossing lane inside a junction.
std::optional<ZoneHit> zone_at(const LaneMap& map, const Vec2& p, double heading);

// An adjacent zone of the ego lane: `offset` is the signed lateral distance (left positive) from
// the ego lane's centreline to the zone's centreline, at the ego's position.
struct AdjacentZone {
  ZoneKind kind = ZoneKind::SameDirectionLane;
  double offset = 0.0;
  double width = 0.0;
  std::string lane_id;
};

// Walks across the road from the ego lane (the nearest driving lane within kEgoLaneHeadingDeg of
// the ego's heading) to kZoneSearchWidth on each side, probing every kZoneProbeStep, and lists
// each zone it enters, nearest first on each side (left side first). Junction lanes are skipped.
std::vector<AdjacentZone> find_adjacent_zones(const LaneMap& map, const Pose2& ego);

}  // namespace cvla::criticdrive
