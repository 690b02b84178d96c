// Road networks as SUMO plain XML (nodes, edges, connections, traffic lights), compiled by
// netconvert into a .net.xml that is cached by the content hash of its inputs.
#pragma once
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/status.h"

namespace cvla {

struct NodeSpec {
  std::string id;
  Vec2 p = Vec2::Zero();
  // netconvert node type: priority, traffic_light, priority_stop, allway_stop, right_before_left,
  // dead_end.
  std::string type = "priority";
};

// One edge. Lanes from the right: [sidewalk] [parking] [bike] driving lanes...
struct EdgeSpec {
  std::string id, from, to;
  int driving_lanes = 1;
  double speed = 13.89;  // m/s
  double lane_width = 3.5;
  double sidewalk_width = 0.0;  // 0 = no sidewalk
  double parking_width = 0.0;   // 0 = no parking lane
  double bike_width = 0.0;      // 0 = no bike lane
  int priority = 1;
  std::vector<Vec2> shape;  // optional inner geometry (without the end nodes)
};

struct ConnectionSpec {
  std::string from, to;
  int from_lane = -1, to_lane = -1;  // -1: let netconvert choose
};

struct NetworkSpec {
  std::vector<NodeSpec> nodes;
  std::vector<EdgeSpec> edges;
  std::vector<ConnectionSpec> connections;
  bool crossings = true;  // guess pedestrian crossings where sidewalks meet
  // Traffic light program timing (static programs netconvert builds).
  double tls_green = 20.0, tls_yellow = 3.0;
  std::string nodes_xml() const;
  std::string edges_xml() const;
  std::string connections_xml() const;
  // Hash of every netconvert input, options included.
  uint64_t content_hash() const;
  // Lane index of the first driving lane on an edge (after sidewalk/parking/bike lanes).
  int first_driving_lane(const std::string& edge_id) const;
  const EdgeSpec* edge(const std::string& id) const;
};

// Checks ids, references and numbers before anything is written.
Status validate(const NetworkSpec& spec);

// Writes the plain XML into `cache_dir/<hash>/` and runs netconvert unless `net.net.xml` is
// already there. Returns the path of the compiled network. Safe against concurrent builders:
// the result is written to a temporary name and renamed.
Result<std::string> build_network(const NetworkSpec& spec, const std::string& cache_dir);

// The default cache folder: $CRITICVLA_CACHE, else ~/.cache/criticvla, else /tmp/criticvla-cache.
std::string default_cache_dir();

}  // namespace cvla
