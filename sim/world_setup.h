// Everything needed to build one route's world, as plain data. Scenarios produce it; the world
// consumes it. A route is fully defined by this value and its seed.
#pragma once
#include <string>
#include <vector>

#include "core/scene.h"
#include "sim/road_network.h"

namespace cvla {

// A SUMO vehicle or flow of the background (or of a scenario when role = Scenario).
struct TrafficSpec {
  std::string id;
  std::vector<std::string> edges;
  std::string vclass = "passenger";  // passenger, bicycle, emergency, truck
  double depart = 0.0;               // s; for flows the begin time
  double end = -1.0;                 // flows only: end time; < 0 means a single vehicle
  double period = 0.0;               // flows only: seconds between departures
  std::string depart_lane = "best";  // lane index as text, "best", "free", "random"
  std::string depart_pos = "base";   // metres as text, "base", "random_free"
  std::string depart_speed = "max";  // m/s as text or "max"
  double max_speed = 13.89;          // vType maxSpeed (m/s)
  double speed_factor = 0.7;         // vType speedFactor: share of the lane limit (Bench2Drive's 70 %)
  ActorRole role = ActorRole::Background;
};

// A SUMO person walking along edges (sidewalks and crossings).
struct PedestrianSpec {
  std::string id;
  std::vector<std::string> edges;
  double depart = 0.0;
  double depart_pos = 0.0;
  double arrival_pos = -1.0;  // < 0: end of the last edge
  double speed = 1.3;
};

// An actor moved by our own script along a world polyline: walkers darting out, cut-ins,
// debris. Its future is known exactly, so the snapshot carries ground-truth future boxes.
struct ScriptedActorSpec {
  std::string id;
  ActorKind kind = ActorKind::Pedestrian;
  ActorRole role = ActorRole::Scenario;
  std::string type_id = "walker.pedestrian";
  double half_length = 0.25, half_width = 0.25;
  std::vector<Vec2> path;  // world frame; the actor faces along the path
  double speed = 1.5;      // m/s once moving
  // Starts moving at start_time, or (when trigger_distance > 0) once the ego centre is within
  // trigger_distance of trigger_point, whichever comes first.
  double start_time = 1e9;
  Vec2 trigger_point = Vec2::Zero();
  double trigger_distance = -1.0;
  bool remove_at_end = false;  // vanish at the end of the path, else stay there
};

// A static prop (parked car, cone, barrier, debris): layout for the collision criterion.
struct PropSpec {
  std::string id;
  std::string type_id = "static.prop.mesh";
  ActorRole role = ActorRole::Parked;
  OrientedBox box;
};

struct WorldSetup {
  NetworkSpec network;
  std::vector<std::string> route_edges;  // the ego's route
  // SUMO lane ids the route drives on where a lane links to the next edge more than once (a lane
  // change the route makes across a node, with the straight link kept for traffic); may be empty.
  std::vector<std::string> route_lanes;
  int ego_lane = 0;          // driving lane on the first edge, 0 = rightmost driving lane
  double start_s = 5.0;      // metres along that lane
  double end_margin = 5.0;   // route ends this far before the last edge's end
  double start_speed = 0.0;  // m/s
  std::vector<TrafficSpec> traffic;
  std::vector<PedestrianSpec> pedestrians;
  std::vector<ScriptedActorSpec> scripted;
  std::vector<PropSpec> props;
  Weather weather;
  // Traffic lights held in a fixed state string for the whole route (tls id -> state), e.g. to
  // make a smoke route's light red on arrival.
  std::vector<std::pair<std::string, std::string>> fixed_tls_states;
};

}  // namespace cvla
