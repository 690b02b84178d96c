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
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <vector>

#include "core/agent.h"
#include "core/hash.h"
#include "core/version.h"
#include "engine/agents.h"
#include "engine/controller.h"
#include "engine/model/departures.h"
#include "engine/model/engine.h"
#include "engine/past_speeds.h"

namespace cvla::model {

namespace fs = std::filesystem;

namespace {

std::string compiled_source_dir() { return std::string(source_dir()) + "/"; }

// The model agents' settings (agent.<name>); the initialisers are the defaults, except `mode`,
// whose default is the agent's own (critic for criticvla; stage1 accepts only stage1).
struct ModelAgentSettings {
  std::string model, checkpoint;           // checkpoint path ("": the shipped default)
  std::optional<int> checkpoint_epoch;     // epoch_NN.ckpt in the folder agent.model names
  std::string model_digest;                // pinned at planning (pin_model)
  int plan_every = 2;                      // engine every N agent steps
  bool creep = true;                       // the controller's deadlock creep
  std::optional<double> speed;             // cap on the driven speed, m/s
  std::string standing_history = "dataset";
  std::optional<int> max_text;             // cap on critique tokens
  CriticMode stage1_mode = CriticMode::None;  // the stage1 agent's mode: always Stage-1
  EngineSettings engine;

  static const SettingsDecl<ModelAgentSettings>& decl(bool critic_agent) {
    static const SettingsDecl<ModelAgentSettings> critic = make(true), stage1 = make(false);
    return critic_agent ? critic : stage1;
  }

 private:
  static SettingsDecl<ModelAgentSettings> make(bool critic_agent) {
    using S = ModelAgentSettings;
    const std::vector<std::pair<std::string, bool>> on_off = {{"on", true}, {"off", false}};
    SettingsDecl<S> d(critic_agent ? "agent 'criticvla'" : "agent 'stage1'", "agent.");
    d.text("model", &S::model, "checkpoint path (default: the shipped models/default.ckpt)")
        .text("checkpoint", &S::checkpoint, "the same as agent.model (a spec's checkpoint = \"...\")")
        .integer("checkpoint_epoch", &S::checkpoint_epoch, 0, 9999,
                 "use epoch_NN.ckpt of the training run folder agent.model names")
        .text("model_digest", &S::model_digest, "the checkpoint's file digest, pinned when a campaign is planned");
    if (critic_agent) {
      d.choice("mode", [](S& s) -> CriticMode& { return s.engine.mode; },
               std::vector<std::pair<std::string, CriticMode>>{
                   {"critic", CriticMode::Language}, {"stage1", CriticMode::None}, {"implicit", CriticMode::Implicit}},
               "critic: language critic; implicit: the implicit critic; stage1: Stage-1 only");
    } else {
      d.choice("mode", &S::stage1_mode,
               std::vector<std::pair<std::string, CriticMode>>{{"stage1", CriticMode::None}},
               "the stage1 agent runs Stage-1 only (use --agent criticvla for a critic)");
    }
    d.integer("steps", [](S& s) -> int& { return s.engine.refine_steps; }, 0, 16,
              "refinement steps k (0: Stage-1 only)")
        .number("noise", [](S& s) -> double& { return s.engine.noise_sigma; }, 0.0, 1e3,
                "Gaussian sigma (m) added to A0 before the critic")
        .integer("noise_seed", [](S& s) -> uint64_t& { return s.engine.noise_seed; }, 0,
                 int64_t{1} << 53, "seed of that noise (the stream also depends on the step)")
        .choice("decode", [](S& s) -> bool& { return s.engine.constrained; },
                std::vector<std::pair<std::string, bool>>{{"constrained", true}, {"free", false}},
                "constrained: template tokens forced, decisions masked to the grammar's choices")
        .flag("kv_cache", [](S& s) -> bool& { return s.engine.kv_cache; }, "reuse keys and values while decoding")
        .integer("max_text", [](S& s) -> std::optional<int>& { return s.max_text; }, 1, 4096,
                 "cap on critique tokens (default: the model's)")
        .choice("gate", [](S& s) -> bool& { return s.engine.gate_on_risk; },
                std::vector<std::pair<std::string, bool>>{{"off", false}, {"risk", true}},
                "risk: A1 = A0 when the critique flags no risk (not in the paper)")
        .number("risk_margin", [](S& s) -> double& { return s.engine.risk_margin; }, 0.0, 1e3,
                "logit margin a risk's True needs over False (not in the paper)")
        .number("action_margin", [](S& s) -> double& { return s.engine.action_margin; }, 0.0, 1e3,
                "logit margin reduce / increase need over maintain (not in the paper)")
        .choice("speed_merge", [](S& s) -> SpeedMerge& { return s.engine.speed_merge; },
                std::vector<std::pair<std::string, SpeedMerge>>{
                    {"refined", SpeedMerge::Refined}, {"slower", SpeedMerge::Slower}, {"input", SpeedMerge::Input}},
                "which speed points a step hands on: refined (the paper), slower, input (route-only ablation)")
        .choice("route_merge", [](S& s) -> RouteMerge& { return s.engine.route_merge; },
                std::vector<std::pair<std::string, RouteMerge>>{
                    {"refined", RouteMerge::Refined}, {"flagged", RouteMerge::Flagged}, {"input", RouteMerge::Input}},
                "which route points a step hands on: refined (the paper), flagged, input (speed-only ablation)")
        .integer("expect_beams", [](S& s) -> int& { return s.engine.expect_beams; }, 0, kMaxExpectBeams,
                 "A1 = mean refinement over the K most probable decision prefixes (0: greedy; not in the paper)")
        .choice("backend", [](S& s) -> Backend& { return s.engine.backend; },
                std::vector<std::pair<std::string, Backend>>{{"lean", Backend::Lean}, {"torch", Backend::Torch}},
                "lean: the plain C++/Eigen inference path; torch: libtorch, the reference (expect_beams needs it)")
        .choice("polish", [](S& s) -> PolishMode& { return s.engine.polish; },
                std::vector<std::pair<std::string, PolishMode>>{{"on", PolishMode::On},
                                                                 {"off", PolishMode::Off},
                                                                 {"route", PolishMode::Route},
                                                                 {"speed", PolishMode::Speed}},
                "end each critic step with the model's polish adaptor, when it has one (not in the paper)")
        .choice("standing_history", &S::standing_history, {"dataset", "known"},
                "past speeds after more than kStillGrace s of standing: unknown as in the dataset, or known")
        .integer("plan_every", &S::plan_every, 1, 20, "run the engine every N agent steps (2: 10 Hz)")
        .choice("creep", &S::creep, on_off, "the controller's deadlock creep")
        .number("speed", &S::speed, 0.0, 1e3, "cap on the driven speed, m/s (default none)");
    return d;
  }
};

class ModelAgent : public Agent {
 public:
  explicit ModelAgent(bool critic_agent) : critic_agent_(critic_agent) {}
  std::string name() const override { return critic_agent_ ? "criticvla" : "stage1"; }

  const SettingsSchema& settings_schema() const override { return ModelAgentSettings::decl(critic_agent_).schema(); }

  Status setup(const AgentContext& ctx) override {
    const std::string me = name();
    auto read = ModelAgentSettings::decl(critic_agent_).read(ctx.settings);
    if (!read) return Status::error(me + ": " + read.message());
    const ModelAgentSettings& a = *read;
    settings_ = a.engine;
    if (!critic_agent_) settings_.mode = CriticMode::None;
    if (a.max_text) settings_.max_text_tokens = *a.max_text;
    // 0 refinement steps is Stage-1 alone (the first row of the paper's steps ablation).
    if (settings_.refine_steps == 0) settings_.mode = CriticMode::None, settings_.refine_steps = 1;
    plan_every_ = a.plan_every;
    speed_cap_ = a.speed ? *a.speed : 1e9;
    const bool standing_known = a.standing_history == "known";
    past_ = PastSpeeds(standing_known);
    ControllerConfig cc;
    cc.creep = a.creep;
    controller_ = PlanController(cc);

    auto resolved = model_checkpoint_path(ctx.settings);
    if (!resolved) return Status::error(me + ": " + resolved.message());
    const std::string path = *resolved;
    // The file's digest goes into the stats; a campaign's pinned digest must match it, so a
    // checkpoint replaced after planning cannot drive records filed under the old one.
    auto digest = file_digest(path);
    if (!digest) return Status::error(me + ": agent.model " + digest.message());
    if (!a.model_digest.empty() && a.model_digest != *digest)
      return Status::error(fmt::format("{}: agent.model_digest: checkpoint {} is {}, not {} (it changed since the "
                                       "campaign was planned)", me, path, *digest, a.model_digest));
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
    // The lean path reads every tensor now, so a checkpoint it cannot run fails setup, never a route.
    if (Status st = e->prepare(settings_.backend); !st) return Status::error(me + ": " + st.message());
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
    cap_plan_speed(&plan, speed_cap_);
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

namespace {
// The checkpoint's own departures (engine/model/departures.h) from its header line alone; a file
// that cannot be read has none here (the agent's setup says why it cannot run).
std::vector<std::string> checkpoint_departures(const std::string& path, bool stage1_only) {
  std::ifstream f(path, std::ios::binary);
  std::string magic, header;
  if (!std::getline(f, magic) || !std::getline(f, header)) return {};
  auto h = nlohmann::json::parse(header, nullptr, false);
  if (!h.is_object()) return {};
  auto cfg = ModelConfig::from_json(h.value("config", nlohmann::json::object()));
  if (!cfg) return {};
  CheckpointMeta meta;
  meta.stage = h.value("stage", "");
  meta.manifest = h.value("manifest", nlohmann::json::object());
  meta.metrics = h.value("metrics", nlohmann::json::object());
  std::vector<std::string> out;
  for (auto& d : departures(*cfg, meta))
    // Stage-1 alone runs only the generator: a Stage-2 file's critic departures do not apply.
    if (!stage1_only || meta.stage != "stage2" || d.rfind("stage1.", 0) == 0) out.push_back("checkpoint: " + d);
  return out;
}
}  // namespace

std::vector<std::string> setting_departures(const std::string& agent, const std::map<std::string, std::string>& settings) {
  std::vector<std::string> out;
  if (agent != "stage1" && agent != "criticvla") return out;
  // The paper's value of each setting that is not in the paper (the engine's defaults).
  static const std::map<std::string, std::string> paper = {
      {"agent.gate", "off"},           {"agent.risk_margin", "0"},      {"agent.action_margin", "0"},
      {"agent.speed_merge", "refined"}, {"agent.route_merge", "refined"}, {"agent.expect_beams", "0"},
      {"agent.polish", "off"}};
  std::map<std::string, std::string> own;
  for (const auto& [k, v] : settings) {
    if (auto it = paper.find(k); it != paper.end() && it->second != v) out.push_back(k + "=" + v);
    if (k.rfind("agent.", 0) == 0) own[k.substr(6)] = v;
  }
  auto get = [&](const char* k, const char* def) {
    auto it = own.find(k);
    return it == own.end() ? std::string(def) : it->second;
  };
  const bool stage1_only = agent == "stage1" || get("mode", "critic") == "stage1" || get("steps", "1") == "0";
  if (auto path = model_checkpoint_path(own))
    for (auto& d : checkpoint_departures(*path, stage1_only)) out.push_back(std::move(d));
  return out;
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
