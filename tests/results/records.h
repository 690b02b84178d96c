// Test helper: Bench2Drive route records built by hand (JSON), with our "criticvla" object or
// without it (an imported CARLA record). The scores are computed here independently of
// results/figures.cc: P as an explicit product of powers, score = round(RC x P, 6).
#pragma once
#include <fmt/format.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/pyround.h"

namespace cvla::testing {

struct Rec {
  int route = 0;
  std::string type = "Accident";                // scenario type; scenario_name is "<type>_<route>"
  double rc = 100;                              // route completion, 0..100
  std::map<std::string, int> events;            // infraction key -> count (not min_speed / outside lanes)
  double outside_pct = -1;                      // >= 0: one outside_route_lanes entry with this percentage
  double outside_m = 10;                        // its metres
  std::vector<double> min_speed = {100, 90};    // checkpoint values (percent)
  std::string fail = "TickRuntime";             // failure message when rc < 100 ("" -> bare "Failed")
  double comfort = 1.0;                         // criticvla.comfort (-1 = none)
  bool criticvla = true;                        // false: an imported record without our object
  int route_points = 200, first_junction = 42;  // Traffic_Signs inputs (N, c)
  double length = 1000;                         // meta.route_length, m
  int attempt = 1;
};

inline double factor(const std::string& key) {
  if (key == "collisions_pedestrian") return 0.5;
  if (key == "collisions_vehicle") return 0.6;
  if (key == "collisions_layout") return 0.65;
  if (key == "red_light") return 0.7;
  if (key == "stop_infraction") return 0.8;
  if (key == "scenario_timeouts") return 0.7;
  if (key == "yield_emergency_vehicle_infractions") return 0.7;
  return 1.0;
}

inline std::string message(const std::string& key, int i) {
  if (key.rfind("collisions_", 0) == 0)
    return fmt::format("Agent collided against object with type=vehicle.x and id={} at (x=1.0, y=2.0, z=0.0)",
                       i + 1);
  if (key == "red_light") return "Agent ran a red light 7 at (x=1.0, y=2.0, z=0.0)";
  if (key == "stop_infraction") return "Agent ran a stop with id=9 at (x=1.0, y=2.0, z=0.0)";
  if (key == "route_dev") return "Agent deviated from the route at (x=1.0, y=2.0, z=0.0)";
  if (key == "vehicle_blocked") return "Agent got blocked at (x=1.0, y=2.0, z=0.0)";
  if (key == "route_timeout") return "Route timeout.";
  if (key == "scenario_timeouts") return "Agent timed out a scenario";
  return "Agent failed to yield to an emergency vehicle";
}

inline nlohmann::json record(const Rec& r) {
  static const char* keys[] = {"collisions_layout",     "collisions_pedestrian",
                               "collisions_vehicle",    "red_light",
                               "stop_infraction",       "outside_route_lanes",
                               "min_speed_infractions", "yield_emergency_vehicle_infractions",
                               "scenario_timeouts",     "route_dev",
                               "vehicle_blocked",       "route_timeout"};
  nlohmann::json inf = nlohmann::json::object();
  int n = 0;
  double p = 1.0;
  for (const char* k : keys) inf[k] = nlohmann::json::array();
  for (const auto& [k, c] : r.events) {
    for (int i = 0; i < c; ++i) inf[k].push_back(message(k, i));
    p *= std::pow(factor(k), c);
    n += c;
  }
  if (r.outside_pct >= 0) {
    inf["outside_route_lanes"].push_back(
        fmt::format("Agent went outside its route lanes for about {} meters ({}% of the completed route)",
                    cvla::fmt_fixed(r.outside_m, 3), cvla::fmt_fixed(r.outside_pct, 2)));
    p *= 1.0 - r.outside_pct / 100.0;
    ++n;
  }
  for (double v : r.min_speed) {
    inf["min_speed_infractions"].push_back("Average speed is " + cvla::py_repr(v) +
                                           "% of the surrounding traffic's one");
    ++n;
  }
  std::string status =
      r.rc >= 100 ? (n > 0 ? "Completed" : "Perfect") : (r.fail.empty() ? "Failed" : "Failed - " + r.fail);
  nlohmann::json j;
  std::string name = r.type + "_" + std::to_string(r.route);
  j["index"] = r.route;
  j["route_id"] = "RouteScenario_" + std::to_string(r.route) + "_rep0";
  j["scenario_name"] = name;
  j["weather_id"] = "3";
  j["save_name"] = j["route_id"].get<std::string>() + "_Town12_" + name + "_3_01_02_03_04_05";
  j["status"] = status;
  j["num_infractions"] = n;
  j["infractions"] = inf;
  nlohmann::json sc;
  if (r.rc >= 100)
    sc["score_route"] = 100;
  else
    sc["score_route"] = r.rc;
  sc["score_penalty"] = cvla::py_round(p, 6);
  sc["score_composed"] = cvla::py_round(std::max(r.rc * p, 0.0), 6);
  j["scores"] = sc;
  j["meta"] = {{"route_length", r.length}, {"duration_game", 42.5}, {"duration_system", 3.25}};
  j["town_name"] = "Town12";
  if (r.criticvla) {
    nlohmann::json c;
    c["suite"] = "unit";
    c["route_index"] = r.route;
    c["scenario_type"] = r.type;
    c["seed"] = 0;
    c["agent"] = "cruise";
    c["config_hash"] = "0123456789abcdef";
    c["end"] = r.rc >= 100 ? "completed" : "tick_cap";
    c["efficiency"] = -1;
    c["comfort"] = r.comfort;
    c["ticks"] = 850;
    c["attempt"] = r.attempt;
    c["route_points"] = r.route_points;
    c["first_junction_point"] = r.first_junction;
    c["code_version"] = "test";
    c["events"] = nlohmann::json::array();
    if (r.outside_pct >= 0)
      c["events"].push_back({{"kind", "outside_route_lanes"},
                             {"time", 1.0},
                             {"x", 0.0},
                             {"y", 0.0},
                             {"other_id", ""},
                             {"value", r.outside_pct},
                             {"source", 0},
                             {"message", inf["outside_route_lanes"][0]}});
    c["agent_stats"] = nlohmann::json::object();
    c["wall_time"] = "2025-01-02T03:04:05";
    j["criticvla"] = c;
  }
  return j;
}

// A real record written by `criticvla route run --suite smoke --route N --json`.
inline nlohmann::json real_record(int route) {
  std::ifstream f(fmt::format("{}/tests/results/data/smoke_route_{:02d}.json", CVLA_SOURCE_DIR, route));
  return nlohmann::json::parse(f);
}

// A fresh temporary directory, removed with the object.
struct TempDir {
  std::filesystem::path path;
  TempDir() {
    static int n = 0;
    path = std::filesystem::temp_directory_path() / fmt::format("cvla-results-{}-{}", getpid(), n++);
    std::filesystem::remove_all(path);
    std::filesystem::create_directories(path);
  }
  ~TempDir() { std::filesystem::remove_all(path); }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

}  // namespace cvla::testing
