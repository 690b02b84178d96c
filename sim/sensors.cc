#include "sim/sensors.h"

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <unordered_map>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/rng.h"

namespace cvla {

namespace {

// ---------------------------------------------------------------------------------------------
// Palette (BGR).
struct BGR {
  uint8_t b = 0, g = 0, r = 0;
};
constexpr BGR kSkyTop{225, 178, 128};
constexpr BGR kSkyHorizon{240, 222, 200};
constexpr BGR kTerrain{62, 98, 78};
constexpr BGR kAsphalt{80, 80, 80};
constexpr BGR kJunction{84, 84, 84};
constexpr BGR kSidewalk{150, 150, 156};
constexpr BGR kParking{118, 102, 92};
constexpr BGR kBike{72, 84, 150};
constexpr BGR kWhite{232, 232, 232};
constexpr BGR kYellow{40, 190, 228};
constexpr BGR kVehicle{190, 80, 30};      // blue
constexpr BGR kBicycle{190, 50, 190};     // magenta
constexpr BGR kPedestrian{50, 140, 250};  // orange
constexpr BGR kStatic{80, 130, 160};      // tan / brown
constexpr BGR kEmergency{235, 225, 30};   // cyan
constexpr BGR kLightRed{30, 30, 235};
constexpr BGR kLightYellow{20, 200, 245};
constexpr BGR kLightGreen{60, 220, 50};
constexpr BGR kLightOff{55, 55, 55};
constexpr BGR kPole{95, 95, 100};
constexpr BGR kStopRed{35, 35, 200};
constexpr BGR kFog{196, 192, 188};
constexpr BGR kBevBackground{38, 38, 38};
constexpr BGR kEgo{70, 225, 70};
constexpr BGR kPlan{255, 255, 255};

inline cv::Scalar sc(BGR c) { return cv::Scalar(c.b, c.g, c.r); }
inline uint8_t clamp8(double v) { return static_cast<uint8_t>(std::min(std::max(v, 0.0) + 0.5, 255.0)); }
inline BGR scale(BGR c, double k) { return {clamp8(c.b * k), clamp8(c.g * k), clamp8(c.r * k)}; }
inline BGR mix(BGR a, BGR b, double t) {
  return {clamp8(a.b + (b.b - a.b) * t), clamp8(a.g + (b.g - a.g) * t), clamp8(a.r + (b.r - a.r) * t)};
}

BGR actor_color(const ActorState& a) {
  if (a.role == ActorRole::Emergency) return kEmergency;
  switch (a.kind) {
    case ActorKind::Vehicle: return kVehicle;
    case ActorKind::Bicycle: return kBicycle;
    case ActorKind::Pedestrian: return kPedestrian;
    case ActorKind::Static: return kStatic;
  }
  return kVehicle;
}

double actor_height(ActorKind k) {
  switch (k) {
    case ActorKind::Vehicle: return 1.5;
    case ActorKind::Bicycle: return 1.7;
    case ActorKind::Pedestrian: return 1.8;
    case ActorKind::Static: return 1.0;
  }
  return 1.5;
}

// The footprint drawn for an actor: pedestrians are thin whatever their collision box says.
OrientedBox drawn_box(const ActorState& a) {
  OrientedBox b = a.box;
  if (a.kind == ActorKind::Pedestrian) {
    b.half_length = std::min(b.half_length, 0.25);
    b.half_width = std::min(b.half_width, 0.25);
  }
  return b;
}

BGR signal_color(SignalColor c) {
  switch (c) {
    case SignalColor::Red: return kLightRed;
    case SignalColor::Yellow: return kLightYellow;
    case SignalColor::Green: return kLightGreen;
    case SignalColor::Off: return kLightOff;
  }
  return kLightOff;
}

uint64_t seed_from_time(double t) {
  uint64_t bits = 0;
  std::memcpy(&bits, &t, sizeof(bits));
  return bits ^ 0x6A09E667F3BCC909ull;
}

// Headlight illumination of a ground point in the ego frame, 0..1.
double headlight(double ex, double ey) {
  double dx = ex - 2.2;
  if (dx <= 0.3) return 0.0;
  constexpr double kRange = 42.0;
  if (dx >= kRange) return 0.0;
  double radial = 1.0 - dx / kRange;
  radial = radial * std::sqrt(radial);
  double ang = std::atan2(std::abs(ey), dx);
  double angular = std::clamp((0.46 - ang) / 0.2, 0.0, 1.0);
  double near_fade = std::clamp((dx - 0.3) / 2.5, 0.0, 1.0);
  return radial * angular * near_fade;
}
constexpr double kNightGround = 0.24;  // ambient at night, fraction of day brightness
constexpr double kNightSky = 0.14;

struct WeatherFx {
  double fog_k = 0.0;  // fog extinction per metre (0: none)
  double gain = 1.0;   // uniform brightness (dusk), unless night
  bool night = false;
  double rain = 0.0;  // 0..1
  bool any_ground_pass() const { return fog_k > 0 || night || gain < 0.999; }
};

WeatherFx weather_fx(const Weather& w) {
  WeatherFx fx;
  if (w.fog_density >= 10) fx.fog_k = 0.07 * std::pow(std::min(w.fog_density, 100.0) / 100.0, 1.5);
  fx.night = w.night();
  if (!fx.night && w.sun_altitude < 15) fx.gain = 0.55 + 0.45 * (w.sun_altitude / 15.0);
  if (w.rain()) fx.rain = std::clamp(w.precipitation / 100.0, 0.2, 1.0);
  return fx;
}

struct P3 {
  double x, y, z;  // camera frame: x right, y down, z along the optical axis
};

bool same_camera(const CameraConfig& a, const CameraConfig& b) {
  return a.width == b.width && a.height == b.height && a.fov_deg == b.fov_deg &&
         a.mount.x() == b.mount.x() && a.mount.y() == b.mount.y() && a.height_m == b.height_m &&
         a.pitch_deg == b.pitch_deg && a.yaw_deg == b.yaw_deg && a.max_range == b.max_range;
}

constexpr int kShift = 2;  // sub-pixel bits for OpenCV drawing
constexpr double kShiftScale = 1 << kShift;

}  // namespace

// ---------------------------------------------------------------------------------------------
// Per camera config: intrinsics, the sky/terrain background, per-row ground depth and the
// night-time gain of every pixel (ambient + headlights on the ground the pixel sees).
struct SensorRenderer::CameraModel {
  CameraConfig cfg;
  double f = 1, u0 = 0, v0 = 0, kx = 1, ky = 1, nkx = 1, nky = 1;
  double cp = 1, sp = 0, cyaw = 1, syaw = 0;
  double horizon_v = 0;
  cv::Mat background;              // CV_8UC3
  std::vector<double> row_depth;   // ground depth at each row centre, infinity above the horizon
  std::vector<uint16_t> night_gain;  // per pixel, 256 = full brightness

  explicit CameraModel(const CameraConfig& c) : cfg(c) {
    const int W = std::max(c.width, 1), H = std::max(c.height, 1);
    f = (W / 2.0) / std::tan(deg2rad(std::clamp(c.fov_deg, 1.0, 179.0)) / 2.0);
    u0 = W / 2.0;
    v0 = H / 2.0;
    kx = (W / 2.0) / f * 1.02;
    ky = (H / 2.0) / f * 1.02;
    nkx = std::sqrt(1 + kx * kx);
    nky = std::sqrt(1 + ky * ky);
    cp = std::cos(deg2rad(c.pitch_deg));
    sp = std::sin(deg2rad(c.pitch_deg));
    cyaw = std::cos(deg2rad(c.yaw_deg));
    syaw = std::sin(deg2rad(c.yaw_deg));
    horizon_v = v0 + f * std::tan(deg2rad(c.pitch_deg));

    background.create(H, W, CV_8UC3);
    row_depth.assign(H, std::numeric_limits<double>::infinity());
    night_gain.assign(static_cast<size_t>(W) * H, static_cast<uint16_t>(kNightSky * 256));
    for (int r = 0; r < H; ++r) {
      double v = r + 0.5;
      double yd = (v - v0) / f;
      double denom = yd * cp - sp;  // > 0 where the ray meets the ground
      bool ground = denom > 1e-9 && c.height_m > 0;
      BGR col;
      if (ground) {
        col = kTerrain;
        row_depth[r] = std::min(c.height_m / denom, 1e5);
      } else {
        double t = std::clamp(v / std::max(horizon_v, 1.0), 0.0, 1.0);
        col = mix(kSkyTop, kSkyHorizon, t * t);
      }
      auto* row = background.ptr<uint8_t>(r);
      for (int u = 0; u < W; ++u) {
        row[3 * u] = col.b;
        row[3 * u + 1] = col.g;
        row[3 * u + 2] = col.r;
        if (!ground) continue;
        double xr = (u + 0.5 - u0) / f;
        double t = row_depth[r];
        double a = t * (cp + yd * sp), l = -t * xr;  // camera-yaw frame
        double ex = c.mount.x() + a * cyaw - l * syaw;
        double ey = c.mount.y() + a * syaw + l * cyaw;
        double g = kNightGround + (1.0 - kNightGround) * 0.95 * headlight(ex, ey);
        night_gain[static_cast<size_t>(r) * W + u] = static_cast<uint16_t>(std::lround(g * 256));
      }
    }
  }
};

// ---------------------------------------------------------------------------------------------
// Per map: ground primitives in world coordinates, bucketed by (layer, grid cell).
struct SensorRenderer::Road {
  enum Layer { kSidewalkLayer, kSideLaneLayer, kDrivingLayer, kJunctionLayer, kMarkingLayer, kLayers };
  struct Prim {
    std::array<Vec2, 4> p;
    int n = 4;  // 4: quad, 3: triangle, 2: line
    BGR col;
    int layer = 0;
    Vec2 c = Vec2::Zero();
    double r = 0;
  };
  std::vector<Prim> prims;
  Vec2 lo = Vec2::Zero();
  double cell = 16.0;
  int nx = 0, ny = 0;
  double max_r = 0;
  std::vector<uint32_t> start;  // (layer * ncells + cell) -> first prim; size L*ncells + 1

  int ncells() const { return nx * ny; }
  // Cells whose square may hold a primitive within `radius` of `p`.
  template <typename F>
  void for_cells_near(const Vec2& p, double radius, F&& fn) const {
    if (nx == 0) return;
    double reach = radius + max_r;
    int x0 = std::max(0, static_cast<int>(std::floor((p.x() - reach - lo.x()) / cell)));
    int x1 = std::min(nx - 1, static_cast<int>(std::floor((p.x() + reach - lo.x()) / cell)));
    int y0 = std::max(0, static_cast<int>(std::floor((p.y() - reach - lo.y()) / cell)));
    int y1 = std::min(ny - 1, static_cast<int>(std::floor((p.y() + reach - lo.y()) / cell)));
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) fn(y * nx + x);
  }
};

namespace {

using Road = SensorRenderer::Road;

std::vector<Vec2> dedup(const std::vector<Vec2>& in) {
  std::vector<Vec2> out;
  for (const auto& p : in)
    if (out.empty() || (p - out.back()).norm() > 1e-6) out.push_back(p);
  return out;
}

// Inserts points so that no segment is longer than `max_len`.
std::vector<Vec2> densify(const std::vector<Vec2>& in, double max_len) {
  std::vector<Vec2> out;
  for (size_t i = 0; i < in.size(); ++i) {
    if (i > 0) {
      double len = (in[i] - in[i - 1]).norm();
      int k = static_cast<int>(std::ceil(len / max_len));
      for (int j = 1; j < k; ++j) out.push_back(in[i - 1] + (in[i] - in[i - 1]) * (double(j) / k));
    }
    out.push_back(in[i]);
  }
  return out;
}

// The polyline offset by `off` to the left (mitred joints).
std::vector<Vec2> offset(const std::vector<Vec2>& pts, double off) {
  std::vector<Vec2> out(pts.size());
  const size_t n = pts.size();
  for (size_t i = 0; i < n; ++i) {
    Vec2 d0 = i > 0 ? (pts[i] - pts[i - 1]).normalized() : (pts[1] - pts[0]).normalized();
    Vec2 d1 = i + 1 < n ? (pts[i + 1] - pts[i]).normalized() : d0;
    Vec2 n0(-d0.y(), d0.x()), n1(-d1.y(), d1.x());
    Vec2 m = n0 + n1;
    double mn = m.norm();
    m = mn > 1e-9 ? Vec2(m / mn) : n0;
    double k = 1.0 / std::max(0.5, m.dot(n0));
    out[i] = pts[i] + m * (off * k);
  }
  return out;
}

void finish_prim(Road::Prim* p) {
  Vec2 c = Vec2::Zero();
  for (int i = 0; i < p->n; ++i) c += p->p[i];
  c /= p->n;
  double r = 0;
  for (int i = 0; i < p->n; ++i) r = std::max(r, (p->p[i] - c).norm());
  p->c = c;
  p->r = r;
}

void add_quad(std::vector<Road::Prim>* out, const Vec2& a, const Vec2& b, const Vec2& c,
              const Vec2& d, BGR col, int layer) {
  const Vec2 q[4] = {a, b, c, d};
  int sign = 0;
  bool convex = true;
  for (int i = 0; i < 4; ++i) {
    double cr = cross2(q[(i + 1) % 4] - q[i], q[(i + 2) % 4] - q[(i + 1) % 4]);
    int s = cr > 1e-12 ? 1 : (cr < -1e-12 ? -1 : 0);
    if (s == 0) continue;
    if (sign == 0) sign = s;
    else if (s != sign) convex = false;
  }
  if (convex) {
    Road::Prim p;
    p.p = {a, b, c, d};
    p.n = 4;
    p.col = col;
    p.layer = layer;
    finish_prim(&p);
    out->push_back(p);
    return;
  }
  for (int t = 0; t < 2; ++t) {
    Road::Prim p;
    p.p = t == 0 ? std::array<Vec2, 4>{a, b, c, c} : std::array<Vec2, 4>{a, c, d, d};
    p.n = 3;
    p.col = col;
    p.layer = layer;
    finish_prim(&p);
    out->push_back(p);
  }
}

void add_line(std::vector<Road::Prim>* out, const Vec2& a, const Vec2& b, BGR col) {
  Road::Prim p;
  p.p = {a, b, b, b};
  p.n = 2;
  p.col = col;
  p.layer = Road::kMarkingLayer;
  finish_prim(&p);
  out->push_back(p);
}

void add_solid(std::vector<Road::Prim>* out, const std::vector<Vec2>& pts, BGR col) {
  for (size_t i = 1; i < pts.size(); ++i) add_line(out, pts[i - 1], pts[i], col);
}

void add_dashed(std::vector<Road::Prim>* out, const std::vector<Vec2>& pts, BGR col) {
  constexpr double kDash = 3.0, kGap = 6.0;
  Polyline pl(pts);
  double L = pl.length();
  for (double s = 1.5; s < L; s += kDash + kGap) {
    double e = std::min(L, s + kDash);
    if (e - s < 0.5) break;
    add_line(out, pl.at(s), pl.at(e), col);
  }
}

}  // namespace

// ---------------------------------------------------------------------------------------------

SensorRenderer::SensorRenderer(SensorConfig cfg) : cfg_(std::move(cfg)) {
  front_ = std::make_unique<CameraModel>(cfg_.front);
  rear_ = std::make_unique<CameraModel>(cfg_.rear);
}
SensorRenderer::~SensorRenderer() = default;
SensorRenderer::SensorRenderer(SensorRenderer&&) noexcept = default;
SensorRenderer& SensorRenderer::operator=(SensorRenderer&&) noexcept = default;

void SensorRenderer::set_map(const LaneMap* map) {
  map_ = map;
  road_.reset();
  if (!map || map->lanes().empty()) return;
  auto road = std::make_unique<Road>();
  const auto& lanes = map->lanes();
  constexpr double kChunk = 10.0;

  // Lanes of each edge by index.
  std::unordered_map<std::string, std::unordered_map<int, int>> by_edge;
  for (size_t i = 0; i < lanes.size(); ++i) by_edge[lanes[i].edge_id][lanes[i].index] = int(i);
  auto neighbour = [&](const Lane& l, int di) -> int {
    auto e = by_edge.find(l.edge_id);
    if (e == by_edge.end()) return -1;
    auto it = e->second.find(l.index + di);
    return it == e->second.end() ? -1 : it->second;
  };

  std::vector<std::vector<Vec2>> dense(lanes.size());
  std::vector<std::vector<Vec2>> left_edge(lanes.size()), right_edge(lanes.size());
  std::vector<std::pair<Vec2, Vec2>> bounds(lanes.size());
  for (size_t i = 0; i < lanes.size(); ++i) {
    const Lane& l = lanes[i];
    auto pts = dedup(l.shape.points());
    if (pts.size() < 2) continue;
    dense[i] = densify(pts, kChunk);
    left_edge[i] = offset(dense[i], l.width / 2);
    right_edge[i] = offset(dense[i], -l.width / 2);
    Vec2 lo = pts[0], hi = pts[0];
    for (const auto& p : pts) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    bounds[i] = {lo, hi};
    int layer;
    BGR col;
    switch (l.kind) {
      case LaneKind::Sidewalk: layer = Road::kSidewalkLayer; col = kSidewalk; break;
      case LaneKind::Parking: layer = Road::kSideLaneLayer; col = kParking; break;
      case LaneKind::Bike: layer = Road::kSideLaneLayer; col = kBike; break;
      default:
        layer = l.in_junction ? Road::kJunctionLayer : Road::kDrivingLayer;
        col = l.in_junction ? kJunction : kAsphalt;
    }
    const auto& L = left_edge[i];
    const auto& R = right_edge[i];
    for (size_t k = 1; k < dense[i].size(); ++k)
      add_quad(&road->prims, L[k - 1], R[k - 1], R[k], L[k], col, layer);
  }

  // Markings of driving lanes outside junctions.
  for (size_t i = 0; i < lanes.size(); ++i) {
    const Lane& l = lanes[i];
    if (l.kind != LaneKind::Driving || l.in_junction || dense[i].size() < 2) continue;
    // Right edge: dashed towards a same-direction driving lane, solid white otherwise.
    int right = neighbour(l, -1);
    if (right >= 0 && lanes[right].kind == LaneKind::Driving && !dense[right].empty())
      add_dashed(&road->prims, right_edge[i], kWhite);
    else
      add_solid(&road->prims, right_edge[i], kWhite);
    // Left edge: owned by the left neighbour's right edge when that is a driving lane.
    int left = neighbour(l, +1);
    if (left >= 0 && lanes[left].kind == LaneKind::Driving && !dense[left].empty()) continue;
    if (left >= 0) {
      add_solid(&road->prims, left_edge[i], kWhite);
      continue;
    }
    // Leftmost lane: an opposite-direction lane whose left edge touches ours makes a centre line.
    Polyline le(left_edge[i]);
    Vec2 q = le.at(le.length() / 2);
    double h = l.shape.heading_at(l.shape.length() / 2);
    int opposite = -1;
    for (size_t k = 0; k < lanes.size() && opposite < 0; ++k) {
      const Lane& o = lanes[k];
      if (k == i || o.kind != LaneKind::Driving || o.in_junction || o.edge_id == l.edge_id ||
          dense[k].size() < 2 || neighbour(o, +1) >= 0)
        continue;
      double margin = o.width + 1.0;
      if (q.x() < bounds[k].first.x() - margin || q.x() > bounds[k].second.x() + margin ||
          q.y() < bounds[k].first.y() - margin || q.y() > bounds[k].second.y() + margin)
        continue;
      auto pr = o.shape.project(q);
      if (pr.lateral > 0 && std::abs(pr.distance - o.width / 2) < 0.6 &&
          std::abs(wrap_angle(pr.heading - h)) > 2.5)
        opposite = int(k);
    }
    // Both lanes of the pair draw their own edge: pairs of unequal length leave no gap.
    add_solid(&road->prims, left_edge[i], opposite < 0 ? kWhite : kYellow);
  }

  // Grid.
  Vec2 lo(std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity());
  Vec2 hi = -lo;
  for (const auto& p : road->prims) {
    lo = lo.cwiseMin(p.c);
    hi = hi.cwiseMax(p.c);
    road->max_r = std::max(road->max_r, p.r);
  }
  if (road->prims.empty()) {
    road_ = std::move(road);
    return;
  }
  road->lo = lo;
  road->nx = std::max(1, static_cast<int>(std::floor((hi.x() - lo.x()) / road->cell)) + 1);
  road->ny = std::max(1, static_cast<int>(std::floor((hi.y() - lo.y()) / road->cell)) + 1);
  const int nc = road->ncells();
  auto key = [&](const Road::Prim& p) {
    int cx = std::clamp(static_cast<int>(std::floor((p.c.x() - lo.x()) / road->cell)), 0, road->nx - 1);
    int cy = std::clamp(static_cast<int>(std::floor((p.c.y() - lo.y()) / road->cell)), 0, road->ny - 1);
    return p.layer * nc + cy * road->nx + cx;
  };
  std::vector<int> keys(road->prims.size());
  for (size_t i = 0; i < road->prims.size(); ++i) keys[i] = key(road->prims[i]);
  std::vector<size_t> order(road->prims.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return keys[a] < keys[b]; });
  std::vector<Road::Prim> sorted;
  sorted.reserve(order.size());
  road->start.assign(static_cast<size_t>(Road::kLayers) * nc + 1, 0);
  for (size_t i : order) {
    sorted.push_back(road->prims[i]);
    road->start[keys[i] + 1]++;
  }
  for (size_t k = 1; k < road->start.size(); ++k) road->start[k] += road->start[k - 1];
  road->prims = std::move(sorted);
  road_ = std::move(road);
}

// ---------------------------------------------------------------------------------------------
// Camera rendering.

namespace {

struct View {
  const SensorRenderer::CameraModel* m;
  double X = 0, Y = 0, h = 0;  // camera position, world
  double cpsi = 1, spsi = 0;   // camera heading, world
  double cp = 1, sp = 0;
  double f = 1, u0 = 0, v0 = 0, kx = 1, ky = 1, nkx = 1, nky = 1;
  double zn = 0.1;
  double range = 80;
  Pose2 ego;

  P3 cam(double wx, double wy, double wz) const {
    double dx = wx - X, dy = wy - Y, dz = wz - h;
    double a = dx * cpsi + dy * spsi;
    double l = -dx * spsi + dy * cpsi;
    return {-l, a * sp - dz * cp, a * cp + dz * sp};
  }
  int outcode(const P3& p) const {
    int c = 0;
    if (p.z < zn) c |= 1;
    if (p.x > kx * p.z) c |= 2;
    if (-p.x > kx * p.z) c |= 4;
    if (p.y > ky * p.z) c |= 8;
    if (-p.y > ky * p.z) c |= 16;
    return c;
  }
  double plane(int k, const P3& p) const {
    switch (k) {
      case 0: return p.z - zn;
      case 1: return kx * p.z - p.x;
      case 2: return kx * p.z + p.x;
      case 3: return ky * p.z - p.y;
      default: return ky * p.z + p.y;
    }
  }
  cv::Point px(const P3& p) const {
    double inv = 1.0 / p.z;
    return {static_cast<int>(std::lrint((u0 + f * p.x * inv - 0.5) * kShiftScale)),
            static_cast<int>(std::lrint((v0 + f * p.y * inv - 0.5) * kShiftScale))};
  }
  // Sphere against the near and side planes (top/bottom too).
  bool sphere_visible(const P3& c, double r) const {
    if (c.z < zn - r) return false;
    if (kx * c.z - c.x < -r * nkx || kx * c.z + c.x < -r * nkx) return false;
    if (ky * c.z - c.y < -r * nky || ky * c.z + c.y < -r * nky) return false;
    return true;
  }
};

View make_view(const SensorRenderer::CameraModel& m, const EgoState& ego) {
  View v;
  v.m = &m;
  v.ego = ego.pose();
  Vec2 c = v.ego.to_world(m.cfg.mount);
  v.X = c.x();
  v.Y = c.y();
  v.h = m.cfg.height_m;
  double psi = ego.yaw + deg2rad(m.cfg.yaw_deg);
  v.cpsi = std::cos(psi);
  v.spsi = std::sin(psi);
  v.cp = m.cp;
  v.sp = m.sp;
  v.f = m.f;
  v.u0 = m.u0;
  v.v0 = m.v0;
  v.kx = m.kx;
  v.ky = m.ky;
  v.nkx = m.nkx;
  v.nky = m.nky;
  v.range = m.cfg.max_range;
  return v;
}

// Clips a convex polygon (camera frame) against the planes in `mask`; returns the vertex count.
int clip_polygon(const View& v, P3* a, int n, int mask, P3* tmp) {
  P3* in = a;
  P3* out = tmp;
  for (int k = 0; k < 5 && n > 0; ++k) {
    if (!(mask & (1 << k))) continue;
    int m = 0;
    for (int i = 0; i < n; ++i) {
      const P3& p = in[i];
      const P3& q = in[(i + 1) % n];
      double dp = v.plane(k, p), dq = v.plane(k, q);
      if (dp >= 0) out[m++] = p;
      if ((dp >= 0) != (dq >= 0)) {
        double t = dp / (dp - dq);
        out[m++] = {p.x + (q.x - p.x) * t, p.y + (q.y - p.y) * t, p.z + (q.z - p.z) * t};
      }
    }
    n = m;
    std::swap(in, out);
  }
  if (in != a) std::copy(in, in + n, a);
  return n;
}

// Fills a convex polygon given in camera coordinates (at most 6 vertices).
void fill_poly(cv::Mat& img, const View& v, P3* pts, int n, BGR col) {
  int codes_and = ~0, codes_or = 0;
  for (int i = 0; i < n; ++i) {
    int c = v.outcode(pts[i]);
    codes_and &= c;
    codes_or |= c;
  }
  if (codes_and) return;
  P3 tmp[16];
  if (codes_or) {
    n = clip_polygon(v, pts, n, codes_or, tmp);
    if (n < 3) return;
  }
  cv::Point ip[16];
  for (int i = 0; i < n; ++i) ip[i] = v.px(pts[i]);
  cv::fillConvexPoly(img, ip, n, sc(col), cv::LINE_8, kShift);
}

// Draws a segment given in camera coordinates; `width_m` sets the thickness by depth.
void draw_segment(cv::Mat& img, const View& v, P3 a, P3 b, BGR col, double width_m, int max_thick) {
  int ca = v.outcode(a), cb = v.outcode(b);
  if (ca & cb) return;
  int mask = ca | cb;
  if (mask) {
    double t0 = 0, t1 = 1;
    for (int k = 0; k < 5; ++k) {
      if (!(mask & (1 << k))) continue;
      double d0 = v.plane(k, a), d1 = v.plane(k, b);
      if (d0 < 0 && d1 < 0) return;
      if (d0 < 0) t0 = std::max(t0, d0 / (d0 - d1));
      else if (d1 < 0) t1 = std::min(t1, d0 / (d0 - d1));
      if (t0 > t1) return;
    }
    P3 na{a.x + (b.x - a.x) * t0, a.y + (b.y - a.y) * t0, a.z + (b.z - a.z) * t0};
    P3 nb{a.x + (b.x - a.x) * t1, a.y + (b.y - a.y) * t1, a.z + (b.z - a.z) * t1};
    a = na;
    b = nb;
  }
  double zmin = std::min(a.z, b.z);
  int thick = std::clamp(static_cast<int>(v.f * width_m / zmin + 0.5), 1, max_thick);
  cv::line(img, v.px(a), v.px(b), sc(col), thick, cv::LINE_8, kShift);
}

void draw_ground(cv::Mat& img, const View& v, const Road& road) {
  Vec2 cam(v.X, v.Y);
  const double range = v.range;
  // Visible cells.
  int cells[4096];
  int nvis = 0;
  const double cell_r = road.cell * 0.7072 + road.max_r;
  std::vector<int> spill;
  road.for_cells_near(cam, range, [&](int id) {
    int cx = id % road.nx, cy = id / road.nx;
    double wx = road.lo.x() + (cx + 0.5) * road.cell, wy = road.lo.y() + (cy + 0.5) * road.cell;
    double dx = wx - v.X, dy = wy - v.Y;
    if (dx * dx + dy * dy > (range + cell_r) * (range + cell_r)) return;
    P3 c = v.cam(wx, wy, 0.0);
    // Near and side planes only: the cell is flat and the camera is above it.
    if (c.z < v.zn - cell_r) return;
    if (v.kx * c.z - c.x < -cell_r * v.nkx || v.kx * c.z + c.x < -cell_r * v.nkx) return;
    if (nvis < 4096) cells[nvis++] = id;
    else spill.push_back(id);
  });
  const int nc = road.ncells();
  for (int layer = 0; layer < Road::kLayers; ++layer) {
    for (int i = 0; i < nvis + static_cast<int>(spill.size()); ++i) {
      int id = i < nvis ? cells[i] : spill[i - nvis];
      uint32_t b = road.start[layer * nc + id], e = road.start[layer * nc + id + 1];
      for (uint32_t j = b; j < e; ++j) {
        const Road::Prim& p = road.prims[j];
        double dx = p.c.x() - v.X, dy = p.c.y() - v.Y;
        double lim = range + p.r;
        if (dx * dx + dy * dy > lim * lim) continue;
        if (p.n == 2) {
          draw_segment(img, v, v.cam(p.p[0].x(), p.p[0].y(), 0.0), v.cam(p.p[1].x(), p.p[1].y(), 0.0),
                       p.col, 0.15, 3);
        } else {
          P3 q[16];
          for (int k = 0; k < p.n; ++k) q[k] = v.cam(p.p[k].x(), p.p[k].y(), 0.0);
          fill_poly(img, v, q, p.n, p.col);
        }
      }
    }
  }
}

// Fog and brightness of the ground layer, per pixel.
void ground_pass(cv::Mat& img, const SensorRenderer::CameraModel& m, const WeatherFx& fx) {
  const int W = img.cols, H = img.rows;
  const uint16_t uniform = static_cast<uint16_t>(std::lround(fx.gain * 256));
  const double sky_depth = 2.0 * m.cfg.max_range;
  for (int r = 0; r < H; ++r) {
    double d = std::min(m.row_depth[r], sky_depth);
    double fog = fx.fog_k > 0 ? 1.0 - std::exp(-fx.fog_k * d) : 0.0;
    const int a_row = static_cast<int>(std::lround((1.0 - fog) * 256));
    const int b_row[3] = {static_cast<int>(std::lround(kFog.b * fog * 256)),
                          static_cast<int>(std::lround(kFog.g * fog * 256)),
                          static_cast<int>(std::lround(kFog.r * fog * 256))};
    uint8_t* row = img.ptr<uint8_t>(r);
    const uint16_t* gain = m.night_gain.data() + static_cast<size_t>(r) * W;
    for (int u = 0; u < W; ++u) {
      const int g = fx.night ? gain[u] : uniform;
      const int A = (a_row * g) >> 8;
      for (int ch = 0; ch < 3; ++ch) {
        int val = (row[3 * u + ch] * A + ((b_row[ch] * g) >> 8)) >> 8;
        row[3 * u + ch] = static_cast<uint8_t>(val > 255 ? 255 : val);
      }
    }
  }
}

// Colour of an object primitive after weather: fog at camera depth, then light.
struct ObjectShade {
  double fog = 0;   // 0..1
  double gain = 1;  // brightness
  BGR apply(BGR c, bool emissive) const {
    BGR f = mix(c, kFog, fog);
    return emissive ? f : scale(f, gain);
  }
};

ObjectShade object_shade(const View& v, const WeatherFx& fx, const Vec2& world, double depth) {
  ObjectShade s;
  if (fx.fog_k > 0) s.fog = 1.0 - std::exp(-fx.fog_k * std::max(depth, 0.0));
  if (fx.night) {
    Vec2 e = v.ego.to_local(world);
    s.gain = kNightGround + (1.0 - kNightGround) * 0.95 * headlight(e.x(), e.y());
  } else {
    s.gain = fx.gain;
  }
  return s;
}

const Vec2 kLightDir = Vec2(0.55, 0.835);  // world-fixed sun direction (unit, horizontal)

// A vertical prism over a convex footprint (CCW), from z0 to z1.
void draw_prism(cv::Mat& img, const View& v, const Vec2* foot, int n, double z0, double z1, BGR col,
                const ObjectShade& shade, bool emissive) {
  P3 bot[8], top[8];
  for (int i = 0; i < n; ++i) {
    bot[i] = v.cam(foot[i].x(), foot[i].y(), z0);
    top[i] = v.cam(foot[i].x(), foot[i].y(), z1);
  }
  for (int i = 0; i < n; ++i) {
    const Vec2& a = foot[i];
    const Vec2& b = foot[(i + 1) % n];
    Vec2 e = b - a;
    Vec2 normal(e.y(), -e.x());  // outward for a CCW footprint
    if ((a.x() - v.X) * normal.x() + (a.y() - v.Y) * normal.y() >= 0) continue;  // back face
    double nn = normal.norm();
    double lambert = nn > 0 ? std::max(0.0, normal.dot(kLightDir) / nn) : 0.0;
    P3 q[16] = {bot[i], bot[(i + 1) % n], top[(i + 1) % n], top[i]};
    double k = emissive ? 0.9 + 0.1 * lambert : 0.62 + 0.38 * lambert;  // lamps: barely shaded
    fill_poly(img, v, q, 4, shade.apply(scale(col, k), emissive));
  }
  if (v.h > z1) {
    P3 q[16];
    for (int i = 0; i < n; ++i) q[i] = top[i];
    fill_poly(img, v, q, n, shade.apply(scale(col, 1.08), emissive));
  } else if (v.h < z0) {
    P3 q[16];
    for (int i = 0; i < n; ++i) q[i] = bot[n - 1 - i];
    fill_poly(img, v, q, n, shade.apply(scale(col, emissive ? 0.8 : 0.5), emissive));
  }
}

void box_footprint(const OrientedBox& b, Vec2* out) {
  Vec2 f = heading_vec(b.yaw) * b.half_length;
  Vec2 l = Vec2(-std::sin(b.yaw), std::cos(b.yaw)) * b.half_width;
  out[0] = b.center + f + l;
  out[1] = b.center - f + l;
  out[2] = b.center - f - l;
  out[3] = b.center + f - l;
}

enum class ObjType : uint8_t { Actor, Light, Stop };
struct Obj {
  double dist;
  ObjType type;
  int idx;
};

constexpr double kPoleTop = 2.4, kHeadBottom = 2.4, kHeadTop = 3.3, kHeadHalf = 0.22;
constexpr double kSignHeight = 2.25, kSignRadius = 0.4;

void draw_pole(cv::Mat& img, const View& v, const Vec2& p, double top, const ObjectShade& shade) {
  draw_segment(img, v, v.cam(p.x(), p.y(), 0.0), v.cam(p.x(), p.y(), top),
               shade.apply(kPole, false), 0.12, 6);
}

void draw_light(cv::Mat& img, const View& v, const TrafficLightState& l, const WeatherFx& fx) {
  P3 c = v.cam(l.location.x(), l.location.y(), kHeadTop / 2);
  ObjectShade shade = object_shade(v, fx, l.location, c.z);
  draw_pole(img, v, l.location, kPoleTop, shade);
  OrientedBox head{l.location, 0.0, kHeadHalf, kHeadHalf};
  if (!l.stop_lines.empty()) {
    Vec2 fw = l.stop_lines.front().forward;
    head.yaw = std::atan2(fw.y(), fw.x());
  }
  Vec2 foot[4];
  box_footprint(head, foot);
  draw_prism(img, v, foot, 4, kHeadBottom, kHeadTop, signal_color(l.color), shade,
             l.color != SignalColor::Off);
}

void draw_stop_sign(cv::Mat& img, const View& v, const StopSign& s, const WeatherFx& fx) {
  P3 c = v.cam(s.location.x(), s.location.y(), kSignHeight);
  ObjectShade shade = object_shade(v, fx, s.location, c.z);
  draw_pole(img, v, s.location, kSignHeight, shade);
  if (c.z < v.zn + kSignRadius) return;
  // A billboard octagon facing the camera.
  P3 q[16];
  for (int i = 0; i < 8; ++i) {
    double a = (i + 0.5) * kPi / 4;
    q[i] = {c.x + kSignRadius * std::cos(a), c.y + kSignRadius * std::sin(a), c.z};
  }
  fill_poly(img, v, q, 8, shade.apply(kStopRed, false));
}

void draw_actor(cv::Mat& img, const View& v, const ActorState& a, const WeatherFx& fx) {
  OrientedBox b = drawn_box(a);
  double hgt = actor_height(a.kind);
  P3 c = v.cam(b.center.x(), b.center.y(), hgt / 2);
  ObjectShade shade = object_shade(v, fx, b.center, c.z);
  Vec2 foot[4];
  box_footprint(b, foot);
  draw_prism(img, v, foot, 4, 0.0, hgt, actor_color(a), shade, false);
}

void rain_pass(cv::Mat& img, const WeatherFx& fx, double time) {
  // Lower contrast toward a dull grey, then streaks and speckle noise.
  const double c = 0.18 + 0.22 * fx.rain;
  uint8_t lut[256];
  for (int i = 0; i < 256; ++i) lut[i] = clamp8(i * (1.0 - c) + 118.0 * c);
  const size_t n = img.total() * img.channels();
  uint8_t* d = img.data;
  for (size_t i = 0; i < n; ++i) d[i] = lut[d[i]];
  Rng rng(seed_from_time(time));
  const int W = img.cols, H = img.rows;
  const int streaks = static_cast<int>((W * H / 800.0) * fx.rain) + 4;
  const BGR sc_col{198, 196, 192};
  for (int i = 0; i < streaks; ++i) {
    int x = rng.below(W), y = rng.below(H);
    int len = 4 + rng.below(std::max(2, H / 12));
    int dx = static_cast<int>(std::lround(len * 0.22));
    cv::line(img, {x, y}, {x + dx, y + len}, sc(sc_col), 1, cv::LINE_8);
  }
  const int speckles = static_cast<int>(W * H * 0.01 * fx.rain);
  for (int i = 0; i < speckles; ++i) {
    int x = rng.below(W), y = rng.below(H);
    int delta = rng.below(41) - 20;
    uint8_t* p = img.ptr<uint8_t>(y) + 3 * x;
    for (int ch = 0; ch < 3; ++ch) p[ch] = static_cast<uint8_t>(std::clamp(p[ch] + delta, 0, 255));
  }
}

}  // namespace

void SensorRenderer::render_camera(const PrivilegedSnapshot& s, const CameraConfig& cam,
                                   Image* out) const {
  std::unique_ptr<CameraModel> tmp;
  const CameraModel* m = nullptr;
  if (front_ && same_camera(cam, front_->cfg)) m = front_.get();
  else if (rear_ && same_camera(cam, rear_->cfg)) m = rear_.get();
  else {
    tmp = std::make_unique<CameraModel>(cam);
    m = tmp.get();
  }
  const int W = m->background.cols, H = m->background.rows;
  out->width = W;
  out->height = H;
  out->channels = 3;
  out->data.resize(static_cast<size_t>(W) * H * 3);
  cv::Mat img(H, W, CV_8UC3, out->data.data());
  std::memcpy(out->data.data(), m->background.data, out->data.size());

  const View v = make_view(*m, s.ego);
  const WeatherFx fx = weather_fx(s.weather);

  // Ground: lanes, markings, stop lines of signalised approaches.
  if (road_) draw_ground(img, v, *road_);
  for (const auto& l : s.lights) {
    for (const auto& sl : l.stop_lines) {
      Vec2 d = sl.point - Vec2(v.X, v.Y);
      if (d.squaredNorm() > v.range * v.range) continue;
      Vec2 left(-sl.forward.y(), sl.forward.x());
      Vec2 a = sl.point + left * (sl.lane_width / 2), b = sl.point - left * (sl.lane_width / 2);
      draw_segment(img, v, v.cam(a.x(), a.y(), 0.0), v.cam(b.x(), b.y(), 0.0), kWhite, 0.4, 4);
    }
  }
  if (fx.any_ground_pass()) ground_pass(img, *m, fx);

  // Objects, far to near.
  Obj objs_small[128];
  std::vector<Obj> objs_big;
  Obj* objs = objs_small;
  const size_t total = s.actors.size() + s.lights.size() + s.stop_signs.size();
  if (total > 128) {
    objs_big.resize(total);
    objs = objs_big.data();
  }
  int nobj = 0;
  auto consider = [&](const Vec2& p, double radius, double zmid, ObjType t, int idx) {
    double dx = p.x() - v.X, dy = p.y() - v.Y;
    double d2 = dx * dx + dy * dy;
    double lim = v.range + radius;
    if (d2 > lim * lim) return;
    if (!v.sphere_visible(v.cam(p.x(), p.y(), zmid), radius)) return;
    objs[nobj++] = {std::sqrt(d2), t, idx};
  };
  for (size_t i = 0; i < s.actors.size(); ++i) {
    const auto& a = s.actors[i];
    OrientedBox b = drawn_box(a);
    double h = actor_height(a.kind);
    double r = std::sqrt(b.half_length * b.half_length + b.half_width * b.half_width + h * h / 4);
    consider(b.center, r, h / 2, ObjType::Actor, int(i));
  }
  for (size_t i = 0; i < s.lights.size(); ++i)
    consider(s.lights[i].location, kHeadTop / 2 + 0.3, kHeadTop / 2, ObjType::Light, int(i));
  for (size_t i = 0; i < s.stop_signs.size(); ++i)
    consider(s.stop_signs[i].location, kSignHeight / 2 + kSignRadius + 0.1, kSignHeight / 2,
             ObjType::Stop, int(i));
  std::sort(objs, objs + nobj, [](const Obj& a, const Obj& b) {
    if (a.dist != b.dist) return a.dist > b.dist;
    if (a.type != b.type) return a.type < b.type;
    return a.idx < b.idx;
  });
  for (int i = 0; i < nobj; ++i) {
    const Obj& o = objs[i];
    switch (o.type) {
      case ObjType::Actor: draw_actor(img, v, s.actors[o.idx], fx); break;
      case ObjType::Light: draw_light(img, v, s.lights[o.idx], fx); break;
      case ObjType::Stop: draw_stop_sign(img, v, s.stop_signs[o.idx], fx); break;
    }
  }

  if (fx.rain > 0) rain_pass(img, fx, s.time);
}

// ---------------------------------------------------------------------------------------------
// Bird's-eye view.

Vec2 SensorRenderer::bev_pixel(const Vec2& p) const {
  const int S = std::max(cfg_.bev_size, 1);
  double ego_row = std::min(cfg_.bev_range * cfg_.bev_ppm, double(S - 1));
  return Vec2(S / 2.0 - p.y() * cfg_.bev_ppm, ego_row - p.x() * cfg_.bev_ppm);
}

void SensorRenderer::render_bev(const PrivilegedSnapshot& s, Image* out,
                                const std::vector<Vec2>* plan) const {
  const int S = std::max(cfg_.bev_size, 1);
  out->width = out->height = S;
  out->channels = 3;
  out->data.resize(static_cast<size_t>(S) * S * 3);
  cv::Mat img(S, S, CV_8UC3, out->data.data());
  img.setTo(sc(kBevBackground));
  const Pose2 ego = s.ego.pose();
  const double ppm = cfg_.bev_ppm;
  auto to_px = [&](const Vec2& world) {
    Vec2 q = bev_pixel(ego.to_local(world));
    return cv::Point(static_cast<int>(std::lrint(q.x() * kShiftScale)),
                     static_cast<int>(std::lrint(q.y() * kShiftScale)));
  };
  auto ego_px = [&](const Vec2& local) {
    Vec2 q = bev_pixel(local);
    return cv::Point(static_cast<int>(std::lrint(q.x() * kShiftScale)),
                     static_cast<int>(std::lrint(q.y() * kShiftScale)));
  };
  // Farthest visible ground from the ego: the raster's far corner.
  Vec2 ego_pix = bev_pixel(Vec2::Zero());
  double reach = std::hypot(std::max(ego_pix.x(), S - ego_pix.x()), std::max(ego_pix.y(), S - ego_pix.y())) / ppm;

  if (road_) {
    const Road& road = *road_;
    std::vector<int> cells;
    road.for_cells_near(ego.p, reach, [&](int id) { cells.push_back(id); });
    const int nc = road.ncells();
    for (int layer = 0; layer < Road::kLayers; ++layer) {
      for (int id : cells) {
        for (uint32_t j = road.start[layer * nc + id]; j < road.start[layer * nc + id + 1]; ++j) {
          const Road::Prim& p = road.prims[j];
          if ((p.c - ego.p).norm() > reach + p.r) continue;
          cv::Point ip[4];
          for (int k = 0; k < p.n; ++k) ip[k] = to_px(p.p[k]);
          if (p.n == 2) cv::line(img, ip[0], ip[1], sc(p.col), 1, cv::LINE_8, kShift);
          else cv::fillConvexPoly(img, ip, p.n, sc(p.col), cv::LINE_8, kShift);
        }
      }
    }
  }
  auto visible = [&](const Vec2& w, double r) { return (w - ego.p).norm() <= reach + r; };
  // Traffic lights: coloured dots at their stop lines; stop signs: red octagons.
  for (const auto& l : s.lights) {
    for (const auto& sl : l.stop_lines) {
      if (!visible(sl.point, 2)) continue;
      cv::circle(img, to_px(sl.point), static_cast<int>(std::max(3.0, 0.8 * ppm) * kShiftScale),
                 sc(signal_color(l.color)), cv::FILLED, cv::LINE_8, kShift);
    }
  }
  for (const auto& st : s.stop_signs) {
    if (!visible(st.location, 2)) continue;
    cv::Point ip[8];
    Vec2 q = bev_pixel(ego.to_local(st.location));
    double r = std::max(3.0, 0.7 * ppm);
    for (int i = 0; i < 8; ++i) {
      double a = (i + 0.5) * kPi / 4;
      ip[i] = cv::Point(static_cast<int>(std::lrint((q.x() + r * std::cos(a)) * kShiftScale)),
                        static_cast<int>(std::lrint((q.y() + r * std::sin(a)) * kShiftScale)));
    }
    cv::fillConvexPoly(img, ip, 8, sc(kStopRed), cv::LINE_8, kShift);
  }
  // Actors: future boxes as outlines, then the box and a heading tick.
  for (const auto& a : s.actors) {
    if (!visible(a.box.center, 10 + a.box.half_length)) continue;
    BGR col = actor_color(a);
    BGR faint = mix(col, kBevBackground, 0.45);
    for (const auto& fb : a.future) {
      Vec2 c[4];
      box_footprint(fb, c);
      cv::Point ip[4];
      for (int k = 0; k < 4; ++k) ip[k] = to_px(c[k]);
      cv::polylines(img, std::vector<std::vector<cv::Point>>{{ip, ip + 4}}, true, sc(faint), 1,
                    cv::LINE_8, kShift);
    }
  }
  for (const auto& a : s.actors) {
    if (!visible(a.box.center, a.box.half_length + 1)) continue;
    Vec2 c[4];
    box_footprint(a.box, c);
    cv::Point ip[4];
    for (int k = 0; k < 4; ++k) ip[k] = to_px(c[k]);
    cv::fillConvexPoly(img, ip, 4, sc(actor_color(a)), cv::LINE_8, kShift);
    // Heading tick: from the front edge outwards, so the box centre keeps the class colour.
    Vec2 fwd = heading_vec(a.box.yaw);
    Vec2 root = a.box.center + fwd * a.box.half_length;
    cv::line(img, to_px(root), to_px(root + fwd * std::max(1.0, 4.0 / ppm)), sc(kWhite), 1,
             cv::LINE_8, kShift);
  }
  // The ego.
  {
    Vec2 c[4];
    OrientedBox eb{Vec2::Zero(), 0.0, s.ego.half_length, s.ego.half_width};
    box_footprint(eb, c);
    cv::Point ip[4];
    for (int k = 0; k < 4; ++k) ip[k] = ego_px(c[k]);
    cv::fillConvexPoly(img, ip, 4, sc(kEgo), cv::LINE_8, kShift);
    cv::line(img, ego_px(Vec2(s.ego.half_length, 0)),
             ego_px(Vec2(s.ego.half_length + std::max(1.0, 4.0 / ppm), 0)), sc(kWhite), 1,
             cv::LINE_8, kShift);
  }
  if (plan) {
    for (const auto& p : *plan)
      cv::circle(img, ego_px(p), static_cast<int>(2 * kShiftScale), sc(kPlan), cv::FILLED,
                 cv::LINE_8, kShift);
  }
}

// ---------------------------------------------------------------------------------------------

Status SensorRenderer::write_png(const Image& img, const std::string& path) {
  if (img.width <= 0 || img.height <= 0 ||
      img.data.size() != static_cast<size_t>(img.width) * img.height * img.channels)
    return Status::error("write_png: image is empty or its data does not match " +
                         std::to_string(img.width) + "x" + std::to_string(img.height) + "x" +
                         std::to_string(img.channels));
  int type;
  switch (img.channels) {
    case 1: type = CV_8UC1; break;
    case 3: type = CV_8UC3; break;
    case 4: type = CV_8UC4; break;
    default:
      return Status::error("write_png: unsupported channel count " + std::to_string(img.channels));
  }
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::path p(path);
  if (p.has_parent_path() && !fs::is_directory(p.parent_path(), ec))
    return Status::error("write_png: directory does not exist: " + p.parent_path().string());
  std::vector<uint8_t> buf;
  try {
    cv::Mat m(img.height, img.width, type, const_cast<uint8_t*>(img.data.data()));
    if (!cv::imencode(".png", m, buf)) return Status::error("write_png: PNG encoding failed");
  } catch (const cv::Exception& e) {
    std::string msg = e.what();
    std::replace(msg.begin(), msg.end(), '\n', ' ');
    return Status::error("write_png: " + msg);
  }
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) return Status::error("write_png: cannot open " + path + ": " + std::strerror(errno));
  f.write(reinterpret_cast<const char*>(buf.data()), static_cast<std::streamsize>(buf.size()));
  f.close();
  if (!f) return Status::error("write_png: cannot write " + path + ": " + std::strerror(errno));
  return Status::ok();
}

}  // namespace cvla
