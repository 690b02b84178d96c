#include "engine/remote/remote_agent.h"

#include <fmt/format.h>

#include <cmath>

#include "core/agent.h"
#include "engine/agents.h"
#include "engine/controller.h"
#include "engine/remote/observation.h"
#include "engine/remote/policy_client.h"

namespace cvla::remote {

namespace {

// The remote agent's settings (agent.<name>); the initialisers are the defaults.
struct RemoteSettings {
  std::string url = "ws://127.0.0.1:8000";
  double timeout_s = 60.0;
  double connect_timeout_s = 20.0;
  std::string server_digest;
  std::string server_name, server_version;  // what the digest was read from, for people
  double speed = 1e9;
  bool creep = true;

  static const SettingsDecl<RemoteSettings>& decl() {
    static const SettingsDecl<RemoteSettings> d = [] {
      using R = RemoteSettings;
      SettingsDecl<R> d("agent 'remote'", "agent.");
      d.text("url", &R::url, "the policy server, ws://host:port[/path] (docs/remote_policy.md)")
          .number("timeout_s", &R::timeout_s, 0.001, 3600, "seconds one step may take before the route ends as crashed")
          .number("connect_timeout_s", &R::connect_timeout_s, 0.001, 600, "seconds to connect and read the metadata")
          .text("server_digest", &R::server_digest, "the server's metadata digest, pinned when a campaign is planned")
          .text("server_name", &R::server_name, "the served model's name, pinned with the digest (shown by summaries)")
          .text("server_version", &R::server_version, "the served model's version, pinned with the digest")
          .number("speed", &R::speed, 0, 1e9, "cap on the driven speed of a plan action, m/s")
          .choice("creep", &R::creep, std::vector<std::pair<std::string, bool>>{{"on", true}, {"off", false}},
                  "the controller's deadlock creep (plan actions)");
      return d;
    }();
    return d;
  }
};

std::string seconds(double s) { return fmt::format("{:g} s", s); }

class RemoteAgent : public Agent {
 public:
  std::string name() const override { return "remote"; }
  const SettingsSchema& settings_schema() const override { return RemoteSettings::decl().schema(); }

  Status setup(const AgentContext& ctx) override {
    auto s = RemoteSettings::decl().read(ctx.settings);
    if (!s) return Status::error("remote: " + s.message());
    settings_ = *s;
    auto c = PolicyClient::connect(settings_.url, deadline_in(settings_.connect_timeout_s));
    if (!c) return Status::error("remote: " + c.message());
    client_ = std::move(*c);
    const ServerInfo& info = client_->server();
    if (!settings_.server_digest.empty() && settings_.server_digest != info.digest)
      return Status::error(fmt::format("remote: agent.server_digest: the server at {} ({} {}) is {}, not {} (its "
                                       "metadata changed since the campaign was planned)",
                                       settings_.url, info.name, info.version, info.digest, settings_.server_digest));
    ControllerConfig cc;
    cc.creep = settings_.creep;
    controller_ = PlanController(cc);
    episode_ = EpisodeInfo{};
    episode_.route = ctx.route;
    episode_.seed = ctx.route_seed;
    episode_.suite = ctx.suite;
    episode_.route_index = ctx.route_index;
    episode_.scenario_type = ctx.scenario_type;
    every_ = 20 / info.hz;
    steps_ = queries_ = texts_ = critiques_ = 0;
    sent_ = ActionKind::Any;
    last_ = RemoteAction{};
    timeout_what_ = "agent.timeout_s = " + seconds(settings_.timeout_s);
    return Status::ok();
  }

  Result<AgentOutput> step(const SensorFrame& frame, const PrivilegedSnapshot*) override {
    const Pose2 now{frame.gnss, frame.compass};
    if (steps_ % every_ == 0) {
      if (Status st = query(frame); !st) return Status::error("remote: " + st.message());
      plan_pose_ = now;
    }
    ++steps_;
    AgentOutput out;
    if (last_.control) {
      out.control = *last_.control;
    } else {
      Plan plan = move_plan(*last_.plan, plan_pose_, now);
      cap_plan_speed(&plan, settings_.speed);
      out.control = controller_.step(plan, frame.speed);
      out.plan = plan;
    }
    out.critique = last_.critique.empty() ? last_.plan_text : last_.critique;
    return out;
  }

  nlohmann::json stats() const override {
    if (!client_) return nlohmann::json::object();
    const ServerInfo& i = client_->server();
    return {{"server_name", i.name},     {"server_version", i.version}, {"server_digest", i.digest},
            {"action", to_string(sent_)}, {"queries", queries_},         {"plans_with_text", texts_},
            {"critiques", critiques_}};
  }

 private:
  Status query(const SensorFrame& frame) {
    const ServerInfo& info = client_->server();
    if (Status st = encode_observation(frame, queries_, info, episode_, &writer_, &scratch_); !st) return st;
    auto m = client_->infer(writer_.bytes(), deadline_in(settings_.timeout_s), timeout_what_);
    if (!m) return m.status();
    ++queries_;
    auto a = decode_action(m->root(), info.action);
    if (!a) {
      client_->close();
      return a.status();
    }
    const ActionKind kind = a->control ? ActionKind::Control : ActionKind::Plan;
    if (sent_ != ActionKind::Any && sent_ != kind)
      return Status::error(fmt::format("action: {} after {} actions; a server sends one kind per episode",
                                       to_string(kind), to_string(sent_)));
    sent_ = kind;
    texts_ += !a->plan_text.empty();
    critiques_ += !a->critique.empty();
    last_ = std::move(*a);
    return Status::ok();
  }

  RemoteSettings settings_;
  std::unique_ptr<PolicyClient> client_;
  PlanController controller_;
  EpisodeInfo episode_;
  Writer writer_;
  std::vector<uint8_t> scratch_;
  RemoteAction last_;
  Pose2 plan_pose_;
  ActionKind sent_ = ActionKind::Any;
  std::string timeout_what_;
  int every_ = 2;
  int64_t steps_ = 0, queries_ = 0, texts_ = 0, critiques_ = 0;
};

}  // namespace

void register_remote_agent() {
  static const bool done = [] {
    (void)register_agent("remote", [] { return std::unique_ptr<Agent>(std::make_unique<RemoteAgent>()); });
    return true;
  }();
  (void)done;
}

Status pin_remote(const std::string& agent, std::map<std::string, std::string>* settings) {
  if (agent != "remote") return Status::ok();
  std::map<std::string, std::string> own;
  for (const auto& [k, v] : *settings)
    if (k.rfind("agent.", 0) == 0) own[k.substr(6)] = v;
  auto s = RemoteSettings::decl().read(own);
  if (!s) return s.status();
  auto c = PolicyClient::connect(s->url, deadline_in(s->connect_timeout_s));
  if (!c) return Status::error(fmt::format("{} (the policy server must run when the campaign is planned: its metadata "
                                           "goes into the config hash)", c.message()));
  const std::string digest = (*c)->server().digest;
  const std::string name = (*c)->server().name, version = (*c)->server().version;
  (*c)->close();
  settings->emplace("agent.server_name", name);
  if (!version.empty()) settings->emplace("agent.server_version", version);
  auto [it, added] = settings->emplace(kServerDigestKey, digest);
  if (!added && it->second != digest)
    return Status::error(fmt::format("{}={} but the server at {} is {}", kServerDigestKey, it->second, s->url, digest));
  return Status::ok();
}

}  // namespace cvla::remote
