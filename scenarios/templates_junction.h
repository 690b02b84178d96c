// Urban junction templates J-X (4 arms) and J-T (3 arms) for the junction families (spec 8.2):
// signals, priority, stop signs, crosswalks, bike lanes, 1-2 lanes per direction.
//
// Every arm is a straight two-way road from the junction centre outwards at its own angle. Its
// edges are "<arm>in" (towards the centre) and "<arm>out" (away from it); the centre node is "C"
// (also the traffic light id). Each edge's shape stops `radius` metres from the centre, so the
// junction polygon, every approach lane's length (arm_length - radius) and every lane point below
// are exact before netconvert runs. Lanes from the right kerb: sidewalk, bike lane, driving lanes.
#pragma once
#include <string>
#include <vector>

#include "sim/road_network.h"

namespace cvla {

struct JunctionArm {
  std::string name;   // "S", "N", "W", "E"
  double angle_deg;   // direction from the centre outwards (0 = east, 90 = north)
};

struct JunctionTemplateParams {
  std::vector<JunctionArm> arms = {{"S", 270}, {"N", 90}, {"W", 180}, {"E", 0}};
  int lanes = 1;             // driving lanes per direction on every arm
  double lane_width = 3.5;
  double speed = 13.89;      // m/s
  double sidewalk = 2.0;     // 0 = none (then no crosswalks)
  double bike = 0.0;         // bike lane width on every edge, 0 = none
  // traffic_light, priority, priority_stop, allway_stop, right_before_left
  std::string control = "traffic_light";
  // priority / priority_stop: the arms of the major road (the others yield / stop).
  std::vector<std::string> major_arms = {"S", "N"};
  double radius = 12.0;      // edges end this far from the centre
  double arm_length = 110.0; // centre to the far end of every arm
};

NetworkSpec junction_network(const JunctionTemplateParams& p);

// A lane slot on an edge: a driving lane counted from the right (0 = rightmost driving lane), the
// bike lane or the sidewalk.
enum class LaneSlot { Driving, Bike, Sidewalk };

// Exact world geometry of the template.
class JunctionGeometry {
 public:
  explicit JunctionGeometry(const JunctionTemplateParams& p) : p_(p) {}
  const JunctionTemplateParams& params() const { return p_; }
  // Unit vector from the centre along the arm.
  Vec2 arm_dir(const std::string& arm) const;
  // Length of every edge's lanes.
  double lane_length() const { return p_.arm_length - p_.radius; }
  // Total width of one direction's carriageway (sidewalk + bike + driving lanes).
  double half_width() const;
  // SUMO lane index of a slot on any edge of the template.
  int sumo_lane(LaneSlot slot, int driving_index = 0) const;
  // Distance of a slot's centre to the right of its edge's centreline (the road's middle).
  double slot_offset(LaneSlot slot, int driving_index = 0) const;
  // Offset of the kerb (the outer edge of the rightmost bike/driving lane) right of the centreline.
  double kerb_offset() const { return half_width() - p_.sidewalk; }
  // World point of a slot's centre on edge "<arm>in" (inbound) or "<arm>out", `dist` metres from
  // the centre, shifted `extra_right` metres further right (of that edge's direction).
  Vec2 point(const std::string& arm, bool inbound, double dist, LaneSlot slot, int driving_index = 0,
             double extra_right = 0.0) const;
  // Direction of travel on edge "<arm>in" / "<arm>out".
  Vec2 heading(const std::string& arm, bool inbound) const;
  // Right-hand normal of the direction of travel.
  Vec2 right_of(const std::string& arm, bool inbound) const;
  bool has_arm(const std::string& arm) const;

 private:
  JunctionTemplateParams p_;
};

// The ego's path of a movement from arm `from` (driving lane `lane`) to arm `to` (same lane index),
// `entry_s` metres of approach and `exit_len` metres of exit road, with the junction crossed on a
// cubic Bezier like netconvert's internal lanes (within about half a metre of them).
Polyline approximate_route(const JunctionGeometry& g, const std::string& from, const std::string& to, int lane,
                           double entry_s, double exit_len);

// Route edges of a movement from arm `from` to arm `to`.
std::vector<std::string> junction_movement(const std::string& from, const std::string& to);

}  // namespace cvla
