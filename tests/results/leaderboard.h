// Test helper: a leaderboard run made by hand in Bench2Drive's checkpoint layout (CARLA records,
// no "criticvla" object; tests/results/records.h builds them): 36 of 40 routes present (every
// tenth from the eighth never produced a record), every ability covered, Traffic_Signs failures
// before, at and after their junction, and the junction completion of every route as the CARLA
// map would give it.
#pragma once
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "tests/results/records.h"

namespace cvla::testing {

inline const char* const kLbTypes[] = {"Accident",
                                       "HighwayCutIn",
                                       "ParkingCutIn",
                                       "InvadingTurn",
                                       "SignalizedJunctionLeftTurn",
                                       "VanillaNonSignalizedTurnEncounterStopsign",
                                       "PedestrianCrossing",
                                       "YieldToEmergencyVehicle",
                                       "T_Junction",
                                       "ConstructionObstacleTwoWays"};

struct Leaderboard {
  std::vector<nlohmann::json> records;
  std::map<int, double> jc;  // junction completion of every route (what the CARLA map gives)
};

inline Leaderboard leaderboard_run() {
  Leaderboard lb;
  const double jcs[] = {0.25, 0.5, 0.3};  // RC 30 passes the first, not the second, ties the third
  for (int k = 0; k < 40; ++k) {
    if (k % 10 == 7) continue;  // routes that never produced a record
    Rec r;
    r.route = 3000 + 7 * k;
    r.type = kLbTypes[k % 10];
    r.criticvla = false;
    r.min_speed = {80.0 + k, 120.5};
    switch (k % 6) {
      case 0:  // success
        break;
      case 1:  // Completed, not a success
        r.events = {{"collisions_vehicle", 1}};
        break;
      case 2:  // failed, clean: credit by junction completion
        r.rc = 30;
        break;
      case 3:  // failed with a collision, past any junction
        r.rc = 80;
        r.events = {{"collisions_pedestrian", 1}};
        break;
      case 4:  // a red light: never credited
        r.rc = 70;
        r.events = {{"red_light", 1}};
        break;
      default:  // a stop sign, then blocked: never credited
        r.rc = 55;
        r.events = {{"stop_infraction", 1}, {"vehicle_blocked", 1}};
        r.fail = "Agent got blocked";
    }
    lb.jc[r.route] = jcs[k % 3];
    nlohmann::json j = record(r);
    j["index"] = static_cast<int>(lb.records.size());
    lb.records.push_back(j);
  }
  return lb;
}

inline nlohmann::ordered_json leaderboard_file(const Leaderboard& lb) {
  nlohmann::ordered_json j;
  j["_checkpoint"]["global_record"] = nlohmann::ordered_json::object();
  j["_checkpoint"]["progress"] = {220, 220};
  j["_checkpoint"]["records"] = lb.records;
  j["entry_status"] = "Finished";
  j["eligible"] = true;
  j["sensors"] = {"carla_camera"};
  j["values"] = nlohmann::ordered_json::array();
  j["labels"] = nlohmann::ordered_json::array();
  return j;
}

inline nlohmann::ordered_json jc_json(const std::map<int, double>& jc) {
  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  for (const auto& [id, v] : jc) j[std::to_string(id)] = v;
  return j;
}

}  // namespace cvla::testing
