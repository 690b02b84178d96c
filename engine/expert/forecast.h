// Forecasts: where each actor's box will be (its ground-truth future boxes when the snapshot has
// them, else constant velocity), where the ego's box will be (a kinematic bicycle tracking the
// expert's path at its planned speeds), and the first time the two overlap.
#pragma once
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "core/scene.h"
#include "engine/expert/local_path.h"
#include "engine/expert/speed_planner.h"

namespace cvla {
namespace expert {

// The actor's box t seconds from now: interpolated between its future boxes (0.25 s apart) up
// to their horizon, extrapolated at the last known velocity beyond; constant velocity without
// futures.
OrientedBox actor_box_at(const ActorState& a, double t);

// True when the actor's heading leaves the course of its futures (a lane change or cut-in the
// lane-following futures do not show): its constant-velocity course is checked as well.
bool leaves_its_lane(const ActorState& a);
// The actor's box t seconds ahead at constant speed along its heading.
OrientedBox actor_box_cv(const ActorState& a, double t);

// The actor's box t seconds ahead braking at `decel` along its heading from now on.
OrientedBox actor_box_braking(const ActorState& a, double t, double decel);

struct EgoSample {
  double t = 0.0;
  Pose2 pose;
  double v = 0.0;
  double s = 0.0;  // path arc length of the planned position
};

// Kinematic bicycle (referenced at the box centre, wheelbase L, steering limited to max_steer)
// steered by pure pursuit onto `path`, at the speeds of `profile`; samples at dt from t = 0.
std::vector<EgoSample> rollout_ego(const LocalPath& path, const EgoState& ego, const SpeedProfile& profile,
                                   double horizon, double dt, double max_steer);

struct CollisionHit {
  size_t actor = 0;   // index into the actors
  double t = 0.0;     // s from now
  double s_ego = 0.0; // ego's path arc length then
  Vec2 rel = Vec2::Zero();  // actor centre in the ego's frame at that time
};

// First overlap of the ego's (inflated) box with any actor accepted by `consider`, in time order.
// `braking` (optional, per actor): a deceleration > 0 predicts that actor braking along its
// heading (a car that brakes for us) instead of following its forecast.
std::optional<CollisionHit> first_collision(const std::vector<EgoSample>& ego_path, const EgoState& ego,
                                            const std::vector<ActorState>& actors, double margin_long,
                                            double margin_lat,
                                            const std::function<bool(size_t)>& consider,
                                            const std::vector<double>* braking = nullptr);

}  // namespace expert
}  // namespace cvla
