// The learned agents (engine/model/model_agent.h). No libtorch include: this TU only sees
// engine/model/engine.h, so it compiles in a second, not twenty.
#include "engine/model/model_agent.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <optional>
#include <vector>

#include "core/agent.h"
#include "core/hash.h"
#include "engine/agents.h"
#include "engine/controller.h"
#include "engine/model/engine.h"
#include "engine/past_speeds.h"

namespace cvla::model {

namespace fs = std::filesystem;

namespace {

// The source tree this file was compiled from: __FILE__ is absolute in CMake builds.
std::string compiled_source_dir() {
  std::string f = __FILE__;
  const std::string tail = "engine/model/model_agent.cc";
  if (f.size() > tail.size() && f.compare(f.size() - tail.size(), tail.size(), tail) == 0)
    return f.substr(0, f.size() - tail.size());
  return "";
}

Plan move_plan(const Plan& p, const Pose2& from, const Pose2& to) {
  Plan out;
  for (int i = 0; i < kRoutePoints; ++i) out.route[i] = to.to_local(from.to_world(p.route[i]));
  for (int i = 0; i < kSpeedPoints; ++i) out.speed[i] = to.to_local(from.to_world(p.speed[i]));
  return out;
}

class ModelAgent : public Agent {
 public:
  explicit ModelAgent(bool critic_agent) : critic_agent_(critic_agent) {}
  std::string name() const override { return critic_agent_ ? "criticvla" : "stage1"; }

  Status setup(const AgentContext& ctx) override {
    const std::string me = name();
    static const char* known[] = {"model",       "mode",          "steps",       "noise",      "noise_seed",
                                  "decode",      "kv_cache",      "max_text",    "gate",       "risk_margin",
                                  "action_margin", "speed_merge", "route_merge", "plan_every", "creep",      "speed",
                                  "checkpoint",  "checkpoint_epoch", "expect_beams", "standing_history", "polish", "model_digest"};
    std::map<std::string, std::string> engine_keys;
    for (const auto& [k, v] : ctx.settings) {
      if (std::find_if(std::begin(known), std::end(known), [&](const char* n) { return k == n; }) == std::end(known))
        return Status::error(fmt::format("{}: unknown setting agent.{} (known: {})", me, k, fmt::join(known, ", ")));
      if (k != "model" && k != "checkpoint" && k != "checkpoint_epoch" && k != "plan_every" && k != "creep" &&
          k != "speed" && k != "standing_history" && k != "model_digest")
        engine_keys[k] = v;
    }
    if (!engine_keys.count("mode")) engine_keys["mode"] = critic_agent_ ? "critic" : "stage1";
    if (!critic_agent_ && engine_keys["mode"] != "stage1")
      return Status::error(fmt::format("stage1: agent.mode={} is not allowed (the stage1 agent runs Stage-1 only; "
                                       "use --agent criticvla)", engine_keys["mode"]));
    auto s = EngineSettings::from_map(engine_keys);
    if (!s) return Status::error(me + ": " + s.message());
    settings_ = *s;

    plan_every_ = 2;
    if (auto it = ctx.settings.find("plan_every"); it != ctx.settings.end()) {
      char* end = nullptr;
      long v = std::strtol(it->second.c_str(), &end, 10);
      if (end == it->second.c_str() || *end || v < 1 || v > 20)
        return Status::error(fmt::format("{}: agent.plan_every: '{}' is not an integer in [1, 20]", me, it->second));
      plan_every_ = static_cast<int>(v);
    }
    speed_cap_ = 1e9;
    if (auto it = ctx.settings.find("speed"); it != ctx.settings.end()) {
      char* end = nullptr;
      double v = std::strtod(it->second.c_str(), &end);
      if (end == it->second.c_str() || *end || !(v >= 0) || !std::isfinite(v))
        return Status::error(fmt::format("{}: agent.speed: '{}' is not a speed >= 0 (m/s)", me, it->second));
      speed_cap_ = v;
    }
    bool standing_known = false;
    if (auto it = ctx.settings.find("standing_history"); it != ctx.settings.end()) {
      if (it->second != "dataset" && it->second != "known")
        return Status::error(fmt::format("{}: agent.standing_history: expected dataset or known, got '{}'", me, it->second));
      standing_known = it->second == "known";
    }
    // Why the default hides them: a critic trained on the dataset's presentation met "known, no
    // motion" only in closed loop (PastSpeeds).
    past_ = PastSpeeds(standing_known);
    ControllerConfig cc;
    if (auto it = ctx.settings.find("creep"); it != ctx.settings.end()) {
      if (it->second != "on" && it->second != "off")
        return Status::error(fmt::format("{}: agent.creep: expected on or off, got '{}'", me, it->second));
      cc.creep = it->second == "on";
    }
    controller_ = PlanController(cc);

    auto resolved = model_checkpoint_path(ctx.settings);
    if (!resolved) return Status::error(me + ": " + resolved.message());
    const std::string path = *resolved;
    // The file's digest goes into the stats; a campaign's pinned digest must match it, so a
    // checkpoint replaced after planning cannot drive records filed under the old one.
    auto digest = file_digest(path);
    if (!digest) return Status::error(me + ": agent.model " + digest.message());
    if (auto it = ctx.settings.find("model_digest"); it != ctx.settings.end() && it->second != *digest)
      return Status::error(fmt::format("{}: agent.model_digest: checkpoint {} is {}, not {} (it changed since the "
                                       "campaign was planned)", me, path, *digest, it->second));
    model_digest_ = *digest;
    CheckpointMeta meta;
    auto e = Engine::load(path, nullptr, &meta);
    if (!e) return Status::error(me + ": " + e.message());
    if (settings_.mode != CriticMode::None && meta.stage != "stage2" && meta.stage != "init")
      return Status::error(fmt::format("{}: checkpoint {} is a '{}' checkpoint without a trained critic; mode {} needs "
                                       "a stage2 checkpoint (or use --agent stage1 / agent.mode=stage1)",
                                       me, path, meta.stage, to_string(settings_.mode)));
    // A critic trained without language (train stage2 --critic implicit) only runs implicitly, and
    // the other way round: the untrained path would refine with weights that never saw it.
    if (settings_.mode != CriticMode::None && meta.stage == "stage2") {
      const bool implicit_ckpt = meta.implicit_critic();
      if (implicit_ckpt != (settings_.mode == CriticMode::Implicit))
        return Status::error(fmt::format("{}: checkpoint {} has {} critic; run it with agent.mode={}", me, path,
                                         implicit_ckpt ? "an implicit" : "a language", implicit_ckpt ? "implicit" : "critic"));
    }
    if (Status st = settings_.check_for(e->config()); !st)
      return Status::error(fmt::format("{}: checkpoint {}: {}", me, path, st.message()));
    engine_ = std::make_unique<Engine>(std::move(*e));
    model_path_ = path;
    last_.reset();
    steps_ = 0;
    return Status::ok();
  }

  Result<AgentOutput> step(const SensorFrame& frame, const PrivilegedSnapshot*) override {
    const Pose2 now{frame.gnss, frame.compass};
    past_.remember(frame);
    if (!last_ || steps_ % plan_every_ == 0) {
      if (frame.front.empty())
        return Status::error(name() + ": no front camera image in the sensor frame (is sim.camera off?)");
      const bool reads_motion = engine_->config().speed_history > 0 || engine_->config().polish_targets > 0;
      auto r = reads_motion ? engine_->infer(past_.fill(frame), settings_) : engine_->infer(frame, settings_);
      if (!r) return Status::error(name() + ": " + r.message());
      count(*r);
      last_ = std::move(*r);
      plan_pose_ = now;
    }
    ++steps_;
    AgentOutput out;
    Plan plan = move_plan(last_->plan(), plan_pose_, now);
    if (double v = plan_desired_speed(plan); v > speed_cap_) {
      // Cap: the speed points pulled towards the ego so the desired speed is the cap.
      const double k = speed_cap_ / v;
      for (auto& p : plan.speed) p *= k;
    }
    out.control = controller_.step(plan, frame.speed);
    out.plan = plan;
    if (settings_.mode != CriticMode::None) {
      out.rough_plan = move_plan(last_->rough, plan_pose_, now);
      out.critique = last_->critique();
    }
    return out;
  }

  nlohmann::json stats() const override {
    nlohmann::json j = {{"engine_calls", engine_calls_}, {"model_digest", model_digest_}};
    if (settings_.mode == CriticMode::None) return j;
    j["critiques"] = critiques_;
    j["well_formed_critiques"] = well_formed_;
    j["critique_tokens"] = critique_tokens_;
    nlohmann::json risks = nlohmann::json::object();
    for (size_t i = 0; i < kRiskNames.size(); ++i) risks[kRiskNames[i]] = risk_counts_[i];
    j["risks_flagged"] = risks;  // per risk: critiques that flagged it
    return j;
  }

 private:
  PastSpeeds past_;  // the ego's recent speeds, for a speed_history critic or a polish adaptor
  static constexpr std::array<const char*, 6> kRiskNames = {"collision",  "speed",     "direction",
                                                             "pedestrian", "stop_sign", "traffic_light"};
  // Counts one engine call: its critiques and the risks they flag ("<risk>=True" in the text).
  void count(const EngineOutput& o) {
    ++engine_calls_;
    critique_tokens_ += o.text_tokens;
    for (size_t c = 0; c < o.critiques.size(); ++c) {
      if (o.critiques[c].empty()) continue;
      ++critiques_;
      well_formed_ += c < o.well_formed.size() && o.well_formed[c];
      for (size_t i = 0; i < kRiskNames.size(); ++i)
        risk_counts_[i] += o.critiques[c].find(std::string(kRiskNames[i]) + "=True") != std::string::npos;
    }
  }
  int64_t engine_calls_ = 0, critiques_ = 0, well_formed_ = 0, critique_tokens_ = 0;
  std::array<int64_t, 6> risk_counts_{};
  bool critic_agent_;
  EngineSettings settings_;
  int plan_every_ = 2;
  double speed_cap_ = 1e9;
  PlanController controller_;
  std::unique_ptr<Engine> engine_;
  std::string model_path_;
  std::string model_digest_;  // file_digest(model_path_)
  std::optional<EngineOutput> last_;
  Pose2 plan_pose_;
  int64_t steps_ = 0;
};

}  // namespace

Result<std::string> model_checkpoint_path(const std::map<std::string, std::string>& settings) {
  std::string path;
  auto mit = settings.find("model"), cit = settings.find("checkpoint");
  if (mit != settings.end() && cit != settings.end() && mit->second != cit->second)
    return Status::error(fmt::format("agent.model={} and agent.checkpoint={} disagree (they are the same setting)",
                                     mit->second, cit->second));
  const bool named = mit != settings.end() || cit != settings.end();
  if (named) {
    path = (mit != settings.end() ? mit : cit)->second;
  } else {
    auto d = default_model_path();
    if (!d) return d.status();
    path = *d;
  }
  std::error_code ec;
  // agent.checkpoint_epoch=N: agent.model names a training run's folder; its epoch_NN.ckpt is used
  // (the critic-epochs ablation sweeps N).
  if (auto it = settings.find("checkpoint_epoch"); it != settings.end()) {
    char* end = nullptr;
    long n = std::strtol(it->second.c_str(), &end, 10);
    if (end == it->second.c_str() || *end || n < 0 || n > 9999)
      return Status::error(fmt::format("agent.checkpoint_epoch: '{}' is not an epoch number", it->second));
    if (!named) return Status::error("agent.checkpoint_epoch needs agent.model = a training run's folder");
    if (!fs::is_directory(path, ec))
      return Status::error(fmt::format("agent.checkpoint_epoch: agent.model {} is not a folder", path));
    path = (fs::path(path) / fmt::format("epoch_{:02d}.ckpt", n)).string();
  }
  if (!fs::is_regular_file(path, ec)) return Status::error(fmt::format("agent.model {}: no such checkpoint file", path));
  return path;
}

Status pin_model(const std::string& agent, std::map<std::string, std::string>* settings) {
  if (agent != "stage1" && agent != "criticvla") return Status::ok();
  std::map<std::string, std::string> own;  // agent.<key> -> <key>, as the agent sees them
  for (const auto& [k, v] : *settings)
    if (k.rfind("agent.", 0) == 0) own[k.substr(6)] = v;
  auto path = model_checkpoint_path(own);
  if (!path) return path.status();
  auto digest = file_digest(*path);
  if (!digest) return Status::error("agent.model " + digest.message());
  auto [it, added] = settings->emplace(kModelDigestKey, *digest);
  if (!added && it->second != *digest)
    return Status::error(fmt::format("{}={} but checkpoint {} is {}", kModelDigestKey, it->second, *path, *digest));
  return Status::ok();
}

Result<std::string> default_model_path() {
  if (const char* env = std::getenv("CRITICVLA_MODEL"); env && *env) {
    std::error_code ec;
    if (fs::is_regular_file(env, ec)) return std::string(env);
    return Status::error(fmt::format("$CRITICVLA_MODEL={}: no such checkpoint file", env));
  }
  std::vector<std::string> tried;
  std::error_code ec;
  fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    fs::path d = exe.parent_path();
    for (int up = 0; up <= 3 && !d.empty(); ++up) {
      for (const fs::path& cand : {d / "models" / "default.ckpt", d / "share" / "criticvla" / "models" / "default.ckpt"}) {
        tried.push_back(cand.string());
        if (fs::is_regular_file(cand, ec)) return cand.string();
      }
      if (d == d.parent_path()) break;
      d = d.parent_path();
    }
  }
  if (std::string src = compiled_source_dir(); !src.empty()) {
    fs::path cand = fs::path(src) / "models" / "default.ckpt";
    tried.push_back(cand.string());
    if (fs::is_regular_file(cand, ec)) return cand.string();
  }
  std::string where;
  for (size_t i = 0; i < tried.size() && i < 3; ++i) where += (i ? ", " : "") + tried[i];
  if (tried.size() > 3) where += fmt::format(" and {} more", tried.size() - 3);
  return Status::error("no agent.model given and no shipped models/default.ckpt found (looked at " + where +
                       "); set agent.model=PATH or $CRITICVLA_MODEL");
}

void register_model_agents() {
  static const bool done = [] {
    (void)register_agent("stage1", [] { return std::unique_ptr<Agent>(std::make_unique<ModelAgent>(false)); });
    (void)register_agent("criticvla", [] { return std::unique_ptr<Agent>(std::make_unique<ModelAgent>(true)); });
    return true;
  }();
  (void)done;
}

}  // namespace cvla::model
