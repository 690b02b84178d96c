// Scenario behaviours and how a route composes them with the background traffic manager.
//
//   RouteDefinition::make_hooks = make_route_hooks(cfg, p, [=] { return std::make_unique<MyBehaviour>(...); });
//
// builds, per run, a RouteHooks that owns a BackgroundTraffic (config `cfg`, seeded from the
// route seed and the run seed) and the scenario's behaviour. Order every tick: the behaviour
// first (it may change the background's hooks), then the background. On start the behaviour
// runs first too, so what it asks for (B-space, closed lanes) shapes the initial bubble.
//
// Helpers for behaviours: route progress, ego speed, a time-to-arrival trigger, and
// "pose-driven" SUMO vehicles: scenario vehicles (ids "sc_...") that our scripts place every tick
// with moveToXY (parked and crashed cars, cut-in cars, cyclists, a car door), so SUMO traffic
// sees and queues behind them while their motion is exactly the script's.
#pragma once
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "scenarios/background.h"
#include "scenarios/catalog.h"
#include "core/rng.h"
#include "sim/route_runner.h"

namespace cvla {

class ScenarioBehaviour : public ScenarioHooks {
 public:
  // The route's background manager; set by RouteHooks before on_start (never null there).
  BackgroundTraffic* bg = nullptr;
  // The run's random stream for the behaviour (seeded from route seed and run seed).
  Rng rng{0};
  Status on_tick(World& w, RouteCriteria& c) override { return Status::ok(); }

  // Route metres the ego has covered (criteria's furthest passed dense point).
  static double progress(const World& w, const RouteCriteria& c);
  // Time-to-arrival of the ego at `p`: straight-line distance / current speed (inf when still).
  static double tta(const World& w, const Vec2& p);
  // The TTA trigger of the spec: tta < t or distance < d.
  static bool tta_trigger(const World& w, const Vec2& p, double t, double d);
  // An actor of the world by id, or nullptr.
  static const ActorState* actor(const World& w, const std::string& id);
};

// Background + behaviour, in that composition order (see above).
class RouteHooks : public ScenarioHooks {
 public:
  RouteHooks(BackgroundConfig cfg, uint64_t bg_seed, std::unique_ptr<ScenarioBehaviour> behaviour);
  Status on_start(World& w, RouteCriteria& c) override;
  Status on_tick(World& w, RouteCriteria& c) override;
  void on_finish(World& w, RouteCriteria& c) override;
  BackgroundTraffic& background() { return bg_; }
  ScenarioBehaviour* behaviour() { return behaviour_.get(); }

 private:
  BackgroundTraffic bg_;
  std::unique_ptr<ScenarioBehaviour> behaviour_;
};

// The hooks factory of a route: a fresh RouteHooks per run. `make_behaviour` may be empty
// (background only). Seeds: derived from p.seed (the route) and p.run_seed (the run).
std::function<std::unique_ptr<ScenarioHooks>()> make_route_hooks(
    const BackgroundConfig& cfg, const ScenarioParams& p,
    std::function<std::unique_ptr<ScenarioBehaviour>()> make_behaviour);

// ---- Pose-driven SUMO vehicles ----------------------------------------------------------------
struct PosedVehicle {
  std::string id;                      // "sc_..." (or "bg_..." to count as background)
  std::string vclass = "passenger";    // passenger, bicycle, emergency, truck
  double length = 4.6, width = 1.85;
  // Adds the vehicle to SUMO at `centre` (box centre and heading). Speed mode and lane changes off.
  // `edge` is any edge it may formally start on (the route's first edge).
  Status add(const Pose2& centre, const std::string& edge) const;
  // Places it at `centre` for the next SUMO step (the world reads it after that step).
  Status place(const Pose2& centre) const;
  Status remove() const;
};

// A scripted stream of vehicles on one lane (B-oncoming of the TwoWays scenarios, and any
// lane flow that yields; the ignore-everything B-flows are family_junction_common's): cars spawn
// at `source_pos` of `lane` whenever the previous one is U(gap_lo, gap_hi) metres past the
// source, drive at `speed` (SUMO car-following: they brake for what is ahead) and are deleted
// past `sink_pos` (or when they leave the lane). They also brake to a stop for the ego when any
// part of it is in their lane ahead within 10 m + 1.6 s x speed (the spec's B-oncoming detection), and drive on once it is not: SUMO's own
// car-following cannot do that for an ego that faces them (it sees the ego as a leader driving
// away at the ego's speed, its body reaching 4.9 m toward them), so without this they run into an
// ego that comes toward them.
class LaneStream {
 public:
  std::string prefix = "sc_onc";
  std::string lane;
  double source_pos = 0, sink_pos = 0;
  double gap_lo = 30, gap_hi = 60;
  double speed = 13.89;
  Status start(Rng& rng);
  Status tick(const World& w, Rng& rng);
  void stop();  // deletes every car of the stream
  const std::vector<std::string>& cars() const { return cars_; }
  bool running() const { return running_; }

 private:
  Status spawn(Rng& rng);
  std::vector<std::string> cars_;
  std::vector<std::string> fresh_;  // spawned since the last tick
  std::vector<std::string> braking_;  // cars told to stop for the ego
  std::string route_;
  double gap_ = 0;
  int counter_ = 0;
  bool running_ = false;
};

}  // namespace cvla
