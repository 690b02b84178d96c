#include "scenarios/templates.h"

namespace cvla {

NetworkSpec straight_road(const StraightRoadParams& p) {
  NetworkSpec n;
  n.nodes = {{"W", Vec2(0, 0), "dead_end"}, {"E", Vec2(p.length, 0), "dead_end"}};
  EdgeSpec f;
  f.id = "fwd";
  f.from = "W";
  f.to = "E";
  f.driving_lanes = p.lanes_fwd;
  f.lane_width = p.lane_width;
  f.speed = p.speed;
  f.sidewalk_width = p.sidewalk;
  f.parking_width = p.parking;
  f.bike_width = p.bike;
  n.edges.push_back(f);
  if (p.lanes_back > 0) {
    EdgeSpec b = f;
    b.id = "back";
    b.from = "E";
    b.to = "W";
    b.driving_lanes = p.lanes_back;
    b.parking_width = 0;
    b.bike_width = 0;
    n.edges.push_back(b);
  }
  n.crossings = false;
  return n;
}

NetworkSpec cross_junction(const CrossJunctionParams& p) {
  NetworkSpec n;
  const double L = p.arm_length;
  n.nodes = {{"C", Vec2(0, 0), p.control},   {"S", Vec2(0, -L), "dead_end"}, {"N", Vec2(0, L), "dead_end"},
             {"W", Vec2(-L, 0), "dead_end"}, {"E", Vec2(L, 0), "dead_end"}};
  for (const char* arm : {"S", "N", "W", "E"}) {
    bool ns = arm[0] == 'S' || arm[0] == 'N';
    bool major = p.minor_is_ns ? !ns : ns;
    for (int dir = 0; dir < 2; ++dir) {
      EdgeSpec e;
      e.id = std::string(arm) + (dir == 0 ? "in" : "out");
      e.from = dir == 0 ? arm : "C";
      e.to = dir == 0 ? "C" : arm;
      e.driving_lanes = p.lanes;
      e.lane_width = p.lane_width;
      e.speed = p.speed;
      e.sidewalk_width = p.sidewalk;
      e.priority = major ? 3 : 1;
      n.edges.push_back(e);
    }
  }
  n.crossings = p.sidewalk > 0;
  return n;
}

std::vector<std::string> junction_route(const std::string& from, const std::string& to) {
  return {from + "in", to + "out"};
}

}  // namespace cvla
