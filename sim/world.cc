#include "sim/world.h"

#include <fmt/format.h>
#include <libsumo/libsumo.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>

#include "core/hash.h"

namespace cvla {
namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;
double us_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::micro>(Clock::now() - t0).count();
}

constexpr const char* kEgoId = "ego";
constexpr double kEgoLength = 4.9, kEgoWidth = 1.86;

// SUMO angles are navigation degrees: 0 = north, clockwise. Ours: radians from +x, CCW.
double sumo_angle_to_yaw(double deg) { return wrap_angle(deg2rad(90.0 - deg)); }
double yaw_to_sumo_angle(double yaw) { return pymod(90.0 - rad2deg(yaw), 360.0); }

b2Vec2 to_b2(const Vec2& v) { return b2Vec2(static_cast<float>(v.x()), static_cast<float>(v.y())); }

std::vector<Vec2> to_points(const libsumo::TraCIPositionVector& pv) {
  std::vector<Vec2> out;
  out.reserve(pv.value.size());
  for (const auto& p : pv.value) {
    Vec2 v(p.x, p.y);
    if (out.empty() || (out.back() - v).norm() > 1e-6) out.push_back(v);
  }
  return out;
}

SignalColor color_of(char c) {
  switch (c) {
    case 'G': case 'g': return SignalColor::Green;
    case 'y': case 'Y': return SignalColor::Yellow;
    case 'o': case 'O': return SignalColor::Off;
    default: return SignalColor::Red;  // r, s (stop), u (red-yellow)
  }
}

std::string edge_of_lane(const std::string& lane) {
  auto pos = lane.rfind('_');
  return pos == std::string::npos ? lane : lane.substr(0, pos);
}

// Every Box2D body's user data points at its actor id (the ego's at this one).
const std::string kEgoTag = kEgoId;

}  // namespace

World::World() = default;
World::~World() { close(); }

void World::close() {
  if (loaded_) {
    try {
      // libsumo keeps the vehicles under moveToXY in a process-wide list that only its next step
      // consumes; close() leaves it, and the next route's first step then touched the freed ego
      // (a worker crashed on a route after one that ended right after a mirror). Consume it.
      libsumo::Simulation::step();
    } catch (...) {
    }
    try {
      libsumo::Simulation::close();
    } catch (...) {
    }
  }
  loaded_ = false;
  bodies_.clear();
  courses_.clear();
  ego_.reset();
  b2_.reset();
}

Status World::write_traffic_file(const WorldSetup& s, const std::string& path) {
  // SUMO drops route-file elements that are not sorted by departure, silently with
  // --no-warnings, so everything is sorted here.
  struct Item {
    double depart;
    std::string xml;
  };
  std::vector<Item> items;
  std::string head = "<routes>\n";
  head += fmt::format("  <vType id=\"ego_type\" vClass=\"passenger\" length=\"{:.2f}\" width=\"{:.2f}\" "
                      "minGap=\"0.5\" maxSpeed=\"40\"/>\n", kEgoLength, kEgoWidth);
  for (const auto& t : s.traffic) {
    if (t.edges.empty()) return Status::error(fmt::format("traffic '{}': no edges", t.id));
    for (const auto& e : t.edges)
      if (!s.network.edge(e)) return Status::error(fmt::format("traffic '{}': unknown edge '{}'", t.id, e));
    std::string vt = "vt_" + t.id;
    double length = t.vclass == "bicycle" ? 1.8 : (t.vclass == "truck" ? 8.0 : 4.6);
    double width = t.vclass == "bicycle" ? 0.65 : (t.vclass == "truck" ? 2.4 : 1.85);
    head += fmt::format("  <vType id=\"{}\" vClass=\"{}\" length=\"{:.2f}\" width=\"{:.2f}\" maxSpeed=\"{:.3f}\" "
                        "speedFactor=\"{:.3f}\" speedDev=\"0.05\" minGap=\"2.5\"{}/>\n",
                        vt, t.vclass, length, width, t.max_speed, t.speed_factor,
                        t.vclass == "emergency" ? " guiShape=\"emergency\"" : "");
    std::string edges;
    for (const auto& e : t.edges) edges += (edges.empty() ? "" : " ") + e;
    std::string common = fmt::format("type=\"{}\" departLane=\"{}\" departPos=\"{}\" departSpeed=\"{}\"", vt,
                                     t.depart_lane, t.depart_pos, t.depart_speed);
    if (t.end < 0) {
      items.push_back({t.depart, fmt::format("  <vehicle id=\"{}\" depart=\"{:.2f}\" {}><route edges=\"{}\"/></vehicle>\n",
                                             t.id, t.depart, common, edges)});
    } else {
      if (!(t.period > 0)) return Status::error(fmt::format("traffic '{}': flow period must be > 0", t.id));
      items.push_back({t.depart, fmt::format("  <flow id=\"{}\" begin=\"{:.2f}\" end=\"{:.2f}\" period=\"{:.3f}\" {}>"
                                             "<route edges=\"{}\"/></flow>\n",
                                             t.id, t.depart, t.end, t.period, common, edges)});
    }
  }
  for (const auto& p : s.pedestrians) {
    if (p.edges.empty()) return Status::error(fmt::format("pedestrian '{}': no edges", p.id));
    std::string edges;
    for (const auto& e : p.edges) edges += (edges.empty() ? "" : " ") + e;
    std::string arrival = p.arrival_pos >= 0 ? fmt::format(" arrivalPos=\"{:.2f}\"", p.arrival_pos) : "";
    items.push_back({p.depart, fmt::format("  <person id=\"{}\" depart=\"{:.2f}\" departPos=\"{:.2f}\" speed=\"{:.2f}\">"
                                           "<walk edges=\"{}\"{}/></person>\n",
                                           p.id, p.depart, p.depart_pos, p.speed, edges, arrival)});
  }
  std::stable_sort(items.begin(), items.end(), [](const Item& a, const Item& b) { return a.depart < b.depart; });
  std::ofstream f(path, std::ios::trunc);
  f << head;
  for (const auto& it : items) f << it.xml;
  f << "</routes>\n";
  if (!f) return Status::error(fmt::format("cannot write traffic file {}", path));
  return Status::ok();
}

Status World::build_lane_map() {
  lanes_ = LaneMap();
  lane_links_.clear();
  for (const auto& id : libsumo::Lane::getIDList()) {
    Lane l;
    l.id = id;
    l.edge_id = libsumo::Lane::getEdgeID(id);
    auto us = id.rfind('_');
    l.index = us == std::string::npos ? 0 : std::atoi(id.c_str() + us + 1);
    l.in_junction = !id.empty() && id[0] == ':';
    l.width = libsumo::Lane::getWidth(id);
    l.speed_limit = libsumo::Lane::getMaxSpeed(id);
    auto allowed = libsumo::Lane::getAllowed(id);
    auto only = [&](const char* c) { return allowed.size() == 1 && allowed[0] == c; };
    if (only("pedestrian")) l.kind = LaneKind::Sidewalk;
    else if (only("custom1")) l.kind = LaneKind::Parking;
    else if (only("bicycle")) l.kind = LaneKind::Bike;
    else l.kind = LaneKind::Driving;
    auto pts = to_points(libsumo::Lane::getShape(id));
    if (pts.size() < 2) continue;  // degenerate internal lanes carry no geometry
    l.shape = Polyline(std::move(pts));
    lanes_.add(std::move(l));
    // Read once here, before any vehicle moves: SUMO's link queries assert on some approach
    // states in mid-run.
    auto& out = lane_links_[id];
    for (const auto& link : libsumo::Lane::getLinks(id)) out.push_back({link.approachedLane, link.approachedInternal});
  }
  lanes_.build();
  if (lanes_.lanes().empty()) return Status::error("network has no lanes");
  return Status::ok();
}

Status World::build_route(const WorldSetup& s) {
  const auto& edges = s.route_edges;
  if (edges.empty()) return Status::error("route: no edges");
  for (const auto& e : edges)
    if (!s.network.edge(e)) return Status::error(fmt::format("route: unknown edge '{}'", e));
  auto lane_id = [](const std::string& e, int i) { return e + "_" + std::to_string(i); };
  auto link_to = [&s](const std::string& lane, const std::string& edge) -> std::optional<libsumo::TraCIConnection> {
    std::optional<libsumo::TraCIConnection> first;
    for (const auto& c : libsumo::Lane::getLinks(lane)) {
      if (edge_of_lane(c.approachedLane) != edge) continue;
      if (std::find(s.route_lanes.begin(), s.route_lanes.end(), c.approachedLane) != s.route_lanes.end()) return c;
      if (!first) first = c;
    }
    return first;
  };
  struct Piece {
    std::vector<Vec2> pts;
    bool junction;
    std::string lane;
    double limit;
  };
  std::vector<Piece> pieces;
  route_lanes_.clear();
  const EdgeSpec* e0 = s.network.edge(edges[0]);
  int first = s.network.first_driving_lane(edges[0]);
  if (s.ego_lane < 0 || s.ego_lane >= e0->driving_lanes)
    return Status::error(fmt::format("route: ego_lane {} not on edge '{}'", s.ego_lane, edges[0]));
  std::string lane = lane_id(edges[0], first + s.ego_lane);
  for (size_t k = 0; k < edges.size(); ++k) {
    std::optional<libsumo::TraCIConnection> link;
    if (k + 1 < edges.size()) {
      link = link_to(lane, edges[k + 1]);
      if (!link) {  // another driving lane of this edge connects: drive the route on that one
        const EdgeSpec* ek = s.network.edge(edges[k]);
        int f = s.network.first_driving_lane(edges[k]);
        int cur = std::atoi(lane.c_str() + lane.rfind('_') + 1);
        int best = -1;
        for (int i = f; i < f + ek->driving_lanes; ++i)
          if (link_to(lane_id(edges[k], i), edges[k + 1]) && (best < 0 || std::abs(i - cur) < std::abs(best - cur)))
            best = i;
        if (best < 0) return Status::error(fmt::format("route: edge '{}' does not connect to '{}'", edges[k], edges[k + 1]));
        lane = lane_id(edges[k], best);
        link = link_to(lane, edges[k + 1]);
      }
    }
    pieces.push_back({to_points(libsumo::Lane::getShape(lane)), false, lane, libsumo::Lane::getMaxSpeed(lane)});
    route_lanes_.push_back(lane);
    if (!link) break;
    std::string via = link->approachedInternal;
    while (!via.empty() && via[0] == ':') {
      pieces.push_back({to_points(libsumo::Lane::getShape(via)), true, via, libsumo::Lane::getMaxSpeed(via)});
      route_lanes_.push_back(via);
      // A turn split by an internal junction continues through the link's next internal lane
      // (e.g. :C_11_0 -> Wout_2 via :C_21_0); the outer link's approachedLane is the exit.
      auto next = libsumo::Lane::getLinks(via);
      if (next.empty()) break;
      const std::string& nv = next[0].approachedInternal;
      via = (!nv.empty() && nv[0] == ':') ? nv : std::string();
    }
    lane = link->approachedLane;
  }
  // Trim the first piece at start_s and the last one end_margin before its end.
  {
    Polyline p(pieces.front().pts);
    if (s.start_s < 0 || s.start_s >= p.length() - 1.0)
      return Status::error(fmt::format("route: start_s {:.1f} outside the first lane ({:.1f} m)", s.start_s, p.length()));
    std::vector<Vec2> t = {p.at(s.start_s)};
    for (size_t i = 0; i < p.size(); ++i)
      if (p.cumulative()[i] > s.start_s + 1e-6) t.push_back(p.points()[i]);
    pieces.front().pts = t;
    Polyline q(pieces.back().pts);
    double end_s = q.length() - s.end_margin;
    if (end_s <= 1.0) return Status::error("route: end_margin longer than the last lane");
    std::vector<Vec2> u;
    for (size_t i = 0; i < q.size(); ++i)
      if (q.cumulative()[i] < end_s - 1e-6) u.push_back(q.points()[i]);
    u.push_back(q.at(end_s));
    pieces.back().pts = u;
  }
  std::vector<Vec2> all;
  std::vector<double> piece_end;  // arc length where each piece ends
  for (const auto& pc : pieces) {
    for (const auto& p : pc.pts)
      if (all.empty() || (all.back() - p).norm() > 1e-6) all.push_back(p);
    piece_end.push_back(Polyline(all).length());
  }
  Polyline line(all);
  Polyline dense = line.resampled(1.0);
  std::vector<DensePoint> dps;
  for (size_t i = 0; i < dense.size(); ++i) {
    double s_i = dense.cumulative()[i];
    size_t k = std::lower_bound(piece_end.begin(), piece_end.end(), s_i - 1e-9) - piece_end.begin();
    k = std::min(k, pieces.size() - 1);
    DensePoint d;
    d.p = dense.points()[i];
    double yaw = line.heading_at(std::min(s_i + 0.01, line.length()));
    if (i + 1 == dense.size()) yaw = line.heading_at(line.length());
    d.forward = heading_vec(yaw);
    d.in_junction = pieces[k].junction;
    d.lane_id = pieces[k].lane;
    d.speed_limit = pieces[k].limit;
    dps.push_back(d);
  }
  route_ = DenseRoute(std::move(dps));
  if (route_.size() < 3) return Status::error("route: shorter than 3 m");
  return Status::ok();
}

void World::build_signals() {
  lights_.clear();
  approaches_.clear();
  stop_signs_.clear();
  for (const auto& tls : libsumo::TrafficLight::getIDList()) {
    auto links = libsumo::TrafficLight::getControlledLinks(tls);
    // Group link indices by incoming edge: one head per approach.
    std::map<std::string, std::vector<int>> by_edge;
    for (size_t i = 0; i < links.size(); ++i)
      if (!links[i].empty()) by_edge[edge_of_lane(links[i][0].fromLane)].push_back(static_cast<int>(i));
    for (const auto& [edge, idx] : by_edge) {
      TrafficLightState light;
      light.id = tls + "@" + edge;
      Approach ap{tls, idx.front()};
      // The approach on the ego's route shows the colour of the link the route takes.
      auto it = std::find(setup_.route_edges.begin(), setup_.route_edges.end(), edge);
      if (it != setup_.route_edges.end() && it + 1 != setup_.route_edges.end())
        for (int i : idx)
          if (edge_of_lane(links[i][0].toLane) == *(it + 1)) { ap.link_index = i; break; }
      std::set<std::string> seen;
      for (int i : idx) {
        const std::string& from = links[i][0].fromLane;
        int li = lanes_.find(from);
        if (li < 0 || lanes_.lane(li).kind != LaneKind::Driving || !seen.insert(from).second) continue;
        const Lane& l = lanes_.lane(li);
        StopLine sl;
        sl.lane_id = from;
        sl.point = l.shape.points().back();
        sl.forward = heading_vec(l.shape.heading_at(l.shape.length()));
        sl.lane_width = l.width;
        light.stop_lines.push_back(sl);
      }
      if (light.stop_lines.empty()) continue;
      // The head stands at the right road edge, 1 m past the stop line of the rightmost lane.
      const StopLine* right = &light.stop_lines.front();
      for (const auto& sl : light.stop_lines)
        if (lanes_.lane(lanes_.find(sl.lane_id)).index < lanes_.lane(lanes_.find(right->lane_id)).index) right = &sl;
      Vec2 r(right->forward.y(), -right->forward.x());
      light.location = right->point + r * (right->lane_width / 2 + 1.0) + right->forward * 1.0;
      lights_.push_back(light);
      approaches_.push_back(ap);
    }
  }
  // Stop signs: every driving lane whose junction link is a stop ('s') or all-way stop ('w').
  for (const auto& l : lanes_.lanes()) {
    if (l.in_junction || l.kind != LaneKind::Driving) continue;
    bool stop = false;
    for (const auto& c : libsumo::Lane::getLinks(l.id))
      if (c.state == "s" || c.state == "w") stop = true;
    if (!stop) continue;
    StopSign sg;
    sg.id = "stop@" + l.id;
    sg.lane_id = l.id;
    Vec2 end = l.shape.points().back();
    Vec2 f = heading_vec(l.shape.heading_at(l.shape.length()));
    Vec2 r(f.y(), -f.x());
    sg.trigger_center = end - f * 2.5;
    sg.trigger_extent = Vec2(1.5, 1.5);
    sg.location = end + r * (l.width / 2 + 1.0);
    stop_signs_.push_back(sg);
  }
}

void World::update_signal_colors() {
  std::map<std::string, std::string> states;
  for (size_t i = 0; i < lights_.size(); ++i) {
    const auto& ap = approaches_[i];
    auto it = states.find(ap.tls);
    if (it == states.end()) it = states.emplace(ap.tls, libsumo::TrafficLight::getRedYellowGreenState(ap.tls)).first;
    const std::string& st = it->second;
    lights_[i].color = ap.link_index < static_cast<int>(st.size()) ? color_of(st[ap.link_index]) : SignalColor::Off;
  }
}

Status World::load(const WorldSetup& setup, uint64_t seed, const std::string& cache_dir) {
  close();
  setup_ = setup;
  time_ = 0.0;
  tick_ = 0;
  contacts_.clear();
  actors_.clear();
  sumo_dims_.clear();
  auto net = build_network(setup.network, cache_dir);
  if (!net) return net.status();
  fs::path run_dir = fs::path(cache_dir) / fmt::format("run-{}", getpid());
  std::error_code ec;
  fs::create_directories(run_dir, ec);
  std::string rou = (run_dir / "traffic.rou.xml").string();
  if (Status st = write_traffic_file(setup, rou); !st) return st;
  uint64_t sumo_seed = derive_seed(seed, "sumo") % 2147483647ULL;
  try {
    libsumo::Simulation::load({"-n", *net, "-r", rou, "--step-length", "0.05", "--no-step-log", "true",
                               "--no-warnings", "true", "--collision.action", "none",
                               "--collision.check-junctions", "false", "--time-to-teleport", "-1",
                               "--seed", std::to_string(sumo_seed), "--begin", "0",
                               "--default.action-step-length", "0.05"});
    loaded_ = true;
    if (Status st = build_lane_map(); !st) return st;
    if (Status st = build_route(setup); !st) return st;
    build_signals();
    for (const auto& [tls, state] : setup.fixed_tls_states) {
      std::string st = state;
      if (st.rfind("all:", 0) == 0 && st.size() == 5)  // one colour for every link of the light
        st = std::string(libsumo::TrafficLight::getRedYellowGreenState(tls).size(), st[4]);
      libsumo::TrafficLight::setRedYellowGreenState(tls, st);
    }
    update_signal_colors();
    // The ego: Box2D owns its motion; SUMO gets it as an externally moved vehicle.
    b2_ = std::make_unique<b2World>(b2Vec2(0, 0));
    Pose2 start{route_[0].p, std::atan2(route_[0].forward.y(), route_[0].forward.x())};
    ego_ = std::make_unique<EgoBody>(b2_.get(), VehicleParams{}, start, setup.start_speed,
                                     const_cast<std::string*>(&kEgoTag));
    libsumo::Route::add("ego_route", setup.route_edges);
    libsumo::Vehicle::add(kEgoId, "ego_route", "ego_type", "now", "first", "base", "0");
    libsumo::Vehicle::setSpeedMode(kEgoId, 0);
    libsumo::Vehicle::setLaneChangeMode(kEgoId, 0);
    Vec2 front = start.p + start.forward() * (kEgoLength / 2);
    libsumo::Vehicle::moveToXY(kEgoId, "", -1, front.x(), front.y(), yaw_to_sumo_angle(start.yaw), 2);
  } catch (const std::exception& e) {
    return Status::error(fmt::format("SUMO load failed: {}", e.what()));
  }
  for (const auto& p : setup.props) {
    b2BodyDef def;
    def.type = b2_staticBody;
    def.position = to_b2(p.box.center);
    def.angle = static_cast<float>(p.box.yaw);
    b2Body* b = b2_->CreateBody(&def);
    b2PolygonShape shape;
    shape.SetAsBox(static_cast<float>(p.box.half_length), static_cast<float>(p.box.half_width));
    b->CreateFixture(&shape, 1.0f);
    bodies_[p.id] = b;
    ActorState a;
    a.id = p.id;
    a.kind = ActorKind::Static;
    a.role = p.role;
    a.type_id = p.type_id;
    a.box = p.box;
    actors_.push_back(a);
  }
  scripts_.clear();
  for (const auto& sc : setup.scripted) {
    if (sc.path.size() < 2) return Status::error(fmt::format("scripted actor '{}': path needs 2 points", sc.id));
    Script s{sc, Polyline(sc.path)};
    scripts_.push_back(s);
  }
  // Each body's user data points at a stable string: the actor id stored in bodies_' key.
  for (auto& [id, b] : bodies_) b->GetUserData().pointer = reinterpret_cast<uintptr_t>(&id);
  try {
    if (Status st = read_sumo_actors(); !st) return st;
  } catch (const std::exception& e) {
    return Status::error(fmt::format("SUMO error: {}", e.what()));
  }
  move_scripted(0.0);
  sync_bodies();
  return Status::ok();
}

Status World::read_sumo_actors() {
  // Props persist; SUMO and scripted actors are re-read every tick.
  actors_.erase(std::remove_if(actors_.begin(), actors_.end(),
                               [](const ActorState& a) { return a.kind != ActorKind::Static || a.role == ActorRole::Scenario; }),
                actors_.end());
  for (const auto& id : libsumo::Vehicle::getIDList()) {
    if (id == kEgoId) continue;
    auto dims = sumo_dims_.find(id);
    if (dims == sumo_dims_.end()) {
      dims = sumo_dims_.emplace(id, std::make_pair(libsumo::Vehicle::getLength(id), libsumo::Vehicle::getWidth(id))).first;
    }
    ActorState a;
    a.id = id;
    std::string vclass = libsumo::Vehicle::getVehicleClass(id);
    if (vclass == "bicycle") {
      a.kind = ActorKind::Bicycle;
      a.type_id = "vehicle.bicycle";
    } else {
      a.kind = ActorKind::Vehicle;
      a.type_id = vclass == "emergency" ? "vehicle.emergency" : "vehicle.car";
    }
    a.role = vclass == "emergency" ? ActorRole::Emergency
                                   : (id.rfind("sc_", 0) == 0 ? ActorRole::Scenario : ActorRole::Background);
    auto pos = libsumo::Vehicle::getPosition(id);
    double yaw = sumo_angle_to_yaw(libsumo::Vehicle::getAngle(id));
    a.speed = libsumo::Vehicle::getSpeed(id);
    Vec2 f = heading_vec(yaw);
    a.box = {Vec2(pos.x, pos.y) - f * (dims->second.first / 2), yaw, dims->second.first / 2, dims->second.second / 2};
    a.velocity = f * a.speed;
    actors_.push_back(a);
  }
  for (const auto& id : libsumo::Person::getIDList()) {
    ActorState a;
    a.id = id;
    a.kind = ActorKind::Pedestrian;
    a.role = ActorRole::Background;
    a.type_id = "walker.pedestrian";
    auto pos = libsumo::Person::getPosition(id);
    double yaw = sumo_angle_to_yaw(libsumo::Person::getAngle(id));
    a.speed = libsumo::Person::getSpeed(id);
    a.box = {Vec2(pos.x, pos.y), yaw, 0.25, 0.3};
    a.velocity = heading_vec(yaw) * a.speed;
    actors_.push_back(a);
  }
  return Status::ok();
}

void World::move_scripted(double dt) {
  const Vec2 ego = ego_->state().position;
  for (auto& s : scripts_) {
    if (s.gone) continue;
    if (!s.moving && (time_ >= s.spec.start_time ||
                      (s.spec.trigger_distance > 0 && (ego - s.spec.trigger_point).norm() <= s.spec.trigger_distance)))
      s.moving = true;
    if (s.moving) s.s = std::min(s.s + s.spec.speed * dt, s.path.length());
    if (s.moving && s.s >= s.path.length() && s.spec.remove_at_end) {
      s.gone = true;
      continue;
    }
    ActorState a;
    a.id = s.spec.id;
    a.kind = s.spec.kind;
    a.role = s.spec.role;
    a.type_id = s.spec.type_id;
    double yaw = s.path.heading_at(s.s);
    a.box = {s.path.at(s.s), yaw, s.spec.half_length, s.spec.half_width};
    bool at_end = s.s >= s.path.length();
    a.speed = s.moving && !at_end ? s.spec.speed : 0.0;
    a.velocity = heading_vec(yaw) * a.speed;
    actors_.push_back(a);
  }
}

void World::sync_bodies() {
  // Kinematic bodies are driven by velocity toward this tick's pose, so contacts respond
  // physically; new actors appear at their pose, vanished ones are destroyed.
  std::unordered_map<std::string, bool> alive;
  for (const auto& a : actors_) {
    if (a.kind == ActorKind::Static && a.role != ActorRole::Scenario) continue;
    alive[a.id] = true;
    auto it = bodies_.find(a.id);
    if (it == bodies_.end()) {
      b2BodyDef def;
      def.type = b2_kinematicBody;
      def.position = to_b2(a.box.center);
      def.angle = static_cast<float>(a.box.yaw);
      b2Body* b = b2_->CreateBody(&def);
      b2PolygonShape shape;
      shape.SetAsBox(static_cast<float>(a.box.half_length), static_cast<float>(a.box.half_width));
      b->CreateFixture(&shape, 1.0f);
      it = bodies_.emplace(a.id, b).first;
      b->GetUserData().pointer = reinterpret_cast<uintptr_t>(&it->first);
      continue;
    }
    b2Body* b = it->second;
    Vec2 cur(b->GetPosition().x, b->GetPosition().y);
    // Box2D moves a body at most b2_maxTranslation (2 m) a step: a pose that jumped farther (a car
    // moved or re-inserted by a scenario, a SUMO teleport) would be followed at 40 m/s over
    // many steps, sweeping through whatever lies between. It is placed at the new pose instead.
    if ((a.box.center - cur).norm() > 0.9 * b2_maxTranslation) {
      b->SetTransform(to_b2(a.box.center), static_cast<float>(a.box.yaw));
      b->SetLinearVelocity(to_b2(a.velocity));
      b->SetAngularVelocity(0.0f);
      continue;
    }
    b->SetLinearVelocity(to_b2((a.box.center - cur) / kTickSeconds));
    b->SetAngularVelocity(static_cast<float>(wrap_angle(a.box.yaw - b->GetAngle()) / kTickSeconds));
  }
  for (auto it = bodies_.begin(); it != bodies_.end();) {
    if (it->second->GetType() == b2_kinematicBody && !alive.count(it->first)) {
      b2_->DestroyBody(it->second);
      it = bodies_.erase(it);
    } else {
      ++it;
    }
  }
}

void World::collect_contacts() {
  contacts_.clear();
  std::unordered_map<std::string, const ActorState*> by_id;
  for (const auto& a : actors_) by_id[a.id] = &a;
  for (b2ContactEdge* ce = ego_->body()->GetContactList(); ce; ce = ce->next) {
    if (!ce->contact->IsTouching()) continue;
    auto* id = reinterpret_cast<const std::string*>(ce->other->GetUserData().pointer);
    if (!id) continue;
    auto it = by_id.find(*id);
    EgoContact c;
    c.other_id = *id;
    c.type_id = it != by_id.end() ? it->second->type_id : "static.prop";
    if (std::none_of(contacts_.begin(), contacts_.end(), [&](const EgoContact& x) { return x.other_id == c.other_id; }))
      contacts_.push_back(c);
  }
}

Status World::step(const Control& control) {
  if (!loaded_) return Status::error("world: step before load");
  Control c = control;
  c.steer = std::clamp(c.steer + noise_steer_, -1.0, 1.0);
  c.throttle = std::clamp(c.throttle + noise_throttle_, 0.0, 1.0);
  auto t0 = Clock::now();
  try {
    libsumo::Simulation::step();
    courses_.clear();
    timings_.sumo_us = us_since(t0);
    auto t1 = Clock::now();
    if (Status st = read_sumo_actors(); !st) return st;
    time_ += kTickSeconds;
    ++tick_;
    move_scripted(kTickSeconds);
    update_signal_colors();
    timings_.sync_us = us_since(t1);
  } catch (const std::exception& e) {
    return Status::error(fmt::format("SUMO error at t={:.2f}: {}", time_, e.what()));
  }
  auto t2 = Clock::now();
  sync_bodies();
  ego_->apply(c, setup_.weather.grip(), kTickSeconds);
  b2_->Step(static_cast<float>(kTickSeconds), 8, 3);
  ego_->sync(kTickSeconds);
  collect_contacts();
  timings_.box2d_us = us_since(t2);
  auto t3 = Clock::now();
  try {
    const EgoState& e = ego_->state();
    Vec2 front = e.position + e.forward() * (kEgoLength / 2);
    libsumo::Vehicle::moveToXY(kEgoId, "", -1, front.x(), front.y(), yaw_to_sumo_angle(e.yaw), 2);
  } catch (const std::exception& ex) {
    return Status::error(fmt::format("SUMO error moving the ego at t={:.2f}: {}", time_, ex.what()));
  }
  timings_.sumo_us += us_since(t3);
  return Status::ok();
}

double World::ego_speed_limit() const {
  auto q = lanes_.nearest(ego_->state().position, LaneKind::Driving);
  return q.found() ? lanes_.lane(q.lane).speed_limit : 13.89;
}

CriteriaTick World::criteria_tick() const {
  CriteriaTick t;
  t.tick = tick_;
  t.game_time = time_;
  t.ego = ego_->state();
  t.contacts = contacts_;
  t.lights = lights_;
  t.stop_signs = stop_signs_;
  double sum = 0;
  int n = 0;
  for (const auto& a : actors_)
    if (a.role == ActorRole::Background && (a.kind == ActorKind::Vehicle || a.kind == ActorKind::Bicycle)) {
      sum += a.speed;
      ++n;
    }
  t.background_count = n;
  t.background_mean_speed = n ? sum / n : 0.0;
  t.speed_limit = ego_speed_limit();
  return t;
}

Polyline World::vehicle_course(const std::string& id, double half_length, double* s0) const {
  auto it = courses_.find(id);
  if (it == courses_.end() || it->second.half_length != half_length) {
    Course c;
    c.half_length = half_length;
    c.line = compute_vehicle_course(id, half_length, &c.s0);
    it = courses_.insert_or_assign(id, std::move(c)).first;
  }
  *s0 = it->second.s0;
  return it->second.line;
}

Polyline World::compute_vehicle_course(const std::string& id, double half_length, double* s0) const {
  // The lanes ahead on the vehicle's route: the rest of its lane, then for each next lane the
  // junction's internal lane(s) leading to it. Enough for the forecast horizon, no more.
  constexpr double kMaxForecastSpeed = 20.0;  // m/s: the course covers this speed's reach
  const double horizon = kFutureSteps * kFutureDt * kMaxForecastSpeed;
  try {
    std::string lane = libsumo::Vehicle::getLaneID(id);
    int li = lanes_.find(lane);
    if (li < 0) return Polyline();
    std::vector<std::string> ahead;  // normal lanes after the current one, in order
    if (!lanes_.lane(li).in_junction) {
      for (const auto& bl : libsumo::Vehicle::getBestLanes(id))
        if (bl.laneID == lane) {
          for (const auto& c : bl.continuationLanes)
            if (!c.empty() && c != lane) ahead.push_back(c);
          break;
        }
    }
    std::vector<Vec2> pts = lanes_.lane(li).shape.points();
    const double pos = libsumo::Vehicle::getLanePosition(id) - half_length;
    double length = lanes_.lane(li).shape.length() - pos;
    auto append = [&](int l) {
      const auto& q = lanes_.lane(l).shape.points();
      for (const auto& p : q)
        if ((p - pts.back()).norm() > 1e-3) pts.push_back(p);
      length += lanes_.lane(l).shape.length();
    };
    std::string from = lane;
    size_t next = 0;
    for (int guard = 0; guard < 16 && length < horizon; ++guard) {
      // One step along the links: an internal lane has one way on; a normal lane takes the
      // link toward the next lane of the route.
      std::string to;
      auto links = lane_links_.find(from);
      if (links == lane_links_.end()) break;
      const bool internal_from = !from.empty() && from[0] == ':';
      for (const auto& [approached, via] : links->second) {
        if (internal_from) {  // (a turn split by an internal junction goes on through the next internal lane)
          to = (!via.empty() && via[0] == ':') ? via : approached;
          break;
        }
        if (next < ahead.size() && approached == ahead[next]) {
          to = via.empty() ? approached : via;
          break;
        }
      }
      if (to.empty()) break;
      const int lt = lanes_.find(to);
      if (lt < 0) break;
      if (!lanes_.lane(lt).in_junction) ++next;
      append(lt);
      from = to;
    }
    Polyline course(std::move(pts));
    *s0 = pos;
    return course;
  } catch (const std::exception&) {
    return Polyline();
  }
}

PrivilegedSnapshot World::snapshot(bool with_futures) const {
  PrivilegedSnapshot s;
  s.time = time_;
  s.ego = ego_->state();
  s.actors = actors_;
  s.lights = lights_;
  s.stop_signs = stop_signs_;
  s.speed_limit = ego_speed_limit();
  s.weather = setup_.weather;
  s.lanes = &lanes_;
  if (!with_futures) return s;
  std::unordered_map<std::string, const Script*> scripts;
  for (const auto& sc : scripts_) scripts[sc.spec.id] = &sc;
  Polyline course;
  double course_s0 = 0.0;
  for (auto& a : s.actors) {
    a.future.clear();
    course = Polyline();
    auto sc = scripts.find(a.id);
    for (int k = 1; k <= kFutureSteps; ++k) {
      double dt = k * kFutureDt;
      OrientedBox b = a.box;
      if (sc != scripts.end()) {  // exact: the script is deterministic once moving
        const Script& x = *sc->second;
        double sf = x.moving ? std::min(x.s + x.spec.speed * dt, x.path.length()) : x.s;
        b.center = x.path.at(sf);
        b.yaw = x.path.heading_at(sf);
      } else if (a.kind != ActorKind::Static) {
        // SUMO actors: along the lanes of their route (through the junction's internal lanes) at
        // the current speed, straight beyond the last one known.
        b.center = a.box.center + a.velocity * dt;
        if (a.kind != ActorKind::Pedestrian) {
          if (k == 1) course = vehicle_course(a.id, a.box.half_length, &course_s0);
          if (course.size() >= 2) {
            const double sf = course_s0 + a.speed * dt;
            if (sf <= course.length()) {
              b.center = course.at(sf);
              b.yaw = course.heading_at(sf);
            } else {
              const double yaw_end = course.heading_at(course.length());
              b.center = course.points().back() + heading_vec(yaw_end) * (sf - course.length());
              b.yaw = yaw_end;
            }
          }
        }
      }
      a.future.push_back(b);
    }
  }
  return s;
}

}  // namespace cvla
