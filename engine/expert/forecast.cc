#include "engine/expert/forecast.h"

#include <algorithm>
#include <cmath>

#include "engine/controller.h"
#include "engine/expert/expert_config.h"

namespace cvla {
namespace expert {

OrientedBox actor_box_at(const ActorState& a, double t) {
  if (t <= 0) return a.box;
  // A standing actor stays where it is. (This also guards against futures that disagree with the
  // current box: the simulator forecasts SUMO vehicles along their lane's centreline, so a car
  // parked off-centre would otherwise jump onto the centreline.)
  if (a.future.empty() || a.speed < kStaticSpeed) {
    OrientedBox b = a.box;
    b.center += a.velocity * t;
    return b;
  }
  const double step = kFutureDt;
  // Futures anchored to the current box: the offset between the box and the futures traced back
  // to t = 0 is carried along (zero when they agree).
  Vec2 f0 = a.future.size() >= 2 ? Vec2(2.0 * a.future[0].center - a.future[1].center) : a.future[0].center - a.velocity * step;
  Vec2 bias = a.box.center - f0;
  if (bias.norm() < kFutureBiasTolerance) bias = Vec2::Zero();
  const double last_t = step * a.future.size();
  auto box_k = [&](size_t k) {
    if (k == 0) return a.box;
    OrientedBox b = a.future[k - 1];
    b.center += bias;
    return b;
  };
  if (t >= last_t) {
    const OrientedBox l = box_k(a.future.size());
    const OrientedBox p = box_k(a.future.size() - 1);
    OrientedBox b = l;
    b.center += (l.center - p.center) / step * (t - last_t);
    return b;
  }
  size_t k = static_cast<size_t>(t / step);
  double f = t / step - k;
  const OrientedBox b0 = box_k(k);
  const OrientedBox b1 = box_k(k + 1);
  OrientedBox b = b0;
  b.center = b0.center + (b1.center - b0.center) * f;
  b.yaw = wrap_angle(b0.yaw + wrap_angle(b1.yaw - b0.yaw) * f);
  return b;
}

bool leaves_its_lane(const ActorState& a) {
  if (a.future.empty() || a.speed < kLaneChangeMinSpeed) return false;
  const Vec2 d = actor_box_at(a, kFutureDt).center - a.box.center;
  if (d.norm() < 1e-3) return false;
  return std::abs(wrap_angle(a.box.yaw - std::atan2(d.y(), d.x()))) > kLaneChangeYaw;
}

OrientedBox actor_box_cv(const ActorState& a, double t) {
  OrientedBox b = a.box;
  b.center += heading_vec(a.box.yaw) * (a.speed * std::max(t, 0.0));
  return b;
}

OrientedBox actor_box_braking(const ActorState& a, double t, double decel) {
  OrientedBox b = a.box;
  t = std::max(t, 0.0);
  const double t_stop = a.speed / std::max(decel, 1e-3);
  const double tt = std::min(t, t_stop);
  b.center += heading_vec(a.box.yaw) * (a.speed * tt - 0.5 * decel * tt * tt);
  return b;
}

std::vector<EgoSample> rollout_ego(const LocalPath& path, const EgoState& ego, const SpeedProfile& profile,
                                   double horizon, double dt, double max_steer) {
  std::vector<EgoSample> out;
  Pose2 pose = ego.pose();
  double s_prev = profile.s_at(0.0);
  const int steps = static_cast<int>(std::lround(horizon / dt));
  out.push_back({0.0, pose, profile.v_at(0.0), s_prev});
  for (int k = 1; k <= steps; ++k) {
    const double t = k * dt;
    const double s_plan = profile.s_at(t);
    const double ds = std::max(0.0, s_plan - s_prev);
    s_prev = s_plan;
    const double v = profile.v_at(t);
    // Pure pursuit onto the path from the current pose.
    auto pr = path.project(pose.p);
    // The controller's own aim distance, so the rollout cuts corners as the car will.
    const double ld = aim_distance_for_speed(v);
    Vec2 target = path.line().at(pr.s + ld);
    Vec2 loc = pose.to_local(target);
    double alpha = std::atan2(loc.y(), loc.x());
    double delta = std::atan(2.0 * ego.wheelbase * std::sin(alpha) / std::max(loc.norm(), 1e-3));
    delta = std::clamp(delta, -max_steer, max_steer);
    // Advance by the planned distance (the profile already integrated the speed).
    const double yaw_mid = pose.yaw + 0.5 * ds * std::tan(delta) / ego.wheelbase;
    pose.p += heading_vec(yaw_mid) * ds;
    pose.yaw = wrap_angle(pose.yaw + ds * std::tan(delta) / ego.wheelbase);
    out.push_back({t, pose, v, s_plan});
  }
  return out;
}

std::optional<CollisionHit> first_collision(const std::vector<EgoSample>& ego_path, const EgoState& ego,
                                            const std::vector<ActorState>& actors, double margin_long,
                                            double margin_lat, const std::function<bool(size_t)>& consider,
                                            const std::vector<double>* braking) {
  std::vector<size_t> idx;
  std::vector<char> cv(actors.size(), 0);
  const double reach = (ego_path.empty() ? 0.0 : (ego_path.back().pose.p - ego.position).norm()) + 40.0;
  for (size_t i = 0; i < actors.size(); ++i)
    if ((actors[i].box.center - ego.position).norm() < reach + actors[i].speed * (ego_path.empty() ? 0 : ego_path.back().t) &&
        consider(i)) {
      idx.push_back(i);
      cv[i] = leaves_its_lane(actors[i]);
    }
  const double hl = ego.half_length + margin_long, hw = ego.half_width + margin_lat;
  const double ego_r = std::hypot(hl, hw);
  for (size_t k = 1; k < ego_path.size(); ++k) {
    const EgoSample& e = ego_path[k];
    OrientedBox eb{e.pose.p, e.pose.yaw, hl, hw};
    for (size_t i : idx) {
      const double brake = braking && i < braking->size() ? (*braking)[i] : 0.0;
      OrientedBox ab = brake > 0 ? actor_box_braking(actors[i], e.t, brake) : actor_box_at(actors[i], e.t);
      double r = std::hypot(ab.half_length, ab.half_width);
      if ((ab.center - eb.center).norm() > ego_r + r) continue;
      if (boxes_overlap(eb, ab)) return CollisionHit{i, e.t, e.s, e.pose.to_local(ab.center)};
      if (cv[i] && brake <= 0) {
        OrientedBox cb = actor_box_cv(actors[i], e.t);
        if (boxes_overlap(eb, cb)) return CollisionHit{i, e.t, e.s, e.pose.to_local(cb.center)};
      }
    }
  }
  return std::nullopt;
}

}  // namespace expert
}  // namespace cvla
