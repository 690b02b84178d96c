// Shared pieces of the mid-block scenario families (A-D, ParkingExit, SequentialLaneChange):
// the geometry parameters every such type draws, the road they build, props and parked cars,
// and a behaviour skeleton with the Bench2Drive life cycle (trigger at a route metre, optional
// 240 s ScenarioTimeout from the trigger, an end condition, clean-up at the end).
#pragma once
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "scenarios/behaviour.h"
#include "scenarios/catalog.h"
#include "scenarios/templates.h"
#include "sim/world_setup.h"

namespace cvla::midblock {

ParamSpec num(const std::string& name, double lo, double hi, const std::string& doc);
ParamSpec choice(const std::string& name, std::vector<std::string> choices, const std::string& doc);

// Ranges of the geometry parameters of one type.
struct GeometryRanges {
  double length_lo = 96, length_hi = 160;  // route metres
  double turn_max = 175;                   // |turn| (0: the type is always straight, no `turn`)
  double width_lo = 3.0, width_hi = 3.6;   // lane width
  double trigger_lo = 10, trigger_hi = 14; // route metre of the trigger
  int lanes_lo = 1, lanes_hi = 1;          // ego-direction driving lanes
  int back_lo = 1, back_hi = 1;            // opposite lanes
};
// length, turn, lane_width, speed_limit (km/h), trigger, and lanes / lanes_back when they vary.
std::vector<ParamSpec> geometry(const GeometryRanges& g);

// The road of a route: `base` completed from the parameters (length, turn, lane_width,
// speed_limit, lanes, lanes_back); a bend too tight for the road's width is lengthened.
Result<MidblockRoad> make_road(const ScenarioParams& p, MidblockRoadParams base);
// A route definition on `road` (network, route, weather, description).
RouteDefinition make_definition(const MidblockRoad& road, const ScenarioParams& p, const std::string& description);

PropSpec prop(const std::string& id, const std::string& type, const Pose2& pose, double half_length,
              double half_width, ActorRole role = ActorRole::Prop);
// Parked car meshes ("static.prop.mesh", layout) along the lane at lateral `y`, every 6.5-9 m with
// gaps, from route metre `from` to `to`, outside the keep-out intervals (route metres).
void park_along(WorldSetup& s, const MidblockRoad& road, Rng& rng, double y, double from, double to,
                const std::vector<std::pair<double, double>>& keep_out, const std::string& prefix = "parked");

// A car shifted toward the kerb inside a parking lane of width w: (w - half_width) / 4.
inline double kerb_push(double lane_w, double half_w) { return (lane_w - half_w) / 4.0; }

// The Bench2Drive scenario life cycle on a mid-block road.
class MidblockBehaviour : public ScenarioBehaviour {
 public:
  Status on_start(World& w, RouteCriteria& c) final;
  Status on_tick(World& w, RouteCriteria& c) final;
  void on_finish(World& w, RouteCriteria& c) final;

  double trigger_s = 12.0;
  bool use_timeout = false;  // the 240 s ScenarioTimeout from the trigger
  std::string edge;          // the route's first edge (for adding SUMO vehicles)
  // Scenario vehicles held still at their pose every tick until removed.
  std::vector<std::pair<PosedVehicle, Pose2>> statics;

  bool triggered() const { return triggered_; }
  bool ended() const { return ended_; }

 protected:
  virtual Status start(World& w, RouteCriteria& c) { return Status::ok(); }
  virtual Status before_trigger(World& w, RouteCriteria& c) { return Status::ok(); }
  virtual Status trigger(World& w, RouteCriteria& c) { return Status::ok(); }
  // After the trigger, every tick until it sets *end.
  virtual Status running(World& w, RouteCriteria& c, bool* end) { return Status::ok(); }
  // Once, when the scenario ends (end condition, timeout, or route end).
  virtual void finish(World& w, RouteCriteria& c) {}
  // After the end, every tick (e.g. actors that drive on).
  virtual Status after(World& w, RouteCriteria& c) { return Status::ok(); }
  void remove_static(const std::string& id);
  double trigger_time_ = 0;

 private:
  bool triggered_ = false, ended_ = false, timeout_ = false;
};

}  // namespace cvla::midblock
