// The keyframe log of one route: what the report's route page draws (bird's-eye keyframes with
// the agent's rough and refined plans and its critique, and the speed profile). Built by the
// worker from the per-tick observer, carried in the `result` message, stored by the coordinator
// (Store::put_frames) and rendered by web/.
//
// Layout (JSON object, version 1; coordinates world frame, metres, 2 decimals; angles radians):
//   {"version": 1, "every_s": 1.0,
//    "route": [[x, y], ...]                       the global plan, a point every ~5 m
//    "speed": [[t, v], ...]                       every kSpeedEveryTicks ticks (4 Hz)
//    "keyframes": [{"t": s, "ego": [x, y, yaw, half_length, half_width], "v": m/s,
//                   "plan": {"route": [[x, y] x20], "speed": [[x, y] x10]} | null,   ego frame
//                   "rough": {...} | null,                                           ego frame
//                   "critique": "..." (omitted when empty),
//                   "actors": [[id, kind, x, y, yaw, half_length, half_width], ...], within kActorRange
//                   "light": "red" | "yellow" | "green" | absent (nearest head within 40 m),
//                   "event": "collision with <id>" (only on keyframes taken for an event)}]}
// Keyframes are taken every `every_ticks` ticks and on the first tick of every new ego contact;
// at most kMaxKeyframes are kept (beyond that every other one is dropped, so a long route still
// spans its whole length). A route of 2000 ticks gives a log of about 60-120 KB.
#pragma once
#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "core/agent.h"
#include "core/scene.h"

namespace cvla {

class World;

class KeyframeLog {
 public:
  static constexpr int kSpeedEveryTicks = 5;
  static constexpr int kMaxKeyframes = 120;
  static constexpr double kActorRange = 40.0;

  explicit KeyframeLog(int every_ticks = 20) : every_ticks_(every_ticks < 1 ? 1 : every_ticks) {}

  // The route runner's per-tick observer; `out` is the agent's output of this tick (null on ticks
  // where the agent was not called).
  void on_tick(const World& world, const SensorFrame& frame, const AgentOutput* out);
  // The log so far (the layout above).
  nlohmann::json to_json() const;

 private:
  int every_ticks_;
  int ticks_ = 0;
  int stride_ = 1;  // keep every stride_-th periodic keyframe once the cap was hit
  int periodic_ = 0;
  AgentOutput last_;  // the agent's latest output (held between its calls)
  bool have_last_ = false;
  std::set<std::string> contacts_;
  nlohmann::json route_ = nlohmann::json::array();
  nlohmann::json speed_ = nlohmann::json::array();
  nlohmann::json keyframes_ = nlohmann::json::array();
};

}  // namespace cvla
