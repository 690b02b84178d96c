// Reading the six risk decisions back out of a critique text (the canonical template of
// shared/spec/criticdrive.md, engine/model/tokenizer.h):
//   risk: collision=True speed=False direction=False pedestrian=False stop_sign=False traffic_light=False
//   action: <longitudinal>; <lateral>
// No torch here.
#pragma once
#include <array>
#include <string>

#include "core/status.h"

namespace cvla::train {

struct ParsedCritique {
  std::array<bool, 6> risks{};  // collision, speed, direction, pedestrian, stop_sign, traffic_light
  std::string longitudinal, lateral;  // the two action phrases ("" when the action line is missing)
};

// The risk line must name all six risks in the template's order, each True or False; the action
// line is optional here (well-formedness is engine/model/tokenizer.h's well_formed()). An error
// names the first thing that does not match.
Result<ParsedCritique> parse_critique(const std::string& text);

}  // namespace cvla::train
