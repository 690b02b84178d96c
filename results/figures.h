// The key figures of one route record, read from its JSON (results/ never includes sim/).
//
// Contract:
// - route_figures() accepts a Bench2Drive route record (spec 5.1: "index" optional, as in
//   merged.json) with or without our "criticvla" object, checks every field it reads and returns
//   a one-line error naming the field otherwise ("route record RouteScenario_3_rep0: ...").
// - Checks beyond types: route_id is "RouteScenario_<int>_rep<int>"; status is one of
//   Bench2Drive's exact strings (spec 4.4; "Started" is never written out, so it is refused);
//   Completed/Perfect <=> score_route >= 100; Perfect => no infraction; num_infractions is the
//   number of strings in the 12 lists; 0 <= RC <= 100, 0 <= P <= 1, score_composed = max(RC x P,
//   0) and P = the product of the lists' penalty factors, both within 1e-4 (the recorded values
//   are rounded to 6 dp and the outside-lanes percentage in its message to 2 dp).
// - The figures are the record's own scores (what Bench2Drive's tools read), plus: success
//   (spec 6.2), efficiency (spec 6.4, from the min-speed messages), comfort (criticvla.comfort),
//   per-kind counts, the metres driven outside lanes (word 8 of that message), the scenario type
//   (criticvla.scenario_type, else the scenario_name before its last '_'), and the
//   Traffic_Signs inputs route_points / first_junction_point (0 / -1 when unknown).
#pragma once
#include "core/infractions.h"
#include <array>
#include <nlohmann/json.hpp>
#include <string>

#include "core/status.h"

namespace cvla {

constexpr int kB2dInfractionKinds = kInfractionKeyCount;
// Bench2Drive's infraction list keys in record order (spec 5.1).
inline constexpr const std::array<const char*, kB2dInfractionKinds>& kB2dInfractionKeys = kInfractionKeys;
// Index into kB2dInfractionKeys, -1 for an unknown key.
int b2d_infraction_index(const std::string& key);
// Indices of the keys the rules name.
enum B2dInfraction : int {
  kCollisionsLayout = 0,
  kCollisionsPedestrian,
  kCollisionsVehicle,
  kRedLight,
  kStopInfraction,
  kOutsideRouteLanes,
  kMinSpeedInfractions,
  kYieldEmergency,
  kScenarioTimeouts,
  kRouteDev,
  kVehicleBlocked,
  kRouteTimeout
};

// Penalty factors per event (spec 4.1; statistics_manager.py PENALTY_VALUE_DICT).
struct B2dPenalty {
  static constexpr double kPedestrian = 0.5;
  static constexpr double kVehicle = 0.6;
  static constexpr double kLayout = 0.65;
  static constexpr double kRedLight = 0.7;
  static constexpr double kStopSign = 0.8;
  static constexpr double kScenarioTimeout = 0.7;
  static constexpr double kYieldEmergency = 0.7;
};

// True for a status string Bench2Drive writes into a finished record (spec 4.4).
bool is_b2d_status(const std::string& status);

// P = product over events: 0.5^ped 0.6^veh 0.65^layout 0.7^red 0.8^stop 0.7^timeout 0.7^EV x
// (1 - outside_lanes_pct / 100); min-speed, deviation, blocked and route timeout do not count.
double penalty_product(const std::array<int, kB2dInfractionKinds>& counts,
                       double outside_lanes_pct);

struct RouteFigures {
  int route_index = 0;        // the XML route id, route_id's field 1
  std::string route_id;       // "RouteScenario_<id>_rep<k>"
  std::string scenario_name;  // XML name, e.g. "ParkingCutIn_1"
  std::string scenario_type;  // e.g. "ParkingCutIn"
  std::string status;
  double route_completion = 0;  // scores.score_route, 0..100
  double penalty = 1;           // scores.score_penalty
  double score = 0;             // scores.score_composed, the route's driving score
  bool success = false;         // Completed/Perfect and only min-speed entries
  double efficiency = -1;       // mean of the min-speed values <= 1000, -1 when none
  double comfort = -1;          // criticvla.comfort (fraction), -1 when none
  std::array<int, kB2dInfractionKinds> counts{};  // strings per list, kB2dInfractionKeys order
  int num_infractions = 0;
  double outside_lanes_m = 0;                     // metres outside lanes (word 8 of the message)
  double outside_lanes_pct = 0;                   // percent of the driven route outside lanes
  double route_length = 0;                        // meta.route_length, m
  double duration_game = 0, duration_system = 0;  // s
  int route_points = 0;                           // criticvla.route_points (N), 0 when unknown
  int first_junction_point = -1;  // criticvla.first_junction_point (c, 1-based), -1 unknown/none
  // Bench2Drive's junction completion (c + 8) / N of the route, given for an imported CARLA record
  // by the user (import b2d --junction-completion; applied by score_stored_run), -1 when not given.
  double junction_completion = -1;
  int attempt = 1;                // criticvla.attempt, 1 for imported records
  bool has_criticvla = false;     // the record carries our "criticvla" object
};

Result<RouteFigures> route_figures(const nlohmann::json& record);

// Outside-lanes message "Agent went outside its route lanes for about <m> meters (<pct>% of the
// completed route)": the metres (the 9th space-separated token) and the percentage.
bool parse_outside_lanes(const std::string& message, double* metres, double* percent);

}  // namespace cvla
