#include "engine/dataset/frame_table.h"

#include <fmt/format.h>

#include <cmath>

namespace cvla::dataset::detail {

using h5::Layout;
using h5::Shape;

namespace {

const Layout kImageLayout{1, 4};  // one frame per chunk: random reads decompress one image
const Layout kDefault{0, 4};

Status bad(const std::string& path, const std::string& what) { return Status::error(path + ": " + what); }

uint8_t light_code(criticdrive::LightColor c) {
  switch (c) {
    case criticdrive::LightColor::None: return 0;
    case criticdrive::LightColor::Red: return 1;
    case criticdrive::LightColor::Yellow: return 2;
    case criticdrive::LightColor::Green: return 3;
  }
  return 0;
}

criticdrive::LightColor light_of(uint8_t c) {
  switch (c) {
    case 1: return criticdrive::LightColor::Red;
    case 2: return criticdrive::LightColor::Yellow;
    case 3: return criticdrive::LightColor::Green;
    default: return criticdrive::LightColor::None;
  }
}

uint8_t class_code(criticdrive::ActorClass c) {
  switch (c) {
    case criticdrive::ActorClass::Vehicle: return 0;
    case criticdrive::ActorClass::Pedestrian: return 1;
    case criticdrive::ActorClass::Bicycle: return 2;
    case criticdrive::ActorClass::Static: return 3;
  }
  return 0;
}

}  // namespace

void plan_from_floats(const float* route, const float* speed, Plan* out) {
  for (int i = 0; i < kRoutePoints; ++i) out->route[i] = Vec2(route[2 * i], route[2 * i + 1]);
  for (int i = 0; i < kSpeedPoints; ++i) out->speed[i] = Vec2(speed[2 * i], speed[2 * i + 1]);
}

void plan_to_floats(const Plan& p, float* route, float* speed) {
  for (int i = 0; i < kRoutePoints; ++i) {
    route[2 * i] = static_cast<float>(p.route[i].x());
    route[2 * i + 1] = static_cast<float>(p.route[i].y());
  }
  for (int i = 0; i < kSpeedPoints; ++i) {
    speed[2 * i] = static_cast<float>(p.speed[i].x());
    speed[2 * i + 1] = static_cast<float>(p.speed[i].y());
  }
}

Status create_frame_columns(hid_t f, hid_t a, int height, int width, const std::string& path) {
  const hsize_t H = height, W = width;
  Status st;
  auto c = [&](Status s) {
    if (st && !s) st = s;
  };
  c(h5::create<int32_t>(f, "step", {}, kDefault, path));
  c(h5::create<double>(f, "time", {}, kDefault, path));
  c(h5::create<uint8_t>(f, "image", {H, W, 3}, kImageLayout, path));
  c(h5::create<float>(f, "speed", {}, kDefault, path));
  c(h5::create<float>(f, "target_points", {kTargetPoints, 2}, kDefault, path));
  c(h5::create<float>(f, "expert_route", {kRoutePoints, 2}, kDefault, path));
  c(h5::create<float>(f, "expert_speed", {kSpeedPoints, 2}, kDefault, path));
  c(h5::create<float>(f, "ego_speed", {}, kDefault, path));
  c(h5::create<float>(f, "ego_half_size", {2}, kDefault, path));
  c(h5::create<float>(f, "wheelbase", {}, kDefault, path));
  c(h5::create<float>(f, "speed_limit", {}, kDefault, path));
  c(h5::create<uint8_t>(f, "traffic_light", {}, kDefault, path));
  c(h5::create<uint8_t>(f, "stop_sign", {}, kDefault, path));
  c(h5::create<double>(f, "weather", {kWeatherColumns}, kDefault, path));
  c(h5::create<int32_t>(f, "weather_preset", {}, kDefault, path));
  c(h5::create<double>(f, "ego_pose", {3}, kDefault, path));
  c(h5::create<float>(f, "control", {3}, kDefault, path));
  c(h5::create<float>(f, "recovery", {}, kDefault, path));
  c(h5::create<int64_t>(f, "actor_first", {}, kDefault, path));
  c(h5::create<int32_t>(f, "actor_count", {}, kDefault, path));
  c(h5::create_strings(a, "id", kDefault, path));
  c(h5::create<uint8_t>(a, "class", {}, kDefault, path));
  c(h5::create<uint8_t>(a, "dynamic", {}, kDefault, path));
  c(h5::create<float>(a, "half_size", {2}, kDefault, path));
  c(h5::create<float>(a, "now", {3}, kDefault, path));
  c(h5::create<float>(a, "future", {kSpeedPoints, 3}, kDefault, path));
  if (!st) return st;
  c(h5::set_attr(f, "weather_columns", std::string("cloudiness,precipitation,puddles,wetness,wind,sun_altitude,fog_density"), path));
  c(h5::set_attr(f, "traffic_light_codes", std::string("0 none, 1 red, 2 yellow, 3 green"), path));
  c(h5::set_attr(a, "class_codes", std::string("0 vehicle, 1 pedestrian, 2 bicycle, 3 static"), path));
  return st;
}

Status append_frames(hid_t f, hid_t a, const std::vector<FrameRecord>& fr, int64_t actor_base, int height, int width,
                     const std::string& path) {
  const size_t n = fr.size();
  if (n == 0) return Status::ok();
  const size_t img = static_cast<size_t>(height) * width * 3;
  std::vector<int32_t> step(n), preset(n), acount(n);
  std::vector<double> time(n), weather(n * kWeatherColumns), pose(n * 3);
  std::vector<uint8_t> image(n * img), light(n), stop(n);
  std::vector<float> speed(n), targets(n * kTargetPoints * 2), eroute(n * kRoutePoints * 2),
      espeed(n * kSpeedPoints * 2), ego_speed(n), half(n * 2), wb(n), limit(n), control(n * 3), recovery(n);
  std::vector<int64_t> afirst(n);
  std::vector<std::string> aid;
  std::vector<uint8_t> acls, adyn;
  std::vector<float> ahalf, anow, afut;
  int64_t arow = actor_base;
  for (size_t i = 0; i < n; ++i) {
    const FrameRecord& r = fr[i];
    if (r.image.width != width || r.image.height != height || r.image.channels != 3 ||
        r.image.data.size() != img)
      return bad(path, fmt::format("frame {} (step {}): image {}x{}x{} (expected {}x{}x3)", i, r.step, r.image.height,
                                   r.image.width, r.image.channels, height, width));
    if (static_cast<int>(r.target_points.size()) != kTargetPoints)
      return bad(path, fmt::format("frame {} (step {}): {} target points (expected {})", i, r.step,
                                   r.target_points.size(), kTargetPoints));
    step[i] = r.step;
    time[i] = r.time;
    std::copy(r.image.data.begin(), r.image.data.end(), image.begin() + i * img);
    speed[i] = static_cast<float>(r.speed);
    for (int k = 0; k < kTargetPoints; ++k) {
      targets[i * 8 + 2 * k] = static_cast<float>(r.target_points[k].x());
      targets[i * 8 + 2 * k + 1] = static_cast<float>(r.target_points[k].y());
    }
    plan_to_floats(r.scene.expert, &eroute[i * kRoutePoints * 2], &espeed[i * kSpeedPoints * 2]);
    ego_speed[i] = static_cast<float>(r.scene.ego_speed);
    half[2 * i] = static_cast<float>(r.scene.ego_half_length);
    half[2 * i + 1] = static_cast<float>(r.scene.ego_half_width);
    wb[i] = static_cast<float>(r.scene.wheelbase);
    limit[i] = static_cast<float>(r.scene.speed_limit);
    light[i] = light_code(r.scene.traffic_light);
    stop[i] = r.scene.stop_sign ? 1 : 0;
    const Weather& w = r.scene.weather;
    double wv[kWeatherColumns] = {w.cloudiness, w.precipitation, w.puddles, w.wetness, w.wind, w.sun_altitude,
                                  w.fog_density};
    std::copy(wv, wv + kWeatherColumns, weather.begin() + i * kWeatherColumns);
    preset[i] = w.preset;
    pose[3 * i] = r.ego_pose.p.x();
    pose[3 * i + 1] = r.ego_pose.p.y();
    pose[3 * i + 2] = r.ego_pose.yaw;
    control[3 * i] = static_cast<float>(r.control.steer);
    control[3 * i + 1] = static_cast<float>(r.control.throttle);
    control[3 * i + 2] = static_cast<float>(r.control.brake);
    recovery[i] = static_cast<float>(r.recovery);
    afirst[i] = arow;
    acount[i] = static_cast<int32_t>(r.scene.actors.size());
    for (const auto& ac : r.scene.actors) {
      aid.push_back(ac.id);
      acls.push_back(class_code(ac.cls));
      adyn.push_back(ac.dynamic ? 1 : 0);
      ahalf.push_back(static_cast<float>(ac.half_length));
      ahalf.push_back(static_cast<float>(ac.half_width));
      anow.push_back(static_cast<float>(ac.now.p.x()));
      anow.push_back(static_cast<float>(ac.now.p.y()));
      anow.push_back(static_cast<float>(ac.now.yaw));
      for (const auto& p : ac.future) {
        afut.push_back(static_cast<float>(p.p.x()));
        afut.push_back(static_cast<float>(p.p.y()));
        afut.push_back(static_cast<float>(p.yaw));
      }
      ++arow;
    }
  }
  Status st;
  auto c = [&](Status s) {
    if (st && !s) st = s;
  };
  c(h5::append(f, "step", step.data(), n, path));
  c(h5::append(f, "time", time.data(), n, path));
  c(h5::append(f, "image", image.data(), n, path));
  c(h5::append(f, "speed", speed.data(), n, path));
  c(h5::append(f, "target_points", targets.data(), n, path));
  c(h5::append(f, "expert_route", eroute.data(), n, path));
  c(h5::append(f, "expert_speed", espeed.data(), n, path));
  c(h5::append(f, "ego_speed", ego_speed.data(), n, path));
  c(h5::append(f, "ego_half_size", half.data(), n, path));
  c(h5::append(f, "wheelbase", wb.data(), n, path));
  c(h5::append(f, "speed_limit", limit.data(), n, path));
  c(h5::append(f, "traffic_light", light.data(), n, path));
  c(h5::append(f, "stop_sign", stop.data(), n, path));
  c(h5::append(f, "weather", weather.data(), n, path));
  c(h5::append(f, "weather_preset", preset.data(), n, path));
  c(h5::append(f, "ego_pose", pose.data(), n, path));
  c(h5::append(f, "control", control.data(), n, path));
  c(h5::append(f, "recovery", recovery.data(), n, path));
  c(h5::append(f, "actor_first", afirst.data(), n, path));
  c(h5::append(f, "actor_count", acount.data(), n, path));
  const size_t m = aid.size();
  c(h5::append_strings(a, "id", aid, path));
  c(h5::append(a, "class", acls.data(), m, path));
  c(h5::append(a, "dynamic", adyn.data(), m, path));
  c(h5::append(a, "half_size", ahalf.data(), m, path));
  c(h5::append(a, "now", anow.data(), m, path));
  c(h5::append(a, "future", afut.data(), m, path));
  return st;
}

Status FrameTable::open(hid_t f, hid_t a, int64_t rows, int height, int width, const std::string& path) {
  path_ = path;
  rows_ = rows;
  height_ = height;
  width_ = width;
  const hsize_t H = height, W = width;
  Status st;
  auto col = [&](auto tag, hid_t loc, const char* name, const Shape& row, h5::Column* out, int64_t expect) {
    using T = decltype(tag);
    if (!st) return;
    auto c = h5::open_column<T>(loc, name, row, path);
    if (!c) {
      st = c.status();
      return;
    }
    if (expect >= 0 && c->rows != static_cast<hsize_t>(expect)) {
      st = bad(path, fmt::format("{}: shape {} (expected {})", c->name, h5::shape_text(c->rows, c->row),
                                 h5::shape_text(expect, row)));
      return;
    }
    *out = std::move(c).value();
  };
  col(int32_t{}, f, "step", {}, &step_, rows);
  col(double{}, f, "time", {}, &time_, rows);
  col(uint8_t{}, f, "image", {H, W, 3}, &image_, rows);
  col(float{}, f, "speed", {}, &speed_, rows);
  col(float{}, f, "target_points", {kTargetPoints, 2}, &targets_, rows);
  col(float{}, f, "expert_route", {kRoutePoints, 2}, &eroute_, rows);
  col(float{}, f, "expert_speed", {kSpeedPoints, 2}, &espeed_, rows);
  col(float{}, f, "ego_speed", {}, &ego_speed_, rows);
  col(float{}, f, "ego_half_size", {2}, &ego_half_, rows);
  col(float{}, f, "wheelbase", {}, &wheelbase_, rows);
  col(float{}, f, "speed_limit", {}, &limit_, rows);
  col(uint8_t{}, f, "traffic_light", {}, &light_, rows);
  col(uint8_t{}, f, "stop_sign", {}, &stop_, rows);
  col(double{}, f, "weather", {kWeatherColumns}, &weather_, rows);
  col(int32_t{}, f, "weather_preset", {}, &preset_, rows);
  col(double{}, f, "ego_pose", {3}, &pose_, rows);
  col(float{}, f, "control", {3}, &control_, rows);
  col(float{}, f, "recovery", {}, &recovery_, rows);
  col(int64_t{}, f, "actor_first", {}, &afirst_, rows);
  col(int32_t{}, f, "actor_count", {}, &acount_, rows);
  col(uint8_t{}, a, "class", {}, &aclass_, -1);
  if (!st) return st;
  actor_rows_ = static_cast<int64_t>(aclass_.rows);
  col(uint8_t{}, a, "dynamic", {}, &adyn_, actor_rows_);
  col(float{}, a, "half_size", {2}, &ahalf_, actor_rows_);
  col(float{}, a, "now", {3}, &anow_, actor_rows_);
  col(float{}, a, "future", {kSpeedPoints, 3}, &afuture_, actor_rows_);
  if (!st) return st;
  auto ids = h5::open_strings(a, "id", path);
  if (!ids) return ids.status();
  if (ids->rows != static_cast<hsize_t>(actor_rows_))
    return bad(path, fmt::format("{}: {} rows (expected {})", ids->name, ids->rows, actor_rows_));
  aid_ = std::move(ids).value();
  return Status::ok();
}

Status FrameTable::read_image(int64_t i, Image* out) const {
  std::vector<uint8_t> buf;
  if (Status st = h5::read_rows<uint8_t>(image_, i, 1, &buf, path_); !st) return st;
  out->width = width_;
  out->height = height_;
  out->channels = 3;
  out->data = std::move(buf);
  return Status::ok();
}

Status FrameTable::read_light(Light* out) const {
  Status st;
  auto c = [&](Status s) {
    if (st && !s) st = s;
  };
  c(h5::read_rows(step_, 0, rows_, &out->step, path_));
  c(h5::read_rows(speed_, 0, rows_, &out->speed, path_));
  c(h5::read_rows(targets_, 0, rows_, &out->target_points, path_));
  c(h5::read_rows(eroute_, 0, rows_, &out->expert_route, path_));
  c(h5::read_rows(espeed_, 0, rows_, &out->expert_speed, path_));
  return st;
}

Status FrameTable::read(int64_t first, int64_t count, std::vector<FrameRecord>* out) const {
  out->clear();
  if (count <= 0) return Status::ok();
  std::vector<int32_t> step, preset, acount;
  std::vector<double> time, weather, pose;
  std::vector<uint8_t> image, light, stop;
  std::vector<float> speed, targets, eroute, espeed, ego_speed, half, wb, limit, control, recovery;
  std::vector<int64_t> afirst;
  Status st;
  auto c = [&](Status s) {
    if (st && !s) st = s;
  };
  c(h5::read_rows(step_, first, count, &step, path_));
  c(h5::read_rows(time_, first, count, &time, path_));
  c(h5::read_rows(image_, first, count, &image, path_));
  c(h5::read_rows(speed_, first, count, &speed, path_));
  c(h5::read_rows(targets_, first, count, &targets, path_));
  c(h5::read_rows(eroute_, first, count, &eroute, path_));
  c(h5::read_rows(espeed_, first, count, &espeed, path_));
  c(h5::read_rows(ego_speed_, first, count, &ego_speed, path_));
  c(h5::read_rows(ego_half_, first, count, &half, path_));
  c(h5::read_rows(wheelbase_, first, count, &wb, path_));
  c(h5::read_rows(limit_, first, count, &limit, path_));
  c(h5::read_rows(light_, first, count, &light, path_));
  c(h5::read_rows(stop_, first, count, &stop, path_));
  c(h5::read_rows(weather_, first, count, &weather, path_));
  c(h5::read_rows(preset_, first, count, &preset, path_));
  c(h5::read_rows(pose_, first, count, &pose, path_));
  c(h5::read_rows(control_, first, count, &control, path_));
  c(h5::read_rows(recovery_, first, count, &recovery, path_));
  c(h5::read_rows(afirst_, first, count, &afirst, path_));
  c(h5::read_rows(acount_, first, count, &acount, path_));
  if (!st) return st;
  // The actor rows of these frames: one contiguous range when frames were appended in order.
  int64_t lo = INT64_MAX, hi = 0;
  for (int64_t i = 0; i < count; ++i) {
    if (acount[i] < 0 || afirst[i] < 0 || afirst[i] + acount[i] > actor_rows_)
      return bad(path_, fmt::format("frame {}: actors {}+{} out of range ({} actor rows)", first + i, afirst[i],
                                    acount[i], actor_rows_));
    if (acount[i] > 0) lo = std::min(lo, afirst[i]), hi = std::max(hi, afirst[i] + acount[i]);
  }
  std::vector<std::string> aid;
  std::vector<uint8_t> acls, adyn;
  std::vector<float> ahalf, anow, afut;
  if (hi > lo) {
    c(h5::read_string_rows(aid_, lo, hi - lo, &aid, path_));
    c(h5::read_rows(aclass_, lo, hi - lo, &acls, path_));
    c(h5::read_rows(adyn_, lo, hi - lo, &adyn, path_));
    c(h5::read_rows(ahalf_, lo, hi - lo, &ahalf, path_));
    c(h5::read_rows(anow_, lo, hi - lo, &anow, path_));
    c(h5::read_rows(afuture_, lo, hi - lo, &afut, path_));
    if (!st) return st;
  }
  const size_t img = static_cast<size_t>(height_) * width_ * 3;
  out->resize(count);
  for (int64_t i = 0; i < count; ++i) {
    FrameRecord& r = (*out)[i];
    r.step = step[i];
    r.time = time[i];
    r.image.width = width_;
    r.image.height = height_;
    r.image.channels = 3;
    r.image.data.assign(image.begin() + i * img, image.begin() + (i + 1) * img);
    r.speed = speed[i];
    r.target_points.clear();
    for (int k = 0; k < kTargetPoints; ++k) r.target_points.emplace_back(targets[i * 8 + 2 * k], targets[i * 8 + 2 * k + 1]);
    criticdrive::CriticInput& s = r.scene;
    plan_from_floats(&eroute[i * kRoutePoints * 2], &espeed[i * kSpeedPoints * 2], &s.expert);
    s.rough = s.expert;
    s.ego_speed = ego_speed[i];
    s.ego_half_length = half[2 * i];
    s.ego_half_width = half[2 * i + 1];
    s.wheelbase = wb[i];
    s.speed_limit = limit[i];
    if (light[i] > 3) return bad(path_, fmt::format("frame {}: traffic_light code {}", first + i, light[i]));
    s.traffic_light = light_of(light[i]);
    s.stop_sign = stop[i] != 0;
    const double* w = &weather[i * kWeatherColumns];
    s.weather.cloudiness = w[0];
    s.weather.precipitation = w[1];
    s.weather.puddles = w[2];
    s.weather.wetness = w[3];
    s.weather.wind = w[4];
    s.weather.sun_altitude = w[5];
    s.weather.fog_density = w[6];
    s.weather.preset = preset[i];
    s.lanes = nullptr;
    r.ego_pose.p = Vec2(pose[3 * i], pose[3 * i + 1]);
    r.ego_pose.yaw = pose[3 * i + 2];
    s.lane_pose = r.ego_pose;
    r.control.steer = control[3 * i];
    r.control.throttle = control[3 * i + 1];
    r.control.brake = control[3 * i + 2];
    r.recovery = recovery[i];
    s.actors.clear();
    s.actors.reserve(acount[i]);
    for (int32_t k = 0; k < acount[i]; ++k) {
      size_t j = static_cast<size_t>(afirst[i] + k - lo);
      criticdrive::CriticActor ac;
      ac.id = aid[j];
      if (acls[j] > 3) return bad(path_, fmt::format("actor row {}: class code {}", lo + j, acls[j]));
      ac.cls = static_cast<criticdrive::ActorClass>(acls[j]);
      ac.dynamic = adyn[j] != 0;
      ac.half_length = ahalf[2 * j];
      ac.half_width = ahalf[2 * j + 1];
      ac.now.p = Vec2(anow[3 * j], anow[3 * j + 1]);
      ac.now.yaw = anow[3 * j + 2];
      for (int t = 0; t < kSpeedPoints; ++t) {
        const float* p = &afut[(j * kSpeedPoints + t) * 3];
        ac.future[t].p = Vec2(p[0], p[1]);
        ac.future[t].yaw = p[2];
      }
      s.actors.push_back(std::move(ac));
    }
  }
  return Status::ok();
}

}  // namespace cvla::dataset::detail
