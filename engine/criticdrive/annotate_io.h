// The stable JSON-lines interface of `criticvla annotate` (../shared/spec/criticdrive.md,
// "Command-line contract"): one input object per line in, one annotation per line out.
//
// Input (ego frame; x forward, y left; metres, seconds, m/s, radians):
//   {"rough": {"route": [[x,y] x20], "speed": [[x,y] x10]},
//    "expert": {"route": [[x,y] x20], "speed": [[x,y] x10]},
//    "ego": {"speed": 7.2, "speed_limit": 13.9, "length": 4.9, "width": 2.1, "wheelbase": 2.9},
//    "actors": [{"id": 12, "class": "vehicle|pedestrian|bicycle|static", "length": 4.5, "width": 1.9,
//                "future": [[x, y, yaw] x10], "now": [x, y, yaw], "dynamic": true}],
//    "traffic_light": "red|yellow|green|none", "stop_sign": false,
//    "weather": {"rain": 0, "fog": 0, "night": false, "wetness": 0},
//    "lanes": [{"kind": "driving|sidewalk|parking|bike", "width": 3.2, "center": [[x,y], ...],
//               "junction": false}]}
// Required: rough, expert, ego.speed, ego.speed_limit. Optional, with defaults: ego.length 4.9,
// ego.width 1.86, ego.wheelbase 2.9; actors []; per actor "now" (default: extrapolated back from
// the first two future poses) and "dynamic" (default: class != static); traffic_light "none";
// stop_sign false; weather all 0 / false (rain = precipitation %, fog = fog density %, wetness %);
// lanes (none: the rule-violation flag is not checked). Unknown keys are ignored.
//
// Output: {"risks": {...six...}, "context": {"complex", "adverse", "rule_violation"},
//          "suggestion": {"longitudinal", "lateral"}, "text", "q", "detail": {...}}.
#pragma once
#include <iosfwd>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/lane_map.h"
#include "core/status.h"
#include "engine/criticdrive/critic.h"

namespace cvla::criticdrive {

// One parsed input line: the critic's input and what it points to.
struct ParsedInput {
  CriticInput input;
  std::unique_ptr<LaneMap> lanes;      // when the line has "lanes"
  std::vector<nlohmann::json> ids;     // each actor's id as given (number or string)
};

// Parses one input object; the error names the field, e.g.
// "field 'rough.route': expected 20 points, got 19".
Result<ParsedInput> parse_annotate_input(const nlohmann::json& j);
// Parses one line of text (bad JSON is an error too).
Result<ParsedInput> parse_annotate_line(const std::string& line);

// The output object for one annotation.
nlohmann::ordered_json annotation_to_json(const ParsedInput& in, const Critique& c);

enum class AnnotateFormat { Json, Text };

// Reads JSON lines from `in` and writes one annotation per line to `out` (json), or the critique
// text and the detail block followed by a blank line (text). Blank lines are skipped. Flushes
// after every annotation. Stops at the first malformed line: the Status names the line (1-based)
// and the field; everything before it has been written. `written` counts annotations.
Status annotate_stream(std::istream& in, std::ostream& out, AnnotateFormat format, long* written = nullptr);

}  // namespace cvla::criticdrive
