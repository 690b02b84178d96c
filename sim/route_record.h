// The record of one route: identity, outcome, the Bench2Drive-derived status and scores, and
// its JSON (the B2D route-record layout of spec 5.1 plus a "criticvla" block).
#pragma once
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/status.h"
#include "sim/criteria.h"

namespace cvla {

struct RouteRecord {
  // identity
  std::string suite;
  int route_index = 0;
  std::string scenario_type;
  std::string scenario_name;
  std::string town = "Procedural";
  std::string weather_id;  // empty = null in JSON ("None" in save_name)
  uint64_t seed = 0;
  std::string agent;
  std::string config_hash;
  // outcome
  RouteEnd end = RouteEnd::Running;
  double route_completion = 0;  // RC 0..100, already rounded to 2 dp by the criterion
  std::vector<InfractionEvent> events;
  double route_length = 0;     // m, full dense route
  double duration_game = 0;    // s
  double duration_system = 0;  // s, wall clock
  int ticks = 0;
  double efficiency = -1;  // mean of min-speed values <= 1000, -1 when none
  double comfort = -1;     // set by the runner
  nlohmann::json agent_stats = nlohmann::json::object();
  int attempt = 1;
  // For Bench2Drive's Traffic_Signs credit: dense route points N and the 1-based position of the
  // first point inside a junction (-1 when the route has none).
  int route_points = 0;
  int first_junction_point = -1;
  std::string code_version;  // git describe of the build that drove the route
  std::string wall_time;  // local start time "YYYY-MM-DDTHH:MM:SS"; feeds save_name's stamp

  // Derived (spec 4).
  std::string route_id() const;  // "RouteScenario_<route_index>_rep0"
  std::string save_name() const;  // <route_id>_<town>_<scenario_name>_<weather|None>_<MM_DD_HH_MM_SS>
  std::string failure_message() const;  // spec 4.3: end reason, then route timeout / dev / blocked
  std::string status() const;           // Perfect / Completed / Failed[ - <message>]
  int num_infractions() const;          // number of strings in all 12 lists
  double penalty() const;               // P, unrounded product
  double score() const;                 // score_composed = round(max(RC * P, 0), 6)
  bool success() const;                 // spec 6.2: Completed/Perfect and only min-speed entries
  // The events in Bench2Drive's statistics order: route criteria (in route_scenario.py order),
  // then scenario criteria; chronological within each criterion.
  std::vector<InfractionEvent> ordered_events() const;
  std::vector<std::string> messages(InfractionKind k) const;
};

// Mean of the checkpoint values <= 1000 (the efficiency tool's per-route value), -1 when none.
double route_efficiency(const std::vector<double>& min_speed_values);

// Fills the outcome from the criteria: end, route_completion, events, route_length, ticks,
// duration_game and efficiency. Identity, duration_system, comfort, agent_stats, attempt and
// wall_time come from `base`.
RouteRecord make_record(const RouteCriteria& c, const RouteRecord& base = RouteRecord());

// Local time now as "YYYY-MM-DDTHH:MM:SS".
std::string wall_time_now();

// The Bench2Drive route record (spec 5.1), keys in B2D's order.
nlohmann::ordered_json to_b2d_json(const RouteRecord& r, int index);
// to_b2d_json(r, r.route_index) plus "criticvla": {suite, route_index, scenario_type, seed, agent,
// config_hash, end, efficiency, comfort, ticks, attempt,
// events: [{kind, time, x, y, other_id, value, source, message}], agent_stats, wall_time}.
nlohmann::ordered_json to_json(const RouteRecord& r);
// The inverse of to_json; every field is checked (a one-line error naming the field), and the
// derived fields (route_id, status, num_infractions, infraction lists, scores) must agree.
Result<RouteRecord> record_from_json(const nlohmann::json& j);
Result<RouteRecord> record_from_json(const nlohmann::ordered_json& j);

}  // namespace cvla
