#include "engine/criticdrive/perturb.h"

#include <algorithm>
#include <cmath>

#include "core/hash.h"
#include "engine/criticdrive/box_test.h"

namespace cvla::criticdrive {

const char* to_string(PerturbKind k) {
  switch (k) {
    case PerturbKind::IncreaseSpeed: return "increase_speed";
    case PerturbKind::ReduceSpeed: return "reduce_speed";
    case PerturbKind::LaneDeviation: return "forced_lane_change";
    case PerturbKind::Collision: return "forced_collision";
  }
  return "?";
}

namespace {

std::array<double, kSpeedPoints + 1> expert_arc_lengths(const Plan& p) {
  std::array<double, kSpeedPoints + 1> s{};
  Vec2 prev = Vec2::Zero();
  for (int k = 0; k < kSpeedPoints; ++k) {
    s[k + 1] = s[k] + (p.speed[k] - prev).norm();
    prev = p.speed[k];
  }
  return s;
}

// Unit left normal of the expert route at point i (central difference, origin before point 0).
Vec2 route_normal(const std::array<Vec2, kRoutePoints>& r, int i) {
  Vec2 a = i > 0 ? r[i - 1] : Vec2::Zero();
  Vec2 b = i + 1 < kRoutePoints ? r[i + 1] : r[i];
  Vec2 t = b - a;
  double n = t.norm();
  if (n < 1e-9) return Vec2(0, 1);
  t /= n;
  return Vec2(-t.y(), t.x());
}

}  // namespace

Perturbation scale_speed(const CriticInput& in, double gamma) {
  Perturbation p;
  p.kind = gamma >= 1.0 ? PerturbKind::IncreaseSpeed : PerturbKind::ReduceSpeed;
  p.gamma = gamma;
  auto s = expert_arc_lengths(in.expert);
  for (double& x : s) x *= gamma;
  TrackPath path = TrackPath::from_route(in.expert.route);
  p.track = retrack(path, SpeedReference::from_arc_lengths(s), in.ego_speed, in.wheelbase);
  return p;
}

Perturbation deviate_lane(const CriticInput& in, const AdjacentZone& zone, int k_start, int l_trans) {
  Perturbation p;
  p.kind = PerturbKind::LaneDeviation;
  p.zone = zone.kind;
  p.zone_offset = zone.offset;
  p.k_start = k_start;
  p.l_trans = l_trans;
  std::array<Vec2, kRoutePoints> shifted;
  for (int i = 0; i < kRoutePoints; ++i) {
    double alpha = std::clamp(static_cast<double>(i + 1 - k_start) / std::max(l_trans, 1), 0.0, 1.0);
    shifted[i] = in.expert.route[i] + route_normal(in.expert.route, i) * (alpha * zone.offset);
  }
  TrackPath path = TrackPath::from_route(shifted);
  p.track = retrack(path, SpeedReference::from_waypoints(in.expert.speed), in.ego_speed, in.wheelbase);
  return p;
}

namespace {

// Distance range reachable in time t from speed v0 under the acceleration limits.
void reachable(double v0, double t, double* lo, double* hi) {
  *hi = v0 * t + 0.5 * kMaxAccel * t * t;
  double t_stop = v0 / kMaxDecel;
  *lo = t >= t_stop ? 0.5 * v0 * t_stop : v0 * t - 0.5 * kMaxDecel * t * t;
}

}  // namespace

std::vector<CollisionCandidate> collision_candidates(const CriticInput& in) {
  std::vector<CollisionCandidate> out;
  const double cos_fov = std::cos(deg2rad(kCollisionFovDeg));
  for (size_t j = 0; j < in.actors.size(); ++j) {
    const CriticActor& a = in.actors[j];
    for (int k = 0; k < kSpeedPoints; ++k) {
      Vec2 p = a.future[k].p;
      double d = p.norm();
      if (d < 1e-6 || d > kCollisionMaxRange || p.x() / d < cos_fov) continue;
      double t = kSpeedDt * (k + 1);
      double delta = in.ego_half_length + a.half_length;
      double v = (d - delta) / t;
      if (!(v > 0) || v > kCollisionMaxSpeed) continue;
      double lo, hi;
      reachable(in.ego_speed, t, &lo, &hi);
      // Some delta fraction in [0, 1] must make the distance reachable.
      if (d - delta > hi || d < lo) continue;
      out.push_back({static_cast<int>(j), k, v});
    }
  }
  return out;
}

bool annotator_overlaps(const CriticInput& in, const Plan& action, int actor, int step) {
  std::array<PoseAt, kSpeedPoints> ego = rollout_poses(action, in.ego_speed, in.wheelbase);
  const CriticActor& a = in.actors[actor];
  FastBox eb(ego[step].p, ego[step].yaw, in.ego_half_length, in.ego_half_width);
  FastBox ab(a.future[step].p, a.future[step].yaw, a.half_length, a.half_width);
  return fast_overlap(eb, ab);
}

std::optional<Perturbation> force_collision(const CriticInput& in, int actor, int step) {
  if (actor < 0 || actor >= static_cast<int>(in.actors.size()) || step < 0 || step >= kSpeedPoints)
    return std::nullopt;
  const CriticActor& a = in.actors[actor];
  const Vec2 p_obj = a.future[step].p;
  const double d = p_obj.norm();
  const double t_crash = kSpeedDt * (step + 1);
  const double delta_nominal = in.ego_half_length + a.half_length;
  // Route: ego -> p_obj -> the expert route kCollisionRejoin past p_obj's projection -> the rest.
  Polyline expert_line([&] {
    std::vector<Vec2> v{Vec2::Zero()};
    v.insert(v.end(), in.expert.route.begin(), in.expert.route.end());
    return v;
  }());
  double s_rejoin = expert_line.project(p_obj).s + kCollisionRejoin;
  TrackPath path;
  path.push(p_obj);
  if (s_rejoin < expert_line.length()) {
    path.push(expert_line.at(s_rejoin));
    for (size_t i = 0; i < expert_line.size(); ++i)
      if (expert_line.cumulative()[i] > s_rejoin) path.push(expert_line.points()[i]);
  } else {
    // p_obj is beyond the expert route's end: keep its direction past p_obj.
    path.push(p_obj + p_obj.normalized() * kCollisionRejoin);
  }
  path.extend_straight(kPathExtension);
  for (double f : kCollisionDeltaFractions) {
    double delta = delta_nominal * f;
    double v_crash = (d - delta) / t_crash;
    if (!(v_crash > 0) || v_crash > kCollisionMaxSpeed) continue;
    Perturbation p;
    p.kind = PerturbKind::Collision;
    p.actor = actor;
    p.crash_step = step;
    p.v_crash = v_crash;
    p.delta_nominal = delta_nominal;
    p.delta_used = delta;
    p.track = retrack(path, SpeedReference::constant(v_crash), in.ego_speed, in.wheelbase);
    if (annotator_overlaps(in, p.track.plan, actor, step)) return p;
  }
  return std::nullopt;
}

std::vector<Perturbation> sample_perturbations(const CriticInput& in, const std::vector<AdjacentZone>& zones,
                                               uint64_t seed, const EpasOptions& opt) {
  SeedStream rng(derive_seed(seed, "epas"));
  std::vector<Perturbation> out;
  out.reserve(std::max(opt.count, 0));
  std::vector<CollisionCandidate> cands = collision_candidates(in);
  double w[kPerturbKinds] = {opt.mix.increase, opt.mix.reduce, zones.empty() ? 0.0 : opt.mix.lane,
                             cands.empty() ? 0.0 : opt.mix.collision};
  for (int n = 0; n < opt.count; ++n) {
    bool done = false;
    while (!done) {
      double total = w[0] + w[1] + w[2] + w[3];
      if (!(total > 0)) return out;
      double u = rng.uniform() * total;
      int kind = 0;
      while (kind < kPerturbKinds - 1 && (u >= w[kind] || w[kind] == 0)) u -= w[kind++];
      switch (static_cast<PerturbKind>(kind)) {
        case PerturbKind::IncreaseSpeed:
          out.push_back(scale_speed(in, rng.uniform(kAggressiveGammaMin, kAggressiveGammaMax)));
          done = true;
          break;
        case PerturbKind::ReduceSpeed:
          out.push_back(scale_speed(in, rng.uniform(kCautiousGammaMin, kCautiousGammaMax)));
          done = true;
          break;
        case PerturbKind::LaneDeviation: {
          const AdjacentZone& z = zones[rng.uniform_int(0, static_cast<int>(zones.size()) - 1)];
          int ks = rng.uniform_int(0, kLaneStartMax);
          int lt = rng.uniform_int(kLaneTransMin, kLaneTransMax);
          out.push_back(deviate_lane(in, z, ks, lt));
          done = true;
          break;
        }
        case PerturbKind::Collision: {
          // A random candidate; one the annotator does not confirm is dropped for this frame.
          while (!cands.empty() && !done) {
            size_t i = static_cast<size_t>(rng.uniform_int(0, static_cast<int>(cands.size()) - 1));
            auto p = force_collision(in, cands[i].actor, cands[i].step);
            if (p) {
              out.push_back(std::move(*p));
              done = true;
            } else {
              cands.erase(cands.begin() + static_cast<long>(i));
            }
          }
          if (cands.empty()) w[3] = 0.0;
          break;
        }
      }
    }
  }
  return out;
}

}  // namespace cvla::criticdrive
