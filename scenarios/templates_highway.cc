#include "scenarios/templates_highway.h"

#include <cmath>

namespace cvla {

namespace {

constexpr double kBendRadius = 50.0;  // branch bends
constexpr double kLead = 90.0;        // straight branch length beyond its bend
constexpr double kTaper = 30.0;       // junction at the end of the acceleration lane

// Points of a circular bend, `step` metres apart. Turning right, the centre lies right of the
// heading: P(h) = c + R(-sin h, cos h); turning left: P(h) = c + R(sin h, -cos h).
std::vector<Vec2> bend(Vec2 c, double h0, double h1, bool right) {
  std::vector<Vec2> pts;
  int n = std::max(4, static_cast<int>(std::ceil(std::abs(h1 - h0) * kBendRadius / 2.0)));
  for (int i = 0; i <= n; ++i) {
    double h = h0 + (h1 - h0) * i / n;
    pts.push_back(right ? Vec2(c + kBendRadius * Vec2(-std::sin(h), std::cos(h)))
                        : Vec2(c + kBendRadius * Vec2(std::sin(h), -std::cos(h))));
  }
  return pts;
}

// A branch that arrives at `end` heading east after running parallel for `par` metres, having
// bent right from heading +angle (it comes from the lower left).
std::vector<Vec2> joining_branch(Vec2 end, double angle, double par) {
  Vec2 a = end - Vec2(par, 0);
  std::vector<Vec2> arc = bend(a + Vec2(0, -kBendRadius), angle, 0.0, true);
  std::vector<Vec2> pts = {arc.front() - heading_vec(angle) * kLead};
  pts.insert(pts.end(), arc.begin(), arc.end());
  pts.push_back(end);
  return pts;
}

// A branch that leaves `start` heading east, runs parallel for `par` metres, then bends away to
// heading -angle (right) or +angle (left).
std::vector<Vec2> leaving_branch(Vec2 start, double angle, double par, bool right) {
  Vec2 a = start + Vec2(par, 0);
  std::vector<Vec2> pts = {start};
  std::vector<Vec2> arc = right ? bend(a + Vec2(0, -kBendRadius), 0.0, -angle, true)
                                : bend(a + Vec2(0, kBendRadius), 0.0, angle, false);
  pts.insert(pts.end(), arc.begin(), arc.end());
  double h = right ? -angle : angle;
  pts.push_back(arc.back() + heading_vec(h) * kLead);
  return pts;
}

EdgeSpec edge(const std::string& id, const std::string& from, const std::string& to, int lanes, double w,
              double speed, std::vector<Vec2> shape, int priority) {
  EdgeSpec e;
  e.id = id;
  e.from = from;
  e.to = to;
  e.driving_lanes = lanes;
  e.lane_width = w;
  e.speed = speed;
  e.sidewalk_width = 0;
  e.priority = priority;
  e.shape = std::move(shape);
  return e;
}

}  // namespace

NetworkSpec on_ramp_network(const OnRampParams& p) {
  NetworkSpec n;
  n.crossings = false;
  const double w = p.lane_width, th = deg2rad(p.angle_deg);
  const double y_ramp = -(p.lanes * w + p.gap);  // left edge of the ramp lane
  std::vector<Vec2> ramp = joining_branch(Vec2(0, y_ramp), th, p.parallel);
  double hout_len = p.accel_lane ? p.accel_length : p.out_length;
  n.nodes = {{"W", Vec2(-p.in_length, 0), "dead_end"},
             {"M", Vec2(p.zone / 2, 0), "priority"},
             {"R", ramp.front(), "dead_end"}};
  n.edges.push_back(edge("Hin", "W", "M", p.lanes, w, p.speed, {Vec2(-p.in_length, 0), Vec2(0, 0)}, 3));
  n.edges.push_back(edge("Rin", "R", "M", 1, w, p.ramp_speed, ramp, 1));
  if (!p.accel_lane) {
    n.nodes.push_back({"E", Vec2(p.zone + hout_len, 0), "dead_end"});
    n.edges.push_back(edge("Hout", "M", "E", p.lanes, w, p.speed, {Vec2(p.zone, 0), Vec2(p.zone + hout_len, 0)}, 3));
    for (int i = 0; i < p.lanes; ++i) n.connections.push_back({"Hin", "Hout", i, i});
    n.connections.push_back({"Rin", "Hout", 0, 0});
  } else {
    double x_d = p.zone + hout_len, x_f = x_d + kTaper;
    n.nodes.push_back({"D", Vec2(x_d + kTaper / 2, 0), "priority"});
    n.nodes.push_back({"E", Vec2(x_f + p.out_length, 0), "dead_end"});
    n.edges.push_back(edge("Hout", "M", "D", p.lanes + 1, w, p.speed, {Vec2(p.zone, 0), Vec2(x_d, 0)}, 3));
    n.edges.push_back(edge("Hfin", "D", "E", p.lanes, w, p.speed, {Vec2(x_f, 0), Vec2(x_f + p.out_length, 0)}, 3));
    for (int i = 0; i < p.lanes; ++i) {
      n.connections.push_back({"Hin", "Hout", i, i + 1});
      n.connections.push_back({"Hout", "Hfin", i + 1, i});
    }
    n.connections.push_back({"Rin", "Hout", 0, 0});
    n.connections.push_back({"Hout", "Hfin", 0, 0});
  }
  return n;
}

double on_ramp_lane_length(const OnRampParams& p) {
  // Lead + bend (the lane runs w/2 inside the shape line) + parallel run.
  double th = deg2rad(p.angle_deg);
  return kLead + (kBendRadius - p.lane_width / 2) * th + p.parallel;
}

NetworkSpec off_ramp_network(const OffRampParams& p) {
  NetworkSpec n;
  n.crossings = false;
  const double w = p.lane_width, th = deg2rad(p.angle_deg);
  const double y_ramp = -(p.lanes * w + p.gap);
  std::vector<Vec2> ramp = leaving_branch(Vec2(p.zone, y_ramp), th, p.parallel, true);
  n.nodes = {{"W", Vec2(-p.in_length, 0), "dead_end"},
             {"X", Vec2(p.zone / 2, 0), "priority"},
             {"E", Vec2(p.zone + p.out_length, 0), "dead_end"},
             {"R", ramp.back(), "dead_end"}};
  n.edges.push_back(edge("Hin", "W", "X", p.lanes, w, p.speed, {Vec2(-p.in_length, 0), Vec2(0, 0)}, 3));
  n.edges.push_back(edge("Hout", "X", "E", p.lanes, w, p.speed, {Vec2(p.zone, 0), Vec2(p.zone + p.out_length, 0)}, 3));
  n.edges.push_back(edge("Rout", "X", "R", 1, w, p.ramp_speed, ramp, 1));
  for (int i = 0; i < p.lanes; ++i) n.connections.push_back({"Hin", "Hout", i, i});
  n.connections.push_back({"Hin", "Rout", 0, 0});
  if (p.lanes >= 2) n.connections.push_back({"Hin", "Rout", 1, 0});
  return n;
}

NetworkSpec interurban_network(const InterurbanParams& p) {
  NetworkSpec n;
  n.crossings = false;
  const double w = p.lane_width, th = deg2rad(p.angle_deg);
  const double z = p.zone;
  n.nodes = {{"W", Vec2(-p.in_length, 0), "dead_end"},
             {"J", Vec2(z / 2, 0), "priority"},
             {"E", Vec2(z + p.out_length, 0), "dead_end"}};
  n.edges.push_back(edge("Ein", "W", "J", p.lanes_east, w, p.speed, {Vec2(-p.in_length, 0), Vec2(0, 0)}, 3));
  n.edges.push_back(edge("Eout", "J", "E", p.lanes_east, w, p.speed, {Vec2(z, 0), Vec2(z + p.out_length, 0)}, 3));
  n.edges.push_back(edge("Win", "E", "J", p.lanes_west, w, p.speed, {Vec2(z + p.out_length, 0), Vec2(z, 0)}, 3));
  n.edges.push_back(edge("Wout", "J", "W", p.lanes_west, w, p.speed, {Vec2(0, 0), Vec2(-p.in_length, 0)}, 3));
  for (int i = 0; i < p.lanes_east; ++i) n.connections.push_back({"Ein", "Eout", i, i});
  for (int i = 0; i < p.lanes_west; ++i) n.connections.push_back({"Win", "Wout", i, i});
  if (p.side_joins) {
    std::vector<Vec2> side = joining_branch(Vec2(0, -(p.lanes_east * w + p.gap)), th, p.parallel);
    n.nodes.push_back({"S", side.front(), "dead_end"});
    n.edges.push_back(edge("Sin", "S", "J", 1, w, p.side_speed, side, 1));
    n.connections.push_back({"Sin", "Eout", 0, 0});
  } else {
    std::vector<Vec2> side = leaving_branch(Vec2(z, p.lanes_west * w + p.gap + w), th, p.parallel, false);
    n.nodes.push_back({"S", side.back(), "dead_end"});
    n.edges.push_back(edge("Sout", "J", "S", 1, w, p.side_speed, side, 1));
    n.connections.push_back({"Ein", "Sout", 0, 0});
  }
  return n;
}

double interurban_side_lane_length(const InterurbanParams& p) {
  double th = deg2rad(p.angle_deg);
  double r = p.side_joins ? kBendRadius - p.lane_width / 2 : kBendRadius + p.lane_width / 2;
  return kLead + r * th + p.parallel;
}

}  // namespace cvla
