#include "scenarios/background.h"

#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include "sim/world.h"

namespace cvla {

namespace {

std::string edge_of(const std::string& lane) {
  auto p = lane.rfind('_');
  return p == std::string::npos ? lane : lane.substr(0, p);
}
int index_of(const std::string& lane) {
  auto p = lane.rfind('_');
  return p == std::string::npos ? 0 : std::atoi(lane.c_str() + p + 1);
}
// ":J1_0_2" -> "J1"
std::string junction_of(const std::string& internal_lane) {
  if (internal_lane.empty() || internal_lane[0] != ':') return "";
  std::string s = internal_lane.substr(1);
  auto p = s.rfind('_');
  if (p == std::string::npos) return s;
  s = s.substr(0, p);
  p = s.rfind('_');
  return p == std::string::npos ? s : s.substr(0, p);
}

enum class CarKind { Road, Oncoming, Entry, Exit };

struct Car {
  std::string id;
  CarKind kind = CarKind::Road;
  int source = -1;
  double set_speed = -2;  // last value given to setSpeed (-2 = never)
  // Read every tick.
  std::string lane;
  double pos = 0, speed = 0, d = 0;  // d: track metres ahead of the ego (negative behind)
  Vec2 xy = Vec2::Zero();
  double yaw = 0;
  double half_length = 2.3, half_width = 0.9;
  bool on_road = false;  // on a lane of the ego's current road
};

double yield_speed(const World& w, const Car& c) {
  return ego_yield_speed(w, c.id, c.xy, c.speed, c.half_length, c.half_width);
}

struct Junction {
  std::string id;
  double s0 = 0, s1 = 0;  // track metres of its first / last route point inside
  std::vector<std::string> entry_lanes;  // non-route incoming driving lanes
  std::string exit_edge;                 // the route's edge after it
};

struct Road {
  double s0 = 0, s1 = 0;
  std::set<std::string> edges;
};

struct Source {
  std::string lane;
  double pos = 0;
  Vec2 xy = Vec2::Zero();
  bool active = true;
  std::string last;  // last car spawned here
};

}  // namespace

// Like CARLA's traffic manager, a car brakes for the ego standing in its course: SUMO does not
// see the externally moved ego as a foe inside junctions, so without this a car with the right
// of way drives into an ego that is (legally or not) in its path.
constexpr double kYieldDecel = 4.0;      // m/s^2 it plans to brake at
constexpr double kYieldGap = 1.0;        // m kept to the ego
constexpr double kYieldEgoMargin = 0.3;  // m around the ego's box
double ego_yield_speed(const World& w, const std::string& id, const Vec2& centre, double speed, double half_length,
                       double half_width, double look) {
  const EgoState& ego = w.ego();
  if (look < 0) look = speed * speed / (2.0 * kYieldDecel) + 2.0 * speed + 8.0;
  if ((ego.position - centre).norm() > look + half_length + ego.half_length + 5.0) return -1;
  double s0 = 0;
  const Polyline course = w.vehicle_course(id, half_length, &s0);
  if (course.size() < 2) return -1;
  const OrientedBox eb{ego.position, ego.yaw, ego.half_length + kYieldEgoMargin, ego.half_width + kYieldEgoMargin};
  for (double ds = 0.5; ds <= look && s0 + ds <= course.length(); ds += 0.5) {
    const double s = s0 + ds;
    const OrientedBox cb{course.at(s), course.heading_at(s), half_length, half_width};
    if (boxes_overlap(cb, eb)) return std::sqrt(2.0 * kYieldDecel * std::max(0.0, ds - kYieldGap));
  }
  return -1;
}

struct BackgroundTraffic::Impl {
  BackgroundConfig cfg;
  Rng rng;
  World* world = nullptr;
  // The route track: the dense route extended over the whole first and last lanes.
  Polyline track;
  std::vector<double> vs;            // track metre of each vertex
  std::vector<std::string> vlane;    // lane under each vertex
  std::vector<Junction> junctions;   // real junctions along the route
  std::vector<Road> roads;
  std::set<std::string> route_edges;
  std::unordered_map<std::string, std::vector<libsumo::TraCIConnection>> links;
  std::vector<Car> cars;
  std::set<std::string> closed;
  std::vector<Source> oncoming_sources;
  int oncoming_road = -2;
  std::vector<Source> entry_sources;
  int road = 0;  // index into roads of the ego's road
  // Hooks.
  double clear_ahead = 0, extra_space = 0, cap = -1, road_spacing = -1, oncoming_spacing = -1;
  bool stop_front = false, stop_behind = false, oncoming_on = true, route_sources = true;
  bool jclear = false, freeze = false, entry_on = true, clear_entry = false;
  double exit_extra = 0;
  std::set<std::string> held;  // clear-out: held at 0
  std::vector<std::pair<Vec2, std::pair<double, double>>> clearouts;
  std::map<std::string, std::string> route_ids;  // edges key -> SUMO route id
  int route_counter = 0;

  double spacing() const { return road_spacing > 0 ? road_spacing : cfg.spacing; }
  double onc_spacing() const { return oncoming_spacing > 0 ? oncoming_spacing : cfg.oncoming_spacing; }

  const std::vector<libsumo::TraCIConnection>& links_of(const std::string& lane) {
    auto it = links.find(lane);
    if (it != links.end()) return it->second;
    std::vector<libsumo::TraCIConnection> l;
    try {
      l = libsumo::Lane::getLinks(lane);
    } catch (const std::exception&) {
    }
    return links.emplace(lane, std::move(l)).first->second;
  }

  const Lane* lane_info(const std::string& id) const {
    int i = world->lanes().find(id);
    return i < 0 ? nullptr : &world->lanes().lane(i);
  }

  bool usable(const std::string& lane) const {
    const Lane* l = lane_info(lane);
    return l && l->kind == LaneKind::Driving && !l->in_junction && l->width >= cfg.min_lane_width && !closed.count(lane);
  }

  std::vector<std::string> driving_lanes(const std::string& edge) const {
    std::vector<std::string> out;
    for (const auto& l : world->lanes().lanes())
      if (l.edge_id == edge && l.kind == LaneKind::Driving && !l.in_junction) out.push_back(l.id);
    std::sort(out.begin(), out.end(), [](const std::string& a, const std::string& b) { return index_of(a) < index_of(b); });
    return out;
  }

  std::string lane_at(double s) const {
    size_t i = std::upper_bound(vs.begin(), vs.end(), s) - vs.begin();
    i = std::clamp<size_t>(i, 1, vs.size()) - 1;
    return vlane[i];
  }

  double track_s(const Vec2& p) const { return track.project(p).s; }

  void build_track(const World& w) {
    const DenseRoute& r = w.route();
    std::vector<Vec2> pts;
    vlane.clear();
    auto shape_of = [&](const std::string& id) -> const Polyline* {
      int i = w.lanes().find(id);
      return i < 0 ? nullptr : &w.lanes().lane(i).shape;
    };
    const Polyline* first = shape_of(r[0].lane_id);
    if (first) {
      double s0 = first->project(r[0].p).s;
      for (double s = 0; s < s0 - 0.5; s += 1.0) {
        pts.push_back(first->at(s));
        vlane.push_back(r[0].lane_id);
      }
    }
    for (const auto& d : r.points()) {
      pts.push_back(d.p);
      vlane.push_back(d.lane_id);
    }
    const Polyline* last = shape_of(r[r.size() - 1].lane_id);
    if (last) {
      double s1 = last->project(r[r.size() - 1].p).s;
      for (double s = s1 + 1.0; s < last->length(); s += 1.0) {
        pts.push_back(last->at(s));
        vlane.push_back(r[r.size() - 1].lane_id);
      }
    }
    track = Polyline(pts);
    vs = track.cumulative();
    // Route edges and junctions.
    route_edges.clear();
    for (const auto& l : vlane)
      if (!l.empty() && l[0] != ':') route_edges.insert(edge_of(l));
    junctions.clear();
    for (size_t i = 0; i < vlane.size();) {
      if (vlane[i].empty() || vlane[i][0] != ':') {
        ++i;
        continue;
      }
      std::string jid = junction_of(vlane[i]);
      size_t j = i;
      while (j + 1 < vlane.size() && junction_of(vlane[j + 1]) == jid) ++j;
      Junction J;
      J.id = jid;
      J.s0 = vs[i];
      J.s1 = vs[j];
      for (size_t k = j + 1; k < vlane.size(); ++k)
        if (vlane[k][0] != ':') {
          J.exit_edge = edge_of(vlane[k]);
          break;
        }
      // Incoming lanes and their targets: fake when every entry has one exit and no two share it.
      std::map<std::string, std::set<std::string>> targets;
      std::map<std::string, std::set<std::string>> sources_of;
      for (const auto& l : w.lanes().lanes()) {
        if (l.in_junction || l.kind != LaneKind::Driving) continue;
        for (const auto& c : links_of(l.id)) {
          if (junction_of(c.approachedInternal) != jid) continue;
          targets[l.edge_id].insert(edge_of(c.approachedLane));
          sources_of[edge_of(c.approachedLane)].insert(l.edge_id);
          if (!route_edges.count(l.edge_id) &&
              std::find(J.entry_lanes.begin(), J.entry_lanes.end(), l.id) == J.entry_lanes.end())
            J.entry_lanes.push_back(l.id);
        }
      }
      bool fake = true;
      for (const auto& [e, t] : targets) fake = fake && t.size() <= 1;
      for (const auto& [e, s] : sources_of) fake = fake && s.size() <= 1;
      if (!fake) junctions.push_back(J);
      i = j + 1;
    }
    roads.clear();
    double s = 0;
    for (const auto& J : junctions) {
      roads.push_back({s, J.s0, {}});
      s = J.s1;
    }
    roads.push_back({s, track.length(), {}});
    for (auto& rd : roads)
      for (size_t i = 0; i < vs.size(); ++i)
        if (vs[i] >= rd.s0 - 1e-6 && vs[i] <= rd.s1 + 1e-6 && vlane[i][0] != ':') rd.edges.insert(edge_of(vlane[i]));
  }

  int road_of(double s) const {
    for (size_t i = 0; i < roads.size(); ++i)
      if (s <= roads[i].s1) return static_cast<int>(i);
    return static_cast<int>(roads.size()) - 1;
  }

  // A random lane-level walk from `lane`, as SUMO edges.
  std::vector<std::string> random_route(const std::string& lane) {
    std::vector<std::string> edges = {edge_of(lane)};
    std::string cur = lane;
    for (int step = 0; step < 8; ++step) {
      std::vector<const libsumo::TraCIConnection*> ok;
      for (const auto& c : links_of(cur)) {
        const Lane* l = lane_info(c.approachedLane);
        if (l && l->kind == LaneKind::Driving && edge_of(c.approachedLane) != edges.back()) ok.push_back(&c);
      }
      if (ok.empty()) break;
      const auto* c = ok[rng.integer(0, static_cast<int64_t>(ok.size()) - 1)];
      cur = c->approachedLane;
      std::string e = edge_of(cur);
      if (std::find(edges.begin(), edges.end(), e) != edges.end()) break;  // no loops
      edges.push_back(e);
    }
    return edges;
  }

  std::string route_for(const std::vector<std::string>& edges) {
    std::string key;
    for (const auto& e : edges) key += e + " ";
    auto it = route_ids.find(key);
    if (it != route_ids.end()) return it->second;
    std::string id = fmt::format("bgr_{}", route_counter++);
    libsumo::Route::add(id, edges);
    route_ids[key] = id;
    return id;
  }

  // True when nothing (ego, actor) stands within `clear` metres of p.
  bool free_at(const Vec2& p, double clear, double ego_clear) const {
    if ((world->ego().position - p).norm() < ego_clear) return false;
    for (const auto& a : world->actors())
      if (a.kind != ActorKind::Pedestrian && (a.box.center - p).norm() < clear) return false;
    return true;
  }

  bool spawn(BackgroundTraffic& self, const std::string& lane, double pos, double speed, CarKind kind, int source,
             std::string* id_out = nullptr) {
    if (!usable(lane)) return false;
    const Lane* l = lane_info(lane);
    pos = std::clamp(pos, 5.0, std::max(5.0, l->shape.length() - 5.0));
    if (l->shape.length() < 12.0) return false;
    Vec2 p = l->shape.at(pos);
    // A margin over the spawn-free radius: the car appears a step later, when it and the ego moved.
    if (!free_at(p, std::max(8.0, spacing() * 0.6), cfg.min_spawn_distance + 1.5)) return false;
    if (cap > 0) speed = std::min(speed, cap);
    std::string id = fmt::format("bg_{}", self.counter_++);
    try {
      std::string route = route_for(random_route(lane));
      std::string type = rng.chance(0.2) ? "bg_van" : "bg_car";
      libsumo::Vehicle::add(id, route, type, "now", std::to_string(index_of(lane)), fmt::format("{:.2f}", pos),
                            fmt::format("{:.2f}", std::max(0.0, speed)));
      libsumo::Vehicle::setLaneChangeMode(id, 0);
    } catch (const std::exception&) {
      return false;
    }
    Car c;
    c.id = id;
    c.kind = kind;
    c.source = source;
    c.lane = lane;
    c.pos = pos;
    c.xy = p;
    cars.push_back(c);
    if (id_out) *id_out = id;
    return true;
  }

  void remove(const std::string& id) {
    try {
      libsumo::Vehicle::remove(id);
    } catch (const std::exception&) {
    }
    cars.erase(std::remove_if(cars.begin(), cars.end(), [&](const Car& c) { return c.id == id; }), cars.end());
    held.erase(id);
  }

  // Lane of `edge` at index k abreast of track metre s, and the position on it.
  bool lane_pos_at(const std::string& lane, double s, double* pos) const {
    const Lane* l = lane_info(lane);
    if (!l) return false;
    auto pr = l->shape.project(track.at(s));
    if (pr.distance > 20) return false;
    *pos = pr.s;
    return true;
  }

  // Same-direction lanes of the ego's road at track metre s (none inside a junction).
  std::vector<std::string> lanes_at(double s) const {
    std::string l = lane_at(s);
    if (l.empty() || l[0] == ':') return {};
    std::vector<std::string> out;
    for (const auto& x : driving_lanes(edge_of(l)))
      if (usable(x)) out.push_back(x);
    return out;
  }
};

BackgroundTraffic::BackgroundTraffic(BackgroundConfig cfg, uint64_t seed)
    : impl_(std::make_unique<Impl>()), cfg_(std::move(cfg)) {
  impl_->cfg = cfg_;
  impl_->rng = Rng(seed, "background");
  for (const auto& l : cfg_.closed_lanes) impl_->closed.insert(l);
}
BackgroundTraffic::~BackgroundTraffic() = default;

void BackgroundTraffic::clear_lane_ahead(double m) { impl_->clear_ahead = std::max(impl_->clear_ahead, m); }
void BackgroundTraffic::set_extra_space(double m) { impl_->extra_space = std::max(0.0, m); }
void BackgroundTraffic::set_speed_cap(double kmh) { impl_->cap = kmh > 0 ? kmh / 3.6 : -1; }
void BackgroundTraffic::stop_front(bool on) { impl_->stop_front = on; }
void BackgroundTraffic::stop_behind(bool on) { impl_->stop_behind = on; }
void BackgroundTraffic::close_lane(const std::string& lane, bool closed) {
  if (closed) {
    impl_->closed.insert(lane);
    std::vector<std::string> gone;
    for (const auto& c : impl_->cars)
      if (c.lane == lane) gone.push_back(c.id);
    for (const auto& id : gone) impl_->remove(id);
  } else {
    impl_->closed.erase(lane);
  }
}
void BackgroundTraffic::set_road_spacing(double m) { impl_->road_spacing = m; }
void BackgroundTraffic::set_oncoming(bool on) {
  impl_->oncoming_on = on;
  if (!on) {
    std::vector<std::string> gone;
    for (const auto& c : impl_->cars)
      if (c.kind == CarKind::Oncoming && c.d > -10) gone.push_back(c.id);
    for (const auto& id : gone) impl_->remove(id);
  }
}
void BackgroundTraffic::set_oncoming_spacing(double m) {
  impl_->oncoming_spacing = m;
  impl_->oncoming_road = -2;  // re-place the sources
}
void BackgroundTraffic::set_route_sources(bool on) { impl_->route_sources = on; }
void BackgroundTraffic::oncoming_clearout(const Vec2& p, double del, double stop) {
  impl_->clearouts.push_back({p, {del, stop}});
}
void BackgroundTraffic::release_stopped() { impl_->held.clear(); }
void BackgroundTraffic::junction_clear(bool on) { impl_->jclear = on; }
void BackgroundTraffic::clear_ego_entry() { impl_->clear_entry = true; }
void BackgroundTraffic::freeze_entries(bool on) { impl_->freeze = on; }
void BackgroundTraffic::set_entry_sources(bool on) { impl_->entry_on = on; }
void BackgroundTraffic::extend_exit(double m) { impl_->exit_extra = std::max(0.0, m); }

std::vector<std::string> BackgroundTraffic::vehicles() const {
  std::vector<std::string> out;
  for (const auto& c : impl_->cars) out.push_back(c.id);
  return out;
}

double BackgroundTraffic::track_s(const Vec2& p) const { return impl_->track_s(p); }

Status BackgroundTraffic::on_start(World& w, RouteCriteria& c) {
  Impl& m = *impl_;
  m.world = &w;
  if (!cfg_.enabled) return Status::ok();
  try {
    libsumo::VehicleType::copy("DEFAULT_VEHTYPE", "bg_car");
    libsumo::VehicleType::copy("DEFAULT_VEHTYPE", "bg_van");
    for (const char* t : {"bg_car", "bg_van"}) {
      bool van = std::string(t) == "bg_van";
      libsumo::VehicleType::setLength(t, van ? 5.2 : 4.6);
      libsumo::VehicleType::setWidth(t, van ? 2.0 : 1.85);
      libsumo::VehicleType::setMinGap(t, cfg_.min_gap);
      libsumo::VehicleType::setMaxSpeed(t, 30.0);
      libsumo::VehicleType::setAccel(t, 2.6);
      libsumo::VehicleType::setDecel(t, 4.5);
      libsumo::VehicleType::setEmergencyDecel(t, 9.0);
      libsumo::VehicleType::setImperfection(t, 0.0);
      libsumo::VehicleType::setSpeedFactor(t, 1.0);
      libsumo::VehicleType::setSpeedDeviation(t, 0.0);
      libsumo::VehicleType::setTau(t, 1.0);
    }
  } catch (const std::exception& e) {
    return Status::error(fmt::format("background: vehicle types: {}", e.what()));
  }
  m.build_track(w);
  ego_s_ = m.track_s(w.ego().position);
  m.road = m.road_of(ego_s_);
  const Road& rd = m.roads[m.road];
  std::string ego_lane = m.lane_at(ego_s_);
  ego_lane_ = ego_lane;
  // The bubble: cars ahead and behind on every lane of the road.
  auto internal = [&](double s) {
    std::string l = m.lane_at(s);
    return l.empty() || l[0] == ':';
  };
  for (const auto& lane : m.lanes_at(ego_s_)) {
    bool own = lane == ego_lane;
    double first = cfg_.min_spawn_distance + 2.0 + (own ? std::max(0.0, m.clear_ahead) : 0.0);
    double s = ego_s_ + first;
    for (int j = 0; j < cfg_.cars_ahead; ++j, s += m.spacing()) {
      while (internal(s) && s < rd.s1) s += 1.0;  // past a lane-shift junction, never inside it
      if (s > rd.s1 - 5) break;
      std::string l = m.lane_at(s);
      std::string target = edge_of(l) + "_" + std::to_string(index_of(lane));
      double pos;
      if (m.lane_pos_at(target, s, &pos)) m.spawn(*this, target, pos, 0.0, CarKind::Road, -1);
    }
    s = ego_s_ - cfg_.min_spawn_distance - 2.0;
    for (int j = 0; j < cfg_.cars_behind; ++j, s -= m.spacing()) {
      while (internal(s) && s > rd.s0) s -= 1.0;
      if (s < rd.s0 + 5) break;
      double pos;
      const Lane* l = m.lane_info(lane);
      double v0 = cfg_.behind_start_speed >= 0 ? std::min(cfg_.behind_start_speed, l ? l->speed_limit : 13.89)
                                               : w.ego().speed;
      if (m.lane_pos_at(lane, s, &pos)) m.spawn(*this, lane, pos, v0, CarKind::Road, -1);
    }
  }
  m.clear_ahead = 0;
  return Status::ok();
}

Status BackgroundTraffic::on_tick(World& w, RouteCriteria& crit) {
  Impl& m = *impl_;
  m.world = &w;
  if (!cfg_.enabled) return Status::ok();
  const EgoState& ego = w.ego();
  // The ego on the track: the projection near its route progress.
  ego_s_ = m.track_s(ego.position);
  const double v = ego.speed;
  {
    auto q = w.lanes().nearest_aligned(ego.position, ego.yaw, 1.0);
    ego_lane_ = q.found() ? w.lanes().lane(q.lane).id : m.lane_at(ego_s_);
  }
  // Refresh the cars (SUMO removes arrivals; pending insertions are dropped).
  try {
    for (const auto& id : libsumo::Simulation::getPendingVehicles())
      if (id.rfind("bg_", 0) == 0) m.remove(id);
  } catch (const std::exception&) {
  }
  std::unordered_map<std::string, const ActorState*> actor;
  for (const auto& a : w.actors()) actor[a.id] = &a;
  int road = m.road_of(ego_s_);
  int prev_junction = junction_;
  // Junction mode.
  junction_ = -1;
  for (size_t j = 0; j < m.junctions.size(); ++j) {
    const Junction& J = m.junctions[j];
    if (ego_s_ >= J.s0 - (30.0 + 1.5 * v) && ego_s_ <= J.s1 + 1.0) {
      junction_ = static_cast<int>(j);
      break;
    }
  }
  std::vector<Car> keep;
  for (auto& c : m.cars) {
    auto it = actor.find(c.id);
    if (it == actor.end()) continue;  // arrived or gone
    try {
      c.lane = libsumo::Vehicle::getLaneID(c.id);
      c.pos = libsumo::Vehicle::getLanePosition(c.id);
    } catch (const std::exception&) {
      continue;
    }
    c.xy = it->second->box.center;
    c.yaw = it->second->box.yaw;
    c.half_length = it->second->box.half_length;
    c.half_width = it->second->box.half_width;
    c.speed = it->second->speed;
    c.d = m.track_s(c.xy) - ego_s_;
    c.on_road = !c.lane.empty() && c.lane[0] != ':' && m.roads[road].edges.count(edge_of(c.lane));
    keep.push_back(c);
  }
  m.cars = std::move(keep);
  std::vector<std::string> gone;
  auto kill = [&](const std::string& id) { gone.push_back(id); };

  // Leaving a junction: keep only the cars on the new road or its oncoming lanes.
  if (prev_junction >= 0 && junction_ < 0) {
    std::set<std::string> opp;
    for (const auto& s : m.oncoming_sources) opp.insert(edge_of(s.lane));
    m.oncoming_road = -2;
    for (const auto& c : m.cars)
      if (!c.on_road && !opp.count(edge_of(c.lane)) && c.kind != CarKind::Oncoming) kill(c.id);
    m.entry_sources.clear();
  }
  // Entering a junction: entry sources and exit seeding.
  if (junction_ >= 0 && junction_ != prev_junction) {
    const Junction& J = m.junctions[junction_];
    m.entry_sources.clear();
    for (const auto& lane : J.entry_lanes) {
      const Lane* l = m.lane_info(lane);
      if (!l || !m.usable(lane)) continue;
      double len = l->shape.length();
      if (len < cfg_.junction_min_source) continue;
      Source s;
      s.lane = lane;
      s.pos = std::max(1.0, len - cfg_.junction_source_distance);
      s.xy = l->shape.at(s.pos);
      s.active = m.rng.chance(cfg_.junction_active_p);
      m.entry_sources.push_back(s);
    }
    if (!J.exit_edge.empty()) {
      for (const auto& lane : m.driving_lanes(J.exit_edge)) {
        const Lane* l = m.lane_info(lane);
        if (!l) continue;
        for (int k = 0; k < cfg_.exit_cars; ++k) {
          double pos = cfg_.exit_first + m.exit_extra + m.spacing() * k;
          if (pos > l->shape.length() - 5) break;
          m.spawn(*this, lane, pos, l->speed_limit * 0.5, CarKind::Exit, -1);
        }
      }
    }
  }
  if (junction_ >= 0) {
    const Junction& J = m.junctions[junction_];
    if (m.entry_on) {
      for (size_t i = 0; i < m.entry_sources.size(); ++i) {
        Source& s = m.entry_sources[i];
        if (!s.active) continue;
        int alive = 0;
        const Car* last = nullptr;
        for (const auto& c : m.cars)
          if (c.kind == CarKind::Entry && c.source == static_cast<int>(i)) {
            ++alive;
            if (c.id == s.last) last = &c;
          }
        bool room = !last || last->lane != s.lane || last->pos - s.pos > cfg_.junction_spacing;
        if (alive < cfg_.junction_max_cars && room) {
          const Lane* l = m.lane_info(s.lane);
          m.spawn(*this, s.lane, s.pos, l ? l->speed_limit * 0.7 : 8.0, CarKind::Entry, static_cast<int>(i), &s.last);
        }
      }
    }
    if (m.jclear)
      for (const auto& c : m.cars)
        if (junction_of(c.lane) == J.id) kill(c.id);
    if (m.clear_entry) {
      for (const auto& c : m.cars)
        if (c.on_road && c.d > 0 && c.d < J.s0 - ego_s_ + 2) kill(c.id);
      m.clear_entry = false;
    }
  } else {
    m.clear_entry = false;
  }

  // Road mode.
  m.road = road;
  const Road& rd = m.roads[road];
  if (junction_ < 0) {
    std::string ego_lane = ego_lane_;
    // B-space: cars in the ego lane within the space are moved forward.
    if (m.clear_ahead > 0) {
      double placed = ego_s_ + m.clear_ahead;
      std::vector<Car*> in;
      for (auto& c : m.cars)
        if (c.on_road && index_of(c.lane) == index_of(ego_lane) && c.d > 0 && c.d < m.clear_ahead) in.push_back(&c);
      for (Car* c : in) {
        placed += m.spacing();
        std::string l = m.lane_at(placed);
        double pos;
        if (placed > rd.s1 - 5 || l.empty() || l[0] == ':') {
          kill(c->id);
          continue;
        }
        std::string target = edge_of(l) + "_" + std::to_string(index_of(ego_lane));
        if (!m.lane_pos_at(target, placed, &pos)) {
          kill(c->id);
          continue;
        }
        try {
          libsumo::Vehicle::moveTo(c->id, target, pos);
        } catch (const std::exception&) {
          kill(c->id);
        }
      }
      m.clear_ahead = 0;
    }
    for (const auto& lane : m.lanes_at(ego_s_)) {
      int k = index_of(lane);
      std::vector<const Car*> ahead, behind;
      for (const auto& c : m.cars) {
        if (!c.on_road || index_of(c.lane) != k || c.kind == CarKind::Oncoming) continue;
        (c.d > 0 ? ahead : behind).push_back(&c);
      }
      std::sort(ahead.begin(), ahead.end(), [](const Car* a, const Car* b) { return a->d < b->d; });
      std::sort(behind.begin(), behind.end(), [](const Car* a, const Car* b) { return a->d > b->d; });
      if (static_cast<int>(ahead.size()) > cfg_.cars_ahead) kill(ahead.back()->id);
      for (const Car* c : behind)
        if (c->d < -(cfg_.source_behind + 40.0)) kill(c->id);
      if (m.route_sources && static_cast<int>(behind.size()) < cfg_.cars_behind) {
        double src = ego_s_ - cfg_.source_behind;
        bool room = behind.empty() || behind.back()->d > -cfg_.source_behind + m.spacing();
        std::string l = src > rd.s0 + 2 ? m.lane_at(src) : "";
        if (room && !l.empty() && l[0] != ':') {
          std::string target = edge_of(l) + "_" + std::to_string(k);
          double pos;
          double speed = behind.empty() ? v : std::min(v, behind.back()->speed);
          if (m.lane_pos_at(target, src, &pos)) m.spawn(*this, target, pos, speed, CarKind::Road, -1);
        }
      }
    }
  }

  // Oncoming sources of the ego's road.
  if (m.oncoming_road != road) {
    m.oncoming_sources.clear();
    m.oncoming_road = road;
    double s_src = std::min(ego_s_ + 2 * m.onc_spacing(), rd.s1 - 5);
    Vec2 p = m.track.at(ego_s_);
    double h = m.track.heading_at(ego_s_);
    auto q = w.lanes().nearest_aligned(p + Vec2(-std::sin(h), std::cos(h)) * 3.0, h + kPi, 0.6);
    if (q.found() && q.proj.distance < 15 && !w.lanes().lane(q.lane).in_junction) {
      for (const auto& lane : m.driving_lanes(w.lanes().lane(q.lane).edge_id)) {
        Source s;
        s.lane = lane;
        (void)s_src;
        m.oncoming_sources.push_back(s);
      }
    }
  }
  if (m.oncoming_on && cfg_.oncoming) {
    double s_src = std::min(ego_s_ + 2 * m.onc_spacing(), rd.s1 - 5);
    for (size_t i = 0; i < m.oncoming_sources.size(); ++i) {
      Source& s = m.oncoming_sources[i];
      const Lane* l = m.lane_info(s.lane);
      if (!l || !m.usable(s.lane) || s_src < ego_s_ + cfg_.min_spawn_distance) continue;
      auto pr = l->shape.project(m.track.at(s_src));
      if (pr.distance > 20) continue;
      s.pos = pr.s;
      s.xy = pr.point;
      const Car* last = nullptr;
      for (const auto& c : m.cars)
        if (c.id == s.last) last = &c;
      bool room = !last || (last->xy - s.xy).norm() > m.onc_spacing();
      if (room) m.spawn(*this, s.lane, s.pos, l->speed_limit, CarKind::Oncoming, static_cast<int>(i), &s.last);
    }
  }
  for (const auto& c : m.cars)
    if (c.kind == CarKind::Oncoming && c.d < -cfg_.oncoming_delete_behind) kill(c.id);

  // Clear-outs (pedestrian crossings): the oncoming cars near the crossing.
  for (const auto& [p, r] : m.clearouts)
    for (const auto& c : m.cars) {
      double dist = (c.xy - p).norm();
      double along = m.track.heading_at(m.track_s(c.xy));
      bool oncoming = c.kind == CarKind::Oncoming || std::cos(wrap_angle(c.yaw - along)) < 0;
      if (!oncoming) continue;
      if (dist < r.first) kill(c.id);
      else if (dist < r.second) m.held.insert(c.id);
    }
  m.clearouts.clear();

  for (const auto& id : gone) m.remove(id);

  // Target speeds.
  const double limit = w.ego_speed_limit();
  const double r_min = 30.0 + 1.7 * v + m.extra_space, r_max = r_min + 15.0;
  std::set<std::string> entry_lanes;
  if (junction_ >= 0)
    for (const auto& l : m.junctions[junction_].entry_lanes) entry_lanes.insert(l);
  for (auto& c : m.cars) {
    double target = -1;  // -1: SUMO's own (the lane limit)
    if (c.on_road && c.kind != CarKind::Oncoming && junction_ < 0) {
      double pct = 2.0;
      if (c.d > 0) pct = c.d < r_min ? 1.0 : (c.d > r_max ? 0.0 : (r_max - c.d) / (r_max - r_min));
      target = std::min(pct * limit, cfg_.max_speed);
    }
    if (m.cap > 0) target = target < 0 ? m.cap : std::min(target, m.cap);
    if (m.stop_front && c.on_road && c.d > 0 && c.kind != CarKind::Oncoming) target = 0;
    if (m.stop_behind && c.on_road && c.d <= 0 && c.kind != CarKind::Oncoming) target = 0;
    if (m.held.count(c.id)) target = 0;
    if (m.freeze && entry_lanes.count(c.lane)) target = 0;
    // (Only once it needs to slow: a higher yield speed would lift it above its own choice.)
    if (const double vy = yield_speed(w, c); vy >= 0 && vy < c.speed + 1.0 && (target < 0 || vy < target)) target = vy;
    if (std::abs(target - c.set_speed) > 0.05) {
      try {
        libsumo::Vehicle::setSpeed(c.id, target);
        c.set_speed = target;
      } catch (const std::exception&) {
      }
    }
  }
  (void)crit;
  return Status::ok();
}

void BackgroundTraffic::on_finish(World& w, RouteCriteria& c) {}

}  // namespace cvla
