#include "scenarios/templates_junction.h"

#include <algorithm>
#include <cmath>

namespace cvla {

NetworkSpec junction_network(const JunctionTemplateParams& p) {
  JunctionGeometry g(p);
  NetworkSpec n;
  n.nodes.push_back({"C", Vec2(0, 0), p.control});
  for (const auto& arm : p.arms) {
    Vec2 d = g.arm_dir(arm.name);
    Vec2 far = d * p.arm_length, near = d * p.radius;
    n.nodes.push_back({arm.name, far, "dead_end"});
    bool major = std::find(p.major_arms.begin(), p.major_arms.end(), arm.name) != p.major_arms.end();
    for (int dir = 0; dir < 2; ++dir) {
      EdgeSpec e;
      e.id = arm.name + (dir == 0 ? "in" : "out");
      e.from = dir == 0 ? arm.name : "C";
      e.to = dir == 0 ? "C" : arm.name;
      e.driving_lanes = p.lanes;
      e.lane_width = p.lane_width;
      e.speed = p.speed;
      e.sidewalk_width = p.sidewalk;
      e.bike_width = p.bike;
      e.priority = major ? 3 : 1;
      // The whole geometry: the edge ends where it enters the junction polygon.
      e.shape = dir == 0 ? std::vector<Vec2>{far, near} : std::vector<Vec2>{near, far};
      n.edges.push_back(e);
    }
  }
  n.crossings = p.sidewalk > 0;
  return n;
}

bool JunctionGeometry::has_arm(const std::string& arm) const {
  return std::any_of(p_.arms.begin(), p_.arms.end(), [&](const JunctionArm& a) { return a.name == arm; });
}

Vec2 JunctionGeometry::arm_dir(const std::string& arm) const {
  for (const auto& a : p_.arms)
    if (a.name == arm) return heading_vec(deg2rad(a.angle_deg));
  return Vec2(1, 0);
}

double JunctionGeometry::half_width() const { return p_.sidewalk + p_.bike + p_.lanes * p_.lane_width; }

int JunctionGeometry::sumo_lane(LaneSlot slot, int k) const {
  int sw = p_.sidewalk > 0, bk = p_.bike > 0;
  switch (slot) {
    case LaneSlot::Sidewalk: return 0;
    case LaneSlot::Bike: return sw;
    default: return sw + bk + k;
  }
}

double JunctionGeometry::slot_offset(LaneSlot slot, int k) const {
  double total = half_width();
  switch (slot) {
    case LaneSlot::Sidewalk: return total - p_.sidewalk / 2;
    case LaneSlot::Bike: return total - p_.sidewalk - p_.bike / 2;
    default: return total - p_.sidewalk - p_.bike - (k + 0.5) * p_.lane_width;
  }
}

Vec2 JunctionGeometry::heading(const std::string& arm, bool inbound) const {
  Vec2 d = arm_dir(arm);
  return inbound ? Vec2(-d) : d;
}

Vec2 JunctionGeometry::right_of(const std::string& arm, bool inbound) const {
  Vec2 h = heading(arm, inbound);
  return Vec2(h.y(), -h.x());
}

Vec2 JunctionGeometry::point(const std::string& arm, bool inbound, double dist, LaneSlot slot, int k,
                             double extra_right) const {
  return arm_dir(arm) * dist + right_of(arm, inbound) * (slot_offset(slot, k) + extra_right);
}

Polyline approximate_route(const JunctionGeometry& g, const std::string& from, const std::string& to, int lane,
                           double entry_s, double exit_len) {
  const double R = g.params().radius;
  Vec2 p0 = g.point(from, true, R, LaneSlot::Driving, lane), h0 = g.heading(from, true);
  Vec2 p3 = g.point(to, false, R, LaneSlot::Driving, lane), h3 = g.heading(to, false);
  double k = (p3 - p0).norm() / 3.0;
  Vec2 p1 = p0 + h0 * k, p2 = p3 - h3 * k;
  std::vector<Vec2> pts = {p0 - h0 * entry_s};
  for (int i = 0; i <= 40; ++i) {
    double t = i / 40.0, u = 1 - t;
    pts.push_back(u * u * u * p0 + 3 * u * u * t * p1 + 3 * u * t * t * p2 + t * t * t * p3);
  }
  pts.push_back(p3 + h3 * exit_len);
  return Polyline(pts);
}

std::vector<std::string> junction_movement(const std::string& from, const std::string& to) {
  return {from + "in", to + "out"};
}

}  // namespace cvla
