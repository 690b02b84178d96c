// The world as the engine and the criteria see it: plain data, no simulator types.
#pragma once
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/geometry.h"

namespace cvla {

class LaneMap;

enum class ActorKind { Vehicle, Bicycle, Pedestrian, Static };
// Who put the actor there: background traffic counts for min-speed; parked cars and props are layout.
enum class ActorRole { Background, Scenario, Parked, Prop, Emergency };

const char* to_string(ActorKind k);
const char* to_string(ActorRole r);

// Number and spacing of the privileged future boxes: the speed waypoints' instants (the first
// ten: 0.25 s ... 2.5 s), continued to 6 s, the expert's junction-check horizon.
constexpr int kFutureSteps = 24;
constexpr double kFutureDt = 0.25;

struct ActorState {
  std::string id;
  ActorKind kind = ActorKind::Vehicle;
  ActorRole role = ActorRole::Background;
  // CARLA-style type string used by the collision classifier, e.g. "vehicle.car",
  // "vehicle.bicycle", "walker.pedestrian", "static.prop.mesh", "static.prop.cone".
  std::string type_id;
  OrientedBox box;
  Vec2 velocity = Vec2::Zero();
  double speed = 0.0;
  // Boxes at t + 0.25 s ... t + kFutureSteps * 0.25 s in the privileged snapshot (exact for
  // scripted actors, along their route's lanes for SUMO vehicles); empty elsewhere.
  std::vector<OrientedBox> future;
};

enum class SignalColor { Red, Yellow, Green, Off };
const char* to_string(SignalColor c);

// One stop line of a traffic light: where an approach lane meets the junction.
struct StopLine {
  std::string lane_id;
  Vec2 point = Vec2::Zero();    // centre of the lane at the stop line
  Vec2 forward = Vec2(1, 0);    // lane direction there (unit)
  double lane_width = 3.2;
};

// A traffic light as Bench2Drive sees one: one head per junction approach.
struct TrafficLightState {
  std::string id;
  Vec2 location = Vec2::Zero();  // the head's position (also its trigger-volume centre)
  SignalColor color = SignalColor::Green;
  std::vector<StopLine> stop_lines;
};

struct StopSign {
  std::string id;
  Vec2 location = Vec2::Zero();       // the sign's position
  Vec2 trigger_center = Vec2::Zero();  // trigger volume centre (on the lane, before the line)
  Vec2 trigger_extent = Vec2(1.5, 1.5);  // half sizes; the test uses an axis-aligned box of 1.2x
  std::string lane_id;
};

struct Weather {
  int preset = 0;
  double cloudiness = 5, precipitation = 0, puddles = 0, wetness = 0, wind = 10;
  double sun_altitude = 90, fog_density = 2;
  bool night() const { return sun_altitude < 0; }
  bool rain() const { return precipitation >= 20; }
  bool fog() const { return fog_density >= 40; }
  // Tyre grip multiplier: a dry road 1.0, a soaked one 0.7.
  double grip() const;
};

struct EgoState {
  Vec2 position = Vec2::Zero();  // centre of the bounding box
  double yaw = 0.0;
  Vec2 velocity = Vec2::Zero();
  Vec2 acceleration = Vec2::Zero();  // world frame, m/s^2
  double yaw_rate = 0.0;             // rad/s, counter-clockwise
  double speed = 0.0;                // horizontal speed, m/s
  double half_length = 2.45;
  double half_width = 0.93;
  double wheelbase = 2.9;
  Vec2 forward() const { return heading_vec(yaw); }
  OrientedBox box() const { return {position, yaw, half_length, half_width}; }
  Pose2 pose() const { return {position, yaw}; }
};

// Everything a privileged driver (expert, critic creator, report) may know about this instant.
struct PrivilegedSnapshot {
  double time = 0.0;
  EgoState ego;
  std::vector<ActorState> actors;
  std::vector<TrafficLightState> lights;
  std::vector<StopSign> stop_signs;
  double speed_limit = 13.89;  // m/s on the ego's lane
  Weather weather;
  const LaneMap* lanes = nullptr;  // owned by the world, valid for the route
  // Route progress: index into the dense route of the furthest passed point.
  int route_index = 0;
};

// A camera or raster image: row-major, 8-bit, `channels` per pixel (3 = BGR).
struct Image {
  int width = 0, height = 0, channels = 3;
  std::vector<uint8_t> data;
  bool empty() const { return data.empty(); }
};

// What a sensor-only agent receives each step.
// SensorFrame::past_speed's spacing: 5 ticks at 20 Hz = 0.25 s, the spacing of the dataset's kept
// frames (sim.collect.every's default).
constexpr int kPastSpeedTicks = 5;
// Standing still: speed below kStillSpeed. The collection thins the frames of an ego that has
// stood for more than kStillGrace s (sim.collect.still_every), so the dataset knows no past speed
// there; the model agent presents such frames the same way (agent.standing_history).
constexpr double kStillSpeed = 0.1;  // m/s
constexpr double kStillGrace = 2.0;  // s

// How long the ego has stood still, from its frames in time order: the one rule behind the
// collection's thinning and the model agent's presentation of it.
class StillClock {
 public:
  void update(double time, double speed) {
    if (speed >= kStillSpeed) since_ = -1.0;
    else if (since_ < 0) since_ = time;
  }
  // Standing for more than kStillGrace s at `time` (the last update's).
  bool long_stand(double time) const { return since_ >= 0 && time - since_ > kStillGrace; }
  void reset() { since_ = -1.0; }

 private:
  double since_ = -1.0;  // when the ego stopped, -1 while moving
};

struct SensorFrame {
  double time = 0.0;
  int step = 0;
  Image front;
  Image rear;  // empty unless enabled
  double speed = 0.0;
  // GNSS position and compass heading (world frame, noise-free), as the leaderboard's GPS + IMU.
  Vec2 gnss = Vec2::Zero();
  double compass = 0.0;
  // Next route target points in the ego frame (x forward, y left), nearest first.
  std::vector<Vec2> target_points;
  // The ego's speed 0.25 s and 0.5 s before this frame (odometry), where known. The simulator
  // leaves them unknown; the model agent fills them from the frames it has seen, for a critic
  // that reads the ego's recent motion (ModelConfig::speed_history). past_speed[k] is the speed
  // (k + 1) * kPastSpeedTicks ticks before `step`.
  std::array<double, 2> past_speed{};
  std::array<bool, 2> past_speed_known{};
};

// A planned action in the ego frame: 20 route points at 1..20 m, 10 speed points at 0.25..2.5 s.
constexpr int kRoutePoints = 20;
constexpr int kSpeedPoints = 10;
struct Plan {
  std::array<Vec2, kRoutePoints> route{};
  std::array<Vec2, kSpeedPoints> speed{};
};

struct Control {
  double steer = 0.0;     // [-1, 1], positive turns left
  double throttle = 0.0;  // [0, 1]
  double brake = 0.0;     // [0, 1]
};

}  // namespace cvla
