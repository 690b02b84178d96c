#include "scenarios/weather.h"

#include <fmt/format.h>

namespace cvla {

namespace {
struct Row {
  int id;
  double cloud, rain, puddles, wet, wind, sun_alt, fog;
  int routes;
};
// id, cloudiness, precipitation, puddles, wetness, wind, sun altitude, fog density, b2d220 routes.
const Row kRows[] = {
    {0, 5, 0, 0, 0, 10, 90, 2, 27},
    {1, 5, 0, 0, 0, 10, 15, 2, 9},
    {2, 20, 30, 50, 0, 30, 45, 3, 3},
    {3, 60, 60, 60, 0, 60, 45, 3, 5},
    {5, 80, 0, 50, 20, 10, 45, 3, 12},
    {6, 5, 0, 50, 0, 10, 15, 10, 15},
    {7, 5, 0, 0, 0, 10, 45, 2, 7},
    {8, 100, 100, 90, 0, 100, 45, 7, 10},
    {9, 70, 60, 60, 0, 60, 45, 50, 9},
    {10, 40, 100, 90, 0, 100, 0, 7, 8},
    {11, 100, 60, 60, 0, 60, 45, 50, 13},
    {12, 5, 0, 0, 0, 10, 45, 50, 8},
    {13, 5, 0, 0, 0, 10, 15, 50, 5},
    {14, 100, 100, 50, 50, 100, 45, 10, 9},
    {15, 100, 50, 100, 80, 80, 45, 10, 10},
    {18, 40, 0, 50, 0, 10, 15, 2, 14},
    {19, 40, 0, 50, 0, 10, -90, 2, 9},
    {20, 60, 30, 50, 60, 30, -90, 3, 5},
    {21, 100, 100, 90, 100, 100, -90, 3, 5},
    {22, 5, 0, 0, 0, 10, -90, 60, 4},
    {23, 80, 60, 60, 80, 60, -90, 60, 8},
    {25, 100, 100, 90, 100, 100, -90, 100, 22},
    {26, 50, 0, 0, 0, 0, 70, 0, 3},
};
}  // namespace

const std::vector<WeatherPreset>& weather_presets() {
  static const std::vector<WeatherPreset> p = [] {
    std::vector<WeatherPreset> out;
    for (const Row& r : kRows) {
      WeatherPreset w;
      w.id = r.id;
      w.weather = Weather{r.id, r.cloud, r.rain, r.puddles, r.wet, r.wind, r.sun_alt, r.fog};
      w.b2d220_routes = r.routes;
      out.push_back(w);
    }
    return out;
  }();
  return p;
}

Result<Weather> weather_preset(int id) {
  std::string known;
  for (const auto& p : weather_presets()) {
    if (p.id == id) return p.weather;
    known += (known.empty() ? "" : " ") + std::to_string(p.id);
  }
  return Status::error(fmt::format("unknown weather preset {} (known: {})", id, known));
}

int draw_weather_id(Rng& rng) {
  int total = 0;
  for (const auto& p : weather_presets()) total += p.b2d220_routes;
  int64_t k = rng.integer(0, total - 1);
  for (const auto& p : weather_presets()) {
    if (k < p.b2d220_routes) return p.id;
    k -= p.b2d220_routes;
  }
  return weather_presets().back().id;
}

std::string weather_label(const Weather& w) {
  std::string s;
  auto add = [&](const char* t) { s += (s.empty() ? "" : " ") + std::string(t); };
  if (w.night()) add("night");
  else if (w.sun_altitude <= 15) add("low-sun");
  else add("day");
  if (w.precipitation >= 60) add("heavy-rain");
  else if (w.rain()) add("rain");
  else if (w.wetness >= 50 || w.puddles >= 50) add("wet");
  if (w.fog()) add("fog");
  if (s == "day") s = "clear";
  return s;
}

}  // namespace cvla
