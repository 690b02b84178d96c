// The comfort sample of one agent step (core/comfort.h) from the ego's state. The route runner
// computes the record's comfort from these samples; `export b2d --metric-dir` writes the same
// samples into Bench2Drive's metric_info.json, so Bench2Drive's tool and our record agree.
#pragma once
#include "core/comfort.h"
#include "core/scene.h"

namespace cvla {

MotionSample motion_sample(const EgoState& ego);

}  // namespace cvla
