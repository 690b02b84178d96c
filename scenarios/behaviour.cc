#include "scenarios/behaviour.h"

#include <fmt/format.h>
#include <libsumo/libsumo.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "sim/world.h"

namespace cvla {

double ScenarioBehaviour::progress(const World& w, const RouteCriteria& c) {
  const auto& cum = w.route().cumulative();
  if (cum.empty()) return 0.0;
  return cum[std::min<size_t>(static_cast<size_t>(std::max(0, c.route_index())), cum.size() - 1)];
}

double ScenarioBehaviour::tta(const World& w, const Vec2& p) {
  double v = w.ego().speed;
  double d = (w.ego().position - p).norm();
  return v > 1e-3 ? d / v : std::numeric_limits<double>::infinity();
}

bool ScenarioBehaviour::tta_trigger(const World& w, const Vec2& p, double t, double d) {
  return tta(w, p) < t || (w.ego().position - p).norm() < d;
}

const ActorState* ScenarioBehaviour::actor(const World& w, const std::string& id) {
  for (const auto& a : w.actors())
    if (a.id == id) return &a;
  return nullptr;
}

RouteHooks::RouteHooks(BackgroundConfig cfg, uint64_t bg_seed, std::unique_ptr<ScenarioBehaviour> behaviour)
    : bg_(std::move(cfg), bg_seed), behaviour_(std::move(behaviour)) {
  if (behaviour_) behaviour_->bg = &bg_;
}

Status RouteHooks::on_start(World& w, RouteCriteria& c) {
  if (behaviour_) {
    if (Status st = behaviour_->on_start(w, c); !st) return st;
  }
  return bg_.on_start(w, c);
}

Status RouteHooks::on_tick(World& w, RouteCriteria& c) {
  if (behaviour_) {
    if (Status st = behaviour_->on_tick(w, c); !st) return st;
  }
  return bg_.on_tick(w, c);
}

void RouteHooks::on_finish(World& w, RouteCriteria& c) {
  if (behaviour_) behaviour_->on_finish(w, c);
  bg_.on_finish(w, c);
}

std::function<std::unique_ptr<ScenarioHooks>()> make_route_hooks(
    const BackgroundConfig& cfg, const ScenarioParams& p,
    std::function<std::unique_ptr<ScenarioBehaviour>()> make_behaviour) {
  uint64_t bg_seed = derive_seed(p.seed ^ splitmix64(p.run_seed), "route-run");
  return [cfg, bg_seed, make_behaviour]() -> std::unique_ptr<ScenarioHooks> {
    std::unique_ptr<ScenarioBehaviour> b = make_behaviour ? make_behaviour() : nullptr;
    if (b) b->rng = Rng(bg_seed, "behaviour");
    return std::make_unique<RouteHooks>(cfg, bg_seed, std::move(b));
  };
}

// ---- PosedVehicle -----------------------------------------------------------------------------

namespace {
double yaw_to_sumo_angle(double yaw) { return pymod(90.0 - rad2deg(yaw), 360.0); }
}  // namespace

Status PosedVehicle::add(const Pose2& c, const std::string& edge) const {
  try {
    std::string type = "vt_" + id;
    libsumo::VehicleType::copy(vclass == "bicycle" ? "DEFAULT_BIKETYPE" : "DEFAULT_VEHTYPE", type);
    libsumo::VehicleType::setVehicleClass(type, vclass);
    libsumo::VehicleType::setLength(type, length);
    libsumo::VehicleType::setWidth(type, width);
    libsumo::VehicleType::setMinGap(type, 0.5);
    libsumo::VehicleType::setMaxSpeed(type, 60.0);
    std::string route = "rt_" + id;
    libsumo::Route::add(route, {edge});
    libsumo::Vehicle::add(id, route, type, "now", "best", "0", "0");
    libsumo::Vehicle::setSpeedMode(id, 0);
    libsumo::Vehicle::setLaneChangeMode(id, 0);
  } catch (const std::exception& e) {
    return Status::error(fmt::format("scenario vehicle {}: {}", id, e.what()));
  }
  return place(c);
}

Status PosedVehicle::place(const Pose2& c) const {
  try {
    Vec2 front = c.p + c.forward() * (length / 2);
    libsumo::Vehicle::moveToXY(id, "", -1, front.x(), front.y(), yaw_to_sumo_angle(c.yaw), 2);
  } catch (const std::exception& e) {
    return Status::error(fmt::format("scenario vehicle {}: {}", id, e.what()));
  }
  return Status::ok();
}

Status PosedVehicle::remove() const {
  try {
    libsumo::Vehicle::remove(id);
  } catch (const std::exception&) {
  }
  return Status::ok();
}

// ---- LaneStream ---------------------------------------------------------------------------------

namespace {

// B-oncoming (bench2drive_scenarios.md): the stream's cars brake for vehicles ahead, detected
// 10 m + 1.6 s x speed ahead within their own width.
constexpr double kStreamDetectBase = 10.0;  // m
constexpr double kStreamDetectTime = 1.6;   // s
// How hard they brake for the ego: a full stop (the original's cars set their speed to the
// hazard's at once; a car brakes with about 8 m/s^2 at most).
constexpr double kStreamHazardDecel = 8.0;  // m/s^2

// Is any part of the ego, facing the car `a`, in `lane` (the car's) ahead of it within its
// detection range? (An ego going the car's way is a leader that SUMO's car-following handles.)
bool ego_ahead_in_lane(const World& w, const Lane& lane, const ActorState& a) {
  if (std::cos(wrap_angle(w.ego().yaw - a.box.yaw)) > 0.0) return false;
  const PolylineProjection pc = lane.shape.project(a.box.center);
  const double front = pc.s + a.box.half_length;
  const double reach = kStreamDetectBase + kStreamDetectTime * a.speed;
  double s_min = std::numeric_limits<double>::infinity(), s_max = -s_min, l_min = s_min, l_max = -s_min;
  for (const Vec2& c : w.ego().box().corners()) {
    const PolylineProjection pr = lane.shape.project(c);
    s_min = std::min(s_min, pr.s), s_max = std::max(s_max, pr.s);
    l_min = std::min(l_min, pr.lateral), l_max = std::max(l_max, pr.lateral);
  }
  return s_max > front && s_min < front + reach && l_min < a.box.half_width && l_max > -a.box.half_width;
}

}  // namespace

Status LaneStream::start(Rng& rng) {
  if (running_) return Status::ok();
  try {
    route_ = fmt::format("rt_{}_{}", prefix, lane);
    std::vector<std::string> edges = {lane.substr(0, lane.rfind('_'))};
    try {
      libsumo::Route::add(route_, edges);
    } catch (const std::exception&) {
      // already added by an earlier start of the same stream
    }
    std::string type = "vt_" + prefix;
    try {
      libsumo::VehicleType::copy("DEFAULT_VEHTYPE", type);
      libsumo::VehicleType::setLength(type, 4.6);
      libsumo::VehicleType::setWidth(type, 1.85);
      libsumo::VehicleType::setMinGap(type, 2.5);
      libsumo::VehicleType::setSpeedFactor(type, 1.0);
      libsumo::VehicleType::setSpeedDeviation(type, 0.0);
      libsumo::VehicleType::setImperfection(type, 0.0);
      libsumo::VehicleType::setMaxSpeed(type, 40.0);
    } catch (const std::exception&) {
    }
  } catch (const std::exception& e) {
    return Status::error(fmt::format("stream {}: {}", prefix, e.what()));
  }
  running_ = true;
  gap_ = rng.uniform(gap_lo, gap_hi);
  return spawn(rng);
}

Status LaneStream::spawn(Rng& rng) {
  std::string id = fmt::format("{}_{}", prefix, counter_++);
  try {
    std::string idx = lane.substr(lane.rfind('_') + 1);
    libsumo::Vehicle::add(id, route_, "vt_" + prefix, "now", idx, fmt::format("{:.2f}", source_pos),
                          fmt::format("{:.2f}", speed));
    libsumo::Vehicle::setLaneChangeMode(id, 0);
    libsumo::Vehicle::setSpeed(id, speed);
  } catch (const std::exception& e) {
    return Status::error(fmt::format("stream {}: {}", prefix, e.what()));
  }
  cars_.push_back(id);
  fresh_.push_back(id);
  gap_ = rng.uniform(gap_lo, gap_hi);
  return Status::ok();
}

Status LaneStream::tick(const World& w, Rng& rng) {
  if (!running_) return Status::ok();
  std::vector<std::string> keep;
  double last_pos = std::numeric_limits<double>::infinity();
  bool last_alive = false;
  std::vector<std::string> pending;
  try {
    pending = libsumo::Simulation::getPendingVehicles();
  } catch (const std::exception&) {
  }
  // Cars added since the last SUMO step are neither pending nor in the world yet (start() spawns
  // the first one right before the first tick): they count as pending once. (Before, the first
  // car was dropped here at once, and the next one spawned right behind it.)
  const std::vector<std::string> fresh = std::move(fresh_);
  fresh_.clear();
  for (const auto& id : cars_) {
    bool is_pending = std::find(pending.begin(), pending.end(), id) != pending.end() ||
                      std::find(fresh.begin(), fresh.end(), id) != fresh.end();
    if (is_pending) {
      keep.push_back(id);
      if (id == cars_.back()) last_alive = true, last_pos = source_pos;
      continue;
    }
    const ActorState* a = ScenarioBehaviour::actor(w, id);
    if (!a) continue;  // arrived
    try {
      std::string l = libsumo::Vehicle::getLaneID(id);
      double pos = libsumo::Vehicle::getLanePosition(id);
      if (l == lane && pos > sink_pos) {
        libsumo::Vehicle::remove(id);
        continue;
      }
      if (int li = w.lanes().find(lane); li >= 0 && l == lane) {
        const bool detected = ego_ahead_in_lane(w, w.lanes().lane(li), *a);
        auto it = std::find(braking_.begin(), braking_.end(), id);
        const bool braking = it != braking_.end();
        if (detected && !braking) {
          libsumo::Vehicle::setDecel(id, kStreamHazardDecel);
          libsumo::Vehicle::setSpeed(id, 0.0);
          braking_.push_back(id);
        } else if (!detected && braking) {
          libsumo::Vehicle::setDecel(id, libsumo::VehicleType::getDecel("vt_" + prefix));
          libsumo::Vehicle::setSpeed(id, speed);
          braking_.erase(it);
        }
      }
      if (id == cars_.back()) {
        last_alive = true;
        last_pos = l == lane ? pos : std::numeric_limits<double>::infinity();
      }
    } catch (const std::exception&) {
      continue;
    }
    keep.push_back(id);
  }
  cars_ = keep;
  braking_.erase(std::remove_if(braking_.begin(), braking_.end(),
                                [&](const std::string& id) { return std::find(keep.begin(), keep.end(), id) == keep.end(); }),
                 braking_.end());
  if (!last_alive || last_pos - source_pos > gap_) return spawn(rng);
  return Status::ok();
}

void LaneStream::stop() {
  for (const auto& id : cars_) {
    try {
      libsumo::Vehicle::remove(id);
    } catch (const std::exception&) {
    }
  }
  cars_.clear();
  fresh_.clear();
  braking_.clear();
  running_ = false;
}

}  // namespace cvla
