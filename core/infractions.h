// Bench2Drive's 12 infraction list keys (../shared/spec/bench2drive_scoring.md 5.1), spelled once:
// the route record's `infractions` lists, the store's count columns and the report use them in
// this order.
#pragma once
#include <array>

namespace cvla {

constexpr int kInfractionKeyCount = 12;
inline constexpr std::array<const char*, kInfractionKeyCount> kInfractionKeys = {
    "collisions_layout",     "collisions_pedestrian",
    "collisions_vehicle",    "red_light",
    "stop_infraction",       "outside_route_lanes",
    "min_speed_infractions", "yield_emergency_vehicle_infractions",
    "scenario_timeouts",     "route_dev",
    "vehicle_blocked",       "route_timeout"};

}  // namespace cvla
