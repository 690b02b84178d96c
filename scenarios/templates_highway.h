// Merge / diverge templates M-ON, M-OFF and M-IU for the highway and interurban families (spec 8.3).
//
// The main carriageway runs along +x. The merge or diverge area is one long junction: the main
// edges stop at x = 0 and resume at x = zone, and the branch meets the junction polygon running
// parallel to the main road (its curve, at `angle_deg`, lies on its own edge), so the branch lane
// and the main lanes converge or split smoothly over `zone` metres, as Town12/13's long highway
// junctions do. Every lane's length on the straight edges is exact before netconvert runs.
#pragma once
#include <string>
#include <vector>

#include "sim/road_network.h"

namespace cvla {

// M-ON: highway "Hin" (node W -> M) -> "Hout" (M -> E); on-ramp "Rin" (R -> M) joins from the right.
// accel_lane = false: the ramp lane merges into lane 0 of "Hout" inside the junction.
// accel_lane = true: "Hout" has one extra lane 0 fed by the ramp (an acceleration lane) that ends at
// node "D", where "Hout" continues as "Hfin" with the main lanes only.
struct OnRampParams {
  int lanes = 2;              // main lanes
  double lane_width = 3.5;
  double speed = 22.22;       // main road, m/s
  double ramp_speed = 16.67;
  double zone = 80.0;         // junction length (x from 0 to zone)
  double angle_deg = 30.0;    // ramp heading before it bends parallel
  double parallel = 40.0;     // straight parallel run of the ramp before the junction
  double gap = 0.5;           // lateral gap ramp lane - main road inside the junction
  bool accel_lane = false;
  double accel_length = 110.0;  // acceleration lane length on "Hout" (accel_lane only)
  double in_length = 160.0;     // "Hin" length
  double out_length = 180.0;    // "Hout" length (accel_lane: "Hfin" length)
};
NetworkSpec on_ramp_network(const OnRampParams& p);
// Length of the ramp lane ("Rin_0"), approximately (within 1 m).
double on_ramp_lane_length(const OnRampParams& p);

// M-OFF: highway "Hin" (W -> X) -> "Hout" (X -> E); exit ramp "Rout" (X -> R) leaves to the right.
// Every main lane continues straight; lane 0 and lane 1 also connect to the exit (lane 1 crosses
// lane 0 inside the junction).
struct OffRampParams {
  int lanes = 2;
  double lane_width = 3.5;
  double speed = 22.22;
  double ramp_speed = 16.67;
  double zone = 70.0;
  double angle_deg = 30.0;   // exit ramp heading after it bends away
  double parallel = 30.0;    // parallel run of the exit ramp after the junction
  double gap = 0.5;
  double in_length = 150.0;
  double out_length = 200.0;
};
NetworkSpec off_ramp_network(const OffRampParams& p);

// M-IU: a two-way interurban road, eastbound "Ein" (W -> J) -> "Eout" (J -> E), westbound
// "Win" (E -> J) -> "Wout" (J -> W). A side road either joins from the right ("Sin", from the
// south-west, connects to eastbound lane 0 inside the junction) or leaves to the left ("Sout",
// crossing the westbound lanes, fed from eastbound lane 0).
struct InterurbanParams {
  int lanes_east = 1, lanes_west = 1;
  double lane_width = 3.5;
  double speed = 19.44;
  double side_speed = 13.89;
  double zone = 80.0;
  bool side_joins = true;   // true: side road joins from the right; false: leaves to the left
  double angle_deg = 40.0;  // side road heading away from the main road's direction
  double parallel = 20.0;
  double gap = 0.5;
  double in_length = 160.0;
  double out_length = 200.0;
};
NetworkSpec interurban_network(const InterurbanParams& p);
double interurban_side_lane_length(const InterurbanParams& p);

}  // namespace cvla
