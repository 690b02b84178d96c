// The CriticVLA trainer (engine/train/trainer.h). One libtorch TU on purpose (compile cost).
#include "engine/train/trainer.h"

#include <fmt/format.h>
#include <torch/csrc/jit/serialization/pickle.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <ostream>
#include <random>
#include <set>
#include <sstream>

#include "core/hash.h"
#include "engine/criticdrive/synthetic.h"
#include "engine/model/engine.h"
#include "engine/model/tokenizer.h"
#include "engine/model/vla.h"
#include "engine/train/data_split.h"

namespace cvla::train {

namespace fs = std::filesystem;
using model::CriticMode;
using model::Engine;
using model::FrameBatch;
using model::ModelConfig;
using model::PlanBatch;
using model::TextBatch;
using torch::Tensor;
namespace F = torch::nn::functional;

const char* to_string(Stage s) { return s == Stage::Stage1 ? "stage1" : "stage2"; }
const char* to_string(Mix m) { return m == Mix::Base ? "base" : "full"; }

double one_cycle_lr(int64_t step, int64_t total, double lr, double warmup) {
  // torch.optim.lr_scheduler.OneCycleLR defaults: div_factor 25, final_div_factor 1e4, cosine.
  const double initial = lr / 25.0, final_lr = initial / 1e4;
  const double up = std::max(1.0, std::floor(warmup * static_cast<double>(total)) - 1.0);
  const double down = std::max(1.0, static_cast<double>(total) - 1.0 - up);
  auto cosine = [](double from, double to, double pct) { return to + (from - to) * 0.5 * (1.0 + std::cos(M_PI * pct)); };
  const double s = static_cast<double>(step);
  if (s <= up) return cosine(initial, lr, s / up);
  return cosine(lr, final_lr, std::min(1.0, (s - up) / down));
}

nlohmann::json EpochMetrics::to_json() const {
  return {{"epoch", epoch},
          {"steps", steps},
          {"samples", samples},
          {"train", {{"loss", loss}, {"lang", lang}, {"route", route}, {"speed", speed}}},
          {"val", val},
          {"lr_end", lr_end},
          {"samples_per_s", samples_per_s},
          {"seconds", seconds}};
}

namespace {

constexpr const char* kStateMagic = "criticvla-trainstate 1";

std::string first_line(const std::string& s) { return s.substr(0, s.find('\n')); }

nlohmann::json result_options(const TrainOptions& o) {
  nlohmann::json j = {{"stage", to_string(o.stage)},
                      {"epochs", o.epochs},
                      {"batch", o.batch},
                      {"lr", o.lr},
                      {"weight_decay", o.weight_decay},
                      {"betas", {o.beta1, o.beta2}},
                      {"warmup", o.warmup},
                      {"clip", o.clip},
                      {"loss_weights", {{"lang", o.w_lang}, {"route", o.w_route}, {"speed", o.w_speed}}},
                      {"seed", o.seed},
                      {"val_fraction", o.val_fraction},
                      {"max_samples", o.max_samples},
                      {"epoch_samples", o.epoch_samples},
                      {"val_max", o.val_max},
                      {"augment",
                       {{"enabled", o.augment.enabled},
                        {"p_color", o.augment.p_color},
                        {"brightness", o.augment.brightness},
                        {"contrast", o.augment.contrast},
                        {"p_shift", o.augment.p_shift},
                        {"max_shift_x", o.augment.max_shift_x},
                        {"max_shift_y", o.augment.max_shift_y}}},
                      {"config", o.config},
                      {"split", o.val_of ? o.split_name : std::string("route_key")}};
  if (o.smooth_l1_beta != 1.0) j["smooth_l1_beta"] = o.smooth_l1_beta;  // absent: 1 (runs before this option resume)
  if (o.held_out) j["held_out"] = o.held_out_name;  // absent: none (runs before this option resume)
  if (o.stage == Stage::Stage2) {
    j["mix"] = to_string(o.mix);
    j["init"] = o.init;
    if (o.implicit_critic) j["critic"] = "implicit";  // absent: language (runs before this option resume)
    if (o.gen_critique_share > 0) j["gen_critique_share"] = o.gen_critique_share;  // absent: 0
    if (!o.refine_reads.empty()) j["refine_reads"] = o.refine_reads;  // absent: the init's
    if (o.vision_lora_rank >= 0) j["vision_lora_rank"] = o.vision_lora_rank;  // absent: the init's
    if (o.speed_history >= 0) j["speed_history"] = o.speed_history;  // absent: the init's
    if (!o.train_only.empty()) j["train_only"] = o.train_only;  // absent: the whole critic
  }
  return j;
}

// One sample's augmentation stream: a function of (seed, epoch, draw position) only.
uint64_t augment_seed(uint64_t seed, int epoch, int64_t draw) {
  return derive_seed(seed ^ splitmix64((static_cast<uint64_t>(epoch) << 40) ^ static_cast<uint64_t>(draw)), "augment");
}

Tensor shift_image(const Tensor& t, int dx, int dy) {
  if (dx == 0 && dy == 0) return t;
  const int64_t H = t.size(2), W = t.size(3);
  Tensor p = F::pad(t, F::PadFuncOptions({std::max(dx, 0), std::max(-dx, 0), std::max(dy, 0), std::max(-dy, 0)})
                           .mode(torch::kReplicate));
  return p.narrow(2, std::max(-dy, 0), H).narrow(3, std::max(-dx, 0), W).contiguous();
}

Tensor augment(Tensor t, const AugmentOptions& a, uint64_t seed) {
  std::mt19937_64 rng(seed);
  auto u = [&] { return unit_double(rng()); };
  // Fixed draw order whatever branches run.
  double pc = u(), b = (2 * u() - 1) * a.brightness, c = 1 + (2 * u() - 1) * a.contrast;
  double ps = u();
  int dx = static_cast<int>(std::floor(u() * (2 * a.max_shift_x + 1))) - a.max_shift_x;
  int dy = static_cast<int>(std::floor(u() * (2 * a.max_shift_y + 1))) - a.max_shift_y;
  if (pc < a.p_color) {
    Tensor mean = t.mean();
    t = ((t - mean) * c + mean + b).clamp(-1.0, 1.0);
  }
  if (ps < a.p_shift) t = shift_image(t, dx, dy);
  return t;
}

struct Batch {
  FrameBatch frame;
  PlanBatch expert, rough;
  TextBatch text;
  std::vector<std::string> critiques;  // the annotator's, when with_text
  int64_t size = 0;
};

std::string sample_name(const criticdrive::TrainSample& s, int64_t i) {
  return fmt::format("sample {} ({} step {})", i, s.route_key, s.step);
}

// Reads and converts `idx`; augmentation when `aug` (the stream of draw `draw0 + k` for the k-th).
Result<Batch> build_batch(const SampleSource& src, const std::vector<int64_t>& idx, const ModelConfig& c,
                          bool with_text, const AugmentOptions* aug, uint64_t seed, int epoch, int64_t draw0) {
  Batch b;
  b.size = static_cast<int64_t>(idx.size());
  std::vector<Tensor> imgs;
  std::vector<float> tp(static_cast<size_t>(b.size * c.n_targets * 2), 0.f), sp(static_cast<size_t>(b.size), 0.f), mo;
  std::vector<Plan> expert, rough;
  std::vector<std::string> texts;
  criticdrive::TrainSample s;
  for (int64_t k = 0; k < b.size; ++k) {
    const int64_t i = idx[static_cast<size_t>(k)];
    if (Status st = src.read(i, &s); !st) return Status::error(fmt::format("sample {}: {}", i, st.message()));
    auto t = model::image_tensor(s.image, c);
    if (!t) return Status::error(fmt::format("{}: {}", sample_name(s, i), t.message()));
    Tensor img = *t;
    if (aug && aug->enabled) img = augment(img, *aug, augment_seed(seed, epoch, draw0 + k));
    imgs.push_back(img);
    model::put_targets(s.target_points, c.n_targets, &tp[static_cast<size_t>(k * c.n_targets * 2)]);
    sp[static_cast<size_t>(k)] = static_cast<float>(s.speed);
    for (float x : model::motion_features(s.speed, s.past_speed, s.past_speed_known)) mo.push_back(x);
    expert.push_back(s.expert);
    rough.push_back(s.rough);
    if (with_text) {
      auto one = model::make_text_batch({s.critique}, c);
      if (!one) {
        std::string m = one.message();
        if (m.rfind("critique 0: ", 0) == 0) m = m.substr(12);
        return Status::error(fmt::format("{}: critique: {}", sample_name(s, i), m));
      }
      texts.push_back(s.critique);
    }
  }
  b.frame.image = torch::cat(imgs, 0);
  b.frame.targets = torch::from_blob(tp.data(), {b.size, c.n_targets, 2}, torch::kFloat).clone();
  b.frame.speed = torch::from_blob(sp.data(), {b.size}, torch::kFloat).clone();
  b.frame.motion = torch::from_blob(mo.data(), {b.size, 4}, torch::kFloat).clone();
  b.expert = model::make_plan_batch(expert);
  b.rough = model::make_plan_batch(rough);
  if (with_text) {
    auto tb = model::make_text_batch(texts, c);
    if (!tb) return tb.status();
    b.text = *tb;
    b.critiques = std::move(texts);
  }
  return b;
}

// TrainOptions::train_only: a critic parameter is trained when its name starts with a prefix.
bool trained_by(const std::vector<std::string>& prefixes, const std::string& name) {
  return std::any_of(prefixes.begin(), prefixes.end(), [&](const std::string& p) { return name.rfind(p, 0) == 0; });
}

// Every --train-only prefix must name at least one critic parameter (a typo would train nothing).
Status check_train_only(const std::vector<std::string>& prefixes, model::CriticVLAImpl& m) {
  std::set<std::string> parts;  // the critic's top-level parts, for the message
  for (const auto& p : m.critic_->named_parameters()) parts.insert(p.key().substr(0, p.key().find('.')));
  for (const auto& prefix : prefixes) {
    bool any = false;
    for (const auto& p : m.critic_->named_parameters()) any = any || trained_by({prefix}, p.key());
    if (prefix.empty() || !any)
      return Status::error(fmt::format("--train-only '{}': no critic parameter's name starts with it (its parts: {})",
                                       prefix, fmt::join(parts, ", ")));
  }
  return Status::ok();
}

// Mean over points of the Euclidean distance, summed over the batch.
double l2_sum(const Tensor& pred, const Tensor& gt) {
  return (pred - gt).norm(2, -1).mean(1).sum().item<double>();
}

struct StepLosses {
  double total = 0, lang = 0, route = 0, speed = 0;
};

// The model, its optimiser and one training step.
class Loop {
 public:
  Loop(Engine engine, const TrainOptions& o) : engine_(std::move(engine)), o_(o) {
    auto& m = model();
    const bool s2 = o.stage == Stage::Stage2;
    for (auto& p : m.s1->parameters()) p.set_requires_grad(!s2);
    if (s2) {
      for (const auto& p : m.critic_->named_parameters()) {
        const bool on = o.train_only.empty() || trained_by(o.train_only, p.key());
        p.value().set_requires_grad(on);
        if (on) params_.push_back(p.value());
      }
    } else {
      params_ = m.s1->parameters();
    }
    torch::optim::AdamWOptions ao(o.lr);
    ao.betas(std::make_tuple(o.beta1, o.beta2)).weight_decay(o.weight_decay);
    opt_ = std::make_unique<torch::optim::AdamW>(params_, ao);
  }

  model::CriticVLAImpl& model() { return *engine_.impl().model; }
  Engine& engine() { return engine_; }
  const ModelConfig& config() const { return engine_.config(); }
  bool stage2() const { return o_.stage == Stage::Stage2; }

  Result<StepLosses> step(const SampleSource& src, const std::vector<int64_t>& idx, int epoch, int64_t draw0,
                          double lr) {
    auto b = build_batch(src, idx, config(), stage2(), &o_.augment, o_.seed, epoch, draw0);
    if (!b) return b.status();
    auto& m = model();
    model::LossWeights w{o_.w_lang, o_.w_route, o_.w_speed, o_.smooth_l1_beta};
    model::Losses l;
    if (stage2()) {
      Tensor ctx;
      {
        torch::NoGradGuard ng;
        ctx = m.encode_context(b->frame);
      }
      ctx = m.critic_context(b->frame, ctx);  // with vision LoRA: differentiable in it
      const model::TextBatch* text = o_.implicit_critic ? nullptr : &b->text;
      if (!o_.implicit_critic && o_.gen_critique_share > 0) {
        auto gen = generated_text(*b, ctx, epoch, draw0);
        if (!gen) return gen.status();
        auto la = model::critic_loss(m.critic(ctx, b->rough, &b->text, CriticMode::Language), &b->text, b->expert, w);
        auto lb = model::critic_loss(m.critic(ctx, b->rough, &*gen, CriticMode::Language), nullptr, b->expert, w);
        l.lang = la.lang, l.route = lb.route, l.speed = lb.speed;
        l.total = w.lang * la.lang + w.route * lb.route + w.speed * lb.speed;
      } else {
        l = model::critic_loss(m.critic(ctx, b->rough, text, o_.implicit_critic ? CriticMode::Implicit : CriticMode::Language),
                               text, b->expert, w);
      }
    } else {
      l = model::stage1_loss(m.stage1(m.encode_context(b->frame)), b->expert, w);
    }
    opt_->zero_grad();
    l.total.backward();
    torch::nn::utils::clip_grad_norm_(params_, o_.clip);
    for (auto& g : opt_->param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
    opt_->step();
    return StepLosses{l.total.item<double>(), l.lang.item<double>(), l.route.item<double>(), l.speed.item<double>()};
  }

  // The critiques the refinement reads this step: the model's own greedy one for the drawn share of
  // samples (a function of seed, epoch and draw position only), the annotator's for the rest.
  Result<TextBatch> generated_text(const Batch& b, const Tensor& ctx, int epoch, int64_t draw0) {
    std::vector<std::string> texts = b.critiques;
    model::EngineSettings gs;  // greedy, constrained: as the agents decode; the critique is all it needs
    gs.polish = model::PolishMode::Off;
    for (int64_t k = 0; k < b.size; ++k) {
      const uint64_t h = augment_seed(o_.seed ^ 0x6a09e667f3bcc909ULL, epoch, draw0 + k);
      if (static_cast<double>(h >> 11) * 0x1.0p-53 >= o_.gen_critique_share) continue;
      std::string text;
      bool wf = false;
      int steps = 0, tokens = 0;
      engine_.impl().critic_step(ctx.narrow(0, k, 1).detach(), model::make_plan_batch({model::plan_from(b.rough, k)}), gs, &text,
                                 &wf, &steps, &tokens);
      texts[static_cast<size_t>(k)] = std::move(text);
    }
    return model::make_text_batch(texts, config());
  }

  Result<nlohmann::json> validate(const SampleSource& src, const std::vector<int64_t>& idx) {
    torch::NoGradGuard ng;
    auto& m = model();
    model::LossWeights w{o_.w_lang, o_.w_route, o_.w_speed, o_.smooth_l1_beta};
    double loss = 0, route = 0, speed = 0, a0_route = 0, a0_speed = 0;
    int64_t correct = 0, tokens = 0, n = 0;
    const int64_t chunk = 64;
    for (size_t at = 0; at < idx.size(); at += chunk) {
      std::vector<int64_t> part(idx.begin() + static_cast<std::ptrdiff_t>(at),
                                idx.begin() + static_cast<std::ptrdiff_t>(std::min(idx.size(), at + chunk)));
      auto b = build_batch(src, part, config(), stage2(), nullptr, 0, 0, 0);
      if (!b) return b.status();
      Tensor ctx = m.encode_context(b->frame);
      const double bs = static_cast<double>(b->size);
      if (stage2()) {
        ctx = m.critic_context(b->frame, ctx);
        const model::TextBatch* text = o_.implicit_critic ? nullptr : &b->text;
        auto out = m.critic(ctx, b->rough, text, o_.implicit_critic ? CriticMode::Implicit : CriticMode::Language);
        auto l = model::critic_loss(out, text, b->expert, w);
        loss += l.total.item<double>() * bs;
        route += l2_sum(out.refined.route, b->expert.route);
        speed += l2_sum(out.refined.speed, b->expert.speed);
        a0_route += l2_sum(b->rough.route, b->expert.route);
        a0_speed += l2_sum(b->rough.speed, b->expert.speed);
        if (text) {
          const int64_t L = b->text.ids.size(1);
          Tensor tgt = b->text.ids.narrow(1, 1, L - 1);
          Tensor pred = out.logits.narrow(1, 0, L - 1).argmax(-1);
          Tensor valid = torch::arange(L - 1).unsqueeze(0) < (b->text.len - 1).unsqueeze(1);
          correct += ((pred == tgt) & valid).sum().item<int64_t>();
          tokens += valid.sum().item<int64_t>();
        }
      } else {
        auto a0 = m.stage1(ctx);
        auto l = model::stage1_loss(a0, b->expert, w);
        loss += l.total.item<double>() * bs;
        route += l2_sum(a0.route, b->expert.route);
        speed += l2_sum(a0.speed, b->expert.speed);
      }
      n += b->size;
    }
    nlohmann::json v = {{"samples", n}};
    if (n == 0) return v;
    const double dn = static_cast<double>(n);
    v["loss"] = loss / dn;
    v["route_l2"] = route / dn;
    v["speed_l2"] = speed / dn;
    if (stage2()) {
      v["a0_route_l2"] = a0_route / dn;
      v["a0_speed_l2"] = a0_speed / dn;
      if (!o_.implicit_critic)
        v["critique_token_acc"] = tokens ? static_cast<double>(correct) / static_cast<double>(tokens) : 0.0;
    }
    return v;
  }

  // AdamW moments and steps of the trained tensors (by position) and the torch CPU RNG.
  std::vector<char> save_state() {
    c10::Dict<std::string, at::Tensor> dict;
    for (size_t i = 0; i < params_.size(); ++i) {
      auto it = opt_->state().find(c10::guts::to_string(params_[i].unsafeGetTensorImpl()));
      if (it == opt_->state().end()) continue;
      auto& st = static_cast<torch::optim::AdamWParamState&>(*it->second);
      dict.insert(fmt::format("adamw.{}.step", i), torch::tensor(st.step(), torch::kLong));
      dict.insert(fmt::format("adamw.{}.exp_avg", i), st.exp_avg().detach().clone());
      dict.insert(fmt::format("adamw.{}.exp_avg_sq", i), st.exp_avg_sq().detach().clone());
    }
    dict.insert("torch_rng", at::detail::getDefaultCPUGenerator().get_state());
    return torch::pickle_save(c10::IValue(dict));
  }

  Status load_state(const std::vector<char>& payload, const std::string& where) {
    try {
      c10::IValue iv = torch::pickle_load(payload);
      if (!iv.isGenericDict()) return Status::error(where + ": payload is not a tensor dictionary");
      auto dict = iv.toGenericDict();
      auto get = [&](const std::string& k) -> std::optional<Tensor> {
        auto it = dict.find(c10::IValue(k));
        if (it == dict.end()) return std::nullopt;
        return it->value().toTensor();
      };
      for (size_t i = 0; i < params_.size(); ++i) {
        auto step = get(fmt::format("adamw.{}.step", i));
        if (!step) continue;
        auto ea = get(fmt::format("adamw.{}.exp_avg", i)), es = get(fmt::format("adamw.{}.exp_avg_sq", i));
        if (!ea || !es || ea->sizes() != params_[i].sizes() || es->sizes() != params_[i].sizes())
          return Status::error(fmt::format("{}: AdamW state of trained tensor {} does not fit the model", where, i));
        auto st = std::make_unique<torch::optim::AdamWParamState>();
        st->step(step->item<int64_t>());
        st->exp_avg(ea->clone());
        st->exp_avg_sq(es->clone());
        opt_->state()[c10::guts::to_string(params_[i].unsafeGetTensorImpl())] = std::move(st);
      }
      if (auto rng = get("torch_rng")) {
        auto gen = at::detail::getDefaultCPUGenerator();
        gen.set_state(*rng);
      }
      return Status::ok();
    } catch (const std::exception& e) {
      return Status::error(where + ": " + first_line(e.what()));
    }
  }

 private:
  Engine engine_;
  TrainOptions o_;
  std::vector<Tensor> params_;
  std::unique_ptr<torch::optim::AdamW> opt_;
};

Status write_file_atomic(const std::string& path, const std::string& head, const std::vector<char>& payload) {
  std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) return Status::error(path + ": cannot write");
    f << head;
    f.write(payload.data(), static_cast<std::streamsize>(payload.size()));
    f.flush();
    if (!f) return Status::error(path + ": write failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) return Status::error(path + ": cannot rename");
  return Status::ok();
}

struct SavedState {
  nlohmann::json header;
  std::vector<char> payload;
};

Result<SavedState> read_state(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return Status::error(path + ": cannot open (nothing to resume)");
  std::string magic, line;
  std::getline(f, magic);
  if (magic != kStateMagic) return Status::error(path + ": not a criticvla trainer state");
  std::getline(f, line);
  SavedState s;
  try {
    s.header = nlohmann::json::parse(line);
  } catch (const std::exception&) {
    return Status::error(path + ": header (line 2) is not valid JSON");
  }
  s.payload.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  if (!s.header.contains("payload_bytes") || s.payload.size() != s.header["payload_bytes"].get<size_t>())
    return Status::error(path + ": payload size does not match its header (truncated?)");
  return s;
}

std::string hms(double s) {
  if (!std::isfinite(s) || s < 0) return "--:--:--";
  long t = static_cast<long>(s + 0.5);
  return fmt::format("{:02d}:{:02d}:{:02d}", t / 3600, (t / 60) % 60, t % 60);
}

Status keep_log_until(const std::string& path, int epoch) {
  std::ifstream in(path);
  if (!in) return Status::ok();
  std::string line, kept;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    try {
      if (nlohmann::json::parse(line).value("epoch", 0) <= epoch) kept += line + "\n";
    } catch (const std::exception&) {
    }
  }
  in.close();
  std::ofstream out(path, std::ios::trunc);
  out << kept;
  return out ? Status::ok() : Status::error(path + ": cannot rewrite");
}

Result<ModelConfig> config_from(const std::vector<std::string>& overrides) {
  ModelConfig cfg;
  for (const auto& kv : overrides) {
    auto eq = kv.find('=');
    if (eq == std::string::npos) return Status::error("--config '" + kv + "': expected key=value");
    if (auto st = cfg.set(kv.substr(0, eq), kv.substr(eq + 1)); !st) return Status::error("--config: " + st.message());
  }
  if (auto st = cfg.finalize(); !st) return Status::error("--config: " + st.message());
  return cfg;
}

Status check_options(const TrainOptions& o) {
  if (o.out_dir.empty()) return Status::error("--out: a directory is required");
  if (o.epochs < 1) return Status::error("--epochs: must be >= 1");
  if (o.batch < 1) return Status::error("--batch: must be >= 1");
  if (!(o.lr > 0) || !std::isfinite(o.lr)) return Status::error("--lr: must be > 0");
  if (!(o.val_fraction >= 0 && o.val_fraction < 1)) return Status::error("--val-fraction: must be in [0, 1)");
  if (!(o.warmup >= 0 && o.warmup < 1)) return Status::error("--warmup: must be in [0, 1)");
  if (!(o.clip > 0)) return Status::error("--clip: must be > 0");
  if (o.w_lang < 0 || o.w_route < 0 || o.w_speed < 0) return Status::error("loss weights must be >= 0");
  if (!(o.smooth_l1_beta > 0) || !std::isfinite(o.smooth_l1_beta)) return Status::error("--smooth-l1-beta: must be > 0");
  if (!(o.gen_critique_share >= 0 && o.gen_critique_share <= 1))
    return Status::error("--gen-critique-share must be in [0, 1]");
  if (o.gen_critique_share > 0 && (o.stage != Stage::Stage2 || o.implicit_critic))
    return Status::error("--gen-critique-share needs stage2 with the language critic");
  if (!o.refine_reads.empty() && (o.stage != Stage::Stage2 || o.implicit_critic))
    return Status::error("--refine-reads needs stage2 with the language critic");
  if (!o.refine_reads.empty() && o.refine_reads != "all" && o.refine_reads != "decisions")
    return Status::error("--refine-reads: expected all or decisions, got '" + o.refine_reads + "'");
  if (o.vision_lora_rank >= 0 && o.stage != Stage::Stage2)
    return Status::error("--vision-lora-rank needs stage2");
  if (o.vision_lora_rank > 64) return Status::error("--vision-lora-rank: must be in 0..64");
  if (o.speed_history >= 0 && o.stage != Stage::Stage2) return Status::error("--speed-history needs stage2");
  if (o.speed_history > 0 && o.speed_history != 2)
    return Status::error(fmt::format("--speed-history: expected 0 or 2, got {}", o.speed_history));
  if (!o.train_only.empty() && o.stage != Stage::Stage2) return Status::error("--train-only needs stage2");
  if (o.stage == Stage::Stage2 && o.init.empty()) return Status::error("stage2: --init STAGE1_CKPT is required");
  if (o.stage == Stage::Stage2 && !o.config.empty())
    return Status::error("stage2: --config is not allowed (the architecture comes from --init)");
  return Status::ok();
}

}  // namespace

Result<TrainSummary> run_training(const TrainOptions& o, const SampleSource& data, const nlohmann::json& data_info,
                                  std::ostream* progress) {
  using clk = std::chrono::steady_clock;
  if (Status st = check_options(o); !st) return st;
  model::use_one_thread();
  const std::string dir = o.out_dir;
  const std::string state_path = dir + "/trainer.state", log_path = dir + "/train_log.jsonl";
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return Status::error(fmt::format("--out {}: {}", dir, ec.message()));
  if (!o.resume && fs::exists(state_path, ec))
    return Status::error(fmt::format("--out {}: already holds a training run ({}); pass --resume to continue it or "
                                     "choose another directory", dir, state_path));

  // Data: the stage's kinds, the split by route, the sampler.
  const KindShares shares = o.stage == Stage::Stage1 ? kStage1Shares : (o.mix == Mix::Base ? kBaseShares : kFullShares);
  std::vector<int64_t> used = select_kinds(data, shares, o.max_samples);
  if (used.empty())
    return Status::error(o.stage == Stage::Stage1 ? "the data has no GT (expert) samples for stage1"
                                                  : fmt::format("the data has no samples for stage2 --mix {}", to_string(o.mix)));
  RouteSplit split;
  if (o.val_of) {
    std::map<std::string, int> side;  // route key -> 1 train, 2 val, 3 both
    for (int64_t i : used) {
      bool v = o.val_of(i);
      (v ? split.val : split.train).push_back(i);
      side[data.route_key(i)] |= v ? 2 : 1;
    }
    for (const auto& [k, s] : side) {
      if (s == 3) return Status::error(fmt::format("split ({}): route {} has samples on both sides", o.split_name, k));
      (s == 2 ? split.val_routes : split.train_routes).push_back(k);
    }
  } else {
    split = split_by_route(data, o.val_fraction, o.seed, &used);
  }
  if (o.held_out) {
    std::set<std::string> kept;
    std::vector<int64_t> train;
    for (int64_t i : split.train)
      if (!o.held_out(i)) train.push_back(i), kept.insert(data.route_key(i));
    split.train = std::move(train);
    split.train_routes.assign(kept.begin(), kept.end());
  }
  if (split.train.empty()) return Status::error("the split leaves no training samples");
  auto sampler = WeightedSampler::create(data, split.train, shares);
  if (!sampler) return Status::error("training split: " + sampler.message());
  int64_t train_pool = 0;
  for (auto n : sampler->group_sizes()) train_pool += n;
  const int64_t epoch_samples = o.epoch_samples > 0 ? o.epoch_samples : train_pool;
  const int64_t steps_per_epoch = (epoch_samples + o.batch - 1) / o.batch;
  const int64_t total_steps = steps_per_epoch * o.epochs;
  std::vector<int64_t> val_idx = evenly_spaced(split.val, o.val_max);

  // The model.
  nlohmann::json init_info;
  Result<Engine> made = Status::error("no model");
  if (o.stage == Stage::Stage1) {
    auto cfg = config_from(o.config);
    if (!cfg) return cfg.status();
    made = Engine::create(*cfg, o.seed);
  } else {
    model::CheckpointMeta im;
    made = Engine::load(o.init, nullptr, &im);
    if (made) init_info = {{"path", o.init}, {"stage", im.stage}, {"manifest", im.manifest}, {"metrics", im.metrics}};
    if (made && !o.refine_reads.empty())
      if (Status st = made->impl().set_refine_reads(o.refine_reads); !st) return Status::error("--refine-reads: " + st.message());
    if (made && o.vision_lora_rank >= 0)
      if (Status st = made->impl().set_vision_lora_rank(o.vision_lora_rank); !st)
        return Status::error("--vision-lora-rank: " + st.message());
    if (made && o.speed_history >= 0)
      if (Status st = made->impl().set_speed_history(o.speed_history); !st)
        return Status::error("--speed-history: " + st.message());
  }
  if (!made) return Status::error((o.stage == Stage::Stage2 ? "--init: " : "") + made.message());
  // A polish adaptor is fitted to the critic it ends: training the critic leaves it stale, so the
  // trained model has none (refit it with `train polish`); the manifest says so.
  int dropped_polish = 0;
  if (o.stage == Stage::Stage2 && made->config().polish_targets > 0) {
    dropped_polish = made->config().polish_targets;
    if (Status st = made->impl().drop_polish(); !st) return Status::error("--init: " + st.message());
    init_info["polish_dropped"] = dropped_polish;  // the init's polish_targets
  }
  if (!o.train_only.empty())
    if (Status st = check_train_only(o.train_only, *made->impl().model); !st) return st;

  int start_epoch = 1;
  int64_t global_step = 0;
  std::optional<SavedState> saved;
  const nlohmann::json ropts = result_options(o);
  if (o.resume) {
    auto s = read_state(state_path);
    if (!s) return Status::error("--resume: " + s.message());
    const nlohmann::json& was = s->header["options"];
    for (auto it = ropts.begin(); it != ropts.end(); ++it)
      if (!was.contains(it.key()) || was[it.key()] != *it)
        return Status::error(fmt::format("--resume: {} was trained with {} {}, not {}", dir, it.key(),
                                         was.contains(it.key()) ? was[it.key()].dump() : "(unset)", it->dump()));
    const int done = s->header.value("epoch", 0);
    global_step = s->header.value("global_step", int64_t{0});
    start_epoch = done + 1;
    ModelConfig cfg = made->config();
    const std::string ck = fmt::format("{}/epoch_{:02d}.ckpt", dir, done);
    auto e = Engine::load(ck, &cfg);
    if (!e) return Status::error("--resume: " + e.message());
    made = std::move(e);
    saved = std::move(*s);
    if (Status st = keep_log_until(log_path, done); !st) return st;
  }
  Loop loop(std::move(*made), o);
  if (saved)
    if (Status st = loop.load_state(saved->payload, state_path); !st) return Status::error("--resume: " + st.message());

  TrainSummary sum;
  sum.first_epoch = start_epoch;
  sum.last_epoch = start_epoch - 1;
  nlohmann::json val_routes = nlohmann::json::array();
  for (size_t i = 0; i < split.val_routes.size() && i < 200; ++i) val_routes.push_back(split.val_routes[i]);
  const auto& es = sampler->effective_shares();
  sum.manifest = {
      {"dataset", data_info},
      {"stage", to_string(o.stage)},
      {"samples", {{"used", count_samples(data, used)},
                   {"train", count_samples(data, split.train)},
                   {"val", count_samples(data, split.val)},
                   {"val_evaluated", static_cast<int64_t>(val_idx.size())}}},
      {"split", {{"by", o.val_of ? o.split_name : std::string("route_key")},
                 {"val_routes", static_cast<int64_t>(split.val_routes.size())},
                 {"train_routes", static_cast<int64_t>(split.train_routes.size())},
                 {"val_route_keys", val_routes}}},
      {"sampling", {{"shares", {{"gt", es[0]}, {"mgs", es[1]}, {"epas", es[2]}}},
                    {"epoch_samples", epoch_samples}, {"steps_per_epoch", steps_per_epoch},
                    {"total_steps", total_steps}}},
      {"train_options", ropts}};
  if (o.held_out) sum.manifest["split"]["held_out"] = o.held_out_name;
  if (!o.provenance.is_null()) sum.manifest["provenance"] = o.provenance;
  if (!o.val_of) {  // the hash split's parameters (a given split is described by its name)
    sum.manifest["split"]["seed"] = o.seed;
    sum.manifest["split"]["val_fraction"] = o.val_fraction;
  }
  if (o.stage == Stage::Stage2) {
    sum.manifest["mix"] = to_string(o.mix);
    sum.manifest["init"] = init_info;
  }
  if (start_epoch > o.epochs) {
    if (progress) *progress << fmt::format("{}: all {} epochs already done in {}\n", to_string(o.stage), o.epochs, dir);
    sum.last_checkpoint = dir + "/last.ckpt";
    return sum;
  }
  if (progress) {
    *progress << fmt::format(
        "{}: {} training samples ({} routes), {} validation samples ({} routes, {} evaluated); {} draws/epoch = {} "
        "steps of {}; epochs {}..{} of {}\n",
        to_string(o.stage), split.train.size(), split.train_routes.size(), split.val.size(), split.val_routes.size(),
        val_idx.size(), epoch_samples, steps_per_epoch, o.batch, start_epoch, o.epochs, o.epochs);
    if (o.stage == Stage::Stage2)
      *progress << fmt::format("stage2 --mix {}: shares used gt {:.3f} mgs {:.3f} epas {:.3f} (groups {} / {} / {})\n",
                               to_string(o.mix), es[0], es[1], es[2], sampler->group_sizes()[0],
                               sampler->group_sizes()[1], sampler->group_sizes()[2]);
  }

  // The critic before any training (Stage-1 + the critic as initialised): epoch 0 of the paper's
  // critic-epochs ablation (agent.checkpoint_epoch=0).
  if (o.stage == Stage::Stage2 && start_epoch == 1) {
    model::CheckpointMeta meta;
    meta.stage = to_string(o.stage);
    meta.manifest = sum.manifest;
    meta.metrics = {{"epoch", 0}};
    if (Status st = loop.engine().save(dir + "/epoch_00.ckpt", meta); !st) return st;
  }

  const auto run0 = clk::now();
  int64_t run_steps = 0;
  const int64_t run_total = steps_per_epoch * (std::min(o.epochs, o.stop_after_epoch > 0 ? o.stop_after_epoch : o.epochs) -
                                               start_epoch + 1);
  for (int epoch = start_epoch; epoch <= o.epochs; ++epoch) {
    const auto e0 = clk::now();
    std::vector<int64_t> draws = sampler->draw_epoch(o.seed, epoch, epoch_samples);
    EpochMetrics em;
    em.epoch = epoch;
    double lr = 0;
    for (int64_t s = 0; s < steps_per_epoch; ++s) {
      const int64_t a = s * o.batch, bsz = std::min<int64_t>(o.batch, epoch_samples - a);
      std::vector<int64_t> idx(draws.begin() + a, draws.begin() + a + bsz);
      lr = one_cycle_lr(global_step, total_steps, o.lr, o.warmup);
      auto l = loop.step(data, idx, epoch, a, lr);
      if (!l) return Status::error(fmt::format("epoch {} step {}: {}", epoch, s + 1, l.message()));
      if (!std::isfinite(l->total))
        return Status::error(fmt::format("epoch {} step {}: the loss is not finite (lower --lr?)", epoch, s + 1));
      ++global_step, ++run_steps;
      em.steps += 1, em.samples += bsz;
      const double db = static_cast<double>(bsz);
      em.loss += l->total * db, em.lang += l->lang * db, em.route += l->route * db, em.speed += l->speed * db;
      const bool last = s + 1 == steps_per_epoch;
      if (progress && o.log_every > 0 && ((s + 1) % o.log_every == 0 || last)) {
        double el = std::chrono::duration<double>(clk::now() - run0).count();
        double sps = static_cast<double>(run_steps * o.batch) / std::max(el, 1e-9);
        double eta = el / static_cast<double>(run_steps) * static_cast<double>(run_total - run_steps);
        std::string lang = o.stage == Stage::Stage2 ? fmt::format("lang {:.4f} ", l->lang) : "";
        std::string line = fmt::format(
            "{} epoch {}/{} step {}/{} ({:3.0f}%) | {:.1f} samples/s | loss {:.4f} ({}route {:.4f} speed {:.4f}) | "
            "lr {:.2e} | ETA {}",
            to_string(o.stage), epoch, o.epochs, s + 1, steps_per_epoch, 100.0 * (s + 1) / steps_per_epoch, sps,
            l->total, lang, l->route, l->speed, lr, hms(eta));
        if (o.tty) {
          const int filled = static_cast<int>(20.0 * static_cast<double>(s + 1) / static_cast<double>(steps_per_epoch));
          std::string bar = "[" + std::string(static_cast<size_t>(filled), '#') +
                            std::string(static_cast<size_t>(20 - filled), '.') + "] ";
          *progress << "\r" << bar << line << "\x1b[K" << (last ? "\n" : "") << std::flush;
        } else {
          *progress << line << "\n" << std::flush;
        }
      }
    }
    const double ns = static_cast<double>(std::max<int64_t>(em.samples, 1));
    em.loss /= ns, em.lang /= ns, em.route /= ns, em.speed /= ns;
    em.lr_end = lr;
    auto val = loop.validate(data, val_idx);
    if (!val) return Status::error(fmt::format("epoch {} validation: {}", epoch, val.message()));
    em.val = *val;
    em.seconds = std::chrono::duration<double>(clk::now() - e0).count();
    em.samples_per_s = static_cast<double>(em.samples) / std::max(em.seconds, 1e-9);

    // Checkpoint, log, state (the commit point), in that order.
    model::CheckpointMeta meta;
    meta.stage = to_string(o.stage);
    meta.manifest = sum.manifest;
    meta.metrics = em.to_json();
    const std::string ck = fmt::format("{}/epoch_{:02d}.ckpt", dir, epoch);
    if (Status st = loop.engine().save(ck, meta); !st) return st;
    if (Status st = loop.engine().save(dir + "/last.ckpt", meta); !st) return st;
    {
      std::ofstream lf(log_path, std::ios::app);
      nlohmann::json line = em.to_json();
      line["stage"] = to_string(o.stage);
      line["checkpoint"] = ck;
      lf << line.dump() << "\n";
      if (!lf) return Status::error(log_path + ": cannot append");
    }
    std::vector<char> payload = loop.save_state();
    nlohmann::json head = {{"epoch", epoch},          {"global_step", global_step}, {"total_steps", total_steps},
                           {"options", ropts},        {"checkpoint", ck},           {"payload_bytes", payload.size()}};
    if (Status st = write_file_atomic(state_path, std::string(kStateMagic) + "\n" + head.dump() + "\n", payload); !st)
      return st;
    sum.epochs.push_back(em);
    sum.last_epoch = epoch;
    sum.last_checkpoint = ck;
    if (progress) {
      std::string extra;
      if (em.val.contains("route_l2"))
        extra = fmt::format(" | val route L2 {:.3f} m speed L2 {:.3f} m", em.val["route_l2"].get<double>(),
                            em.val["speed_l2"].get<double>());
      if (em.val.contains("critique_token_acc"))
        extra += fmt::format(" critique tokens {:.1f}%", 100.0 * em.val["critique_token_acc"].get<double>());
      *progress << fmt::format("{} epoch {}/{} done in {}: train loss {:.4f}{} -> {}\n", to_string(o.stage), epoch,
                               o.epochs, hms(em.seconds), em.loss, extra, ck)
                << std::flush;
    }
    if (o.stop_after_epoch > 0 && epoch >= o.stop_after_epoch && epoch < o.epochs) {
      if (progress) *progress << fmt::format("stopping after epoch {} (--stop-after-epoch); --resume continues\n", epoch);
      break;
    }
  }
  return sum;
}

Result<double> measure_trainer_samples_per_s(Stage stage, const model::ModelConfig& config, int batch, int steps,
                                             uint64_t seed) {
  model::use_one_thread();
  ModelConfig cfg0 = config;
  if (Status st = cfg0.finalize(); !st) return st;
  const ModelConfig* cfg = &cfg0;
  std::vector<criticdrive::TrainSample> samples;
  std::mt19937_64 rng(seed);
  const int n = std::max(batch, 8);
  for (int i = 0; i < n; ++i) {
    auto in = criticdrive::synthetic_frame(seed * 1000 + static_cast<uint64_t>(i));
    criticdrive::TrainSample s;
    s.kind = stage == Stage::Stage1 ? SampleKind::GT : SampleKind::MGS;
    s.route_key = fmt::format("bench/{}", i);
    s.image.width = cfg->image_width, s.image.height = cfg->image_height, s.image.channels = 3;
    s.image.data.resize(static_cast<size_t>(s.image.width * s.image.height * 3));
    for (auto& b : s.image.data) b = static_cast<uint8_t>(rng() & 0xff);
    s.speed = in.ego_speed;
    s.target_points = {Vec2(20, 0), Vec2(50, 0)};
    s.expert = in.expert;
    s.rough = stage == Stage::Stage1 ? in.expert : in.rough;
    s.critique = criticdrive::annotate(in).text;
    samples.push_back(std::move(s));
  }
  criticdrive::MemorySampleSource src(std::move(samples));
  auto e = Engine::create(*cfg, seed);
  if (!e) return e.status();
  TrainOptions o;
  o.stage = stage;
  o.batch = batch;
  Loop loop(std::move(*e), o);
  std::vector<double> t;
  for (int i = 0; i < steps + 2; ++i) {
    std::vector<int64_t> idx;
    for (int k = 0; k < batch; ++k) idx.push_back((i * batch + k) % n);
    auto t0 = std::chrono::steady_clock::now();
    auto l = loop.step(src, idx, 1, i * batch, 1e-4);
    if (!l) return l.status();
    if (i >= 2) t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(t.begin(), t.end());
  return batch / t[t.size() / 2];
}

}  // namespace cvla::train
