#include "engine/dataset/collector.h"

#include <fmt/format.h>

#include <cmath>
#include <cstdlib>

#include "core/hash.h"
#include "engine/expert/expert_config.h"

namespace cvla::dataset {

namespace {

constexpr const char* kDirKey = "sim.collect.dir";
constexpr const char* kEveryKey = "sim.collect.every";
constexpr const char* kStillKey = "sim.collect.still_every";
constexpr const char* kDriverKey = "sim.collect.driver";
constexpr const char* kDriverModelKey = "sim.collect.driver_model";
constexpr double kTick = 0.05;  // s, the world's fixed step (sim/world.h kTickSeconds)

enum PerturbKind { kSteer = 0, kBrake = 1, kThrottle = 2 };

}  // namespace

bool is_collect_key(const std::string& key) { return key.rfind("sim.collect.", 0) == 0; }
bool is_driver_key(const std::string& key) { return key == kDriverKey || key == kDriverModelKey; }

const SettingsSchema& collect_settings_schema() {
  static const SettingsSchema s = [] {
    SettingsSchema s("the world", "sim.");
    s.text("collect.dir", std::nullopt, "CriticDrive collection: the folder shards go to (turns collection on)")
        .integer("collect.every", std::nullopt, 1, 1000, "keep a frame every N ticks (default 5)")
        .number("collect.perturb", std::nullopt, 0.0, 5.0, "control perturbations per second (default 0)")
        .integer("collect.still_every", std::nullopt, 0, 100000,
                 "while standing, keep a frame every N ticks (default 40; 0: every collect.every)")
        .text("collect.driver", std::nullopt, "DAgger: the agent whose control is applied (the expert labels)")
        .text("collect.driver_model", std::nullopt, "the driver's agent.model");
    return s;
  }();
  return s;
}

Result<std::optional<CollectOptions>> parse_collect_settings(const std::map<std::string, std::string>& s) {
  CollectOptions o;
  std::map<std::string, std::string> keys;
  for (const auto& [k, v] : s)
    if (is_collect_key(k)) keys[k] = v;
  auto read = collect_settings_schema().read_full(keys);
  if (!read) return read.status();
  const Settings& c = *read;
  const bool any = !keys.empty(), dir = c.has("collect.dir"), still = c.has("collect.still_every");
  if (dir) o.dir = c.text("collect.dir");
  if (c.has("collect.every")) o.every = static_cast<int>(c.integer("collect.every"));
  if (c.has("collect.perturb")) o.perturb = c.number("collect.perturb");
  if (still) o.still_every = static_cast<int>(c.integer("collect.still_every"));
  if (c.has("collect.driver")) {
    o.driver = c.text("collect.driver");
    if (o.driver == "expert") return Status::error(fmt::format("{}: '{}' is not another agent's name", kDriverKey, o.driver));
  }
  if (c.has("collect.driver_model")) o.driver_model = c.text("collect.driver_model");
  if (!o.driver_model.empty() && o.driver.empty())
    return Status::error(fmt::format("{} needs {}", kDriverModelKey, kDriverKey));
  if (!still) o.still_every = (o.still_every + o.every - 1) / o.every * o.every;  // the default, on the grid
  if (o.still_every % o.every != 0)
    return Status::error(fmt::format("{}: {} is not a multiple of {} ({})", kStillKey, o.still_every, kEveryKey, o.every));
  if (!any) return std::optional<CollectOptions>();
  if (!dir) return Status::error(fmt::format("{} is required with the other sim.collect.* settings", kDirKey));
  return std::optional<CollectOptions>(o);
}

CollectingAgent::CollectingAgent(std::unique_ptr<Agent> inner, CollectOptions opt, ShardInfo info,
                                 ImageResizer resize, std::unique_ptr<Agent> driver)
    : inner_(std::move(inner)),
      driver_(std::move(driver)),
      opt_(std::move(opt)),
      resize_(std::move(resize)),
      rng_(derive_seed(info.seed ^ fnv1a64(info.route_key), "collect.perturb")) {
  shard_.info = std::move(info);
  shard_.info.every = opt_.every;
  shard_.info.perturb = opt_.perturb;
  shard_.info.still_every = opt_.still_every;
  shard_.info.image_height = opt_.image_height;
  shard_.info.image_width = opt_.image_width;
}

std::string CollectingAgent::shard_path() const {
  return opt_.dir + "/" + shard_file_name(shard_.info.suite, shard_.info.route, shard_.info.seed, shard_.info.variant);
}

void CollectingAgent::track_stop_signs(const PrivilegedSnapshot& s, double dt) {
  const Pose2 ego = s.ego.pose();
  for (const StopSign& sg : s.stop_signs) {
    if (served_.count(sg.id)) continue;
    Vec2 local = ego.to_local(sg.trigger_center);
    if (local.x() < -expert::kStopSignServeDistance && std::abs(local.y()) < 2 * expert::kStopSignLateral) {
      served_.insert(sg.id);  // behind us: passed
      continue;
    }
    if (local.norm() < expert::kStopSignServeDistance && s.ego.speed < expert::kStopSignStopSpeed) {
      double& held = hold_[sg.id];
      held += dt;
      if (held >= expert::kStopSignHold) served_.insert(sg.id);
    } else {
      hold_[sg.id] = 0.0;
    }
  }
}

Status CollectingAgent::setup(const AgentContext& ctx) {
  if (Status st = inner_->setup(ctx); !st) return st;
  if (!driver_) return Status::ok();
  AgentContext dctx;
  dctx.route = ctx.route;
  dctx.seed = ctx.seed;
  if (!opt_.driver_model.empty()) dctx.settings["model"] = opt_.driver_model;
  if (Status st = driver_->setup(dctx); !st) return Status::error("sim.collect.driver: " + st.message());
  return Status::ok();
}

Result<AgentOutput> CollectingAgent::step(const SensorFrame& frame, const PrivilegedSnapshot* priv) {
  auto r = inner_->step(frame, priv);
  if (!r) return r;
  if (!priv) return Status::error("collect: the agent got no privileged snapshot");
  const std::optional<Plan> label = r->plan;  // the expert's plan from this state
  AgentOutput out;
  if (driver_) {
    auto d = driver_->step(frame, driver_->wants_privileged() ? priv : nullptr);
    if (!d) return Status::error("sim.collect.driver: " + d.message());
    out = std::move(d).value();
  } else {
    out = std::move(r).value();
  }
  const double dt = last_time_ < 0 ? kTick * tick_interval() : frame.time - last_time_;
  last_time_ = frame.time;
  track_stop_signs(*priv, dt);
  still_.update(frame.time, frame.speed);
  if (!have_map_ && priv->lanes) {
    shard_.lanes = priv->lanes->lanes();
    have_map_ = true;
  }
  const int tick = static_cast<int>(std::lround(frame.time / kTick));

  // The perturbation state: end one that ran out, maybe start one.
  if (until_ >= 0 && frame.time >= until_ - 1e-9) {
    last_end_ = until_;
    until_ = -1.0;
  }
  if (until_ < 0 && opt_.perturb > 0 && frame.time >= kPerturbNotBefore) {
    double p = 1.0 - std::exp(-opt_.perturb * dt);
    if (rng_.uniform() < p) {
      until_ = frame.time + rng_.uniform(kPerturbMinDuration, kPerturbMaxDuration);
      kind_ = rng_.uniform_int(0, 2);
      if (kind_ == kSteer)
        amount_ = rng_.uniform(kPerturbSteerMin, kPerturbSteerMax) * (rng_.uniform() < 0.5 ? -1.0 : 1.0);
      else if (kind_ == kBrake)
        amount_ = rng_.uniform(kPerturbBrakeMin, kPerturbBrakeMax);
      else
        amount_ = rng_.uniform(kPerturbThrottleMin, kPerturbThrottleMax);
      ++shard_.info.perturbations;
    }
  }
  if (until_ >= 0) {
    Control& c = out.control;
    if (kind_ == kSteer) {
      c.steer = std::clamp(c.steer + amount_, -1.0, 1.0);
    } else if (kind_ == kBrake) {
      c.brake = std::max(c.brake, amount_);
      c.throttle = 0.0;
    } else {
      c.throttle = std::clamp(c.throttle + amount_, 0.0, 1.0);
      c.brake = 0.0;
    }
    return out;  // a perturbed frame is not an expert frame
  }
  if ((tick - 1) % opt_.every != 0 || !label) return out;
  if (opt_.still_every > 0 && still_.long_stand(frame.time) &&
      (tick - 1) % opt_.still_every != 0)
    return out;  // standing for a while: thinned
  if (frame.front.empty()) return Status::error("collect: no front camera image (sim.camera must be on)");

  FrameRecord rec;
  rec.step = tick;
  rec.time = frame.time;
  resize_(frame.front, opt_.image_height, opt_.image_width, &rec.image);
  rec.speed = frame.speed;
  rec.target_points = frame.target_points;
  if (rec.target_points.empty()) rec.target_points.push_back(Vec2::Zero());
  while (static_cast<int>(rec.target_points.size()) < kTargetPoints) rec.target_points.push_back(rec.target_points.back());
  rec.target_points.resize(kTargetPoints);
  criticdrive::SnapshotContext ctx;
  ctx.served_stop_signs.assign(served_.begin(), served_.end());
  rec.scene = criticdrive::input_from_snapshot(*priv, *label, *label, ctx);
  rec.scene.lanes = nullptr;  // the shard's lane map replaces the world's pointer
  rec.ego_pose = priv->ego.pose();
  rec.scene.lane_pose = rec.ego_pose;
  rec.control = out.control;
  rec.recovery = last_end_ >= 0 ? frame.time - last_end_ : -1.0;
  shard_.frames.push_back(std::move(rec));
  return out;
}

Shard CollectingAgent::finish(int ticks, const std::string& route_end) {
  shard_.info.ticks = ticks;
  shard_.info.route_end = route_end;
  shard_.info.frames = static_cast<int64_t>(shard_.frames.size());
  return std::move(shard_);
}

}  // namespace cvla::dataset
