#include "engine/criticdrive/critic.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <iterator>

#include "engine/criticdrive/box_test.h"

namespace cvla::criticdrive {

// ---------------------------------------------------------------- names

const char* to_string(ActorClass c) {
  switch (c) {
    case ActorClass::Vehicle: return "vehicle";
    case ActorClass::Pedestrian: return "pedestrian";
    case ActorClass::Bicycle: return "bicycle";
    case ActorClass::Static: return "static";
  }
  return "?";
}

bool parse_actor_class(const std::string& s, ActorClass* out) {
  for (ActorClass c : {ActorClass::Vehicle, ActorClass::Pedestrian, ActorClass::Bicycle, ActorClass::Static})
    if (s == to_string(c)) {
      *out = c;
      return true;
    }
  return false;
}

const char* to_string(LightColor c) {
  switch (c) {
    case LightColor::None: return "none";
    case LightColor::Red: return "red";
    case LightColor::Yellow: return "yellow";
    case LightColor::Green: return "green";
  }
  return "?";
}

const char* to_string(Topology t) {
  switch (t) {
    case Topology::Straight: return "straight";
    case Topology::LeftTurn: return "left_turn";
    case Topology::RightTurn: return "right_turn";
    case Topology::LaneChangeLeft: return "lane_change_left";
    case Topology::LaneChangeRight: return "lane_change_right";
  }
  return "?";
}

const char* to_string(Intent i) {
  switch (i) {
    case Intent::Accelerating: return "accelerating";
    case Intent::Decelerating: return "decelerating";
    case Intent::Maintaining: return "maintaining";
    case Intent::BrakingToStop: return "braking_to_stop";
  }
  return "?";
}

const char* to_string(Side s) { return s == Side::Left ? "left" : "right"; }

const char* risk_name(int i) {
  static const char* names[kRiskCount] = {"collision", "speed", "direction", "pedestrian", "stop_sign", "traffic_light"};
  return (i >= 0 && i < kRiskCount) ? names[i] : "?";
}

// ---------------------------------------------------------------- step 1 helpers

double route_heading(const std::array<Vec2, kRoutePoints>& route) {
  Vec2 m = Vec2::Zero();
  for (int i = kRoutePoints - kHeadingTailPoints; i < kRoutePoints; ++i) m += route[i];
  m /= kHeadingTailPoints;
  return std::atan2(m.y(), m.x());
}

Topology classify_topology(const std::array<Vec2, kRoutePoints>& route, double* turn_deg, double* lateral) {
  // Heading change from the ego's heading (+x) through the segments of origin, p1..p20 (zero-length
  // ones skipped), summed so a path turning more than 180 degrees still counts in full.
  // While every segment heads forward (x > 0) the sum telescopes to the last segment's heading:
  // one atan2 instead of twenty.
  Vec2 prev_pt = Vec2::Zero(), last_dir(1, 0);
  bool forward = true;
  for (int i = 0; i < kRoutePoints && forward; ++i) {
    Vec2 d = route[i] - prev_pt;
    if (d.squaredNorm() < 1e-18) continue;
    forward = d.x() > 0;
    last_dir = d;
    prev_pt = route[i];
  }
  double turn = 0.0;
  if (forward) {
    turn = std::atan2(last_dir.y(), last_dir.x());
  } else {
    Vec2 prev_dir(1, 0);
    prev_pt = Vec2::Zero();
    for (int i = 0; i < kRoutePoints; ++i) {
      Vec2 d = route[i] - prev_pt;
      if (d.squaredNorm() < 1e-18) continue;
      turn += std::atan2(cross2(prev_dir, d), prev_dir.dot(d));
      prev_dir = d;
      prev_pt = route[i];
    }
  }
  // Final lateral displacement: left of the ego's heading.
  double lat = route[kRoutePoints - 1].y();
  double td = rad2deg(turn);
  if (turn_deg) *turn_deg = td;
  if (lateral) *lateral = lat;
  if (std::abs(td) > kTurnHeadingChangeDeg) return td > 0 ? Topology::LeftTurn : Topology::RightTurn;
  if (std::abs(lat) > kLaneChangeLateral) return lat > 0 ? Topology::LaneChangeLeft : Topology::LaneChangeRight;
  return Topology::Straight;
}

// ---------------------------------------------------------------- step 2 helpers

double intent_slope(const std::array<double, kSpeedPoints>& v) {
  double sw = 0, st = 0, sv = 0;
  for (int k = 1; k <= kSpeedPoints; ++k) {
    double w = k, t = kSpeedDt * k;
    sw += w;
    st += w * t;
    sv += w * v[k - 1];
  }
  double tm = st / sw, vm = sv / sw;
  double num = 0, den = 0;
  for (int k = 1; k <= kSpeedPoints; ++k) {
    double w = k, dt = kSpeedDt * k - tm;
    num += w * dt * (v[k - 1] - vm);
    den += w * dt * dt;
  }
  return num / den;
}

Intent classify_intent(const std::array<double, kSpeedPoints>& v, double current_speed, double* slope) {
  double s = intent_slope(v);
  if (slope) *slope = s;
  if (v[kSpeedPoints - 1] < kStopFinalSpeed && current_speed >= kStopCurrentSpeed) return Intent::BrakingToStop;
  if (s > kIntentSlope) return Intent::Accelerating;
  if (s < -kIntentSlope) return Intent::Decelerating;
  return Intent::Maintaining;
}

namespace {

double relative_error(double a, double ref) {
  double d = std::abs(a - ref);
  if (ref > 1e-9) return d / ref;
  return d > 0 ? std::numeric_limits<double>::infinity() : 0.0;
}

// One decimal, correctly rounded (fmt, like Python's format(x, ".1f")), into buf; returns the
// printed value in tenths (speeds are never negative), so printed values compare exactly.
long format1(double x, char* buf, size_t cap) {
  auto r = fmt::format_to_n(buf, cap - 1, "{:.1f}", x);
  *r.out = '\0';
  long tenths = 0;
  for (const char* c = buf; *c; ++c)
    if (*c >= '0' && *c <= '9') tenths = tenths * 10 + (*c - '0');
  return buf[0] == '-' ? -tenths : tenths;
}

}  // namespace

// ---------------------------------------------------------------- step 3

void check_collisions(const CriticInput& in, const Plan& action, CollisionDetail* out) {
  out->hit = false;
  out->actor = out->step = -1;
  out->time = 0.0;
  out->distance_now = 0.0;
  out->box_tests = out->pairs = 0;
  out->ego = rollout_poses(action, in.ego_speed, in.wheelbase);
  const size_t n = in.actors.size();
  // Bounding-circle radii once per actor.
  constexpr size_t kStackActors = 64;
  double radii_stack[kStackActors];
  std::vector<double> radii_heap;
  double* radii = radii_stack;
  if (n > kStackActors) {
    radii_heap.resize(n);
    radii = radii_heap.data();
  }
  for (size_t j = 0; j < n; ++j) {
    const auto& a = in.actors[j];
    radii[j] = std::sqrt(a.half_length * a.half_length + a.half_width * a.half_width);
  }
  const double er = std::sqrt(in.ego_half_length * in.ego_half_length + in.ego_half_width * in.ego_half_width);
  for (int k = 0; k < kSpeedPoints; ++k) {
    const Vec2 ec = out->ego[k].p;
    bool ego_built = false;
    FastBox eb;
    for (size_t j = 0; j < n; ++j) {
      const CriticActor& a = in.actors[j];
      ++out->pairs;
      const Vec2& ac = a.future[k].p;
      double dx = ac.x() - ec.x(), dy = ac.y() - ec.y(), rr = er + radii[j];
      if (dx * dx + dy * dy > rr * rr) continue;
      ++out->box_tests;
      if (!ego_built) {
        eb = FastBox(ec, out->ego[k].yaw, in.ego_half_length, in.ego_half_width);
        ego_built = true;
      }
      FastBox ab(ac, a.future[k].yaw, a.half_length, a.half_width);
      if (sat_overlap(eb, ab)) {
        out->hit = true;
        out->actor = static_cast<int>(j);
        out->step = k;
        out->time = kSpeedDt * (k + 1);
        out->distance_now = a.now.p.norm();
        return;
      }
    }
  }
}

// ---------------------------------------------------------------- the four steps

void annotate(const CriticInput& in, Critique* out) {
  Critique& c = *out;
  // ---- Step 1: lateral.
  LateralDetail& L = c.lat;
  {
    double hr = route_heading(in.rough.route), he = route_heading(in.expert.route);
    L.heading_rough_deg = rad2deg(hr);
    L.heading_expert_deg = rad2deg(he);
    L.angle_deg = std::abs(rad2deg(wrap_angle(hr - he)));
    L.angle_risk = L.angle_deg > kAngleThresholdDeg;

    // Cross-track error of each rough point to the expert polyline (origin prepended).
    struct Seg {
      Vec2 a, d;
      double inv_len2, inv_len, len;
    };
    Seg segs[kRoutePoints];
    int ns = 0;
    Vec2 prev = Vec2::Zero();
    for (int i = 0; i < kRoutePoints; ++i) {
      Vec2 d = in.expert.route[i] - prev;
      double l2 = d.squaredNorm();
      if (l2 > 1e-18) segs[ns++] = {prev, d, 1.0 / l2, 1.0 / std::sqrt(l2), std::sqrt(l2)};
      prev = in.expert.route[i];
    }
    double max_d2 = -1.0, lat_sum = 0.0;
    int max_i = 0;
    for (int i = 0; i < kRoutePoints; ++i) {
      const Vec2& p = in.rough.route[i];
      double best = std::numeric_limits<double>::infinity();
      double best_lat = 0.0;
      if (ns == 0) {
        best = p.squaredNorm();
      }
      auto test = [&](int s) {
        const Seg& g = segs[s];
        double px = p.x() - g.a.x(), py = p.y() - g.a.y();
        double u = std::clamp((px * g.d.x() + py * g.d.y()) * g.inv_len2, 0.0, 1.0);
        double ex = px - g.d.x() * u, ey = py - g.d.y() * u;
        double d2 = ex * ex + ey * ey;
        if (d2 < best) {
          best = d2;
          best_lat = (g.d.x() * py - g.d.y() * px) * g.inv_len;
        }
      };
      // The segment at the same index first (usually the nearest), then every other one unless
      // its start is too far for any of its points to be nearer (|p - a| > sqrt(best) + len).
      const int guess = std::min(i, ns - 1);
      if (guess >= 0) test(guess);
      const double root = std::sqrt(best);
      for (int s = 0; s < ns; ++s) {
        if (s == guess) continue;
        const Seg& g = segs[s];
        double px = p.x() - g.a.x(), py = p.y() - g.a.y(), r = root + g.len;
        if (px * px + py * py > r * r) continue;
        test(s);
      }
      if (best > max_d2) {
        max_d2 = best;
        max_i = i;
      }
      if (i >= kRoutePoints - kOffsetSidePoints) lat_sum += best_lat;
    }
    L.max_cte = std::sqrt(std::max(max_d2, 0.0));
    L.max_cte_index = max_i;
    L.offset_risk = L.max_cte > kRouteOffsetThreshold;
    L.topology_rough = classify_topology(in.rough.route, &L.turn_rough_deg, &L.lateral_rough);
    L.topology_expert = classify_topology(in.expert.route, &L.turn_expert_deg, &L.lateral_expert);
    L.topology_risk = L.topology_rough != L.topology_expert;
    L.offset_mean = lat_sum / kOffsetSidePoints;
    L.offset_side = L.offset_mean >= 0 ? Side::Left : Side::Right;
  }
  c.risks[kDirection] = L.angle_risk || L.offset_risk || L.topology_risk;

  // ---- Step 2: longitudinal.
  LongitudinalDetail& G = c.lon;
  {
    G.speed_now = in.ego_speed;
    G.speed_limit = in.speed_limit;
    G.limit_risk = in.ego_speed > kSpeedLimitMargin * in.speed_limit;
    G.v_rough = speed_profile(in.rough.speed);
    G.v_expert = speed_profile(in.expert.speed);
    double ar = 0, ae = 0;
    for (int k = 0; k < kAverageSpeedPoints; ++k) ar += G.v_rough[k], ae += G.v_expert[k];
    G.avg_rough = ar / kAverageSpeedPoints;
    G.avg_expert = ae / kAverageSpeedPoints;
    G.avg_abs = std::abs(G.avg_rough - G.avg_expert);
    G.avg_rel = relative_error(G.avg_rough, G.avg_expert);
    G.avg_risk = G.avg_rel > kSpeedRelThreshold && G.avg_abs > kSpeedAbsThreshold;
    G.future_rough = G.v_rough[kSpeedPoints - 1];
    G.future_expert = G.v_expert[kSpeedPoints - 1];
    G.future_abs = std::abs(G.future_rough - G.future_expert);
    G.future_rel = relative_error(G.future_rough, G.future_expert);
    G.future_risk = G.future_rel > kSpeedRelThreshold && G.future_abs > kSpeedAbsThreshold;
    G.intent_rough = classify_intent(G.v_rough, in.ego_speed, &G.slope_rough);
    G.intent_expert = classify_intent(G.v_expert, in.ego_speed, &G.slope_expert);
    G.intent_risk = G.intent_rough != G.intent_expert;
  }
  c.risks[kSpeed] = G.limit_risk || G.avg_risk || G.future_risk || G.intent_risk;

  // ---- Step 3: collision.
  check_collisions(in, in.rough, &c.col);
  c.risks[kCollision] = c.col.hit;

  // ---- Step 4: environment and context.
  EnvironmentDetail& E = c.env;
  {
    E.nearest_pedestrian = std::numeric_limits<double>::infinity();
    E.pedestrian_actor = -1;
    E.dynamic_participants = 0;
    for (size_t j = 0; j < in.actors.size(); ++j) {
      const CriticActor& a = in.actors[j];
      if (a.dynamic) ++E.dynamic_participants;
      if (a.cls == ActorClass::Pedestrian) {
        double d = a.now.p.norm();
        if (d < E.nearest_pedestrian) {
          E.nearest_pedestrian = d;
          E.pedestrian_actor = static_cast<int>(j);
        }
      }
    }
    const Weather& w = in.weather;
    E.rain = w.precipitation >= kRainThreshold;
    E.fog = w.fog_density >= kFogThreshold;
    E.night = w.sun_altitude < kNightSunAltitude;
    E.wet = w.wetness > kWetnessThreshold;
    E.lanes_checked = in.lanes != nullptr;
    E.violation_index = -1;
    if (in.lanes) {
      const auto& r = in.rough.route;
      for (int i = 0; i < kRoutePoints; ++i) {
        Vec2 a = i > 0 ? r[i - 1] : Vec2::Zero();
        Vec2 b = i + 1 < kRoutePoints ? r[i + 1] : r[i];
        Vec2 d = b - a;
        double heading = in.lane_pose.yaw + std::atan2(d.y(), d.x());
        auto z = zone_at(*in.lanes, in.lane_pose.to_world(r[i]), heading);
        if (z && forbidden(z->kind)) {
          E.violation_index = i;
          E.violation_zone = z->kind;
          break;
        }
      }
    }
  }
  c.risks[kPedestrian] = E.nearest_pedestrian < kPedestrianRadius;
  c.risks[kStopSign] = in.stop_sign;
  c.risks[kTrafficLight] = in.traffic_light == LightColor::Red;
  c.complex = E.dynamic_participants > kComplexParticipants;
  c.adverse = E.rain || E.fog || E.night || E.wet;
  c.rule_violation = E.violation_index >= 0;

  // ---- Q(A).
  int triggered = 0;
  for (bool r : c.risks) triggered += r ? 1 : 0;
  c.q = static_cast<double>(kRiskCount - triggered) / kRiskCount;

  // ---- Action suggestions (safety first) and the canonical text.
  char vp[32], vg[32];
  // Compared as printed (one decimal), so the suggestion never reads "reduce from 7.4 to 7.4".
  long rp = format1(G.avg_rough, vp, sizeof vp);
  long rg = format1(G.avg_expert, vg, sizeof vg);
  c.longitudinal.clear();
  auto lo = std::back_inserter(c.longitudinal);
  if (c.risks[kSpeed] && rp > rg)
    fmt::format_to(lo, "reduce speed from {} m/s to {} m/s", vp, vg);
  else if (c.risks[kSpeed] && rp < rg)
    fmt::format_to(lo, "increase speed from {} m/s to {} m/s", vp, vg);
  else
    fmt::format_to(lo, "maintain speed at {} m/s", vp);
  c.lateral.clear();
  auto la = std::back_inserter(c.lateral);
  if (c.risks[kCollision])
    fmt::format_to(la, "collision risk with {}, proceed with caution and yield", to_string(in.actors[c.col.actor].cls));
  else if (c.risks[kDirection])
    fmt::format_to(la, "adjust direction to the {}", L.offset_side == Side::Left ? "right" : "left");
  else
    c.lateral.append("maintain direction");
  auto tf = [](bool b) { return b ? "True" : "False"; };
  c.text.clear();
  fmt::format_to(std::back_inserter(c.text),
                 "risk: collision={} speed={} direction={} pedestrian={} stop_sign={} traffic_light={}\n"
                 "action: {}; {}",
                 tf(c.risks[kCollision]), tf(c.risks[kSpeed]), tf(c.risks[kDirection]), tf(c.risks[kPedestrian]),
                 tf(c.risks[kStopSign]), tf(c.risks[kTrafficLight]), c.longitudinal, c.lateral);
}

// ---------------------------------------------------------------- detail as text

std::string detail_text(const CriticInput& in, const Critique& c) {
  auto tf = [](bool b) { return b ? "True" : "False"; };
  const auto& L = c.lat;
  const auto& G = c.lon;
  const auto& C = c.col;
  const auto& E = c.env;
  std::string s;
  auto o = std::back_inserter(s);
  fmt::format_to(o, "detail:\n");
  fmt::format_to(o,
                 "  lateral: heading rough {:.2f} deg, expert {:.2f} deg, angle {:.2f} deg (> {}: {}); "
                 "max cross-track {:.2f} m at point {} (> {} m: {}); topology rough {} (turn {:.1f} deg, lateral "
                 "{:.2f} m), expert {} (turn {:.1f} deg, lateral {:.2f} m) (mismatch: {}); offset of the last {} "
                 "points {:+.2f} m ({})\n",
                 L.heading_rough_deg, L.heading_expert_deg, L.angle_deg, kAngleThresholdDeg, tf(L.angle_risk), L.max_cte,
                 L.max_cte_index + 1, kRouteOffsetThreshold, tf(L.offset_risk), to_string(L.topology_rough),
                 L.turn_rough_deg, L.lateral_rough, to_string(L.topology_expert), L.turn_expert_deg, L.lateral_expert,
                 tf(L.topology_risk), kOffsetSidePoints, L.offset_mean, to_string(L.offset_side));
  fmt::format_to(o,
                 "  longitudinal: speed now {:.2f} m/s, limit {:.2f} m/s (> {} x limit: {}); average speed rough "
                 "{:.2f}, expert {:.2f} m/s (rel {:.1f} %, abs {:.2f} m/s: {}); future speed rough {:.2f}, expert "
                 "{:.2f} m/s (rel {:.1f} %, abs {:.2f} m/s: {}); intent rough {} (slope {:+.2f} m/s^2), expert {} "
                 "(slope {:+.2f} m/s^2) (mismatch: {})\n",
                 G.speed_now, G.speed_limit, kSpeedLimitMargin, tf(G.limit_risk), G.avg_rough, G.avg_expert,
                 100 * G.avg_rel, G.avg_abs, tf(G.avg_risk), G.future_rough, G.future_expert, 100 * G.future_rel,
                 G.future_abs, tf(G.future_risk), to_string(G.intent_rough), G.slope_rough, to_string(G.intent_expert),
                 G.slope_expert, tf(G.intent_risk));
  if (C.hit) {
    const auto& a = in.actors[C.actor];
    fmt::format_to(o,
                   "  collision: ego box overlaps {} '{}' at t = {:.2f} s (distance now {:.2f} m); kinematic bicycle "
                   "rollout at {} s, separating-axis test on 2-D boxes (the road is flat: height adds nothing); "
                   "{} pairs, {} past the bounding circles\n",
                   to_string(a.cls), a.id, C.time, C.distance_now, kBicycleDt, C.pairs, C.box_tests);
  } else {
    fmt::format_to(o,
                   "  collision: none; kinematic bicycle rollout at {} s, separating-axis test on 2-D boxes (the road "
                   "is flat: height adds nothing); {} pairs, {} past the bounding circles\n",
                   kBicycleDt, C.pairs, C.box_tests);
  }
  std::string ped = E.pedestrian_actor >= 0 ? fmt::format("{:.2f} m ('{}')", E.nearest_pedestrian,
                                                          in.actors[E.pedestrian_actor].id)
                                            : std::string("none");
  std::string viol = !E.lanes_checked       ? std::string("not checked (no lane map)")
                     : E.violation_index < 0 ? std::string("False")
                                             : fmt::format("True ({} at point {})", to_string(E.violation_zone),
                                                           E.violation_index + 1);
  fmt::format_to(o,
                 "  environment: nearest pedestrian {} (< {} m: {}); stop sign {}; traffic light {}; dynamic "
                 "participants {} (complex > {}: {}); rain {} fog {} night {} wetness {:.0f} % (adverse: {}); rule "
                 "violation {}",
                 ped, kPedestrianRadius, tf(c.risks[kPedestrian]), tf(in.stop_sign), to_string(in.traffic_light),
                 E.dynamic_participants, kComplexParticipants, tf(c.complex), tf(E.rain), tf(E.fog), tf(E.night),
                 in.weather.wetness, tf(c.adverse), viol);
  return s;
}

// ---------------------------------------------------------------- snapshot conversion

namespace {

ActorClass class_of(ActorKind k) {
  switch (k) {
    case ActorKind::Vehicle: return ActorClass::Vehicle;
    case ActorKind::Bicycle: return ActorClass::Bicycle;
    case ActorKind::Pedestrian: return ActorClass::Pedestrian;
    case ActorKind::Static: return ActorClass::Static;
  }
  return ActorClass::Vehicle;
}

LightColor color_of(SignalColor c) {
  switch (c) {
    case SignalColor::Red: return LightColor::Red;
    case SignalColor::Yellow: return LightColor::Yellow;
    case SignalColor::Green: return LightColor::Green;
    case SignalColor::Off: return LightColor::None;
  }
  return LightColor::None;
}

// The expert route in the world: the ego centre, the 20 points, extended straight to `lookahead`.
std::vector<Vec2> world_route(const Pose2& ego, const Plan& plan, double lookahead) {
  std::vector<Vec2> pts;
  pts.reserve(kRoutePoints + 2);
  pts.push_back(ego.p);
  double len = 0;
  for (const auto& p : plan.route) {
    Vec2 w = ego.to_world(p);
    len += (w - pts.back()).norm();
    pts.push_back(w);
  }
  if (len < lookahead && pts.size() >= 2) {
    Vec2 d = pts.back() - pts[pts.size() - 2];
    if (d.norm() > 1e-9) pts.push_back(pts.back() + d.normalized() * (lookahead - len));
  }
  return pts;
}

}  // namespace

CriticInput input_from_snapshot(const PrivilegedSnapshot& snap, const Plan& rough, const Plan& expert,
                                const SnapshotContext& ctx) {
  CriticInput in;
  in.rough = rough;
  in.expert = expert;
  const Pose2 ego = snap.ego.pose();
  in.ego_speed = snap.ego.speed;
  in.ego_half_length = snap.ego.half_length;
  in.ego_half_width = snap.ego.half_width;
  in.wheelbase = snap.ego.wheelbase;
  in.speed_limit = snap.speed_limit;
  in.weather = snap.weather;
  in.lanes = snap.lanes;
  in.lane_pose = ego;
  for (const auto& a : snap.actors) {
    if ((a.box.center - ego.p).norm() > kActorRange) continue;
    CriticActor c;
    c.id = a.id;
    c.cls = class_of(a.kind);
    c.dynamic = a.kind != ActorKind::Static && a.role != ActorRole::Parked && a.role != ActorRole::Prop;
    c.half_length = a.box.half_length;
    c.half_width = a.box.half_width;
    c.now.p = ego.to_local(a.box.center);
    c.now.yaw = wrap_angle(a.box.yaw - ego.yaw);
    for (int k = 0; k < kSpeedPoints; ++k) {
      OrientedBox b = a.box;
      if (static_cast<int>(a.future.size()) >= kSpeedPoints) {
        b = a.future[k];
      } else if (a.kind != ActorKind::Static) {
        b.center = a.box.center + a.velocity * (kSpeedDt * (k + 1));
      }
      c.future[k].p = ego.to_local(b.center);
      c.future[k].yaw = wrap_angle(b.yaw - ego.yaw);
    }
    in.actors.push_back(std::move(c));
  }
  std::vector<Vec2> route = world_route(ego, expert, kSignalLookahead);
  // Traffic light: the first stop line the route crosses in its direction.
  double best_s = std::numeric_limits<double>::infinity();
  const double cos_max = std::cos(deg2rad(kStopLineHeadingDeg));
  for (const auto& light : snap.lights) {
    for (const auto& sl : light.stop_lines) {
      Vec2 left(-sl.forward.y(), sl.forward.x());
      Vec2 a = sl.point + left * (0.5 * sl.lane_width), b = sl.point - left * (0.5 * sl.lane_width);
      double s = 0;
      for (size_t i = 0; i + 1 < route.size(); ++i) {
        Vec2 d = route[i + 1] - route[i];
        double len = d.norm();
        if (len > 1e-9 && d.dot(sl.forward) / len >= cos_max && segments_intersect(route[i], route[i + 1], a, b)) {
          double along = s + (sl.point - route[i]).dot(d) / len;
          if (along < best_s && s <= kSignalLookahead) {
            best_s = along;
            in.traffic_light = color_of(light.color);
          }
          break;
        }
        s += len;
      }
    }
  }
  // Stop sign: the route passes through an unserved sign's trigger box.
  for (const auto& sign : snap.stop_signs) {
    if (std::find(ctx.served_stop_signs.begin(), ctx.served_stop_signs.end(), sign.id) != ctx.served_stop_signs.end())
      continue;
    Vec2 ext = sign.trigger_extent * kStopTriggerScale;
    auto inside = [&](const Vec2& p) {
      Vec2 d = (p - sign.trigger_center).cwiseAbs();
      return d.x() <= ext.x() && d.y() <= ext.y();
    };
    double s = 0;
    bool hit = false;
    for (size_t i = 0; i + 1 < route.size() && !hit && s <= kSignalLookahead; ++i) {
      Vec2 d = route[i + 1] - route[i];
      double len = d.norm();
      int n = std::max(1, static_cast<int>(std::ceil(len / 0.25)));
      for (int j = 0; j <= n && !hit; ++j) hit = inside(route[i] + d * (static_cast<double>(j) / n));
      s += len;
    }
    if (hit) in.stop_sign = true;
  }
  return in;
}

}  // namespace cvla::criticdrive
