#include "scenarios/templates.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "sim/world_setup.h"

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

// ---------------------------------------------------------------------------------------------
// MidblockRoad

namespace {
// Strip widths of the ego direction from the right kerb: sidewalk, parking, bike, driving lanes.
struct Layout {
  double sw = 0, pk = 0, bk = 0, lw = 3.5;
  int n = 1;
  bool pk_left = false;
  double total() const { return sw + (pk_left ? 0 : pk) + bk + n * lw + (pk_left ? lw : 0); }
};
}  // namespace

Result<MidblockRoad> MidblockRoad::make(const MidblockRoadParams& p_in) {
  MidblockRoadParams p = p_in;
  if (p.lanes_fwd < 1 || p.lanes_fwd > 4) return Status::error("road: lanes_fwd must be 1..4");
  if (p.lanes_back < 0 || p.lanes_back > 3) return Status::error("road: lanes_back must be 0..3");
  if (p.ego_lane < 0 || p.ego_lane >= p.lanes_fwd) return Status::error("road: ego_lane not a driving lane");
  if (!(p.lane_width >= 2.5 && p.lane_width <= 4.5)) return Status::error("road: lane_width must be 2.5..4.5 m");
  if (!(p.route_length >= 20 && p.route_length <= 400)) return Status::error("road: route_length must be 20..400 m");
  if (!(std::abs(p.turn_deg) <= 175)) return Status::error("road: |turn_deg| must be <= 175");
  if (p.before < 10 || p.after < 10) return Status::error("road: before and after must be >= 10 m");
  if (p.parking_left && (p.lanes_back > 0 || p.parking <= 0))
    return Status::error("road: parking_left needs a one-way road and parking > 0");
  if (p.start_in_parking && (p.parking <= 0 || p.parking_left))
    return Status::error("road: start_in_parking needs a right parking lane");
  if (p.start_in_parking) p.parking = p.lane_width;  // the strip is a driving lane at the start
  if (p.parking_left) p.parking = p.lane_width;
  int shifted = p.ego_lane + static_cast<int>(p.shifts.size());
  if (shifted >= p.lanes_fwd) return Status::error("road: more route shifts than lanes to the left");

  MidblockRoad r;
  r.p_ = p;
  const double L = p.route_length;
  double bend_start = p.bend_start >= 0 ? p.bend_start : 0.30 * L;
  double arc = p.bend_length > 0 ? p.bend_length : 0.45 * L;
  double theta = -deg2rad(p.turn_deg);  // left turn (negative) is counter-clockwise
  r.u0_ = p.before + bend_start;
  r.arc_ = std::abs(theta) > 1e-9 ? arc : 0.0;
  r.kappa_ = r.arc_ > 0 ? theta / r.arc_ : 0.0;
  r.y_ego0_ = p.start_in_parking ? r.parking_y() : r.driving_y(p.ego_lane);
  if (r.kappa_ != 0) {
    double R = 1.0 / std::abs(r.kappa_);
    // The inner edge of the road must keep a sane radius.
    double inner = r.kappa_ > 0 ? r.left_kerb_y() : -r.right_kerb_y();
    if (R - inner < 8.0)
      return Status::error(fmt::format("road: bend radius {:.1f} m too tight for a {:.1f} m wide side", R, inner));
  }
  double u_end = r.u_of(L);
  double U = u_end + p.after;
  // Reference line samples: every metre along the arc, the straight ends.
  auto ref_point = [&](double u) {
    if (r.arc_ == 0 || u <= r.u0_) return Vec2(u, 0.0);
    double k = r.kappa_;
    if (u <= r.u0_ + r.arc_) {
      double h = k * (u - r.u0_);
      return Vec2(r.u0_ + std::sin(h) / k, (1 - std::cos(h)) / k);
    }
    double th = k * r.arc_;
    Vec2 e(r.u0_ + std::sin(th) / k, (1 - std::cos(th)) / k);
    return Vec2(e + heading_vec(th) * (u - r.u0_ - r.arc_));
  };
  auto sample = [&](double ua, double ub) {
    std::vector<Vec2> pts = {ref_point(ua)};
    if (r.arc_ > 0) {
      double a0 = std::max(ua, r.u0_), a1 = std::min(ub, r.u0_ + r.arc_);
      if (a0 > ua + 1e-6 && a0 < ub - 1e-6) pts.push_back(ref_point(a0));
      for (double u = std::ceil(a0) ; u < a1; u += 1.0)
        if (u > ua + 0.5 && u < ub - 0.5 && u > a0 + 0.5) pts.push_back(ref_point(u));
      if (a1 > ua + 1e-6 && a1 < ub - 1e-6 && a1 > a0) pts.push_back(ref_point(a1));
    }
    pts.push_back(ref_point(ub));
    std::vector<Vec2> out;
    for (const auto& q : pts)
      if (out.empty() || (out.back() - q).norm() > 0.05) out.push_back(q);
    return out;
  };
  {
    std::vector<Vec2> all = sample(0, U);
    r.ref_ = Polyline(all);
  }

  // Segments of the ego direction: cut by the parking exit and the shifts.
  struct Gap {
    double ua, ub;
  };
  std::vector<Gap> gaps;
  if (p.start_in_parking) gaps.push_back({p.before + 1.5, p.before + 1.5 + p.exit_length});
  std::vector<double> shifts = p.shifts;
  std::sort(shifts.begin(), shifts.end());
  for (double s : shifts) {
    double ua = r.u_of(s);
    if (!gaps.empty() && ua < gaps.back().ub + 5)
      return Status::error("road: route shifts must be at least 5 m apart");
    gaps.push_back({ua, ua + p.shift_length});
  }
  if (!gaps.empty() && gaps.back().ub > u_end - 5) return Status::error("road: a route shift runs past the route end");

  NetworkSpec& n = r.net_;
  n.crossings = false;
  n.nodes.push_back({"W", ref_point(0), "dead_end"});
  for (size_t i = 0; i < gaps.size(); ++i)
    n.nodes.push_back({fmt::format("J{}", i + 1), ref_point((gaps[i].ua + gaps[i].ub) / 2), "priority"});
  n.nodes.push_back({"E", ref_point(U), "dead_end"});
  std::vector<int> route_lane;  // driving lane per segment (edge index), -1 = parking strip lane
  int lane = p.start_in_parking ? -1 : p.ego_lane;
  for (size_t i = 0; i <= gaps.size(); ++i) {
    EdgeSpec e;
    e.id = i == 0 ? "fwd" : fmt::format("fwd{}", i);
    e.from = i == 0 ? "W" : fmt::format("J{}", i);
    e.to = i == gaps.size() ? "E" : fmt::format("J{}", i + 1);
    double ua = i == 0 ? 0.0 : gaps[i - 1].ub, ub = i == gaps.size() ? U : gaps[i].ua;
    e.shape = sample(ua, ub);
    e.lane_width = p.lane_width;
    e.speed = p.speed;
    e.sidewalk_width = p.sidewalk;
    e.bike_width = p.bike;
    e.priority = 2;
    bool pk_as_lane = (p.start_in_parking && i == 0) || p.parking_left;
    e.parking_width = pk_as_lane ? 0.0 : p.parking;
    e.driving_lanes = p.lanes_fwd + (pk_as_lane ? 1 : 0);
    n.edges.push_back(e);
    r.fwd_edges_.push_back(e.id);
    route_lane.push_back(lane);
    if (i < gaps.size()) lane = (p.start_in_parking && i == 0) ? 0 : lane + 1;
  }
  // Connections across every gap: straight for each lane, the route lane diagonal instead.
  for (size_t i = 0; i < gaps.size(); ++i) {
    const EdgeSpec& a = n.edges[i];
    const EdgeSpec& b = n.edges[i + 1];
    int fa = n.first_driving_lane(a.id), fb = n.first_driving_lane(b.id);
    // Index of lane k (counting from the right kerb, strips included) is the same on both sides.
    int lanes_a = fa + a.driving_lanes;
    for (int idx = 0; idx < lanes_a; ++idx) {
      int to = idx;
      bool is_route = (route_lane[i] < 0 && idx == fa) || (route_lane[i] >= 0 && idx == fa + route_lane[i]);
      if (is_route) to = fb + route_lane[i + 1];
      n.connections.push_back({a.id, b.id, idx, to});
      // A route lane change (not the parking exit) keeps the lane's straight link for traffic:
      // background cars keep their lanes, as on Bench2Drive's roads; the route takes the diagonal.
      if (is_route && route_lane[i] >= 0 && to != idx && idx < fb + b.driving_lanes)
        n.connections.push_back({a.id, b.id, idx, idx});
    }
  }
  if (p.lanes_back > 0) {
    EdgeSpec b;
    b.id = "back";
    b.from = "E";
    b.to = "W";
    std::vector<Vec2> sh = r.ref_.points();
    std::reverse(sh.begin(), sh.end());
    b.shape = sh;
    b.driving_lanes = p.lanes_back;
    b.lane_width = p.lane_width;
    b.speed = p.speed;
    b.sidewalk_width = p.sidewalk;
    b.priority = 2;
    n.edges.push_back(b);
  }
  r.route_edges_ = r.fwd_edges_;
  for (size_t i = 0; i < route_lane.size(); ++i)
    if (route_lane[i] >= 0)
      r.route_lanes_.push_back(fmt::format("{}_{}", r.fwd_edges_[i], n.first_driving_lane(r.fwd_edges_[i]) + route_lane[i]));
  r.start_s_ = p.before;
  // The last edge's route lane runs to U; the route ends `after` metres before it, measured
  // along that lane.
  double y_last = route_lane.back() < 0 ? r.parking_y() : r.driving_y(route_lane.back());
  auto lane_len = [&](double ua, double ub, double y) {
    // Length of the offset curve at y between reference metres ua and ub.
    double a0 = std::clamp(r.u0_, ua, ub), a1 = std::clamp(r.u0_ + r.arc_, ua, ub);
    return (ub - ua) + (a1 - a0) * (-r.kappa_ * y);
  };
  double u_route_end = r.u_of(L);
  r.end_margin_ = lane_len(u_route_end, U, y_last);
  if (Status st = validate(n); !st) return st;
  return r;
}

void MidblockRoad::apply(WorldSetup& s) const {
  s.network = net_;
  s.route_edges = route_edges_;
  s.route_lanes = route_lanes_;
  s.ego_lane = p_.start_in_parking ? 0 : p_.ego_lane;
  s.start_s = start_s_;
  s.end_margin = end_margin_;
}

double MidblockRoad::u_of(double s) const {
  double f = 1.0 - kappa_ * y_ego0_;
  double u = p_.before + s;
  if (u <= u0_ || arc_ == 0) return u;
  double s_arc = (u - u0_);
  if (s_arc <= arc_ * f) return u0_ + s_arc / f;
  return u0_ + arc_ + (s_arc - arc_ * f);
}

double MidblockRoad::s_of_u(double u) const {
  double f = 1.0 - kappa_ * y_ego0_;
  if (u <= u0_ || arc_ == 0) return u - p_.before;
  if (u <= u0_ + arc_) return u0_ - p_.before + (u - u0_) * f;
  return u0_ - p_.before + arc_ * f + (u - u0_ - arc_);
}

Vec2 MidblockRoad::at(double s, double y) const {
  double u = u_of(s);
  double h = yaw(s);
  Vec2 base;
  if (arc_ == 0 || u <= u0_) {
    base = Vec2(u, 0.0);
  } else if (u <= u0_ + arc_) {
    double k = kappa_;
    double hh = k * (u - u0_);
    base = Vec2(u0_ + std::sin(hh) / k, (1 - std::cos(hh)) / k);
  } else {
    double k = kappa_, th = k * arc_;
    Vec2 e(u0_ + std::sin(th) / k, (1 - std::cos(th)) / k);
    base = e + heading_vec(th) * (u - u0_ - arc_);
  }
  return base + Vec2(-std::sin(h), std::cos(h)) * y;
}

double MidblockRoad::yaw(double s) const {
  double u = u_of(s);
  if (arc_ == 0 || u <= u0_) return 0.0;
  return kappa_ * (std::min(u, u0_ + arc_) - u0_);
}

std::vector<Vec2> MidblockRoad::path(double s0, double s1, double y, double step) const {
  std::vector<Vec2> out;
  double dir = s1 >= s0 ? 1.0 : -1.0;
  int n = std::max(1, static_cast<int>(std::ceil(std::abs(s1 - s0) / step)));
  for (int i = 0; i <= n; ++i) out.push_back(at(s0 + dir * std::abs(s1 - s0) * i / n, y));
  return out;
}

double MidblockRoad::s_of(const Vec2& p) const { return s_of_u(ref_.project(p).s); }

namespace {
Layout layout_of(const MidblockRoadParams& p) {
  Layout l;
  l.sw = p.sidewalk;
  l.pk = p.parking;
  l.bk = p.bike;
  l.lw = p.lane_width;
  l.n = p.lanes_fwd;
  l.pk_left = p.parking_left;
  return l;
}
}  // namespace

double MidblockRoad::right_kerb_y() const { return -layout_of(p_).total(); }
double MidblockRoad::sidewalk_y() const { return right_kerb_y() + p_.sidewalk / 2; }
double MidblockRoad::parking_y() const {
  if (p_.parking_left) return -p_.lane_width / 2;
  return right_kerb_y() + p_.sidewalk + p_.parking / 2;
}
double MidblockRoad::bike_y() const {
  return right_kerb_y() + p_.sidewalk + (p_.parking_left ? 0 : p_.parking) + p_.bike / 2;
}
double MidblockRoad::driving_y(int k) const {
  return right_kerb_y() + p_.sidewalk + (p_.parking_left ? 0 : p_.parking) + p_.bike + (k + 0.5) * p_.lane_width;
}
double MidblockRoad::back_y(int k) const {
  double wb = p_.sidewalk + p_.lanes_back * p_.lane_width;
  return wb - p_.sidewalk - (k + 0.5) * p_.lane_width;
}
double MidblockRoad::left_sidewalk_y() const {
  return p_.lanes_back > 0 ? p_.sidewalk + p_.lanes_back * p_.lane_width - p_.sidewalk / 2 : 0.0;
}
double MidblockRoad::left_kerb_y() const {
  return p_.lanes_back > 0 ? p_.sidewalk + p_.lanes_back * p_.lane_width : 0.0;
}

int MidblockRoad::route_lane(double s) const {
  int lane = p_.start_in_parking ? -1 : p_.ego_lane;
  if (p_.start_in_parking && s > 1.5 + p_.exit_length / 2) lane = 0;
  std::vector<double> sh = p_.shifts;
  std::sort(sh.begin(), sh.end());
  for (double x : sh)
    if (s > x + p_.shift_length / 2) ++lane;
  return lane;
}

double MidblockRoad::route_y(double s) const {
  int l = route_lane(s);
  return l < 0 ? parking_y() : driving_y(l);
}

}  // namespace cvla
