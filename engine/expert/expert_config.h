// Every number the privileged expert uses, in one place. Where PDM-Lite (carla_garage
// leaderboard_2, see ../shared/spec/expert_and_controller.md) gives a value it is quoted; the
// others are ours and say why.
#pragma once

namespace cvla {
namespace expert {

// --- Route following and target speed -------------------------------------------------------
constexpr double kTargetSpeedRatio = 0.72;          // PDM-Lite ratio_target_speed_limit
constexpr double kMaxSpeedInJunction = 64.0 / 3.6;  // PDM-Lite max_speed_in_junction (m/s)
constexpr double kJunctionSpeedLookahead = 30.0;    // m: the junction cap applies this far ahead
constexpr int kTrackerBackSearch = 3;               // dense points searched behind the last index
constexpr int kTrackerForwardSearch = 40;           // ... and ahead of it
constexpr double kPathBehind = 10.0;                // m of route kept behind the ego in the path
constexpr double kPathAhead = 110.0;                // m of route ahead in the path
constexpr double kPathExtension = 40.0;             // m of straight padding past the route's end
// Curvature speed limit (ours: our tyres carry about 9.8 m/s^2 dry; keep turns comfortable).
constexpr double kMaxLateralAccel = 3.0;            // m/s^2, times the weather's grip
constexpr double kCurveApproachDecel = 2.0;         // m/s^2 to slow down before a bend
constexpr double kCurvatureWindow = 2.0;            // m each side for the heading difference
constexpr double kMinCurveSpeed = 2.5;              // m/s: never plan slower than this for a bend

// --- IDM (PDM-Lite) ----------------------------------------------------------------------------
constexpr double kIdmAccel = 24.0;            // a, m/s^2
constexpr double kIdmDecelLowSpeed = 8.7;     // b below kIdmDecelSwitchSpeed
constexpr double kIdmDecelHighSpeed = 3.72;   // b above it
constexpr double kIdmDecelSwitchSpeed = 6.02; // m/s
constexpr double kIdmDelta = 4.0;
constexpr double kLeaderS0 = 4.0, kLeaderT = 0.25;          // vehicles, bicycles, pedestrians
constexpr double kRedLightS0 = 6.0, kRedLightT = 0.1;       // gap from the ego centre to the line
constexpr double kStopSignS0 = 2.0, kStopSignT = 0.1;       // gap from the ego centre to the sign
constexpr double kObstacleS0 = 2.0, kObstacleT = 0.1;       // static obstacles

// --- The plan (what the expert intends; the controller executes it) ---------------------------
constexpr double kRolloutDt = 0.05;       // s, IDM integration step (PDM-Lite idm_t_bound)
constexpr double kPlanMaxAccel = 2.5;     // m/s^2: below our car's 3.5 so the plan is reachable
constexpr double kPlanMaxDecelDry = 7.5;  // m/s^2: below our car's 8 (dry), times grip
// Ours: the IDM with PDM-Lite's a = 24 m/s^2 brakes late and hard; as a plan that reads "speed up,
// then slam the brakes". Each obstacle's IDM desired speed is bounded by the speed from which
// this deceleration stops at its minimum gap, so plans slow down early and smoothly.
constexpr double kPlanComfortDecelDry = 3.0;  // m/s^2, times grip
constexpr double kMinSpeedForRatio = 0.1; // m/s: IDM's v/v0 with v0 below this brakes
// Standing within this much of the IDM's minimum gap behind something standing: stay (the IDM
// would creep the rest of the way, which reads as "go" in the plan).
constexpr double kStandstillSpeed = 0.1;       // m/s
constexpr double kStandstillGapTolerance = 2.0;  // m

// --- Corridor: which actors are in the ego's way --------------------------------------------
constexpr double kCorridorMarginVehicle = 0.35;  // m added to the ego half width
constexpr double kCorridorMarginVru = 0.7;       // m for pedestrians and bicycles
constexpr double kCorridorMarginStanding = 0.15; // m for cars standing across our path
constexpr double kActorRange = 90.0;             // m: farther actors are ignored
constexpr int kPedestrianForecastSteps = 10;     // 2.5 s of a walker's forecast is checked against our corridor
constexpr double kLeaderMaxHeadingDiff = 1.0;    // rad: moving along the path (else speed 0)
constexpr double kCrossingMovingSpeed = 1.0;     // m/s: crossing vehicles faster than this are not IDM leaders

// --- Actor predictions: acceleration observed over the steps ---------------------------------
constexpr double kAccelSmoothing = 0.3;  // exponential smoothing of the measured acceleration
constexpr double kAccelClamp = 6.0;      // m/s^2
constexpr double kAccelMin = 0.5;        // m/s^2: slower changes keep the constant-speed futures

// --- Collision forecast (PDM-Lite: 20 Hz for 2.0 s, oriented boxes) -------------------------
constexpr double kForecastHorizon = 2.0;   // s
constexpr double kForecastDt = 0.05;       // s
constexpr double kForecastMarginLong = 0.4;  // m added to the ego half length
constexpr double kForecastMarginLat = 0.15;  // m added to the ego half width
constexpr double kForecastMarginFullSpeed = 5.0;  // m/s: full margins from this speed on
constexpr double kForecastMarginMinScale = 0.25;  // share of the margins at a standstill
constexpr int kForecastIterations = 4;     // re-plans before braking hard
constexpr double kForecastStopS0 = 1.0;    // m kept before the point of contact
constexpr double kForecastHoldSpeed = 0.5; // m/s: slower, a forecast hit holds us where we are
constexpr double kForecastRearFactor = 0.5;  // actor centre this many half lengths behind: ignored
constexpr double kForecastInLineFactor = 0.7;  // ... when also this much in line with us (of both half widths)
constexpr double kLaneChangeYaw = 0.05;        // rad between heading and futures: a lane change
constexpr double kLaneChangeMinSpeed = 2.0;    // m/s
constexpr double kFutureBiasTolerance = 0.3;  // m: futures this far off the current box are re-anchored

// --- Traffic lights and stop signs -------------------------------------------------------------
constexpr double kSignalLookahead = 60.0;    // m along the path
constexpr double kSignalMaxHeadingDiff = 0.8;  // rad between the stop line and the path
constexpr double kYellowMaxDecel = 3.5;      // m/s^2: stop on yellow only if this suffices
constexpr double kStopSignServeDistance = 3.0;  // m, ego centre to the trigger centre (PDM-Lite <3 m)
constexpr double kStopSignStopSpeed = 0.05;  // m/s: standing (the criterion wants < 0.1)
constexpr double kStopSignHold = 0.5;        // s standing there before going on
constexpr double kStopSignLateral = 2.5;     // m: trigger centre this close to the path

// --- Junction conflict check ------------------------------------------------------------------
constexpr double kJunctionCheckDistance = 35.0;  // m from the ego front to the junction entry
constexpr double kJunctionHorizon = 6.0;         // s of ego rollout through the junction
constexpr double kJunctionSampleDt = 0.1;        // s
constexpr double kJunctionTimeBuffer = 0.5;      // s: actor boxes checked at t +- this
constexpr double kJunctionMarginLong = 1.5;      // m added to the ego half length (front and back)
constexpr double kJunctionPatience = 15.0;       // s waiting, then the tighter margins below
constexpr double kJunctionTimeBufferTight = 0.2; // s
constexpr double kJunctionMarginLongTight = 0.7; // m
constexpr double kJunctionPatienceLong = 30.0;   // s waiting, then the tightest margins below
constexpr double kJunctionTimeBufferTightest = 0.1;  // s
constexpr double kJunctionMarginLongTightest = 0.3;  // m (as when committed)
// Brisk: taking a gap in a stream or clearing a junction with the car's own acceleration.
constexpr double kBriskAccel = 3.2;              // m/s^2 (our car: 3.5 at full throttle)
constexpr double kBriskLateralAccel = 4.5;       // m/s^2, times grip
constexpr double kJunctionCoopPatience = 20.0;   // s waiting, then background traffic is expected to brake
constexpr double kCoopDecel = 3.0;               // m/s^2 it brakes with for us
constexpr double kJunctionCommitTime = 2.0;      // s after taking a gap: only real collisions stop us
constexpr double kJunctionMarginLongCommitted = 0.3;  // m
constexpr double kJunctionExitCheck = 30.0;      // m past the junction exit still checked (merges)
constexpr double kJunctionMarginLat = 0.3;       // m added to the ego half width
constexpr double kJunctionMovingSpeed = 0.5;     // m/s: slower actors are not in the check
constexpr double kJunctionMaxStopDecel = 4.0;    // m/s^2: if stopping needs more, go on
constexpr double kJunctionStopS0 = 1.0;          // m before the entry
constexpr double kJunctionHoldSpeed = 2.0;       // m/s: slower with the nose in, we still hold
constexpr double kJunctionHoldGap = 0.3;         // m ahead of the front bumper
constexpr double kRedLightStopDecel = 6.0;       // m/s^2 an actor approaching red can stop with
constexpr double kStopSignAheadMin = 1.0;        // m: an actor this far before its stop sign will stop
// Creeping up to the first conflict zone (as drivers do at a left turn or a merge): the first
// place along our path where our box would touch the course of a crossing actor (its forecast
// over the check's horizon). While a conflict holds us, we wait just before that place instead of
// at the junction entry, so a gap needs only the time to cross the zone, not to reach it.
constexpr double kCreepSweepDt = 0.2;        // s between the actor boxes of its course
constexpr double kCreepStep = 0.25;          // m between the ego boxes searched along the path
constexpr double kCreepMarginLong = 0.7;     // m added to the ego half length (the tight margin)
constexpr double kCreepGap = 0.5;            // m kept between the (inflated) front and the zone
constexpr double kCreepRunUp = 5.0;          // m kept before a zone where the stream crosses our course
constexpr double kCrossingMinHeading = 1.5708;  // rad between our heading and the actor's: a crossing, not a merge
constexpr double kCreepMin = 1.0;            // m: a zone closer than this past the usual stop is not worth it
constexpr double kCreepPassed = 0.5;         // m: the check ends once the front is this far past the point

// --- Lane shifts around obstacles (PDM-Lite: route shifts with smooth transitions) -----------
constexpr double kShiftLookahead = 50.0;     // m: obstacles this far ahead are considered
constexpr double kNoShiftAfterJunction = 15.0;  // m: no shifts around sites this close past a junction
constexpr double kStaticSpeed = 0.1;         // m/s: a vehicle this slow may be an obstacle
constexpr double kSlowObstacleRatio = 0.5;   // bicycles slower than this x our target are passed
constexpr double kClusterGap = 15.0;         // m: obstacles closer than this are one site
constexpr double kShiftRampRadius = 6.0;     // m: ramps are at least two arcs of this radius
                                             // (our car turns at 4.1 m): 10 m for a 3.5 m shift
constexpr double kNudgeRampMin = 4.0;        // m: shortest ramp, however small the shift
constexpr double kShiftRampRadiusStanding = 4.5;  // m: from a standstill
constexpr double kStandingRampSpeed = 1.0;   // m/s
constexpr double kShiftRampTime = 2.0;       // s of speed per ramp
constexpr double kShiftRampMax = 25.0;       // m
constexpr double kShiftClearFront = 1.0;     // m: ramp done this far before the obstacle
constexpr double kShiftClearBack = 3.0;      // m: ramp back starts once the rear is this far past
constexpr double kStaticClearance = 0.3;     // m between the ego and an obstacle when passing
constexpr double kOvertakeStopGap = 12.0;    // m: wait this far behind an obstacle to pass it
                                             // (room to swing out a whole lane)
constexpr double kLaneMatchDistance = 1.0;   // m: a lane centre this close to the shifted point
constexpr double kSameDirMaxHeading = 0.5;   // rad: same-direction lane
constexpr double kOppositeMinHeading = 2.6;  // rad: opposite-direction lane
constexpr double kSameDirCommitDistance = 45.0;  // m from the ego front to the site
// Through the oncoming lane: start from the waiting point (PDM-Lite starts the overtake within
// 8 m); starting on the way there puts us in that lane a second or two earlier, before the
// scenario lifts its wrong-lane check.
constexpr double kOncomingCommitDistance = kOvertakeStopGap + 2.0;  // m, front to a standing site
constexpr double kOncomingCommitDistanceMoving = 25.0;  // m, front to moving cyclists (passed on the move)
constexpr double kOvertakeSpeed = 50.0 / 3.6;    // m/s, PDM-Lite overtaking speed
constexpr double kOncomingSafetyGap = 15.0;      // m an oncoming car must still be away at the end
constexpr double kOncomingTimeMargin = 1.5;      // s added to the overtake duration
constexpr double kOvertakePatience = 20.0;       // s waiting, then the oncoming stream is expected to brake
constexpr double kCoopReaction = 0.7;            // s before a car that brakes for us does
// In the oncoming lane on a committed pass, an oncoming car that sees us brakes (the B-oncoming
// streams stop for us); stopping early in its lane would leave us nose to nose for good.
constexpr double kOncomingCoopDecel = 3.0;       // m/s^2 (harder assumptions end in collisions)
// Out in the oncoming lane with oncoming traffic ahead (it stops short of us): back into our lane
// once the rear is this far past the site, on the tightest ramp, or we meet it nose to nose with
// no room left to turn in (and neither of us can move).
constexpr double kOncomingClearBack = 1.0;       // m
constexpr double kSameDirRearTtc = 4.0;          // s: a car behind in the target lane
constexpr double kSameDirRearGap = 8.0;          // m
constexpr double kSameDirFrontGap = 8.0;         // m beyond the site
constexpr double kOvertakeAbortLateral = 0.5;    // m: abort only before leaving our lane
constexpr double kOvertakeAbortMargin = 4.0;     // m more than the waiting gap to abort (braking room)
// Nudges: passing an obstacle that sticks a little into our lane by moving over inside the lane.
constexpr double kNudgeClearance = 0.45;    // m between the ego and the obstacle (> the corridor margin)
constexpr double kNudgeClearanceVru = 1.0;  // m when passing cyclists
constexpr double kNudgeCentreMargin = 0.3;  // m: the ego centre stays this far inside our lane
constexpr double kNudgeIntrusion = 0.35;    // m the ego body may lean over the lane's edge
// A nudge that leans into the oncoming lane waits only for oncoming cars that come closer to its
// band than this (cars keeping to their lane pass it, as they pass an open door).
constexpr double kNudgeOncomingClearance = 0.5;  // m

// Oncoming cars cutting into our lane (InvadingTurn): keep right inside the lane.
constexpr double kCrossingSpeedMin = 1.0;    // m/s toward us
constexpr double kIntruderLookahead = 40.0;  // m
constexpr double kIntruderHold = 10.0;       // m kept to the right after the last intruder

// --- Emergency vehicle from behind -----------------------------------------------------------
constexpr double kEvDetectDistance = 60.0;   // m behind the ego
constexpr double kEvPassedDistance = 8.0;    // m: EV front this far ahead -> shift back
// Making way for an emergency vehicle takes a smaller gap in the next lane than a pass does
// (the cars there brake for us; the EV must get through within seconds).
constexpr double kEvRearGap = 6.0;           // m
constexpr double kEvRearTtc = 2.0;           // s

}  // namespace expert
}  // namespace cvla
