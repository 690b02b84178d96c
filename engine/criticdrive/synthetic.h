// Synthetic CriticDrive frames for the annotate benchmark and tests: an expert plan driven along a
// random straight / curve / lane change at a random speed and acceleration, a rough plan that
// deviates from it (rotation, lateral shift, speed scaling), and `actors` participants around the
// path with constant-velocity future boxes. Deterministic in the seed.
#pragma once
#include <cstdint>

#include "engine/criticdrive/critic.h"

namespace cvla::criticdrive {

CriticInput synthetic_frame(uint64_t seed, int actors = 10);

// A plan along a path of piecewise-constant curvature from the origin, heading +x: `kappa(s)`
// sampled every metre, at speed v0 and constant acceleration a (never below 0).
Plan plan_along(double (*kappa)(double s, const void* ctx), const void* ctx, double v0, double a);

}  // namespace cvla::criticdrive
