// The 23 weather presets of Bench2Drive's weather.xml (spec bench2drive_scenarios.md section 6)
// as data, and their assignment to routes: b2d220 route i keeps the preset of original route i
// (so the suite has the original mix exactly: 53 night routes, 107 with rain, 69 with fog >= 50);
// other suites draw a preset with the original mix as weights.
//
// Weather acts in the simulator through core Weather: sensors (night, fog, rain rendering) and
// tyre grip (wetness / puddles / rain, Weather::grip).
#pragma once
#include <string>
#include <vector>

#include "core/scene.h"
#include "core/status.h"
#include "core/rng.h"

namespace cvla {

struct WeatherPreset {
  int id = 0;           // W-id of weather.xml (0..26, 23 of them used)
  Weather weather;      // weather.preset == id
  int b2d220_routes = 0;  // how many of the 220 original routes use it (the draw weight)
};

// All 23 presets in id order.
const std::vector<WeatherPreset>& weather_presets();
// The preset with this id; an error naming the known ids otherwise.
Result<Weather> weather_preset(int id);
// A preset id drawn with the original b2d220 mix as weights.
int draw_weather_id(Rng& rng);
// "clear noon", "night rain fog", ...: the salient traits, for listings.
std::string weather_label(const Weather& w);

}  // namespace cvla
