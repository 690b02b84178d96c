#include "engine/model/config.h"

#include <fmt/format.h>

#include <cmath>
#include <sstream>

#include "engine/model/tokenizer.h"

namespace cvla::model {

namespace {

int out_size(int in, int k, int s) { return (in + 2 * (k / 2) - k) / s + 1; }

template <typename T>
void get(const nlohmann::json& j, const char* key, T& out, std::string& err) {
  if (!err.empty()) return;
  auto it = j.find(key);
  if (it == j.end()) {
    err = std::string("model config: missing key '") + key + "'";
    return;
  }
  try {
    out = it->get<T>();
  } catch (const std::exception&) {
    err = std::string("model config: key '") + key + "' has the wrong type";
  }
}

std::string value_text(const nlohmann::json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); }

// Every field, the optional ones too (to_json leaves those out at their defaults): what set(),
// the unknown-key check and diff() go by.
nlohmann::json every_field(const ModelConfig& c) {
  nlohmann::json j = c.to_json();
  j["refine_reads"] = c.refine_reads;
  j["vision_lora_rank"] = c.vision_lora_rank;
  j["speed_history"] = c.speed_history;
  j["polish_targets"] = c.polish_targets;
  return j;
}

}  // namespace

int ModelConfig::vis_h() const {
  int h = image_height;
  for (size_t i = 0; i < conv_kernels.size(); ++i) h = out_size(h, conv_kernels[i], conv_strides[i]);
  return h;
}

int ModelConfig::vis_w() const {
  int w = image_width;
  for (size_t i = 0; i < conv_kernels.size(); ++i) w = out_size(w, conv_kernels[i], conv_strides[i]);
  return w;
}

Status ModelConfig::finalize() {
  const auto& tk = Tokenizer::get();
  if (vocab_size == 0) vocab_size = tk.size();
  if (tokenizer.empty()) tokenizer = tk.version();
  auto bad = [](const std::string& m) { return Status::error("model config: " + m); };
  if (image_height < 8 || image_width < 8) return bad("image size must be at least 8x8");
  if (conv_kernels.size() != conv_channels.size() + 1 || conv_strides.size() != conv_kernels.size())
    return bad("conv_kernels and conv_strides need one entry per layer (conv_channels + 1)");
  for (size_t i = 0; i < conv_kernels.size(); ++i) {
    if (conv_kernels[i] < 1 || conv_strides[i] < 1) return bad("conv kernels and strides must be >= 1");
    if (i < conv_channels.size() && conv_channels[i] < 1) return bad("conv channels must be >= 1");
  }
  if (vis_h() < 1 || vis_w() < 1) return bad("the conv stack reduces the image to nothing");
  if (d_model < 8 || n_heads < 1 || d_model % n_heads != 0) return bad("d_model must be a multiple of n_heads");
  if (n_layers < 1 || d_ff < 1) return bad("n_layers and d_ff must be >= 1");
  if (n_targets < 1 || state_hidden < 1 || head_hidden < 1) return bad("n_targets, state_hidden, head_hidden must be >= 1");
  if (route_queries < 1 || kRoutePoints % route_queries != 0) return bad("route_queries must divide 20");
  if (speed_queries < 1 || kSpeedPoints % speed_queries != 0) return bad("speed_queries must divide 10");
  if (lora_rank < 1 || !(lora_alpha > 0)) return bad("lora_rank and lora_alpha must be positive");
  if (enc_hidden1 < 1 || enc_hidden2 < 1 || adaptor_hidden < 1) return bad("encoder/adaptor widths must be >= 1");
  if (max_text_tokens < 8 || max_text_tokens > 512) return bad("max_text_tokens must be in 8..512");
  if (vision_lora_rank < 0) return bad("vision_lora_rank must be >= 0");
  if (speed_history != 0 && speed_history != 2) return bad("speed_history must be 0 or 2");
  if (polish_targets < 0 || polish_targets > kMaxPolishTargets)
    return bad(fmt::format("polish_targets must be in 0..{}", kMaxPolishTargets));
  if (refine_reads != "all" && refine_reads != "decisions")
    return bad("refine_reads must be all or decisions, not '" + refine_reads + "'");
  if (vocab_size != tk.size() || tokenizer != tk.version())
    return bad("built for tokenizer " + tokenizer + " (" + std::to_string(vocab_size) +
               " tokens), this build has " + tk.version() + " (" + std::to_string(tk.size()) + ")");
  return Status::ok();
}

nlohmann::json ModelConfig::to_json() const {
  nlohmann::json j{{"image_height", image_height},   {"image_width", image_width},
                 {"conv_channels", conv_channels}, {"conv_kernels", conv_kernels},
                 {"conv_strides", conv_strides},   {"d_model", d_model},
                 {"n_heads", n_heads},             {"n_layers", n_layers},
                 {"d_ff", d_ff},                   {"n_targets", n_targets},
                 {"state_hidden", state_hidden},   {"route_queries", route_queries},
                 {"speed_queries", speed_queries}, {"head_hidden", head_hidden},
                 {"lora_rank", lora_rank},         {"lora_alpha", lora_alpha},
                 {"enc_hidden1", enc_hidden1},     {"enc_hidden2", enc_hidden2},
                 {"adaptor_hidden", adaptor_hidden}, {"max_text_tokens", max_text_tokens},
                 {"target_scale", target_scale},   {"speed_scale", speed_scale},
                 {"plan_scale", plan_scale},       {"vocab_size", vocab_size},
                 {"tokenizer", tokenizer}};
  // Written only when not the default, so checkpoints of the paper's critic keep the layout older
  // builds read.
  if (refine_reads != "all") j["refine_reads"] = refine_reads;
  if (vision_lora_rank != 0) j["vision_lora_rank"] = vision_lora_rank;
  if (speed_history != 0) j["speed_history"] = speed_history;
  if (polish_targets != 0) j["polish_targets"] = polish_targets;
  return j;
}

Result<ModelConfig> ModelConfig::from_json(const nlohmann::json& j) {
  if (!j.is_object()) return Status::error("model config: not a JSON object");
  ModelConfig c;
  std::string err;
  get(j, "image_height", c.image_height, err);
  get(j, "image_width", c.image_width, err);
  get(j, "conv_channels", c.conv_channels, err);
  get(j, "conv_kernels", c.conv_kernels, err);
  get(j, "conv_strides", c.conv_strides, err);
  get(j, "d_model", c.d_model, err);
  get(j, "n_heads", c.n_heads, err);
  get(j, "n_layers", c.n_layers, err);
  get(j, "d_ff", c.d_ff, err);
  get(j, "n_targets", c.n_targets, err);
  get(j, "state_hidden", c.state_hidden, err);
  get(j, "route_queries", c.route_queries, err);
  get(j, "speed_queries", c.speed_queries, err);
  get(j, "head_hidden", c.head_hidden, err);
  get(j, "lora_rank", c.lora_rank, err);
  get(j, "lora_alpha", c.lora_alpha, err);
  get(j, "enc_hidden1", c.enc_hidden1, err);
  get(j, "enc_hidden2", c.enc_hidden2, err);
  get(j, "adaptor_hidden", c.adaptor_hidden, err);
  get(j, "max_text_tokens", c.max_text_tokens, err);
  get(j, "target_scale", c.target_scale, err);
  get(j, "speed_scale", c.speed_scale, err);
  get(j, "plan_scale", c.plan_scale, err);
  get(j, "vocab_size", c.vocab_size, err);
  get(j, "tokenizer", c.tokenizer, err);
  if (j.contains("refine_reads")) get(j, "refine_reads", c.refine_reads, err);  // absent before it existed
  if (j.contains("vision_lora_rank")) get(j, "vision_lora_rank", c.vision_lora_rank, err);  // likewise
  if (j.contains("speed_history")) get(j, "speed_history", c.speed_history, err);  // likewise
  if (j.contains("polish_targets")) get(j, "polish_targets", c.polish_targets, err);  // likewise
  if (!err.empty()) return Status::error(err);
  auto known = every_field(c);
  for (auto it = j.begin(); it != j.end(); ++it)
    if (!known.contains(it.key())) return Status::error("model config: unknown key '" + it.key() + "'");
  return c;
}

Status ModelConfig::set(const std::string& key, const std::string& value) {
  auto j = every_field(*this);
  if (!j.contains(key)) return Status::error("model config: unknown key '" + key + "'");
  auto& slot = j[key];
  try {
    if (slot.is_array()) {
      std::vector<int> v;
      std::stringstream ss(value);
      std::string part;
      while (std::getline(ss, part, ',')) v.push_back(std::stoi(part));
      slot = v;
    } else if (slot.is_string()) {
      slot = value;
    } else if (slot.is_number_float()) {
      slot = std::stod(value);
    } else {
      size_t used = 0;
      int v = std::stoi(value, &used);
      if (used != value.size()) throw std::invalid_argument(value);
      slot = v;
    }
  } catch (const std::exception&) {
    return Status::error("model config: bad value '" + value + "' for " + key);
  }
  auto c = from_json(j);
  if (!c) return c.status();
  *this = *c;
  return Status::ok();
}

std::string ModelConfig::diff(const ModelConfig& other) const {
  auto a = every_field(*this), b = every_field(other);
  for (auto it = a.begin(); it != a.end(); ++it)
    if (*it != b[it.key()]) return it.key() + " " + value_text(*it) + " vs " + value_text(b[it.key()]);
  return "";
}

FlopsEstimate estimate_flops(const ModelConfig& c, int text_tokens) {
  FlopsEstimate f;
  f.text_tokens = text_tokens;
  const double d = c.d_model;
  // Vision.
  int h = c.image_height, w = c.image_width, cin = 3;
  for (size_t i = 0; i < c.conv_kernels.size(); ++i) {
    int k = c.conv_kernels[i], s = c.conv_strides[i];
    h = out_size(h, k, s), w = out_size(w, k, s);
    int cout = i < c.conv_channels.size() ? c.conv_channels[i] : c.d_model;
    f.vision += 2.0 * h * w * cout * cin * k * k;
    cin = cout;
  }
  const double sh = c.state_hidden;
  double state = 2.0 * c.state_tokens() * (3 * sh + sh * sh + sh * d);
  // Backbone: `n` new tokens whose keys/values follow `past` cached ones (causal).
  auto backbone = [&](double n, double past) {
    double lin = 2.0 * n * (4 * d * d + 2 * d * c.d_ff);
    double keys = n * past + n * (n + 1) / 2;  // sum of attended key counts
    return c.n_layers * (lin + 2.0 * 2.0 * keys * d);
  };
  const int ctx = c.visual_tokens() + c.state_tokens();
  const int nq = c.route_queries + c.speed_queries;
  double heads = 2.0 * c.route_queries * (d * c.head_hidden + c.head_hidden * 2.0 * kRoutePoints / c.route_queries) +
                 2.0 * c.speed_queries * (d * c.head_hidden + c.head_hidden * 2.0 * kSpeedPoints / c.speed_queries);
  f.stage1 = f.vision + state + backbone(ctx + 1 + nq, 0) + heads;
  const int na = kRoutePoints + kSpeedPoints;
  double enc = 2.0 * na * (2 * c.enc_hidden1 + double(c.enc_hidden1) * c.enc_hidden2 + c.enc_hidden2 * d);
  double ah = c.adaptor_hidden;
  double adaptor = 2.0 * na * (d * 2 * ah + 2 * ah * ah + ah * 2);
  const double prefix = ctx + 1 + na;
  const double text = text_tokens + 2;  // BOS .. EOS
  double lm = 2.0 * text * d * c.vocab_size;
  if (c.vision_lora_rank > 0) f.critic_vision = f.vision;  // LoRA merged into the kernels: same cost
  const double motion = c.speed_history > 0 ? 2.0 * (4 * sh + sh * sh + sh * d) : 0.0;  // one row
  const double ph = polish_hidden(c), pf = polish_frame_inputs(c);
  for (const double pts : {2.0 * kRoutePoints, 2.0 * kSpeedPoints})  // one row through each MLP
    adaptor += c.polish_targets > 0 ? 2.0 * ((2 * pts + pf) * ph + ph * ph + ph * pts) : 0.0;
  f.critic = f.critic_vision + motion + enc + backbone(prefix + text + na, 0) + lm + adaptor;
  f.implicit_critic = f.critic_vision + motion + enc + backbone(prefix + na, 0) + adaptor;
  return f;
}

const char* to_string(Backend b) { return b == Backend::Lean ? "lean" : "torch"; }

const char* to_string(CriticMode m) {
  switch (m) {
    case CriticMode::None: return "stage1";
    case CriticMode::Language: return "critic";
    case CriticMode::Implicit: return "implicit";
  }
  return "?";
}

Result<EngineSettings> EngineSettings::from_map(const std::map<std::string, std::string>& kv) {
  EngineSettings s;
  auto bad = [](const std::string& k, const std::string& v, const std::string& want) {
    return Status::error("setting " + k + "=" + v + ": expected " + want);
  };
  for (const auto& [k, v] : kv) {
    try {
      size_t used = 0;
      if (k == "mode") {
        if (v == "stage1") s.mode = CriticMode::None;
        else if (v == "critic") s.mode = CriticMode::Language;
        else if (v == "implicit") s.mode = CriticMode::Implicit;
        else return bad(k, v, "stage1, critic or implicit");
      } else if (k == "steps") {
        const int k_steps = std::stoi(v, &used);
        if (used != v.size() || k_steps < 0 || k_steps > 16) return bad(k, v, "an integer in 0..16");
        // 0 refinement steps is Stage-1 alone (the first row of the paper's steps ablation).
        if (k_steps == 0) s.mode = CriticMode::None;
        else s.refine_steps = k_steps;
      } else if (k == "noise") {
        s.noise_sigma = std::stod(v, &used);
        if (used != v.size() || !(s.noise_sigma >= 0) || !std::isfinite(s.noise_sigma)) return bad(k, v, "a sigma >= 0 (m)");
      } else if (k == "noise_seed") {
        s.noise_seed = std::stoull(v, &used);
        if (used != v.size()) return bad(k, v, "an unsigned integer");
      } else if (k == "decode") {
        if (v == "constrained") s.constrained = true;
        else if (v == "free") s.constrained = false;
        else return bad(k, v, "constrained or free");
      } else if (k == "kv_cache") {
        if (v == "true" || v == "1") s.kv_cache = true;
        else if (v == "false" || v == "0") s.kv_cache = false;
        else return bad(k, v, "true or false");
      } else if (k == "gate") {
        if (v == "off") s.gate_on_risk = false;
        else if (v == "risk") s.gate_on_risk = true;
        else return bad(k, v, "off or risk");
      } else if (k == "speed_merge") {
        if (v == "refined") s.speed_merge = SpeedMerge::Refined;
        else if (v == "slower") s.speed_merge = SpeedMerge::Slower;
        else if (v == "input") s.speed_merge = SpeedMerge::Input;
        else return bad(k, v, "refined, slower or input");
      } else if (k == "route_merge") {
        if (v == "refined") s.route_merge = RouteMerge::Refined;
        else if (v == "flagged") s.route_merge = RouteMerge::Flagged;
        else if (v == "input") s.route_merge = RouteMerge::Input;
        else return bad(k, v, "refined, flagged or input");
      } else if (k == "risk_margin") {
        s.risk_margin = std::stod(v, &used);
        if (used != v.size() || !(s.risk_margin >= 0) || !std::isfinite(s.risk_margin))
          return bad(k, v, "a logit margin >= 0");
      } else if (k == "action_margin") {
        s.action_margin = std::stod(v, &used);
        if (used != v.size() || !(s.action_margin >= 0) || !std::isfinite(s.action_margin))
          return bad(k, v, "a logit margin >= 0");
      } else if (k == "expect_beams") {
        s.expect_beams = std::stoi(v, &used);
        if (used != v.size() || s.expect_beams < 0 || s.expect_beams > kMaxExpectBeams)
          return bad(k, v, fmt::format("an integer in 0..{}", kMaxExpectBeams));
      } else if (k == "polish") {
        if (v == "on") s.polish = PolishMode::On;
        else if (v == "off") s.polish = PolishMode::Off;
        else if (v == "route") s.polish = PolishMode::Route;
        else if (v == "speed") s.polish = PolishMode::Speed;
        else return bad(k, v, "on, off, route or speed");
      } else if (k == "backend") {
        if (v == "lean") s.backend = Backend::Lean;
        else if (v == "torch") s.backend = Backend::Torch;
        else return bad(k, v, "lean or torch");
      } else if (k == "max_text") {
        s.max_text_tokens = std::stoi(v, &used);
        if (used != v.size() || s.max_text_tokens < 1) return bad(k, v, "a positive integer");
      }
    } catch (const std::exception&) {
      return bad(k, v, "a number");
    }
  }
  return s;
}

Status EngineSettings::check_for(const ModelConfig& c) const {
  if (expect_beams < 0 || expect_beams > kMaxExpectBeams)
    return Status::error(fmt::format("expect_beams={}: expected an integer in 0..{}", expect_beams, kMaxExpectBeams));
  if (route_merge == RouteMerge::Flagged && mode == CriticMode::Implicit)
    return Status::error("route_merge=flagged: an implicit critic writes no critique to flag a direction risk in");
  if (expect_beams == 0 || mode != CriticMode::Language) return Status::ok();
  if (c.refine_reads != "decisions")
    return Status::error(fmt::format("expect_beams={}: the model's refinement reads refine_reads = {} of the critique; "
                                     "expected refinement needs one that reads the decisions only",
                                     expect_beams, c.refine_reads));
  if (risk_margin > 0 || action_margin > 0)
    return Status::error(fmt::format("expect_beams={} with {}={}: the beams weigh the critic's own "
                                     "probabilities, so a margin does not apply; set one of them",
                                     expect_beams, risk_margin > 0 ? "risk_margin" : "action_margin",
                                     risk_margin > 0 ? risk_margin : action_margin));
  return Status::ok();
}

}  // namespace cvla::model
