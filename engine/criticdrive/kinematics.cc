#include "engine/criticdrive/kinematics.h"

#include <algorithm>
#include <cmath>

#include "core/pchip.h"

namespace cvla::criticdrive {

namespace {

// sin and cos of a small angle by their series (|x| <= 0.25: error below 1e-10), else libm.
inline void small_sincos(double x, double* s, double* c) {
  if (std::abs(x) > 0.25) {
    *s = std::sin(x);
    *c = std::cos(x);
    return;
  }
  double x2 = x * x;
  *s = x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0)));
  *c = 1.0 - x2 / 2.0 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0 * (1.0 - x2 / 56.0)));
}

// sin(x) / x (series below 0.25: error below 1e-11).
inline double sinc(double x) {
  if (std::abs(x) < 0.25) {
    double x2 = x * x;
    return 1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0));
  }
  return std::sin(x) / x;
}

inline Vec2 rotate(const Vec2& h, double c, double s) { return Vec2(h.x() * c - h.y() * s, h.x() * s + h.y() * c); }

constexpr int kStepsPerWaypoint = 5;  // kSpeedDt / kBicycleDt
static_assert(kStepsPerWaypoint * kBicycleDt > kSpeedDt - 1e-12 && kStepsPerWaypoint * kBicycleDt < kSpeedDt + 1e-12,
              "speed waypoints must fall on integration steps");
constexpr int kHorizonSteps = kStepsPerWaypoint * kSpeedPoints;

}  // namespace

// ---------------------------------------------------------------- TrackPath

void TrackPath::clear() {
  n_ = 1;
  pts_[0] = Vec2::Zero();
  cum_[0] = 0.0;
}

void TrackPath::push(const Vec2& p) {
  if (n_ >= kCapacity) return;
  Vec2 v = p - pts_[n_ - 1];
  double d = v.norm();
  if (!(d > 1e-6)) return;  // also drops NaN
  dir_[n_ - 1] = v / d;
  pts_[n_] = p;
  cum_[n_] = cum_[n_ - 1] + d;
  ++n_;
}

void TrackPath::extend_straight(double length) {
  Vec2 dir(1, 0);
  if (n_ >= 2) dir = dir_[n_ - 2];
  push(pts_[n_ - 1] + dir * length);
}

TrackPath TrackPath::from_route(const std::array<Vec2, kRoutePoints>& route, double extension) {
  TrackPath t;
  for (const auto& p : route) t.push(p);
  if (extension > 0) t.extend_straight(extension);
  return t;
}

Vec2 TrackPath::at(double s, int* hint) const {
  if (n_ == 1 || s <= 0) return pts_[0];
  if (s >= cum_[n_ - 1]) return pts_[n_ - 1];
  int i = hint ? std::clamp(*hint, 0, n_ - 2) : 0;
  while (i > 0 && cum_[i] > s) --i;
  while (i < n_ - 2 && cum_[i + 1] < s) ++i;
  if (hint) *hint = i;
  double seg = cum_[i + 1] - cum_[i];
  double u = seg > 0 ? (s - cum_[i]) / seg : 0.0;
  return pts_[i] + (pts_[i + 1] - pts_[i]) * u;
}

// ---------------------------------------------------------------- SpeedReference

SpeedReference SpeedReference::from_waypoints(const std::array<Vec2, kSpeedPoints>& w) {
  std::array<double, kSpeedPoints + 1> s{};
  Vec2 prev = Vec2::Zero();
  for (int k = 0; k < kSpeedPoints; ++k) {
    s[k + 1] = s[k] + (w[k] - prev).norm();
    prev = w[k];
  }
  return from_arc_lengths(s);
}

SpeedReference SpeedReference::from_arc_lengths(const std::array<double, kSpeedPoints + 1>& s) {
  SpeedReference r;
  r.s_ = s;
  // Fritsch-Carlson slopes (core/pchip.h) at the knots t_k = 0.25 k (exact in binary, so the
  // spacing is exactly equal and the helper takes its equal-spacing forms).
  std::array<double, kSpeedPoints + 1> t{};
  for (int k = 0; k <= kSpeedPoints; ++k) t[k] = kSpeedDt * k;
  pchip_slopes(t.data(), s.data(), kSpeedPoints + 1, r.d_.data());
  r.finish();
  return r;
}

void SpeedReference::finish() {
  const double h = kSpeedDt;
  for (int k = 0; k < kSpeedPoints; ++k) {
    double y0 = s_[k], y1 = s_[k + 1], m0 = d_[k] * h, m1 = d_[k + 1] * h;
    m_[k] = m0;
    c2_[k] = 3 * (y1 - y0) - 2 * m0 - m1;
    c3_[k] = 2 * (y0 - y1) + m0 + m1;
  }
}

SpeedReference SpeedReference::constant(double v) {
  SpeedReference r;
  for (int k = 0; k <= kSpeedPoints; ++k) {
    r.s_[k] = v * kSpeedDt * k;
    r.d_[k] = v;
  }
  r.finish();
  return r;
}

void SpeedReference::eval(double t, double* s, double* v, double* a) const {
  const double h = kSpeedDt;
  const double t_end = h * kSpeedPoints;
  if (t <= 0) {
    *s = 0.0;
    *v = d_[0];
    *a = 0.0;
    return;
  }
  if (t >= t_end) {
    *s = s_[kSpeedPoints] + d_[kSpeedPoints] * (t - t_end);
    *v = d_[kSpeedPoints];
    *a = 0.0;
    return;
  }
  constexpr double inv_h = 1.0 / kSpeedDt;
  int k = std::min(static_cast<int>(t * inv_h), kSpeedPoints - 1);
  double x = t * inv_h - k;
  double m = m_[k], c2 = c2_[k], c3 = c3_[k];
  *s = s_[k] + x * (m + x * (c2 + x * c3));
  *v = (m + x * (2 * c2 + 3 * x * c3)) * inv_h;
  *a = (2 * c2 + 6 * c3 * x) * (inv_h * inv_h);
}

// ---------------------------------------------------------------- BicycleTracker

double BicycleLimits::curvature_limit(double v) const {
  double v2 = v * v;
  if (v2 * max_curvature <= max_lateral_accel) return max_curvature;
  return max_lateral_accel / v2;
}

BicycleTracker::BicycleTracker(const TrackPath& path, const SpeedReference& ref, double wheelbase, double v0,
                               const BicycleLimits& limits)
    : path_(path), ref_(ref), wheelbase_(wheelbase > 0.5 ? wheelbase : 0.5), lim_(limits) {
  st_.v = std::max(0.0, v0);
  // The ego is taken to be steering as its plan asks already (within the limits).
  double lim = lim_.curvature_limit(st_.v);
  st_.curvature = std::clamp(pursuit_curvature(), -lim, lim);
}

double BicycleTracker::project(const Vec2& p, int from, int to, int* seg) const {
  const int last = std::min(to, path_.size() - 2);
  int best = from;
  double best_d = 1e300, best_t = 0.0;
  for (int i = from; i <= last; ++i) {
    const Vec2& a = path_.point(i);
    const Vec2& u = path_.dir(i);
    double wx = p.x() - a.x(), wy = p.y() - a.y();
    double t = std::clamp(wx * u.x() + wy * u.y(), 0.0, path_.seg_length(i));
    double ex = wx - u.x() * t, ey = wy - u.y() * t;
    double dist = ex * ex + ey * ey;
    if (dist < best_d) {
      best_d = dist;
      best = i;
      best_t = t;
    }
  }
  *seg = best;
  return path_.cum(best) + best_t;
}

double BicycleTracker::pursuit_curvature() {
  if (path_.size() < 2) return 0.0;
  // Where the ego is on the path (a short forward window: the projection only moves forward).
  double s_proj = project(st_.p, seg_, seg_ + 1, &seg_);
  // Steering-lag compensation: pursue from the pose the ego reaches, holding its curvature, in
  // the time it needs to unwind that curvature at the steering-rate limit. Without it, pure
  // pursuit under a rate limit overshoots a sudden lateral step by metres.
  Vec2 p = st_.p, h = h_;
  int pseg = seg_;
  const double kl = st_.curvature * wheelbase_;
  const double kdot = lim_.max_steer_rate * (1.0 + kl * kl) / wheelbase_;
  const double ds = st_.v * std::min(std::abs(st_.curvature) / kdot, kMaxSteerPreview);
  if (ds > 1e-3) {
    double dpsi = st_.curvature * ds, sh, ch;
    small_sincos(0.5 * dpsi, &sh, &ch);
    Vec2 mid = rotate(h_, ch, sh);
    p = st_.p + mid * (ds * sinc(0.5 * dpsi));
    h = rotate(mid, ch, sh);
    // The compensated pose moves forward too, mostly: a short window around its last segment.
    s_proj = project(p, std::max(seg_, pseg_ - 1), std::max(seg_, pseg_) + 1, &pseg);
  }
  pseg_ = pseg;
  double ld = std::clamp(kLookaheadGain * st_.v, kLookaheadMin, kLookaheadMax);
  Vec2 target = path_.at(s_proj + ld, &tseg_);
  Vec2 d = target - p;
  double lx = h.x() * d.x() + h.y() * d.y();
  double ly = -h.y() * d.x() + h.x() * d.y();
  double d2 = lx * lx + ly * ly;
  if (d2 < 1e-12) return 0.0;
  return 2.0 * ly / d2;
}

void BicycleTracker::step(bool geometry_mode) {
  const double dt = kBicycleDt;
  // Longitudinal.
  double v = st_.v, v1, a;
  if (geometry_mode) {
    v = std::max(v, kGeometrySpeed);
    v1 = v;
    a = 0.0;
  } else {
    double s_ref, v_ref, a_ref;
    ref_.eval(st_.t + 0.5 * dt, &s_ref, &v_ref, &a_ref);
    double s_err = s_ref - (st_.s + v * 0.5 * dt);
    a = a_ref + kSpeedGainV * (v_ref - v) + kSpeedGainS * s_err;
    a = std::clamp(a, -lim_.max_decel, lim_.max_accel);
    v1 = v + a * dt;
    if (v1 < 0) {
      v1 = 0.0;
      a = -v / dt;
    }
  }
  // Lateral: pure pursuit, limited in curvature (geometry and friction) and in steering rate.
  double lim = lim_.curvature_limit(std::max(v, v1));
  double k_des = std::clamp(pursuit_curvature(), -lim, lim);
  double kl = st_.curvature * wheelbase_;
  double rate = lim_.max_steer_rate * (1.0 + kl * kl) / wheelbase_;  // d kappa / d delta = sec^2 / L
  double dk = std::clamp(k_des - st_.curvature, -rate * dt, rate * dt);
  double k = std::clamp(st_.curvature + dk, -lim, lim);
  // Exact arc of constant curvature over ds.
  double ds = 0.5 * (v + v1) * dt;
  double dpsi = k * ds;
  double sh, ch;
  small_sincos(0.5 * dpsi, &sh, &ch);
  Vec2 mid = rotate(h_, ch, sh);
  st_.p += mid * (ds * sinc(0.5 * dpsi));
  h_ = rotate(mid, ch, sh);
  h_ /= h_.norm();
  st_.yaw += dpsi;
  st_.v = v1;
  st_.s += ds;
  st_.t += dt;
  st_.curvature = k;
  st_.accel = a;
}

// ---------------------------------------------------------------- rollouts

std::array<PoseAt, kSpeedPoints> rollout_poses(const Plan& plan, double v0, double wheelbase) {
  TrackPath path = TrackPath::from_route(plan.route);
  SpeedReference ref = SpeedReference::from_waypoints(plan.speed);
  BicycleTracker tr(path, ref, wheelbase, v0);
  std::array<PoseAt, kSpeedPoints> out;
  for (int k = 0; k < kSpeedPoints; ++k) {
    for (int i = 0; i < kStepsPerWaypoint; ++i) tr.step();
    out[k].p = tr.state().p;
    out[k].yaw = tr.state().yaw;
  }
  return out;
}

namespace {
struct TraceStep {
  Vec2 p;
  double yaw, s, ds, k;
};
}  // namespace

Retracked retrack(const TrackPath& path, const SpeedReference& ref, double v0, double wheelbase,
                  const BicycleLimits& limits) {
  BicycleTracker tr(path, ref, wheelbase, v0, limits);
  thread_local std::vector<TraceStep> trace;
  trace.clear();
  Retracked r;
  const double route_len = static_cast<double>(kRoutePoints);
  double k_prev = tr.state().curvature;
  r.max_abs_curvature = std::abs(k_prev);
  constexpr int kMaxSteps = 4000;
  for (int i = 0; i < kMaxSteps; ++i) {
    bool in_horizon = i < kHorizonSteps;
    if (!in_horizon && tr.state().s >= route_len + 1e-6) break;
    BicycleState before = tr.state();
    tr.step(!in_horizon);
    const BicycleState& st = tr.state();
    trace.push_back({before.p, before.yaw, before.s, st.s - before.s, st.curvature});
    r.max_abs_curvature = std::max(r.max_abs_curvature, std::abs(st.curvature));
    r.max_curvature_rate = std::max(r.max_curvature_rate, std::abs(st.curvature - k_prev) / kBicycleDt);
    k_prev = st.curvature;
    if (in_horizon) {
      double vmax = std::max(before.v, st.v);
      r.max_lateral_accel = std::max(r.max_lateral_accel, vmax * vmax * std::abs(st.curvature));
      r.max_accel = std::max(r.max_accel, st.accel);
      r.min_accel = std::min(r.min_accel, st.accel);
      if ((i + 1) % kStepsPerWaypoint == 0) r.plan.speed[(i + 1) / kStepsPerWaypoint - 1] = st.p;
      if (i + 1 == kHorizonSteps) r.driven_at_horizon = st.s;
    }
  }
  // Re-sample the driven curve at 1 m of arc length, exactly on its arcs.
  size_t j = 0;
  for (int m = 0; m < kRoutePoints; ++m) {
    double s = m + 1.0;
    while (j + 1 < trace.size() && trace[j].s + trace[j].ds < s) ++j;
    const TraceStep& t = trace[j];
    double u = std::clamp(s - t.s, 0.0, std::max(t.ds, 0.0));
    double dpsi = t.k * u;
    double yaw = t.yaw + 0.5 * dpsi;
    r.plan.route[m] = t.p + Vec2(std::cos(yaw), std::sin(yaw)) * (u * sinc(0.5 * dpsi));
  }
  return r;
}

std::array<double, kSpeedPoints> speed_profile(const std::array<Vec2, kSpeedPoints>& w) {
  std::array<double, kSpeedPoints> v{};
  Vec2 prev = Vec2::Zero();
  for (int k = 0; k < kSpeedPoints; ++k) {
    v[k] = (w[k] - prev).norm() / kSpeedDt;
    prev = w[k];
  }
  return v;
}

}  // namespace cvla::criticdrive
