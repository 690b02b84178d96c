// The sensor frame a camera-less agent (cruise) reads in the scenario tests: the ego's state only.
#pragma once
#include "core/scene.h"
#include "sim/world.h"

namespace cvla::testing {

inline SensorFrame state_frame(const World& w) {
  SensorFrame f;
  f.time = w.time();
  f.speed = w.ego().speed;
  f.gnss = w.ego().position;
  f.compass = w.ego().yaw;
  return f;
}

}  // namespace cvla::testing
