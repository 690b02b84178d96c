// Background traffic around the ego (spec bench2drive_scenarios.md section 5): one manager per
// route, composed with the route's scenario behaviour (scenarios/behaviour.h). It drives SUMO
// through libsumo from the scenario hooks, after the agent has acted each tick.
//
// Road mode (the ego between junctions):
//  - every same-direction lane of the ego's road (route edges joined by "fake" junctions, i.e.
//    junctions without crossing movements) gets `cars_ahead` cars ahead and `cars_behind` behind,
//    `spacing` metres apart, at route start, never past a junction and never within
//    `min_spawn_distance` of the ego;
//  - a per-lane source trails `source_behind` metres behind the ego and spawns when the lane's
//    last car is more than `spacing` from it (at most `cars_behind` cars behind); the new car
//    starts at min(ego speed, the lane's last car's speed);
//  - a lane with more than `cars_ahead` cars ahead loses its front-most car;
//  - target speeds every tick: ahead of the ego 100 % of the ego's speed limit within
//    r_min = 30 m + 1.7 s * v_ego (+ extra space), falling linearly to 0 % at r_max = r_min + 15 m;
//    behind the ego up to 200 %; all capped at 90 km/h and at B-cap.
// Oncoming lanes: a source `2 * oncoming_spacing` metres ahead of the ego (80 m by default,
// never inside a junction) spawns whenever its previous car is more than `oncoming_spacing`
// away; cars more than 80 m behind the ego are deleted.
// Junction mode (from 30 m + 1.5 s * v_ego before a real junction of the route until the ego has
// left it): every non-route entry lane gets a source `junction_source_distance` upstream (at
// least 15 m; active with probability 0.8; one car every 15 m; at most 6 alive), the route's exit
// lanes are seeded with up to 2 cars (30 m past the exit, then 15 m); cars in the junction obey
// signals and pick turns at random. Leaving the junction deletes the cars that are neither on
// the route's road nor on its oncoming lanes.
//
// Vehicles have ids "bg_<n>" (the world counts them as background), lane changes off, random
// routes through the network from the lane they spawn on, seeded from the route's seeds.
//
// Scenario hooks (section 5, "Scenario hooks"): every setter takes effect on the next tick.
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/rng.h"
#include "sim/route_runner.h"

namespace cvla {

struct BackgroundConfig {
  bool enabled = true;
  int cars_ahead = 2, cars_behind = 2;  // per same-direction lane (road mode)
  double spacing = 15.0;                // m between road-mode cars and their source gap
  double min_spawn_distance = 20.0;     // nothing spawns closer to the ego
  double source_behind = 30.0;          // road-mode source behind the ego
  bool oncoming = true;
  double oncoming_spacing = 40.0;       // one oncoming car every this many metres
  double oncoming_delete_behind = 80.0;
  double junction_source_distance = 40.0, junction_min_source = 15.0, junction_active_p = 0.8;
  double junction_spacing = 15.0;
  int junction_max_cars = 6;
  int exit_cars = 2;
  double exit_first = 30.0;
  double max_speed = 25.0;              // 90 km/h
  double min_lane_width = 2.25;         // narrower lanes get no spawns
  double min_gap = 10.0;                // SUMO minGap of background cars (the 10 m TM gap)
  // Speed of the cars placed behind the ego at route start (< 0: the ego's speed, i.e. standing
  // at a standing start). ParkingExit sets the lane limit so traffic flows past the parked ego.
  double behind_start_speed = -1.0;
  // SUMO lane ids that never get background cars (e.g. a parking strip modelled as a lane).
  std::vector<std::string> closed_lanes;
};

// The speed that stops SUMO vehicle `id` (box centre, speed, half sizes) a metre short of the
// ego standing in its course ahead, as CARLA's traffic manager brakes for it; -1 when its course
// is clear up to `look` metres (< 0: its braking distance + 2 s + 8 m). Background cars and flow
// cars that respect vehicles use it; the emergency vehicle as its bounding-box hazard check.
double ego_yield_speed(const World& w, const std::string& id, const Vec2& centre, double speed, double half_length,
                       double half_width, double look = -1);

class BackgroundTraffic : public ScenarioHooks {
 public:
  // `seed` should mix the route's seed and the run seed (make_route_hooks does).
  BackgroundTraffic(BackgroundConfig cfg, uint64_t seed);
  ~BackgroundTraffic() override;

  Status on_start(World& w, RouteCriteria& c) override;
  Status on_tick(World& w, RouteCriteria& c) override;
  void on_finish(World& w, RouteCriteria& c) override;

  // ---- Scenario hooks ------------------------------------------------------------------
  // B-space, one shot: cars in the ego's lane within `metres` ahead are moved forward beyond
  // it (deleted when there is no room); at route start nothing spawns there.
  void clear_lane_ahead(double metres);
  // Extra space kept ahead of the ego by the speed profile (r_min and r_max grow by it).
  void set_extra_space(double metres);
  // B-cap: every background car limited to `kmh`; <= 0 lifts the cap.
  void set_speed_cap(double kmh);
  // Hard brake: cars ahead of the ego on its road (any lane) target 0 while on.
  void stop_front(bool on);
  // Cars behind the ego on its road target 0 while on (door opening).
  void stop_behind(bool on);
  // Removes (closed = true: deletes its cars, no more spawns) or re-adds one SUMO lane.
  void close_lane(const std::string& lane_id, bool closed);
  // The ego's current route lane (closed or not), for close_lane.
  std::string ego_lane_id() const { return ego_lane_; }
  // Road-mode spacing (ParkingExit: 25 m).
  void set_road_spacing(double metres);
  // Oncoming sources on/off; off also deletes the oncoming cars ahead of the ego.
  void set_oncoming(bool on);
  // Oncoming spacing (the source then sits at twice the spacing); <= 0 restores the default.
  void set_oncoming_spacing(double metres);
  // The road-mode sources behind the ego on/off.
  void set_route_sources(bool on);
  // Oncoming clear-out (pedestrian crossings): oncoming background cars within `delete_radius`
  // of the point are deleted, those within `stop_radius` held at 0 until release_stopped().
  void oncoming_clearout(const Vec2& point, double delete_radius = 20.0, double stop_radius = 30.0);
  void release_stopped();
  // Junction takeover (B-junction) of the route's next (or current) junction.
  void junction_clear(bool on);     // delete cars inside it, and any that enter, while on
  void clear_ego_entry();           // one shot: delete cars on the ego's entry lanes ahead of it
  void freeze_entries(bool on);     // cars on non-route entry lanes held at 0 while on
  void set_entry_sources(bool on);  // junction entry sources on/off
  void extend_exit(double metres);  // exit seeding this much further down; cars there pushed

  // ---- Introspection ----------------------------------------------------------------------
  bool junction_mode() const { return junction_ >= 0; }
  // Background vehicles alive now (ids).
  std::vector<std::string> vehicles() const;
  int spawned() const { return counter_; }
  // Route-track metre of the ego and of a world point (the route extended over its first and
  // last lanes), for behaviours that reason "ahead / behind".
  double ego_track_s() const { return ego_s_; }
  double track_s(const Vec2& p) const;
  const BackgroundConfig& config() const { return cfg_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  BackgroundConfig cfg_;
  int counter_ = 0;
  int junction_ = -1;
  double ego_s_ = 0;
  std::string ego_lane_;
};

}  // namespace cvla
