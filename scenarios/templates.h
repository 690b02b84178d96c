// Parametric road templates written as SUMO plain XML specs (compiled by the simulator's
// netconvert cache). Each template names its edges so routes and actors can refer to them.
//
//  - straight_road / cross_junction / junction_route: the first templates (smoke suite).
//  - MidblockRoad: template S of the scenario spec (section 8): a road segment with 1-3 lanes
//    each way (or one-way), a constant-radius bend of any angle, a right-edge strip (parking
//    lane, bike lane) and sidewalks, optional lane shifts of the route (SequentialLaneChange) and
//    a start inside the parking strip (ParkingExit). It also answers the geometry questions the
//    scenario builders ask: where is the point `s` metres along the ego route, `y` metres left of
//    the road centre, and which way does the road point there.
#pragma once
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/status.h"
#include "sim/road_network.h"

namespace cvla {

struct WorldSetup;

// A straight road from (0,0) to (length,0). Forward edge "fwd" (west->east), optional backward
// edge "back" (east->west). Lanes from the right kerb: sidewalk, parking, bike, driving lanes.
struct StraightRoadParams {
  double length = 160.0;
  int lanes_fwd = 1, lanes_back = 1;  // lanes_back = 0: one-way road
  double lane_width = 3.5;
  double speed = 13.89;
  double sidewalk = 2.0, parking = 0.0, bike = 0.0;  // widths, 0 = none
};
NetworkSpec straight_road(const StraightRoadParams& p);

// A four-arm junction at the origin; arms "S","N","W","E" of `arm_length`. Edges are named
// "<arm>in" (towards the centre) and "<arm>out" (away from it), e.g. "Sin", "Nout".
struct CrossJunctionParams {
  double arm_length = 80.0;
  int lanes = 1;  // per direction on every arm
  double lane_width = 3.5;
  double speed = 13.89;
  double sidewalk = 2.0;
  // "traffic_light", "priority" (N-S major), "priority_stop" (stops on W and E), "allway_stop".
  std::string control = "traffic_light";
  bool minor_is_ns = false;  // priority / priority_stop: make N-S the minor (stop) road instead
};
NetworkSpec cross_junction(const CrossJunctionParams& p);

// Straight-ahead and turning routes through the cross junction from arm `from`.
std::vector<std::string> junction_route(const std::string& from, const std::string& to);

// ---------------------------------------------------------------------------------------------
// Template S: the mid-block road.
//
// Frame: the road's reference line (the centre line between the two directions; the right edge
// of the ego direction's lanes is `right_kerb_y()`) starts at the origin heading east (+x). It
// runs `before` metres to the route start, bends by `turn_deg` over an arc that starts
// `bend_start` metres into the route, and ends `after` metres past the route end.
// Lateral offsets `y` are metres left of the reference line (negative = the ego side).
// Route metres `s` are measured along the ego's starting lane from the route start, the way
// the dense route measures them (so they match World::route().cumulative() within centimetres).
struct MidblockRoadParams {
  double route_length = 130.0;   // m of ego route
  double before = 45.0;          // road before the route start (room for traffic behind the ego)
  double after = 45.0;           // road after the route end
  double turn_deg = 0.0;         // net turn, negative = left (spec convention); |turn| <= 175
  double bend_start = -1.0;      // route metre where the arc starts (< 0: 30 % of the route)
  double bend_length = -1.0;     // arc length on the reference line (< 0: 45 % of the route)
  int lanes_fwd = 1;             // ego direction, 1..4
  int lanes_back = 1;            // opposite direction, 0 (one-way) .. 3
  double lane_width = 3.5;
  double speed = 13.89;          // m/s on every lane
  double sidewalk = 2.0;         // width on both kerbs (the left one only on two-way roads), 0 = none
  double parking = 0.0;          // parking lane on the ego direction's right, 0 = none
  double bike = 0.0;             // bike lane on the ego direction's right (inside the parking lane)
  // A parking lane on the left of a one-way road: modelled as one extra (leftmost) driving lane
  // of `parking` width that background traffic never uses. Needs lanes_back == 0.
  bool parking_left = false;
  int ego_lane = 0;              // driving lane the route starts on, 0 = rightmost
  // Route metres where the route moves one lane to the left; each move is spread over
  // `shift_length` metres (a short junction whose only connection from the route lane is the
  // diagonal one). Used by SequentialLaneChange.
  std::vector<double> shifts;
  double shift_length = 14.0;
  // The route starts in the parking strip (ParkingExit): the first `before` + 1.5 m of the road
  // have a narrow driving lane in place of the parking lane, and the route leaves it for driving
  // lane 0 over `exit_length` metres. Needs parking > 0.
  bool start_in_parking = false;
  double exit_length = 9.0;
};

class MidblockRoad {
 public:
  // Checks the parameters (lanes, widths, radius of the bend against the road width).
  static Result<MidblockRoad> make(const MidblockRoadParams& p);

  const MidblockRoadParams& params() const { return p_; }
  const NetworkSpec& network() const { return net_; }
  // Network, route edges, ego lane, start_s and end_margin into a world setup.
  void apply(WorldSetup& s) const;
  const std::vector<std::string>& route_edges() const { return route_edges_; }
  // Edge ids of the ego direction in driving order, and of the opposite direction ("" if none).
  const std::vector<std::string>& fwd_edges() const { return fwd_edges_; }
  std::string back_edge() const { return p_.lanes_back > 0 ? "back" : ""; }

  // Lane centres, metres left of the reference line, in the main layout.
  double driving_y(int k) const;  // ego-direction driving lane k (0 = rightmost)
  double back_y(int k) const;     // opposite lane k (0 = its rightmost, the one farthest from the centre)
  double parking_y() const;       // right parking lane (or the left one with parking_left)
  double bike_y() const;
  double sidewalk_y() const;      // right sidewalk centre
  double left_sidewalk_y() const; // left sidewalk centre (two-way roads with sidewalks)
  double right_kerb_y() const;    // outer edge of the rightmost strip of the ego direction
  double left_kerb_y() const;     // outer edge of the leftmost strip of the road
  // Lateral of the route lane centre at route metre s (changes at shifts / the parking exit).
  double route_y(double s) const;
  int route_lane(double s) const;  // driving lane index of the route at s (-1 in the parking strip)

  // World point `s` route metres along, `y` metres left of the reference line.
  Vec2 at(double s, double y) const;
  // Heading of the road at route metre s (radians, counter-clockwise from +x).
  double yaw(double s) const;
  Pose2 pose(double s, double y) const { return {at(s, y), yaw(s)}; }
  // A polyline along the road at lateral y from route metre s0 to s1 (every `step` metres).
  std::vector<Vec2> path(double s0, double s1, double y, double step = 1.0) const;
  // Route metre abreast of a world point (projection on the reference line), for tests.
  double s_of(const Vec2& p) const;

  double lane_width() const { return p_.lane_width; }
  double route_length() const { return p_.route_length; }
  // Length of the whole road from its start, reference line.
  double road_length() const { return ref_.length(); }

 private:
  double u_of(double s) const;  // reference arc length at route metre s
  double s_of_u(double u) const;
  MidblockRoadParams p_;
  NetworkSpec net_;
  std::vector<std::string> route_edges_, fwd_edges_, route_lanes_;
  Polyline ref_;
  double u0_ = 0, arc_ = 0, kappa_ = 0;  // arc start (reference metres), arc length, curvature
  double y_ego0_ = 0;                    // route lane at the start, left of the reference
  double start_s_ = 0, end_margin_ = 0;
};

}  // namespace cvla
