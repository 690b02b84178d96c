// The Extra Perturbation-Augmented Subset (EPAS): rough actions made from the expert action by
// velocity scaling, forced lane deviation into an adjacent zone and forced collision synthesis,
// each re-tracked with the kinematic bicycle (kinematics.h) so it is physically feasible, and the
// default mixture of the paper. All randomness comes from an explicit seed (SplitMix64 streams,
// the same numbers on every machine). Inputs are the critic's (critic.h): `in.expert` is the
// action perturbed, `in.rough` is ignored; the ego and the actors are in the ego frame.
#pragma once
#include <cstdint>
#include <optional>
#include <vector>

#include "core/rng.h"
#include "engine/criticdrive/critic.h"
#include "engine/criticdrive/kinematics.h"
#include "engine/criticdrive/zones.h"

namespace cvla::criticdrive {

enum class PerturbKind { IncreaseSpeed, ReduceSpeed, LaneDeviation, Collision };
constexpr int kPerturbKinds = 4;
// "increase_speed", "reduce_speed", "forced_lane_change", "forced_collision" (the paper's table).
const char* to_string(PerturbKind k);

struct Perturbation {
  PerturbKind kind = PerturbKind::IncreaseSpeed;
  Retracked track;  // the re-tracked action and the limits it reached
  const Plan& action() const { return track.plan; }
  // Velocity scaling.
  double gamma = 1.0;
  // Lane deviation.
  ZoneKind zone = ZoneKind::SameDirectionLane;
  double zone_offset = 0.0;  // W, left positive
  int k_start = 0, l_trans = 0;
  // Forced collision.
  int actor = -1;       // index into CriticInput::actors
  int crash_step = -1;  // speed-waypoint index: t_crash = 0.25 (crash_step + 1)
  double v_crash = 0.0;
  double delta_nominal = 0.0;  // half-lengths of ego and object (the contract's delta_safety)
  double delta_used = 0.0;     // the fraction of it that made the annotator confirm the overlap
};

// Velocity scaling: the expert route, the expert speed profile (its arc lengths) times gamma.
Perturbation scale_speed(const CriticInput& in, double gamma);

// Forced lane deviation: p'_i = p_i + alpha_i W n_i (n_i the expert route's left normal at point
// i, alpha_i = clamp((i - k_start) / l_trans, 0, 1) for i = 1..20), at the expert speed profile.
Perturbation deviate_lane(const CriticInput& in, const AdjacentZone& zone, int k_start, int l_trans);

// An object and instant that forced-collision synthesis may aim at: visible ahead (within
// kCollisionFovDeg of +x and kCollisionMaxRange) and reachable (0 < v_crash <= kCollisionMaxSpeed
// and within the acceleration limits from the current speed).
struct CollisionCandidate {
  int actor = -1;
  int step = -1;
  double v_crash = 0.0;
};
std::vector<CollisionCandidate> collision_candidates(const CriticInput& in);

// Forced collision with actor `actor` at speed-waypoint index `step`: route from the ego to p_obj
// then back to the expert route kCollisionRejoin further on, driven at v_crash =
// (|p_obj| - delta) / t_crash. delta starts at the contract's delta_safety (half-lengths) and takes
// the kCollisionDeltaFractions in turn until the annotator's rollout of the re-tracked action
// overlaps the actor at t_crash; nullopt when none does.
std::optional<Perturbation> force_collision(const CriticInput& in, int actor, int step);

// True when the annotator's collision rollout of `action` overlaps actor `actor` at index `step`.
bool annotator_overlaps(const CriticInput& in, const Plan& action, int actor, int step);

// The default mixture (the paper's table), as weights.
struct Mixture {
  double increase = kMixIncrease, reduce = kMixReduce, lane = kMixLane, collision = kMixCollision;
};

struct EpasOptions {
  int count = kPerturbationsPerFrame;
  Mixture mix;
};

// `count` perturbations of the frame. A kind that is impossible here (no adjacent zone, no
// collision candidate the annotator confirms) is left out and the others are drawn in their
// proportions. `zones` usually comes from find_adjacent_zones on the frame's lane map.
std::vector<Perturbation> sample_perturbations(const CriticInput& in, const std::vector<AdjacentZone>& zones,
                                               uint64_t seed, const EpasOptions& opt = EpasOptions());

// The deterministic stream behind sample_perturbations: the one seeded stream (core/rng.h).
using SeedStream = Rng;

}  // namespace cvla::criticdrive
