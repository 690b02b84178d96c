#include "core/scene.h"

#include <algorithm>

namespace cvla {

const char* to_string(ActorKind k) {
  switch (k) {
    case ActorKind::Vehicle: return "vehicle";
    case ActorKind::Bicycle: return "bicycle";
    case ActorKind::Pedestrian: return "pedestrian";
    case ActorKind::Static: return "static";
  }
  return "?";
}

const char* to_string(ActorRole r) {
  switch (r) {
    case ActorRole::Background: return "background";
    case ActorRole::Scenario: return "scenario";
    case ActorRole::Parked: return "parked";
    case ActorRole::Prop: return "prop";
    case ActorRole::Emergency: return "emergency";
  }
  return "?";
}

const char* to_string(SignalColor c) {
  switch (c) {
    case SignalColor::Red: return "red";
    case SignalColor::Yellow: return "yellow";
    case SignalColor::Green: return "green";
    case SignalColor::Off: return "off";
  }
  return "?";
}

double Weather::grip() const {
  // Wetness and standing water lower grip linearly down to 70 % on a soaked road.
  double wet = std::clamp(std::max(wetness, 0.6 * puddles + 0.4 * precipitation) / 100.0, 0.0, 1.0);
  return 1.0 - 0.3 * wet;
}

}  // namespace cvla
