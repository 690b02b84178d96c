// The closed-loop world of one route: SUMO (in-process libsumo) moves traffic, signals and
// pedestrians; Box2D moves the ego and resolves every contact; our scripts move scenario actors.
// libsumo holds one simulation per process, so at most one World may be loaded at a time.
#pragma once
#include <box2d/box2d.h>

#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "core/lane_map.h"
#include "core/route.h"
#include "core/scene.h"
#include "core/status.h"
#include "sim/criteria.h"
#include "sim/ego_dynamics.h"
#include "sim/world_setup.h"

namespace cvla {

constexpr double kTickSeconds = 0.05;  // 20 Hz, Bench2Drive's fixed step

// Microseconds spent per part of the last tick, for `criticvla bench sim`.
struct TickTimings {
  double sumo_us = 0, box2d_us = 0, sync_us = 0;
};

class World {
 public:
  World();
  ~World();
  World(const World&) = delete;
  World& operator=(const World&) = delete;

  // Builds the network (netconvert, cached), writes the traffic file, loads SUMO with the seed,
  // spawns the ego and every actor. Any error is returned, never thrown.
  Status load(const WorldSetup& setup, uint64_t seed, const std::string& cache_dir);
  // Advances the world one tick with the given ego control.
  Status step(const Control& control);
  void close();

  double time() const { return time_; }
  int tick() const { return tick_; }
  const EgoState& ego() const { return ego_->state(); }
  const DenseRoute& route() const { return route_; }
  const LaneMap& lanes() const { return lanes_; }
  const Weather& weather() const { return setup_.weather; }
  // Ego contacts of the last tick (every other body touching the ego), CARLA collision events.
  const std::vector<EgoContact>& contacts() const { return contacts_; }
  const std::vector<TrafficLightState>& lights() const { return lights_; }
  const std::vector<StopSign>& stop_signs() const { return stop_signs_; }
  // All actors now (SUMO vehicles and persons, scripted actors, props), without futures.
  const std::vector<ActorState>& actors() const { return actors_; }
  // Fills the privileged snapshot; futures are predicted (SUMO) or exact (scripted, props).
  PrivilegedSnapshot snapshot(bool with_futures) const;
  // Inputs of the criteria for this tick.
  CriteriaTick criteria_tick() const;
  double ego_speed_limit() const;
  const TickTimings& timings() const { return timings_; }
  // The course ahead of SUMO vehicle `id` along its route's lanes (with the junctions' internal
  // lanes), about 120 m; *s0 = where its centre is on it (`half_length` behind its front).
  // Empty when SUMO does not know the vehicle's lane. Computed once per vehicle between SUMO
  // steps (the snapshot's futures and the background's yield both ask each tick).
  Polyline vehicle_course(const std::string& id, double half_length, double* s0) const;
  // Control perturbation hooks for scenarios (e.g. ControlLoss): added to the next controls.
  void set_control_noise(double steer, double throttle) { noise_steer_ = steer, noise_throttle_ = throttle; }

 private:
  struct Body;  // a Box2D body mirroring one actor
  Status build_lane_map();
  Status build_route(const WorldSetup& s);
  void build_signals();
  void update_signal_colors();
  Status write_traffic_file(const WorldSetup& s, const std::string& path);
  Status read_sumo_actors();
  void move_scripted(double dt);
  void sync_bodies();
  void collect_contacts();

  WorldSetup setup_;
  bool loaded_ = false;
  double time_ = 0.0;
  int tick_ = 0;
  LaneMap lanes_;
  // Each lane's links as (approached lane, internal lane via which), read at load.
  std::unordered_map<std::string, std::vector<std::pair<std::string, std::string>>> lane_links_;
  struct Course {
    double half_length = 0, s0 = 0;
    Polyline line;
  };
  mutable std::unordered_map<std::string, Course> courses_;  // this tick's vehicle_course results
  Polyline compute_vehicle_course(const std::string& id, double half_length, double* s0) const;
  DenseRoute route_;
  std::vector<std::string> route_lanes_;  // lane ids the dense route runs on, in order
  std::unique_ptr<b2World> b2_;
  std::unique_ptr<EgoBody> ego_;
  std::vector<ActorState> actors_;
  std::unordered_map<std::string, b2Body*> bodies_;
  // Scripted actors' progress along their paths.
  struct Script {
    ScriptedActorSpec spec;
    Polyline path;
    double s = 0.0;
    bool moving = false, gone = false;
  };
  std::vector<Script> scripts_;
  // Traffic lights: one state per junction approach; which SUMO link index colours it.
  struct Approach {
    std::string tls;
    int link_index = 0;
  };
  std::vector<TrafficLightState> lights_;
  std::vector<Approach> approaches_;
  std::vector<StopSign> stop_signs_;
  std::vector<EgoContact> contacts_;
  std::unordered_map<std::string, std::pair<double, double>> sumo_dims_;  // id -> length, width
  double noise_steer_ = 0.0, noise_throttle_ = 0.0;
  TickTimings timings_;
};

}  // namespace cvla
