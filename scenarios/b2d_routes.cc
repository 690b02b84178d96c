#include "scenarios/b2d_routes.h"

#include <cassert>

namespace cvla {

namespace {
const B2dRouteFacts kRoutes[kB2d220Size] = {
    {"ParkingCutIn", "T12", 134, 0, 15},  // 0
    {"ParkedObstacle", "T12", 134, 0, 25},  // 1
    {"HazardAtSideLane", "T12", 120, 0, 8},  // 2
    {"HazardAtSideLane", "T12", 134, 0, 18},  // 3
    {"ConstructionObstacleTwoWays", "T12", 134, 0, 25},  // 4
    {"ConstructionObstacleTwoWays", "T12", 134, 0, 7},  // 5
    {"AccidentTwoWays", "T12", 134, 0, 0},  // 6
    {"ParkingExit", "T12", 134, 0, 0},  // 7
    {"SignalizedJunctionRightTurn", "T12", 77, 90, 8},  // 8
    {"OppositeVehicleRunningRedLight", "T12", 82, -88, 22},  // 9
    {"NonSignalizedJunctionLeftTurn", "T12", 76, -90, 23},  // 10
    {"NonSignalizedJunctionLeftTurn", "T12", 77, -109, 0},  // 11
    {"NonSignalizedJunctionLeftTurn", "T12", 75, -90, 5},  // 12
    {"NonSignalizedJunctionRightTurn", "T12", 71, 90, 3},  // 13
    {"OppositeVehicleTakingPriority", "T12", 76, -90, 15},  // 14
    {"OppositeVehicleTakingPriority", "T12", 79, -90, 9},  // 15
    {"OppositeVehicleTakingPriority", "T12", 76, -87, 5},  // 16
    {"VehicleTurningRoute", "T12", 74, -90, 6},  // 17
    {"VehicleTurningRoutePedestrian", "T12", 72, -90, 0},  // 18
    {"EnterActorFlow", "T12", 82, -93, 11},  // 19
    {"BlockedIntersection", "T12", 72, 59, 14},  // 20
    {"BlockedIntersection", "T12", 71, 90, 25},  // 21
    {"MergerIntoSlowTraffic", "T12", 138, 0, 5},  // 22
    {"MergerIntoSlowTraffic", "T12", 140, 36, 15},  // 23
    {"HighwayCutIn", "T12", 106, 0, 18},  // 24
    {"VanillaSignalizedTurnEncounterRedLight", "T12", 64, -89, 1},  // 25
    {"VanillaNonSignalizedTurn", "T12", 63, 90, 18},  // 26
    {"VanillaNonSignalizedTurn", "T12", 64, 90, 25},  // 27
    {"VanillaNonSignalizedTurn", "T12", 65, 94, 5},  // 28
    {"VanillaNonSignalizedTurnEncounterStopsign", "T12", 54, -90, 18},  // 29
    {"ConstructionObstacle", "T12", 135, 0, 7},  // 30
    {"ConstructionObstacle", "T12", 134, 0, 11},  // 31
    {"Accident", "T12", 134, 0, 6},  // 32
    {"Accident", "T12", 134, 0, 11},  // 33
    {"ParkedObstacle", "T12", 134, 0, 0},  // 34
    {"ConstructionObstacleTwoWays", "T12", 134, 0, 0},  // 35
    {"AccidentTwoWays", "T12", 104, 0, 11},  // 36
    {"ParkedObstacleTwoWays", "T12", 134, 0, 6},  // 37
    {"ParkedObstacleTwoWays", "T12", 114, 0, 10},  // 38
    {"StaticCutIn", "T12", 135, 0, 25},  // 39
    {"StaticCutIn", "T12", 134, 0, 5},  // 40
    {"InvadingTurn", "T12", 100, 0, 2},  // 41
    {"InvadingTurn", "T12", 114, 0, 14},  // 42
    {"OppositeVehicleRunningRedLight", "T12", 78, 0, 3},  // 43
    {"OppositeVehicleRunningRedLight", "T12", 84, 0, 7},  // 44
    {"NonSignalizedJunctionLeftTurn", "T12", 76, -90, 15},  // 45
    {"NonSignalizedJunctionRightTurn", "T12", 81, 87, 11},  // 46
    {"OppositeVehicleTakingPriority", "T12", 78, -90, 21},  // 47
    {"VehicleTurningRoute", "T12", 74, -90, 25},  // 48
    {"BlockedIntersection", "T12", 73, 90, 19},  // 49
    {"MergerIntoSlowTraffic", "T12", 164, 24, 0},  // 50
    {"HighwayCutIn", "T12", 138, 0, 23},  // 51
    {"HighwayCutIn", "T12", 108, 0, 0},  // 52
    {"HighwayCutIn", "T12", 137, 0, 6},  // 53
    {"CrossingBicycleFlow", "T12", 82, -90, 12},  // 54
    {"CrossingBicycleFlow", "T12", 82, -90, 8},  // 55
    {"CrossingBicycleFlow", "T12", 85, -90, 19},  // 56
    {"CrossingBicycleFlow", "T12", 83, -90, 25},  // 57
    {"CrossingBicycleFlow", "T12", 79, -90, 0},  // 58
    {"VanillaSignalizedTurnEncounterRedLight", "T12", 53, 90, 18},  // 59
    {"VanillaNonSignalizedTurn", "T12", 61, 87, 0},  // 60
    {"VanillaNonSignalizedTurnEncounterStopsign", "T12", 61, -87, 6},  // 61
    {"VanillaNonSignalizedTurnEncounterStopsign", "T12", 59, -90, 11},  // 62
    {"ParkingCrossingPedestrian", "T13", 134, 0, 19},  // 63
    {"ParkingCrossingPedestrian", "T13", 118, 0, 0},  // 64
    {"Accident", "T13", 134, 0, 0},  // 65
    {"YieldToEmergencyVehicle", "T13", 104, 0, 5},  // 66
    {"YieldToEmergencyVehicle", "T13", 104, 0, 14},  // 67
    {"YieldToEmergencyVehicle", "T13", 104, 0, 19},  // 68
    {"YieldToEmergencyVehicle", "T13", 104, 0, 21},  // 69
    {"AccidentTwoWays", "T13", 133, 26, 25},  // 70
    {"HazardAtSideLaneTwoWays", "T13", 134, 0, 25},  // 71
    {"ParkedObstacleTwoWays", "T13", 134, 0, 20},  // 72
    {"VehicleOpensDoorTwoWays", "T13", 134, 0, 1},  // 73
    {"VehicleOpensDoorTwoWays", "T13", 134, 0, 9},  // 74
    {"VehicleOpensDoorTwoWays", "T13", 134, 0, 13},  // 75
    {"VehicleOpensDoorTwoWays", "T13", 132, 27, 19},  // 76
    {"ParkingExit", "T13", 134, 0, 25},  // 77
    {"ParkingExit", "T13", 134, 0, 5},  // 78
    {"HardBreakRoute", "T13", 136, -84, 25},  // 79
    {"ControlLoss", "T13", 133, 29, 20},  // 80
    {"InvadingTurn", "T13", 104, 0, 23},  // 81
    {"InvadingTurn", "T13", 102, 0, 5},  // 82
    {"InvadingTurn", "T13", 104, 0, 8},  // 83
    {"NonSignalizedJunctionRightTurn", "T13", 73, 90, 21},  // 84
    {"NonSignalizedJunctionRightTurn", "T13", 71, 96, 25},  // 85
    {"NonSignalizedJunctionRightTurn", "T13", 71, 90, 5},  // 86
    {"OppositeVehicleTakingPriority", "T13", 75, 93, 0},  // 87
    {"VehicleTurningRoute", "T13", 65, 90, 11},  // 88
    {"VehicleTurningRoute", "T13", 78, -90, 15},  // 89
    {"VehicleTurningRoute", "T13", 74, -79, 20},  // 90
    {"VehicleTurningRoutePedestrian", "T13", 78, -90, 8},  // 91
    {"VehicleTurningRoutePedestrian", "T13", 72, 72, 14},  // 92
    {"EnterActorFlow", "T13", 82, 0, 0},  // 93
    {"MergerIntoSlowTraffic", "T13", 223, 26, 10},  // 94
    {"MergerIntoSlowTraffic", "T13", 182, -20, 25},  // 95
    {"HighwayCutIn", "T13", 142, 0, 12},  // 96
    {"VanillaSignalizedTurnEncounterRedLight", "T13", 63, 87, 12},  // 97
    {"VanillaSignalizedTurnEncounterRedLight", "T13", 60, -93, 8},  // 98
    {"VanillaSignalizedTurnEncounterRedLight", "T13", 53, 90, 23},  // 99
    {"VanillaNonSignalizedTurn", "T13", 62, 90, 11},  // 100
    {"VanillaNonSignalizedTurnEncounterStopsign", "T13", 58, -90, 25},  // 101
    {"VanillaNonSignalizedTurnEncounterStopsign", "T13", 63, -90, 0},  // 102
    {"SignalizedJunctionLeftTurn", "T12", 81, -90, 13},  // 103
    {"SignalizedJunctionLeftTurn", "T12", 71, -93, 0},  // 104
    {"SignalizedJunctionLeftTurn", "T12", 77, -90, 25},  // 105
    {"SignalizedJunctionLeftTurn", "T12", 76, -90, 18},  // 106
    {"SignalizedJunctionLeftTurn", "T12", 75, -90, 6},  // 107
    {"SignalizedJunctionRightTurn", "T12", 64, 90, 0},  // 108
    {"VehicleTurningRoutePedestrian", "T12", 75, -91, 18},  // 109
    {"VehicleTurningRoutePedestrian", "T12", 75, -90, 22},  // 110
    {"EnterActorFlow", "T12", 86, 0, 18},  // 111
    {"EnterActorFlow", "T12", 82, 0, 6},  // 112
    {"PedestrianCrossing", "T12", 76, 0, 1},  // 113
    {"VanillaSignalizedTurnEncounterGreenLight", "T12", 56, -90, 25},  // 114
    {"VanillaSignalizedTurnEncounterGreenLight", "T12", 60, -93, 19},  // 115
    {"VanillaSignalizedTurnEncounterGreenLight", "T12", 59, -90, 14},  // 116
    {"SequentialLaneChange", "T12", 118, 0, 12},  // 117
    {"SequentialLaneChange", "T12", 117, 0, 18},  // 118
    {"SequentialLaneChange", "T12", 123, 0, 21},  // 119
    {"SequentialLaneChange", "T12", 118, 0, 6},  // 120
    {"SequentialLaneChange", "T12", 123, 0, 0},  // 121
    {"DynamicObjectCrossing", "T12", 134, 0, 19},  // 122
    {"ParkingCrossingPedestrian", "T12", 134, 0, 25},  // 123
    {"ParkingCutIn", "T12", 134, 0, 0},  // 124
    {"ParkingCutIn", "T12", 134, 0, 6},  // 125
    {"ParkingCutIn", "T12", 134, 0, 25},  // 126
    {"ConstructionObstacleTwoWays", "T12", 134, 0, 15},  // 127
    {"HighwayExit", "T12", 107, 66, 2},  // 128
    {"HighwayExit", "T12", 100, 0, 3},  // 129
    {"HighwayExit", "T13", 166, 0, 15},  // 130
    {"HighwayExit", "T12", 155, 32, 9},  // 131
    {"InterurbanAdvancedActorFlow", "T13", 155, 24, 19},  // 132
    {"InterurbanAdvancedActorFlow", "T12", 115, 66, 25},  // 133
    {"InterurbanAdvancedActorFlow", "T12", 149, 29, 7},  // 134
    {"MergerIntoSlowTrafficV2", "T12", 146, 0, 0},  // 135
    {"InterurbanActorFlow", "T13", 160, -23, 18},  // 136
    {"InterurbanActorFlow", "T12", 107, -46, 1},  // 137
    {"InterurbanActorFlow", "T13", 134, 0, 10},  // 138
    {"InterurbanActorFlow", "T12", 112, -38, 25},  // 139
    {"HighwayExit", "T13", 162, -23, 20},  // 140
    {"InterurbanAdvancedActorFlow", "T13", 155, 24, 1},  // 141
    {"InterurbanAdvancedActorFlow", "T12", 115, 66, 9},  // 142
    {"MergerIntoSlowTrafficV2", "T13", 151, 0, 26},  // 143
    {"InterurbanActorFlow", "T12", 107, -46, 6},  // 144
    {"ParkingCrossingPedestrian", "T03", 134, -59, 10},  // 145
    {"DynamicObjectCrossing", "T01", 134, 0, 15},  // 146
    {"DynamicObjectCrossing", "T02", 134, 0, 5},  // 147
    {"Accident", "T10", 102, -90, 23},  // 148
    {"DynamicObjectCrossing", "T11", 134, 0, 10},  // 149
    {"HazardAtSideLaneTwoWays", "T07", 132, 54, 18},  // 150
    {"ParkingCrossingPedestrian", "T02", 104, 0, 6},  // 151
    {"HardBreakRoute", "T10", 102, -90, 21},  // 152
    {"DynamicObjectCrossing", "T15", 134, 0, 25},  // 153
    {"ControlLoss", "T10", 102, -90, 6},  // 154
    {"ConstructionObstacle", "T06", 134, 0, 10},  // 155
    {"ParkedObstacle", "T06", 134, 0, 9},  // 156
    {"ParkingCutIn", "T05", 137, -90, 11},  // 157
    {"HardBreakRoute", "T01", 130, 0, 10},  // 158
    {"ControlLoss", "T02", 104, 0, 13},  // 159
    {"ConstructionObstacle", "T04", 146, -45, 14},  // 160
    {"ConstructionObstacle", "T04", 142, -31, 0},  // 161
    {"Accident", "T03", 126, 0, 25},  // 162
    {"ControlLoss", "T01", 132, 0, 0},  // 163
    {"HazardAtSideLane", "T04", 156, -76, 26},  // 164
    {"ParkedObstacle", "T05", 143, -59, 20},  // 165
    {"StaticCutIn", "T06", 139, 169, 12},  // 166
    {"YieldToEmergencyVehicle", "T03", 96, 0, 9},  // 167
    {"HazardAtSideLane", "T05", 135, 0, 12},  // 168
    {"ParkedObstacle", "T15", 140, -62, 14},  // 169
    {"ConstructionObstacleTwoWays", "T11", 108, 0, 9},  // 170
    {"HazardAtSideLane", "T15", 129, 47, 0},  // 171
    {"AccidentTwoWays", "T15", 106, 0, 18},  // 172
    {"HazardAtSideLaneTwoWays", "T03", 132, 54, 1},  // 173
    {"AccidentTwoWays", "T05", 131, 84, 5},  // 174
    {"PedestrianCrossing", "T07", 86, 0, 11},  // 175
    {"ParkedObstacleTwoWays", "T11", 102, 0, 13},  // 176
    {"ParkedObstacleTwoWays", "T03", 132, 54, 23},  // 177
    {"VehicleOpensDoorTwoWays", "T11", 102, 0, 7},  // 178
    {"HazardAtSideLaneTwoWays", "T04", 136, -70, 7},  // 179
    {"HazardAtSideLaneTwoWays", "T05", 136, -79, 11},  // 180
    {"VanillaSignalizedTurnEncounterGreenLight", "T07", 53, 93, 0},  // 181
    {"VanillaSignalizedTurnEncounterGreenLight", "T07", 51, 87, 8},  // 182
    {"ParkingExit", "T03", 136, -73, 12},  // 183
    {"MergerIntoSlowTrafficV2", "T06", 137, 0, 13},  // 184
    {"StaticCutIn", "T05", 136, -57, 15},  // 185
    {"MergerIntoSlowTrafficV2", "T06", 124, 0, 22},  // 186
    {"StaticCutIn", "T15", 136, -47, 0},  // 187
    {"HardBreakRoute", "T04", 146, -45, 1},  // 188
    {"MergerIntoSlowTrafficV2", "T06", 139, 0, 3},  // 189
    {"ControlLoss", "T11", 134, 0, 14},  // 190
    {"ParkingExit", "T03", 132, 54, 8},  // 191
    {"HardBreakRoute", "T03", 132, 54, 6},  // 192
    {"T_Junction", "T07", 75, -87, 8},  // 193
    {"OppositeVehicleRunningRedLight", "T04", 88, 0, 11},  // 194
    {"OppositeVehicleRunningRedLight", "T03", 76, 87, 19},  // 195
    {"SignalizedJunctionRightTurn", "T05", 72, 87, 26},  // 196
    {"SignalizedJunctionRightTurn", "T05", 77, 90, 10},  // 197
    {"NonSignalizedJunctionLeftTurn", "T03", 83, -90, 11},  // 198
    {"SignalizedJunctionRightTurn", "T15", 76, 86, 18},  // 199
    {"BlockedIntersection", "T04", 84, -59, 9},  // 200
    {"EnterActorFlow", "T05", 77, 90, 23},  // 201
    {"PedestrianCrossing", "T03", 79, 112, 7},  // 202
    {"PedestrianCrossing", "T04", 68, 93, 23},  // 203
    {"BlockedIntersection", "T11", 69, 84, 0},  // 204
    {"PedestrianCrossing", "T11", 67, 87, 5},  // 205
    {"T_Junction", "T01", 120, 90, 1},  // 206
    {"T_Junction", "T02", 81, -90, 15},  // 207
    {"NonSignalizedJunctionLeftTurnEnterFlow", "T04", 78, -90, 8},  // 208
    {"NonSignalizedJunctionLeftTurnEnterFlow", "T04", 80, -90, 14},  // 209
    {"SignalizedJunctionLeftTurnEnterFlow", "T04", 83, -96, 22},  // 210
    {"T_Junction", "T04", 87, 45, 9},  // 211
    {"T_Junction", "T10", 156, 56, 6},  // 212
    {"SignalizedJunctionLeftTurnEnterFlow", "T15", 82, -115, 3},  // 213
    {"NonSignalizedJunctionLeftTurnEnterFlow", "T12", 80, -87, 18},  // 214
    {"NonSignalizedJunctionLeftTurnEnterFlow", "T12", 79, -90, 1},  // 215
    {"NonSignalizedJunctionLeftTurnEnterFlow", "T12", 87, -90, 12},  // 216
    {"SignalizedJunctionLeftTurnEnterFlow", "T12", 76, -90, 0},  // 217
    {"SignalizedJunctionLeftTurnEnterFlow", "T12", 82, -90, 2},  // 218
    {"SignalizedJunctionLeftTurnEnterFlow", "T12", 86, -93, 6},  // 219
};
}  // namespace

const B2dRouteFacts& b2d220_route(int index) {
  assert(index >= 0 && index < kB2d220Size);
  return kRoutes[index];
}

std::vector<int> b2d220_indices_of(const std::string& type) {
  std::vector<int> out;
  for (int i = 0; i < kB2d220Size; ++i)
    if (type == kRoutes[i].type) out.push_back(i);
  return out;
}

const std::vector<std::string>& b2d220_types() {
  static const std::vector<std::string> t = {
      "Accident", "ParkedObstacle", "ConstructionObstacle", "HazardAtSideLane", "AccidentTwoWays",
      "ParkedObstacleTwoWays", "ConstructionObstacleTwoWays", "HazardAtSideLaneTwoWays",
      "VehicleOpensDoorTwoWays", "InvadingTurn", "YieldToEmergencyVehicle", "HardBreakRoute", "ControlLoss",
      "ParkingCutIn", "StaticCutIn", "DynamicObjectCrossing", "ParkingCrossingPedestrian",
      "OppositeVehicleRunningRedLight", "OppositeVehicleTakingPriority", "VehicleTurningRoute",
      "VehicleTurningRoutePedestrian", "BlockedIntersection", "PedestrianCrossing", "SignalizedJunctionLeftTurn",
      "NonSignalizedJunctionLeftTurn", "SignalizedJunctionRightTurn", "NonSignalizedJunctionRightTurn",
      "SignalizedJunctionLeftTurnEnterFlow", "NonSignalizedJunctionLeftTurnEnterFlow", "EnterActorFlow",
      "CrossingBicycleFlow", "HighwayCutIn", "HighwayExit", "MergerIntoSlowTraffic", "MergerIntoSlowTrafficV2",
      "InterurbanActorFlow", "InterurbanAdvancedActorFlow", "SequentialLaneChange", "ParkingExit",
      "VanillaSignalizedTurnEncounterGreenLight", "VanillaSignalizedTurnEncounterRedLight",
      "VanillaNonSignalizedTurn", "VanillaNonSignalizedTurnEncounterStopsign", "T_Junction"};
  return t;
}

const std::vector<int>& core44_indices() {
  static const std::vector<int> c = {2, 4, 10, 22, 29, 33, 39, 44, 47, 57, 60, 66, 75, 80, 81, 84, 88, 96, 98, 107, 110, 117, 131, 135, 137, 142, 146, 151, 157, 158, 160, 169, 174, 177, 180, 181, 183, 199, 200, 201, 205, 206, 216, 219};
  return c;
}

}  // namespace cvla
