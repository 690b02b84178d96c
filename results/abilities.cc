#include "results/abilities.h"

#include <algorithm>
#include <set>

namespace cvla {

const char* ability_name(Ability a) {
  switch (a) {
    case Ability::Overtaking:
      return "Overtaking";
    case Ability::Merging:
      return "Merging";
    case Ability::EmergencyBrake:
      return "Emergency_Brake";
    case Ability::GiveWay:
      return "Give_Way";
    case Ability::TrafficSigns:
      return "Traffic_Signs";
  }
  return "";
}

const std::vector<std::string>& ability_types(Ability a) {
  static const std::vector<std::string> kOvertaking = {"Accident",
                                                       "AccidentTwoWays",
                                                       "ConstructionObstacle",
                                                       "ConstructionObstacleTwoWays",
                                                       "HazardAtSideLaneTwoWays",
                                                       "HazardAtSideLane",
                                                       "ParkedObstacleTwoWays",
                                                       "ParkedObstacle",
                                                       "VehicleOpensDoorTwoWays"};
  static const std::vector<std::string> kMerging = {"CrossingBicycleFlow",
                                                    "EnterActorFlow",
                                                    "HighwayExit",
                                                    "InterurbanActorFlow",
                                                    "HighwayCutIn",
                                                    "InterurbanAdvancedActorFlow",
                                                    "MergerIntoSlowTrafficV2",
                                                    "MergerIntoSlowTraffic",
                                                    "NonSignalizedJunctionLeftTurn",
                                                    "NonSignalizedJunctionRightTurn",
                                                    "NonSignalizedJunctionLeftTurnEnterFlow",
                                                    "ParkingExit",
                                                    "SequentialLaneChange",
                                                    "SignalizedJunctionLeftTurn",
                                                    "SignalizedJunctionRightTurn",
                                                    "SignalizedJunctionLeftTurnEnterFlow"};
  static const std::vector<std::string> kEmergencyBrake = {"BlockedIntersection",
                                                           "DynamicObjectCrossing",
                                                           "HardBreakRoute",
                                                           "OppositeVehicleTakingPriority",
                                                           "OppositeVehicleRunningRedLight",
                                                           "ParkingCutIn",
                                                           "PedestrianCrossing",
                                                           "ParkingCrossingPedestrian",
                                                           "StaticCutIn",
                                                           "VehicleTurningRoute",
                                                           "VehicleTurningRoutePedestrian",
                                                           "ControlLoss"};
  static const std::vector<std::string> kGiveWay = {"InvadingTurn", "YieldToEmergencyVehicle"};
  // The source list repeats OppositeVehicleTakingPriority, OppositeVehicleRunningRedLight,
  // PedestrianCrossing, VehicleTurningRoute and VehicleTurningRoutePedestrian; membership is
  // what counts, so each appears once here (19 distinct types).
  static const std::vector<std::string> kTrafficSigns = {
      "BlockedIntersection",
      "OppositeVehicleTakingPriority",
      "OppositeVehicleRunningRedLight",
      "PedestrianCrossing",
      "VehicleTurningRoute",
      "VehicleTurningRoutePedestrian",
      "EnterActorFlow",
      "CrossingBicycleFlow",
      "NonSignalizedJunctionLeftTurn",
      "NonSignalizedJunctionRightTurn",
      "NonSignalizedJunctionLeftTurnEnterFlow",
      "SignalizedJunctionLeftTurn",
      "SignalizedJunctionRightTurn",
      "SignalizedJunctionLeftTurnEnterFlow",
      "T_Junction",
      "VanillaNonSignalizedTurn",
      "VanillaSignalizedTurnEncounterGreenLight",
      "VanillaSignalizedTurnEncounterRedLight",
      "VanillaNonSignalizedTurnEncounterStopsign"};
  switch (a) {
    case Ability::Overtaking:
      return kOvertaking;
    case Ability::Merging:
      return kMerging;
    case Ability::EmergencyBrake:
      return kEmergencyBrake;
    case Ability::GiveWay:
      return kGiveWay;
    case Ability::TrafficSigns:
      return kTrafficSigns;
  }
  return kGiveWay;
}

std::vector<Ability> abilities_of(const std::string& type) {
  std::vector<Ability> out;
  for (Ability a : kAllAbilities) {
    const auto& v = ability_types(a);
    if (std::find(v.begin(), v.end(), type) != v.end()) out.push_back(a);
  }
  return out;
}

const std::vector<std::string>& b2d_scenario_types() {
  static const std::vector<std::string> all = [] {
    std::set<std::string> s;
    for (Ability a : kAllAbilities)
      for (const auto& t : ability_types(a)) s.insert(t);
    return std::vector<std::string>(s.begin(), s.end());
  }();
  return all;
}

}  // namespace cvla
