// Parametric road templates written as SUMO plain XML specs (compiled by the simulator's
// netconvert cache). Each template names its edges so routes and actors can refer to them.
#pragma once
#include <string>
#include <vector>

#include "sim/road_network.h"

namespace cvla {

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

}  // namespace cvla
