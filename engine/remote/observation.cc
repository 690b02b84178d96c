#include "engine/remote/observation.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

namespace cvla::remote {

namespace {

constexpr int kFracBits = 11;
constexpr int kOne = 1 << kFracBits;

struct Tap {
  int i0, i1, w1;  // sample = src[i0] * (kOne - w1) + src[i1] * w1
};

std::vector<Tap> taps(int src, int dst) {
  std::vector<Tap> t(dst);
  const double scale = static_cast<double>(src) / dst;
  for (int x = 0; x < dst; ++x) {
    double s = std::clamp((x + 0.5) * scale - 0.5, 0.0, static_cast<double>(src - 1));
    int i0 = static_cast<int>(std::floor(s));
    int i1 = std::min(i0 + 1, src - 1);
    t[x] = {i0, i1, static_cast<int>(std::lround((s - i0) * kOne))};
  }
  return t;
}

const Image* camera(const SensorFrame& f, const std::string& name) { return name == "front" ? &f.front : &f.rear; }

}  // namespace

void resize_bgr_to_rgb(const Image& src, int width, int height, std::vector<uint8_t>* out) {
  out->resize(static_cast<size_t>(width) * height * 3);
  uint8_t* o = out->data();
  const uint8_t* s = src.data.data();
  const size_t stride = static_cast<size_t>(src.width) * 3;
  if (src.width == width && src.height == height) {
    for (size_t i = 0, n = static_cast<size_t>(width) * height; i < n; ++i, o += 3, s += 3)
      o[0] = s[2], o[1] = s[1], o[2] = s[0];
    return;
  }
  const auto xs = taps(src.width, width), ys = taps(src.height, height);
  for (int y = 0; y < height; ++y) {
    const uint8_t* r0 = s + ys[y].i0 * stride;
    const uint8_t* r1 = s + ys[y].i1 * stride;
    const int wy1 = ys[y].w1, wy0 = kOne - wy1;
    for (int x = 0; x < width; ++x, o += 3) {
      const int a = xs[x].i0 * 3, b = xs[x].i1 * 3, wx1 = xs[x].w1, wx0 = kOne - wx1;
      for (int c = 0; c < 3; ++c) {
        const int top = r0[a + c] * wx0 + r0[b + c] * wx1;
        const int bot = r1[a + c] * wx0 + r1[b + c] * wx1;
        o[2 - c] = static_cast<uint8_t>((top * wy0 + bot * wy1 + (1 << (2 * kFracBits - 1))) >> (2 * kFracBits));
      }
    }
  }
}

Status encode_observation(const SensorFrame& f, int query, const ServerInfo& server, const EpisodeInfo& ep,
                          Writer* w, std::vector<uint8_t>* scratch) {
  for (const auto& name : server.cameras) {
    const Image* im = camera(f, name);
    if (im->empty())
      return Status::error(fmt::format("the server asks for camera '{}' but the frame has none ({})", name,
                                       name == "rear" ? "the rear camera is off: set sim.rear_camera" : "is sim.camera off?"));
    if (im->channels != 3 || im->width <= 0 || im->height <= 0 ||
        im->data.size() != static_cast<size_t>(im->width) * im->height * 3)
      return Status::error(fmt::format("camera '{}': not a 3-channel image", name));
  }
  const bool plan_now = query == 0 && ep.route && !ep.route->empty();
  const bool many = server.cameras.size() > 1;
  uint32_t n = 8 + (server.cameras.empty() ? 0 : 1) + (many ? 1 : 0) + (plan_now ? 1 : 0);
  w->clear();
  w->map(n);
  const std::vector<int64_t> hw3 = {server.height, server.width, 3};
  if (!server.cameras.empty()) {
    w->str("image");
    resize_bgr_to_rgb(*camera(f, server.cameras[0]), server.width, server.height, scratch);
    w->ndarray("|u1", hw3, scratch->data(), scratch->size());
  }
  if (many) {
    w->str("images");
    w->map(static_cast<uint32_t>(server.cameras.size()));
    for (const auto& name : server.cameras) {
      w->str(name);
      resize_bgr_to_rgb(*camera(f, name), server.width, server.height, scratch);
      w->ndarray("|u1", hw3, scratch->data(), scratch->size());
    }
  }
  w->str("speed");
  w->f64(f.speed);
  w->str("target_points");
  std::vector<float> tp;
  tp.reserve(f.target_points.size() * 2);
  for (const auto& p : f.target_points) tp.push_back(static_cast<float>(p.x())), tp.push_back(static_cast<float>(p.y()));
  w->ndarray("<f4", {static_cast<int64_t>(f.target_points.size()), 2}, tp.data(), tp.size() * sizeof(float));
  w->str("gnss");
  const double g[2] = {f.gnss.x(), f.gnss.y()};
  w->ndarray("<f8", {2}, g, sizeof g);
  w->str("compass");
  w->f64(f.compass);
  w->str("time");
  w->f64(f.time);
  w->str("step");
  w->i64(query);
  w->str("route");
  w->map(3);
  w->str("suite");
  w->str(ep.suite);
  w->str("index");
  w->i64(ep.route_index);
  w->str("scenario_type");
  w->str(ep.scenario_type);
  w->str("seed");
  w->u64(ep.seed);
  if (plan_now) {
    w->str("global_plan");
    std::vector<double> pts;
    pts.reserve(ep.route->size() * 2);
    for (const auto& p : ep.route->points()) pts.push_back(p.p.x()), pts.push_back(p.p.y());
    w->ndarray("<f8", {static_cast<int64_t>(ep.route->size()), 2}, pts.data(), pts.size() * sizeof(double));
  }
  return Status::ok();
}

namespace {

Status points(const msgpack::object& o, const char* field, int rows, Vec2* out) {
  auto t = as_tensor(o, field);
  if (!t) return t.status();
  if (t->shape.size() != 2 || t->shape[0] != rows || t->shape[1] != 2) {
    std::string got;
    for (auto d : t->shape) got += (got.empty() ? "" : ", ") + std::to_string(d);
    return Status::error(fmt::format("{}: expected shape [{}, 2], got [{}]", field, rows, got));
  }
  for (int i = 0; i < rows; ++i) {
    const double x = t->values[2 * i], y = t->values[2 * i + 1];
    if (!std::isfinite(x) || !std::isfinite(y))
      return Status::error(fmt::format("{}: point {} is not finite ({}, {})", field, i, x, y));
    out[i] = Vec2(x, y);
  }
  return Status::ok();
}

}  // namespace

Result<RemoteAction> decode_action(const msgpack::object& root, ActionKind expect) {
  if (root.type != msgpack::type::MAP)
    return Status::error(fmt::format("action: expected a msgpack map, got {}", type_name(root)));
  static const char* known[] = {"steer", "throttle", "brake", "route", "speed", "plan", "critique"};
  bool seen[7] = {};
  const msgpack::object* val[7] = {};
  for (uint32_t i = 0; i < root.via.map.size; ++i) {
    auto k = key_text(root.via.map.ptr[i].key, "action");
    if (!k) return k.status();
    int idx = -1;
    for (int j = 0; j < 7; ++j)
      if (*k == known[j]) idx = j;
    if (idx < 0)
      return Status::error(fmt::format("action: unknown key '{}' (expected steer, throttle, brake or route, speed; "
                                       "optional plan, critique)", *k));
    if (seen[idx]) return Status::error(fmt::format("action: key '{}' twice", *k));
    seen[idx] = true;
    val[idx] = &root.via.map.ptr[i].val;
  }
  const bool any_control = seen[0] || seen[1] || seen[2], any_plan = seen[3] || seen[4];
  if (any_control && any_plan)
    return Status::error("action: both control keys (steer/throttle/brake) and plan keys (route/speed); send one kind");
  if (!any_control && !any_plan)
    return Status::error("action: missing key 'steer' (or 'route'): no control and no plan in the action");
  if (any_control && expect == ActionKind::Plan)
    return Status::error("action: steer/throttle/brake, but the server's metadata announced action \"plan\"");
  if (any_plan && expect == ActionKind::Control)
    return Status::error("action: route/speed, but the server's metadata announced action \"control\"");
  RemoteAction a;
  if (any_control) {
    Control c;
    double* dst[3] = {&c.steer, &c.throttle, &c.brake};
    const double lo[3] = {-1, 0, 0};
    for (int j = 0; j < 3; ++j) {
      const std::string field = fmt::format("action.{}", known[j]);
      if (!seen[j]) return Status::error(fmt::format("action: missing key '{}'", known[j]));
      auto v = as_number(*val[j], field);
      if (!v) return v.status();
      if (!std::isfinite(*v)) return Status::error(fmt::format("{}: not finite ({})", field, *v));
      if (*v < lo[j] || *v > 1) return Status::error(fmt::format("{}: {} outside [{}, 1]", field, *v, lo[j]));
      *dst[j] = *v;
    }
    a.control = c;
  } else {
    if (!seen[3]) return Status::error("action: missing key 'route' (a plan needs route and speed)");
    if (!seen[4]) return Status::error("action: missing key 'speed' (a plan needs route and speed)");
    Plan p;
    if (Status s = points(*val[3], "action.route", kRoutePoints, p.route.data()); !s) return s;
    if (Status s = points(*val[4], "action.speed", kSpeedPoints, p.speed.data()); !s) return s;
    a.plan = p;
  }
  for (int j : {5, 6}) {
    if (!seen[j] || val[j]->type == msgpack::type::NIL) continue;
    auto t = as_text(*val[j], fmt::format("action.{}", known[j]));
    if (!t) return t.status();
    (j == 5 ? a.plan_text : a.critique) = *t;
  }
  return a;
}

}  // namespace cvla::remote
