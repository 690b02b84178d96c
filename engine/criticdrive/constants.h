// Every number of CriticDrive in one place: the critic's thresholds, the kinematic bicycle's
// limits and the perturbation (EPAS) ranges. Numbers the paper gives are marked (paper); numbers
// of ours are marked (ours) and are reported in the detail block where they decide something.
// The contract is ../shared/spec/criticdrive.md.
#pragma once

namespace cvla::criticdrive {

// ---- Plan layout (contract "Frames and units") ----
constexpr double kSpeedDt = 0.25;  // s between speed waypoints
constexpr int kHeadingTailPoints = 5;  // (paper) k: the last k route points give a path's heading

// ---- Step 1: lateral risk ----
constexpr double kAngleThresholdDeg = 7.5;   // (paper) tau_theta
constexpr double kRouteOffsetThreshold = 2.0;  // (paper) tau_lat, metres of cross-track error
constexpr double kTurnHeadingChangeDeg = 30.0;  // (ours) total heading change of a turn
constexpr double kLaneChangeLateral = 2.0;      // (ours) final lateral displacement of a lane change
constexpr int kOffsetSidePoints = 5;            // (contract) last rough points giving the offset side

// ---- Step 2: longitudinal risk ----
constexpr double kSpeedLimitMargin = 0.9;   // (paper) risk if v_now > 0.9 x limit
constexpr int kAverageSpeedPoints = 3;      // (paper) "average speed" = mean of v_1..v_3
constexpr double kSpeedRelThreshold = 0.20;  // (paper) tau_rel
constexpr double kSpeedAbsThreshold = 0.5;   // (paper) tau_abs, m/s
constexpr double kIntentSlope = 0.5;         // (ours) m/s^2: Accelerating above, Decelerating below -
constexpr double kStopFinalSpeed = 0.5;      // (ours) BrakingToStop if v_10 below this ...
constexpr double kStopCurrentSpeed = 1.0;    // (ours) ... and the current speed at least this

// ---- Step 3: collision ----
// (ours) the ego's box is tested at the 10 speed-waypoint instants; boxes are 2-D.

// ---- Step 4: environment and context ----
constexpr double kPedestrianRadius = 10.0;  // (paper) pedestrian risk if distance < 10 m (now)
constexpr int kComplexParticipants = 6;     // (paper) complex scene if dynamic participants > 6
constexpr double kWetnessThreshold = 40.0;  // (paper) adverse if road wetness > 40 %
constexpr double kRainThreshold = 20.0;     // (ours, = Weather::rain()) precipitation counting as rain
constexpr double kFogThreshold = 40.0;      // (ours, = Weather::fog()) fog density counting as fog
constexpr double kNightSunAltitude = 0.0;   // (ours, = Weather::night()) sun below the horizon
// Snapshot conversion (ours): what "ahead" and "nearby" mean when the context comes from a world.
constexpr double kActorRange = 60.0;         // actors farther than this from the ego are dropped
constexpr double kSignalLookahead = 30.0;    // red light / stop sign within this far along the route
constexpr double kStopLineHeadingDeg = 60.0;  // the route crosses a stop line in its direction
constexpr double kStopTriggerScale = 1.2;    // the stop sign's trigger box, as the criteria test it
constexpr double kLaneHeadingOppositeDeg = 90.0;  // a driving lane this far off the path heading is opposite

// ---- The kinematic bicycle (ours) ----
constexpr double kBicycleDt = 0.05;          // s, integration step (contract)
constexpr double kMaxCurvature = 0.2;        // 1/m: a 5 m minimum turning radius
constexpr double kMaxSteerRate = 1.0;        // rad/s of front-wheel angle (an evasive steering rate)
constexpr double kMaxLateralAccel = 8.0;     // m/s^2: curvature <= this / v^2 (friction)
constexpr double kMaxAccel = 4.0;            // m/s^2
constexpr double kMaxDecel = 8.0;            // m/s^2 (braking, positive number)
constexpr double kLookaheadMin = 4.0;        // m, pure pursuit
constexpr double kLookaheadGain = 0.7;       // s: lookahead = clamp(gain * v, min, max)
constexpr double kLookaheadMax = 12.0;       // m
constexpr double kMaxSteerPreview = 1.0;     // s, longest steering-lag compensation
constexpr double kSpeedGainV = 4.0;          // 1/s, speed tracking: a = kv (v_ref - v) + ks (s_ref - s)
constexpr double kSpeedGainS = 4.0;          // 1/s^2
constexpr double kPathExtension = 40.0;      // m of straight path past the last route point
constexpr double kGeometrySpeed = 3.0;       // m/s: a re-tracked route is driven on at least this
                                             // fast after 2.5 s so it always reaches 20 m

// ---- Perturbations, EPAS ----
constexpr double kAggressiveGammaMin = 1.1, kAggressiveGammaMax = 1.5;  // (paper)
constexpr double kCautiousGammaMin = 0.3, kCautiousGammaMax = 0.9;      // (paper)
constexpr int kLaneStartMax = 8;      // (ours) k_start ~ U{0..8}
constexpr int kLaneTransMin = 4;      // (ours) L_trans ~ U{4..10}
constexpr int kLaneTransMax = 10;
constexpr double kZoneSearchWidth = 12.0;  // (ours) m either side of the ego lane searched for zones
constexpr double kZoneProbeStep = 0.25;    // (ours) m between probes across the road
constexpr double kEgoLaneHeadingDeg = 60.0;  // (ours) the ego lane: nearest aligned driving lane
constexpr double kCollisionFovDeg = 60.0;    // (ours) half-angle of "visible ahead"
constexpr double kCollisionMaxRange = 40.0;  // (ours) m, farthest candidate object
constexpr double kCollisionMaxSpeed = 20.0;  // (ours) m/s, fastest v_crash synthesised
constexpr double kCollisionRejoin = 6.0;     // (ours) m after p_obj where the route rejoins the original
// (ours) delta_safety fractions tried in turn until the annotator confirms the overlap at t_crash:
// the contract's delta (half-lengths) first; smaller ones when the object is crossing.
constexpr double kCollisionDeltaFractions[] = {1.0, 0.75, 0.5, 0.25, 0.0};
// (paper) default mixture: increase speed, reduce speed, forced lane change, forced collision.
constexpr double kMixIncrease = 0.3688, kMixReduce = 0.3718, kMixLane = 0.0946, kMixCollision = 0.1648;
constexpr int kPerturbationsPerFrame = 10;  // (paper: 10.9 M from 1.06 M frames)

}  // namespace cvla::criticdrive
