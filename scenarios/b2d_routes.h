// The original Bench2Drive-220 routes as facts (spec bench2drive_scenarios.md, section 4 blocks and
// the appendix): for every route index its scenario type, town, approximate length, net turn and
// weather preset. Our own routes re-create the type, length, turn and weather of each index; the
// scenario parameters are drawn by us (scenarios/suite_file.h).
#pragma once
#include <string>
#include <vector>

namespace cvla {

constexpr int kB2d220Size = 220;

struct B2dRouteFacts {
  const char* type;   // Bench2Drive scenario type of the route
  const char* town;   // "T12", ...
  double length;      // m, approximate (spec section 1)
  int turn_deg;       // net turn, negative = left, 0 = straight (|turn| < 20)
  int weather;        // preset id of spec section 6
};

// Route `index` in 0..219 (asserted).
const B2dRouteFacts& b2d220_route(int index);
// The route indices of one scenario type, in route order (5 for each of the 44 types).
std::vector<int> b2d220_indices_of(const std::string& type);
// The 44 scenario types in spec section 4 order (Accident first, T_Junction last).
const std::vector<std::string>& b2d220_types();
// The Bench2Drive Core Set (CriticVLA paper, appendix table "Core Set Details"): one b2d220
// index per scenario type, sorted.
const std::vector<int>& core44_indices();

}  // namespace cvla
