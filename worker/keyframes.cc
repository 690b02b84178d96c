#include "worker/keyframes.h"

#include <cmath>

#include "sim/world.h"

namespace cvla {

namespace {

double r2(double x) { return std::round(x * 100.0) / 100.0; }

nlohmann::json plan_json(const Plan& p) {
  nlohmann::json route = nlohmann::json::array(), speed = nlohmann::json::array();
  for (const auto& q : p.route) route.push_back({r2(q.x()), r2(q.y())});
  for (const auto& q : p.speed) speed.push_back({r2(q.x()), r2(q.y())});
  return {{"route", route}, {"speed", speed}};
}

const char* light_name(SignalColor c) {
  switch (c) {
    case SignalColor::Red: return "red";
    case SignalColor::Yellow: return "yellow";
    case SignalColor::Green: return "green";
    case SignalColor::Off: break;
  }
  return nullptr;
}

}  // namespace

void KeyframeLog::on_tick(const World& world, const SensorFrame& frame, const AgentOutput* out) {
  if (++ticks_ == 1) {
    const DenseRoute& r = world.route();
    double next = 0;
    for (size_t i = 0; i < r.size(); ++i)
      if (r.cumulative()[i] >= next || i + 1 == r.size()) {
        route_.push_back({r2(r[i].p.x()), r2(r[i].p.y())});
        next = r.cumulative()[i] + 5.0;
      }
  }
  if (out) {
    last_ = *out;
    have_last_ = true;
  }
  const EgoState& ego = world.ego();
  if (ticks_ % kSpeedEveryTicks == 0) speed_.push_back({r2(frame.time), r2(ego.speed)});

  std::string event;
  for (const auto& c : world.contacts())
    if (contacts_.insert(c.other_id).second && event.empty()) event = "collision with " + c.other_id;
  bool periodic = ticks_ % every_ticks_ == 1 || every_ticks_ == 1;
  if (periodic) periodic = periodic_++ % stride_ == 0;
  if (!periodic && event.empty()) return;

  nlohmann::json k;
  k["t"] = r2(frame.time);
  k["ego"] = {r2(ego.position.x()), r2(ego.position.y()), r2(ego.yaw), r2(ego.half_length), r2(ego.half_width)};
  k["v"] = r2(ego.speed);
  k["plan"] = have_last_ && last_.plan ? plan_json(*last_.plan) : nlohmann::json();
  k["rough"] = have_last_ && last_.rough_plan ? plan_json(*last_.rough_plan) : nlohmann::json();
  if (have_last_ && !last_.critique.empty()) k["critique"] = last_.critique;
  nlohmann::json actors = nlohmann::json::array();
  for (const auto& a : world.actors()) {
    if ((a.box.center - ego.position).norm() > kActorRange) continue;
    actors.push_back({a.id, to_string(a.kind), r2(a.box.center.x()), r2(a.box.center.y()), r2(a.box.yaw),
                      r2(a.box.half_length), r2(a.box.half_width)});
  }
  k["actors"] = std::move(actors);
  double best = 40.0;
  const char* light = nullptr;
  for (const auto& l : world.lights()) {
    double d = (l.location - ego.position).norm();
    if (d < best && light_name(l.color)) best = d, light = light_name(l.color);
  }
  if (light) k["light"] = light;
  if (!event.empty()) k["event"] = event;
  keyframes_.push_back(std::move(k));

  if (static_cast<int>(keyframes_.size()) >= kMaxKeyframes) {  // thin: every other periodic one goes
    nlohmann::json kept = nlohmann::json::array();
    int n = 0;
    for (auto& f : keyframes_)
      if (f.contains("event") || n++ % 2 == 0) kept.push_back(std::move(f));
    keyframes_ = std::move(kept);
    stride_ *= 2;
  }
}

nlohmann::json KeyframeLog::to_json() const {
  return {{"version", 1}, {"every_s", every_ticks_ * stride_ * kTickSeconds}, {"route", route_},
          {"speed", speed_},
          {"keyframes", keyframes_}};
}

}  // namespace cvla
