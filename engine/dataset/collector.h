// CriticDrive data collection: an Agent that wraps the privileged expert, passes its control on
// (perturbed now and then, so the data shows recoveries) and keeps every `every`-th tick's frame
// with the expert plan and the critic's input for the shard (shard.h).
//
// Settings of a route job (`--set` / campaign [settings]; they are sim.* keys because campaign
// specs and `route run` accept only agent.* and sim.*; the agent never sees them):
//   sim.collect.dir=PATH      write the job's shard into PATH (created); turns collection on
//   sim.collect.every=N       ticks between kept frames, 1..1000 (default 5: 4 Hz at 20 Hz ticks)
//   sim.collect.perturb=P     control perturbations per second, 0..5 (default 0): each agent step
//                             starts one with probability 1 - exp(-P dt); it lasts U(0.5, 1.5) s
//                             and is one of: a steering offset of +-U(0.15, 0.4), a brake of
//                             U(0.3, 0.8) (throttle 0), a throttle of U(0.3, 0.7) (brake 0). Frames
//                             during a perturbation are not kept; frames after it are (`recovery`
//                             says how long after). Seeded from the job seed and the route key.
//   sim.collect.still_every=N while the ego has stood still (speed < kStillSpeed) for more than
//                             kStillGrace s, keep only ticks with (t - 1) % N == 0; a multiple of
//                             `every`, 0 = off (default 40: one frame per 2 s), so a route stuck
//                             behind an obstacle until the tick cap does not fill the data with
//                             the same standing frame.
//   sim.collect.driver=AGENT  another agent drives (its controls move the car, the record is its
//                             drive) while the expert rides along and labels every kept frame with
//                             the plan it would follow from there: DAgger-style frames of the
//                             states that agent gets itself into (e.g. stage1: the model's own
//                             closed-loop mistakes, for the critic's MGS samples). Default: the
//                             expert drives. Perturbations, if any, act on the driver's control.
//   sim.collect.driver_model=PATH  the driver's agent.model (a model agent's checkpoint).
// Collection needs the privileged expert and the front camera (sim.camera=on); anything else is a
// one-line error before the route runs.
//
// Kept frames: ticks t with (t - 1) % every == 0 that are not inside a perturbation nor thinned
// while standing (t counts from 1, so a route of T ticks without perturbation and with
// still_every = 0 keeps ceil(T / every) frames).
#pragma once
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>

#include "core/agent.h"
#include "core/settings.h"
#include "engine/criticdrive/perturb.h"
#include "engine/dataset/shard.h"

namespace cvla::dataset {

struct CollectOptions {
  std::string dir;
  int every = 5;
  double perturb = 0.0;  // per second
  int still_every = 40;  // ticks; 0 = keep standing frames at `every`
  std::string driver;        // "" : the expert drives; else the agent whose control is applied
  std::string driver_model;  // the driver's agent.model ("" : its default)
  int image_height = 64, image_width = 128;  // the model's input size (engine/model/config.h)
};

// The sim.collect.* keys of `settings`: nullopt when sim.collect.dir is absent (and no other
// sim.collect.* key is given); an unknown key or a bad value is a one-line error naming the key.
Result<std::optional<CollectOptions>> parse_collect_settings(const std::map<std::string, std::string>& settings);
// The sim.* declarations of the sim.collect.* keys (no defaults: their presence turns collection
// on); the world's schema (worker/world_settings.h) includes them.
const SettingsSchema& collect_settings_schema();
// True for the keys parse_collect_settings owns.
bool is_collect_key(const std::string& key);
// True for the sim.collect.* keys that change what is driven (the driver): they are part of a
// shard's variant, so a DAgger shard never shares a file name with the expert's of that route.
bool is_driver_key(const std::string& key);

// The perturbation model's numbers (ours).
constexpr double kPerturbMinDuration = 0.5, kPerturbMaxDuration = 1.5;  // s
constexpr double kPerturbSteerMin = 0.15, kPerturbSteerMax = 0.4;      // added to steer
constexpr double kPerturbBrakeMin = 0.3, kPerturbBrakeMax = 0.8;
constexpr double kPerturbThrottleMin = 0.3, kPerturbThrottleMax = 0.7;
constexpr double kPerturbNotBefore = 1.0;  // s: none in the route's first second
// Standing still and the grace before thinning: kStillSpeed, kStillGrace (core/scene.h).

// Resizes a BGR camera image to height x width (the worker passes OpenCV INTER_AREA).
using ImageResizer = std::function<void(const Image& in, int height, int width, Image* out)>;

class CollectingAgent : public Agent {
 public:
  // `info` names the shard (suite, route, seed, variant, route key, scenario ...). `inner` is the
  // expert (the labels); `driver`, when given (opt.driver), drives: step() returns its output.
  // The two must step at the same tick interval.
  CollectingAgent(std::unique_ptr<Agent> inner, CollectOptions opt, ShardInfo info, ImageResizer resize,
                  std::unique_ptr<Agent> driver = nullptr);
  std::string name() const override { return (driver_ ? driver_ : inner_)->name(); }
  // The expert gets `ctx`; the driver the same route and seed with agent.model = opt.driver_model.
  Status setup(const AgentContext& ctx) override;
  Result<AgentOutput> step(const SensorFrame& frame, const PrivilegedSnapshot* priv) override;
  bool wants_privileged() const override { return inner_->wants_privileged(); }
  int tick_interval() const override { return inner_->tick_interval(); }
  nlohmann::json stats() const override { return (driver_ ? driver_ : inner_)->stats(); }

  // The shard of the route so far, with the record's outcome in its info (ticks, route_end).
  Shard finish(int ticks, const std::string& route_end);
  // Where finish()'s shard goes: <dir>/<shard_file_name>.
  std::string shard_path() const;
  int frames() const { return static_cast<int>(shard_.frames.size()); }
  bool perturbing() const { return until_ >= 0; }

 private:
  void track_stop_signs(const PrivilegedSnapshot& s, double dt);

  std::unique_ptr<Agent> inner_, driver_;
  CollectOptions opt_;
  ImageResizer resize_;
  Shard shard_;
  criticdrive::SeedStream rng_;
  bool have_map_ = false;
  double last_time_ = -1.0;
  // The perturbation in progress (until_ < 0: none) and when the last one ended.
  double until_ = -1.0, last_end_ = -1.0;
  StillClock still_;  // how long the ego has stood
  int kind_ = 0;
  double amount_ = 0.0;
  // Stop signs served as the expert serves them (stood still near the trigger, or passed).
  std::set<std::string> served_;
  std::map<std::string, double> hold_;
};

}  // namespace cvla::dataset
