// The route page's drill-down: the speed profile and bird's-eye keyframes (rough and refined
// plans, actors, critique) drawn as inline SVG from a route's keyframe log (worker/keyframes.h).
//
// Contract:
// - keyframe_section() accepts any JSON: a log of another layout or version, or missing fields,
//   gives a short "no keyframes" note instead of failing; every string goes through html_escape.
// - At most kMaxPanels keyframes are drawn: every event keyframe (collisions) first, then evenly
//   spaced ones, in time order.
#pragma once
#include <nlohmann/json.hpp>
#include <string>

namespace cvla::web {

constexpr int kMaxPanels = 12;

// HTML for the "Speed profile" and "Keyframes" sections of a route page.
std::string keyframe_section(const nlohmann::json& frames);

}  // namespace cvla::web
