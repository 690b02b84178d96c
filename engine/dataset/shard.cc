#include "engine/dataset/shard.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "core/version.h"
#include "engine/dataset/frame_table.h"
#include "engine/dataset/h5.h"

namespace cvla::dataset {

namespace {

Status bad(const std::string& path, const std::string& what) { return Status::error(path + ": " + what); }

uint8_t lane_kind_code(LaneKind k) {
  switch (k) {
    case LaneKind::Driving: return 0;
    case LaneKind::Sidewalk: return 1;
    case LaneKind::Parking: return 2;
    case LaneKind::Bike: return 3;
  }
  return 0;
}

Status fsync_path(const std::string& p, bool dir) {
  int fd = ::open(p.c_str(), dir ? O_RDONLY | O_DIRECTORY : O_RDONLY);
  if (fd < 0) return Status::error(fmt::format("{}: cannot open to sync: {}", p, std::strerror(errno)));
  int rc = ::fsync(fd);
  int err = errno;
  ::close(fd);
  if (rc != 0 && !dir) return Status::error(fmt::format("{}: fsync: {}", p, std::strerror(err)));
  return Status::ok();
}

Status write_info(hid_t root, const ShardInfo& in, int64_t frames, int64_t actors, const std::string& path) {
  Status st;
  auto c = [&](Status s) {
    if (st && !s) st = s;
  };
  c(h5::set_attr(root, "format", std::string(kShardFormat), path));
  c(h5::set_attr(root, "version", static_cast<int64_t>(kShardVersion), path));
  c(h5::set_attr(root, "suite", in.suite, path));
  c(h5::set_attr(root, "route", static_cast<int64_t>(in.route), path));
  c(h5::set_attr(root, "seed", static_cast<uint64_t>(in.seed), path));
  c(h5::set_attr(root, "variant", in.variant, path));
  c(h5::set_attr(root, "route_key", in.route_key, path));
  c(h5::set_attr(root, "scenario_type", in.scenario_type, path));
  c(h5::set_attr(root, "scenario_name", in.scenario_name, path));
  c(h5::set_attr(root, "town", in.town, path));
  c(h5::set_attr(root, "weather_id", in.weather_id, path));
  c(h5::set_attr(root, "agent", in.agent, path));
  c(h5::set_attr(root, "code_version", in.code_version.empty() ? std::string(git_version()) : in.code_version, path));
  c(h5::set_attr(root, "project_version", std::string(version()), path));
  c(h5::set_attr(root, "settings", in.settings, path));
  c(h5::set_attr(root, "collect_every", static_cast<int64_t>(in.every), path));
  c(h5::set_attr(root, "collect_perturb", in.perturb, path));
  c(h5::set_attr(root, "collect_still_every", static_cast<int64_t>(in.still_every), path));
  c(h5::set_attr(root, "perturbations", static_cast<int64_t>(in.perturbations), path));
  c(h5::set_attr(root, "ticks", static_cast<int64_t>(in.ticks), path));
  c(h5::set_attr(root, "route_end", in.route_end, path));
  c(h5::set_attr(root, "frames", frames, path));
  c(h5::set_attr(root, "actors", actors, path));
  c(h5::set_attr(root, "image_height", static_cast<int64_t>(in.image_height), path));
  c(h5::set_attr(root, "image_width", static_cast<int64_t>(in.image_width), path));
  return st;
}

Status write_map(hid_t g, const std::vector<Lane>& lanes, const std::string& path) {
  std::vector<std::string> id, edge;
  std::vector<int32_t> index, count;
  std::vector<uint8_t> kind, junction;
  std::vector<double> width, limit, points;
  std::vector<int64_t> first;
  for (const Lane& l : lanes) {
    id.push_back(l.id);
    edge.push_back(l.edge_id);
    index.push_back(l.index);
    kind.push_back(lane_kind_code(l.kind));
    junction.push_back(l.in_junction ? 1 : 0);
    width.push_back(l.width);
    limit.push_back(l.speed_limit);
    first.push_back(static_cast<int64_t>(points.size() / 2));
    count.push_back(static_cast<int32_t>(l.shape.size()));
    for (const Vec2& p : l.shape.points()) points.push_back(p.x()), points.push_back(p.y());
  }
  const h5::Layout L{0, 4};
  Status st;
  auto c = [&](Status s) {
    if (st && !s) st = s;
  };
  c(h5::write_strings(g, "lane_id", id, L, path));
  c(h5::write_strings(g, "edge_id", edge, L, path));
  c(h5::write<int32_t>(g, "index", {}, index, L, path));
  c(h5::write<uint8_t>(g, "kind", {}, kind, L, path));
  c(h5::write<uint8_t>(g, "in_junction", {}, junction, L, path));
  c(h5::write<double>(g, "width", {}, width, L, path));
  c(h5::write<double>(g, "speed_limit", {}, limit, L, path));
  c(h5::write<int64_t>(g, "point_first", {}, first, L, path));
  c(h5::write<int32_t>(g, "point_count", {}, count, L, path));
  c(h5::write<double>(g, "points", {2}, points, L, path));
  if (st) c(h5::set_attr(g, "kind_codes", std::string("0 driving, 1 sidewalk, 2 parking, 3 bike"), path));
  return st;
}

Status read_map(hid_t g, std::vector<Lane>* out, const std::string& path) {
  std::vector<std::string> id, edge;
  std::vector<int32_t> index, count;
  std::vector<uint8_t> kind, junction;
  std::vector<double> width, limit, points;
  std::vector<int64_t> first;
  Status st;
  auto c = [&](Status s) {
    if (st && !s) st = s;
  };
  c(h5::read_all_strings(g, "lane_id", -1, &id, path));
  if (!st) return st;
  const int64_t n = static_cast<int64_t>(id.size());
  c(h5::read_all_strings(g, "edge_id", n, &edge, path));
  c(h5::read_all<int32_t>(g, "index", {}, n, &index, path));
  c(h5::read_all<uint8_t>(g, "kind", {}, n, &kind, path));
  c(h5::read_all<uint8_t>(g, "in_junction", {}, n, &junction, path));
  c(h5::read_all<double>(g, "width", {}, n, &width, path));
  c(h5::read_all<double>(g, "speed_limit", {}, n, &limit, path));
  c(h5::read_all<int64_t>(g, "point_first", {}, n, &first, path));
  c(h5::read_all<int32_t>(g, "point_count", {}, n, &count, path));
  c(h5::read_all<double>(g, "points", {2}, -1, &points, path));
  if (!st) return st;
  const int64_t np = static_cast<int64_t>(points.size() / 2);
  out->clear();
  for (int64_t i = 0; i < n; ++i) {
    if (first[i] < 0 || count[i] < 0 || first[i] + count[i] > np)
      return bad(path, fmt::format("map lane {}: points {}+{} out of range ({})", id[i], first[i], count[i], np));
    if (kind[i] > 3) return bad(path, fmt::format("map lane {}: kind code {}", id[i], kind[i]));
    Lane l;
    l.id = id[i];
    l.edge_id = edge[i];
    l.index = index[i];
    l.kind = static_cast<LaneKind>(kind[i]);
    l.in_junction = junction[i] != 0;
    l.width = width[i];
    l.speed_limit = limit[i];
    std::vector<Vec2> pts;
    for (int32_t k = 0; k < count[i]; ++k) pts.emplace_back(points[2 * (first[i] + k)], points[2 * (first[i] + k) + 1]);
    l.shape = Polyline(std::move(pts));
    out->push_back(std::move(l));
  }
  return Status::ok();
}

Result<ShardInfo> read_info(hid_t root, const std::string& path) {
  auto fmt_name = h5::attr_string(root, "format", path);
  if (!fmt_name) return bad(path, "not a CriticDrive frames shard (no format attribute)");
  if (*fmt_name != kShardFormat)
    return bad(path, fmt::format("not a CriticDrive frames shard (format '{}', expected '{}')", *fmt_name, kShardFormat));
  auto ver = h5::attr_int(root, "version", path);
  if (!ver) return ver.status();
  if (*ver != kShardVersion)
    return bad(path, fmt::format("{} version {} is not supported (this build reads version {})", kShardFormat, *ver,
                                 kShardVersion));
  ShardInfo in;
  Status st;
  auto s = [&](const char* name, std::string* out) {
    if (!st) return;
    auto v = h5::attr_string(root, name, path);
    if (v) *out = *v; else st = v.status();
  };
  auto i = [&](const char* name, auto* out) {
    if (!st) return;
    auto v = h5::attr_int(root, name, path);
    if (v) *out = static_cast<std::remove_pointer_t<decltype(out)>>(*v); else st = v.status();
  };
  s("suite", &in.suite);
  i("route", &in.route);
  if (st) {
    auto v = h5::attr_uint(root, "seed", path);
    if (v) in.seed = *v; else st = v.status();
  }
  s("variant", &in.variant);
  s("route_key", &in.route_key);
  s("scenario_type", &in.scenario_type);
  s("scenario_name", &in.scenario_name);
  s("town", &in.town);
  s("weather_id", &in.weather_id);
  s("agent", &in.agent);
  s("code_version", &in.code_version);
  s("settings", &in.settings);
  i("collect_every", &in.every);
  if (st) {
    auto v = h5::attr_double(root, "collect_perturb", path);
    if (v) in.perturb = *v; else st = v.status();
  }
  i("collect_still_every", &in.still_every);
  i("perturbations", &in.perturbations);
  i("ticks", &in.ticks);
  s("route_end", &in.route_end);
  i("frames", &in.frames);
  i("actors", &in.actors);
  i("image_height", &in.image_height);
  i("image_width", &in.image_width);
  if (!st) return st;
  if (in.frames < 0 || in.actors < 0) return bad(path, "negative frame or actor count");
  if (in.image_height < 1 || in.image_width < 1 || in.image_height > 4096 || in.image_width > 4096)
    return bad(path, fmt::format("image size {}x{} out of range", in.image_height, in.image_width));
  return in;
}

}  // namespace

Status detail::commit_file(const std::string& tmp, const std::string& path, const WriteHooks& hooks) {
  if (Status st = fsync_path(tmp, false); !st) {
    std::remove(tmp.c_str());
    return st;
  }
  if (hooks.before_rename) hooks.before_rename(tmp);
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    int err = errno;
    std::remove(tmp.c_str());
    return bad(path, fmt::format("cannot rename {} into place: {}", tmp, std::strerror(err)));
  }
  std::string dir = std::filesystem::path(path).parent_path().string();
  fsync_path(dir.empty() ? "." : dir, true);
  return Status::ok();
}

const LaneMap& Shard::lane_map() const {
  if (!map_) {
    auto m = std::make_shared<LaneMap>();
    for (const Lane& l : lanes) m->add(l);
    m->build();
    map_ = std::move(m);
  }
  return *map_;
}

std::string shard_file_name(const std::string& suite, int route, uint64_t seed, const std::string& variant) {
  return variant.empty() ? fmt::format("{}_r{}_s{}.h5", suite, route, seed)
                         : fmt::format("{}_r{}_s{}_{}.h5", suite, route, seed, variant);
}

std::string route_key(const std::string& suite, int route, uint64_t seed, const std::string& variant) {
  return variant.empty() ? fmt::format("{}/{}/seed{}", suite, route, seed)
                         : fmt::format("{}/{}/seed{}/{}", suite, route, seed, variant);
}

Status write_shard(const std::string& path, const Shard& shard, const WriteHooks& hooks) {
  std::lock_guard<std::recursive_mutex> g(h5::lock());
  const std::string tmp = fmt::format("{}.tmp.{}", path, ::getpid());
  std::remove(tmp.c_str());
  int64_t actors = 0;
  for (const auto& f : shard.frames) actors += static_cast<int64_t>(f.scene.actors.size());
  Status st;
  {
    auto file = h5::create_file(tmp);
    if (!file) return bad(path, "cannot create the temporary file " + tmp);
    hid_t root = file->get();
    st = write_info(root, shard.info, static_cast<int64_t>(shard.frames.size()), actors, path);
    auto fg = h5::create_group(root, "frames", path);
    auto ag = h5::create_group(root, "actors", path);
    auto mg = h5::create_group(root, "map", path);
    if (st && (!fg || !ag || !mg)) st = !fg ? fg.status() : !ag ? ag.status() : mg.status();
    if (st) st = detail::create_frame_columns(fg->get(), ag->get(), shard.info.image_height, shard.info.image_width, path);
    if (st)
      st = detail::append_frames(fg->get(), ag->get(), shard.frames, 0, shard.info.image_height,
                                 shard.info.image_width, path);
    if (st) st = write_map(mg->get(), shard.lanes, path);
    if (st) st = h5::flush(root, path);
  }  // the file is closed here
  if (!st) {
    std::remove(tmp.c_str());
    return st;
  }
  return detail::commit_file(tmp, path, hooks);
}

Result<ShardInfo> read_shard_info(const std::string& path) {
  std::lock_guard<std::recursive_mutex> g(h5::lock());
  auto file = h5::open_file(path);
  if (!file) return file.status();
  return read_info(file->get(), path);
}

Result<Shard> read_shard(const std::string& path) {
  std::lock_guard<std::recursive_mutex> g(h5::lock());
  auto file = h5::open_file(path);
  if (!file) return file.status();
  Shard sh;
  auto info = read_info(file->get(), path);
  if (!info) return info.status();
  sh.info = *info;
  auto fg = h5::open_group(file->get(), "frames", path);
  if (!fg) return fg.status();
  auto ag = h5::open_group(file->get(), "actors", path);
  if (!ag) return ag.status();
  auto mg = h5::open_group(file->get(), "map", path);
  if (!mg) return mg.status();
  detail::FrameTable t;
  if (Status st = t.open(fg->get(), ag->get(), sh.info.frames, sh.info.image_height, sh.info.image_width, path); !st)
    return st;
  if (Status st = t.read(0, sh.info.frames, &sh.frames); !st) return st;
  int64_t actors = 0;
  for (const auto& f : sh.frames) actors += static_cast<int64_t>(f.scene.actors.size());
  if (actors != sh.info.actors)
    return bad(path, fmt::format("frames reference {} actor rows (the actors attribute says {})", actors, sh.info.actors));
  if (Status st = read_map(mg->get(), &sh.lanes, path); !st) return st;
  return sh;
}

void quantize_frame(FrameRecord* f) {
  // Through a volatile float: GCC 12.2 at -O2/-O3 (SLP vectoriser) drops the round trip
  // static_cast<double>(static_cast<float>(x)) for two adjacent doubles (a miscompile).
  auto q = [](double v) {
    volatile float r = static_cast<float>(v);
    return static_cast<double>(r);
  };
  auto qv = [&](Vec2& p) { p = Vec2(q(p.x()), q(p.y())); };
  f->speed = q(f->speed);
  for (auto& p : f->target_points) qv(p);
  auto& s = f->scene;
  for (auto& p : s.expert.route) qv(p);
  for (auto& p : s.expert.speed) qv(p);
  s.rough = s.expert;
  s.ego_speed = q(s.ego_speed);
  s.ego_half_length = q(s.ego_half_length);
  s.ego_half_width = q(s.ego_half_width);
  s.wheelbase = q(s.wheelbase);
  s.speed_limit = q(s.speed_limit);
  s.lanes = nullptr;
  s.lane_pose = f->ego_pose;
  for (auto& a : s.actors) {
    a.half_length = q(a.half_length);
    a.half_width = q(a.half_width);
    qv(a.now.p);
    a.now.yaw = q(a.now.yaw);
    for (auto& p : a.future) {
      qv(p.p);
      p.yaw = q(p.yaw);
    }
  }
  f->control.steer = q(f->control.steer);
  f->control.throttle = q(f->control.throttle);
  f->control.brake = q(f->control.brake);
  f->recovery = q(f->recovery);
}

}  // namespace cvla::dataset
