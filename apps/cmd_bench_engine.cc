// criticvla bench engine: per-frame latency of the CriticVLA engine on one core (Stage-1 alone and
// with one critic step) on both backends side by side (torch, lean), parameter counts, FLOPs per
// frame against the floor (the measured torch::mm and Eigen GEMM rates, in the same run), and
// training samples/s for each stage.
#include <fmt/format.h>

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <memory>
#include <random>
#include <sstream>
#include <thread>

#include <time.h>

#include "apps/commands.h"
#include "engine/model/engine.h"
#include "engine/model/lean/ops.h"
#include "engine/train/trainer.h"

namespace cvla::app {

namespace {

struct EngineBenchOptions {
  std::string checkpoint;
  std::vector<std::string> config;
  int frames = 200;
  int train_batch = 16, train_steps = 5;
  int expect_beams = 8;  // the expected-refinement case (models whose refinement reads the decisions)
  bool train = true;
  uint64_t seed = 1;
};

std::vector<SensorFrame> synthetic_frames(int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<SensorFrame> out;
  for (int i = 0; i < n; ++i) {
    SensorFrame f;
    f.step = i;
    f.front.width = 256, f.front.height = 128, f.front.channels = 3;  // the sim's camera size
    f.front.data.resize(256 * 128 * 3);
    for (auto& b : f.front.data) b = static_cast<uint8_t>(rng() & 0xff);
    f.speed = static_cast<double>(rng() % 140) / 10.0;
    f.target_points = {Vec2(15.0 + rng() % 30, static_cast<double>(rng() % 21) - 10.0), Vec2(60, 0)};
    out.push_back(std::move(f));
  }
  return out;
}

struct Timing {
  double median = 0, p90 = 0, min = 0;  // wall clock per frame, ms
  double cpu_median = 0;                 // this thread's CPU time per frame, ms
  double critic_median = 0;              // the critic part of the wall time
  double steps = 0, tokens = 0, well_formed = 0;
};

double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec / 1e6;
}

double median_of(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// Wall time and thread CPU time per frame: on a shared machine the wall clock includes the time
// other processes held the core, the thread's CPU time does not (it is the one-core latency).
Result<Timing> time_frames(model::Engine& e, const std::vector<SensorFrame>& frames, int n,
                           const model::EngineSettings& s) {
  std::vector<double> total, cpu, critic;
  Timing t;
  for (int i = 0; i < n + 10; ++i) {
    const SensorFrame& f = frames[static_cast<size_t>(i) % frames.size()];
    double c0 = thread_cpu_ms();
    auto w0 = std::chrono::steady_clock::now();
    auto r = e.infer(f, s);
    double wall = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - w0).count();
    double c1 = thread_cpu_ms();
    if (!r) return r.status();
    if (i < 10) continue;  // warm-up
    total.push_back(wall);
    cpu.push_back(c1 - c0);
    critic.push_back(r->critic_ms);
    t.steps += r->decode_steps, t.tokens += r->text_tokens;
    for (bool w : r->well_formed) t.well_formed += w;
  }
  std::sort(total.begin(), total.end());
  t.median = total[total.size() / 2], t.p90 = total[total.size() * 9 / 10], t.min = total.front();
  t.cpu_median = median_of(cpu);
  t.critic_median = median_of(critic);
  t.steps /= n, t.tokens /= n, t.well_formed /= n;
  return t;
}

void run_engine_bench(const EngineBenchOptions& o) {
  model::ModelConfig cfg;
  for (const auto& kv : o.config) {
    auto eq = kv.find('=');
    if (eq == std::string::npos) return fail(kExitBadInput, "--config '" + kv + "': expected key=value");
    if (auto st = cfg.set(kv.substr(0, eq), kv.substr(eq + 1)); !st) return fail(kExitBadInput, st.message());
  }
  auto made = o.checkpoint.empty() ? model::Engine::create(cfg, o.seed)
                                   : model::Engine::load(o.checkpoint, o.config.empty() ? nullptr : &cfg);
  if (!made) return fail(kExitFailed, made.message());
  model::Engine& e = *made;
  const auto& c = e.config();
  model::use_one_thread();
  auto frames = synthetic_frames(20, o.seed);

  std::ostringstream os;
  char buf[512];
  auto line = [&](const char* fmt, auto... args) {
    std::snprintf(buf, sizeof buf, fmt, args...);
    os << buf << '\n';
  };
  line("engine bench: one thread (torch::set_num_threads(1), OPENBLAS_NUM_THREADS=%s), %s",
       std::getenv("OPENBLAS_NUM_THREADS") ? std::getenv("OPENBLAS_NUM_THREADS") : "unset",
       o.checkpoint.empty() ? "freshly initialised weights" : o.checkpoint.c_str());
  const int s1_tokens = c.visual_tokens() + c.state_tokens() + 1 + c.route_queries + c.speed_queries;
  line("architecture: image %dx%d -> %d visual tokens (%dx%d); d=%d, %d layers x %d heads, ffn %d; "
       "Stage-1 sequence %d tokens; LoRA r=%d alpha=%.0f",
       c.image_height, c.image_width, c.visual_tokens(), c.vis_h(), c.vis_w(), c.d_model, c.n_layers,
       c.n_heads, c.d_ff, s1_tokens, c.lora_rank, c.lora_alpha);
  auto pc = e.parameter_counts();
  line("parameters: %lld total = Stage-1 %lld + critic %lld (of which LoRA %lld)",
       static_cast<long long>(pc.total()), static_cast<long long>(pc.stage1),
       static_cast<long long>(pc.critic), static_cast<long long>(pc.lora));

  struct Case {
    const char* name;
    model::EngineSettings s;
  };
  std::vector<Case> cases;
  model::EngineSettings s;
  s.mode = model::CriticMode::None;
  cases.push_back({"stage1 only", s});
  s = {};
  cases.push_back({"stage1 + critic, 1 step (language, constrained, cache)", s});
  s.kv_cache = false;
  cases.push_back({"stage1 + critic, 1 step, no KV cache", s});
  s = {};
  s.constrained = false;
  cases.push_back({"stage1 + critic, 1 step, free decoding", s});
  s = {};
  s.mode = model::CriticMode::Implicit;
  cases.push_back({"stage1 + implicit critic, 1 step", s});
  std::string expect_name = fmt::format("stage1 + critic, 1 step, expected over {} beams", o.expect_beams);
  if (c.refine_reads == "decisions" && o.expect_beams > 0) {
    s = {};
    s.expect_beams = o.expect_beams;
    cases.push_back({expect_name.c_str(), s});
  }
  double load[3] = {0, 0, 0};
  if (getloadavg(load, 3) < 1) load[0] = -1;
  if (Status st = e.prepare(model::Backend::Lean); !st) return fail(kExitFailed, st.message());
  // Every case's FLOPs need its critique length: the torch run of each case comes first.
  line("latency per frame, ms, median over %d frames after 10 warm-up frames (load average %.2f on %u cores); "
       "cpu = this thread's CPU time, wall = wall clock:",
       o.frames, load[0], std::thread::hardware_concurrency());
  line("  %-52s %9s %9s %9s %9s %7s %9s", "case", "torch cpu", "lean cpu", "torch wall", "lean wall", "speedup",
       "lean crit");
  struct Row {
    double flops = 0, torch_cpu = 0, lean_cpu = -1;
  };
  std::vector<Row> rows;
  double text_tokens = 0;
  for (size_t i = 0; i < cases.size(); ++i) {
    model::EngineSettings ts = cases[i].s, ls = cases[i].s;
    ts.backend = model::Backend::Torch, ls.backend = model::Backend::Lean;
    auto t = time_frames(e, frames, o.frames, ts);
    if (!t) return fail(kExitFailed, t.message());
    const bool lean_runs = ls.expect_beams == 0 || ls.mode != model::CriticMode::Language;
    Result<Timing> l = lean_runs ? time_frames(e, frames, o.frames, ls) : Result<Timing>(Timing{});
    if (!l) return fail(kExitFailed, l.message());
    if (i == 1) text_tokens = t->tokens;
    std::string extra;
    if (cases[i].s.mode != model::CriticMode::None) {
      char b[200];
      std::snprintf(b, sizeof b, "  [%.1f backbone calls, %.1f text tokens, %.0f%% well formed]", t->steps, t->tokens,
                    100.0 * t->well_formed);
      extra = b;
    }
    if (!cases[i].s.kv_cache) extra += " (lean always caches)";
    auto fl = model::estimate_flops(c, static_cast<int>(t->tokens + 0.5));
    Row r;
    r.flops = cases[i].s.mode == model::CriticMode::None       ? fl.stage1
              : cases[i].s.mode == model::CriticMode::Implicit ? fl.stage1 + fl.implicit_critic
                                                               : fl.stage1 + fl.critic;
    r.torch_cpu = t->cpu_median;
    if (lean_runs) {
      r.lean_cpu = l->cpu_median;
      line("  %-52s %9.3f %9.3f %9.3f %9.3f %6.1fx %9.3f%s", cases[i].name, t->cpu_median, l->cpu_median, t->median,
           l->median, t->cpu_median / l->cpu_median, l->critic_median, extra.c_str());
    } else {
      line("  %-52s %9.3f %9s %9.3f %9s %7s %9s%s", cases[i].name, t->cpu_median, "-", t->median, "-", "", "",
           (extra + " (lean: not run, backend=torch)").c_str());
    }
    rows.push_back(r);
  }
  line("  (lean crit = the critic part of lean's wall time, Stage-1 excluded)");
  auto fl = model::estimate_flops(c, static_cast<int>(text_tokens + 0.5));
  double gflops = model::measure_matmul_gflops();
  double eigen_gflops = model::lean::measure_gemm_gflops();
  line("FLOPs per frame (analytic, 2 x multiply-adds): Stage-1 %.2f MFLOP (vision %.2f), critic step "
       "%.2f MFLOP (%d text tokens), implicit critic step %.2f MFLOP",
       fl.stage1 / 1e6, fl.vision / 1e6, fl.critic / 1e6, fl.text_tokens, fl.implicit_critic / 1e6);
  line("floor: torch::mm 6400x128 @ 128x512, one thread: %.1f GFLOP/s; Eigen GEMM (the lean build), same shape: "
       "%.1f GFLOP/s",
       gflops, eigen_gflops);
  line("  %-52s %9s %9s %10s %10s", "case", "MFLOP", "floor ms", "torch/floor", "lean/floor");
  for (size_t i = 0; i < cases.size(); ++i) {
    const double floor_ms = rows[i].flops / gflops / 1e6;  // at the torch::mm rate
    char lean_ratio[32] = "-";
    if (rows[i].lean_cpu >= 0) std::snprintf(lean_ratio, sizeof lean_ratio, "%.1fx", rows[i].lean_cpu / floor_ms);
    line("  %-52s %9.2f %9.3f %9.1fx %10s", cases[i].name, rows[i].flops / 1e6, floor_ms, rows[i].torch_cpu / floor_ms,
         lean_ratio);
  }
  line("  (floor ms = the case's FLOPs at the torch::mm rate; at the Eigen rate it is %.2fx that)", gflops / eigen_gflops);
  if (o.train) {
    for (bool stage2 : {false, true}) {
      auto fresh = model::Engine::create(c, o.seed + 1);  // the probe trains: never the loaded weights
      if (!fresh) return fail(kExitFailed, fresh.message());
      double sps = model::measure_train_samples_per_s(*fresh, stage2, o.train_batch, o.train_steps);
      line("training, %s: %.1f samples/s (batch %d, forward + backward + AdamW, median of %d steps)",
           stage2 ? "Stage-2 (critic weights, teacher-forced critique)" : "Stage-1 (generator weights)", sps,
           o.train_batch, o.train_steps);
    }
    // The trainer's own step (engine/train): batch assembly from samples + augmentation + the above + clip.
    for (auto stage : {train::Stage::Stage1, train::Stage::Stage2}) {
      auto sps = train::measure_trainer_samples_per_s(stage, c, o.train_batch, o.train_steps, o.seed + 2);
      if (!sps) return fail(kExitFailed, sps.message());
      line("trainer step (criticvla train), %s: %.1f samples/s (batch %d: sample -> tensors, augmentation, forward, "
           "backward, clip, AdamW; median of %d steps)",
           train::to_string(stage), *sps, o.train_batch, o.train_steps);
    }
  }
  std::cout << os.str();
}

}  // namespace

void add_bench_scenarios_command(CLI::App& app);  // apps/cmd_bench_scenarios.cc

void add_bench_engine_command(CLI::App& app) {
  add_bench_scenarios_command(app);  // (registered here: main.cc calls this after add_bench_commands)
  auto* bench = app.get_subcommand("bench");
  auto* cmd = bench->add_subcommand("engine", "CriticVLA engine: latency per frame on one core, parameters, FLOPs, "
                                               "training samples/s");
  auto o = std::make_shared<EngineBenchOptions>();
  cmd->add_option("--checkpoint", o->checkpoint, "Checkpoint to time (default: freshly initialised weights)");
  cmd->add_option("--config", o->config, "Architecture override key=value (repeatable), e.g. d_model=96");
  cmd->add_option("--frames", o->frames, "Frames to time per case")->check(CLI::Range(10, 100000));
  cmd->add_option("--train-batch", o->train_batch, "Batch of the training probe")->check(CLI::Range(1, 1024));
  cmd->add_option("--train-steps", o->train_steps, "Timed steps of the training probe")->check(CLI::Range(1, 1000));
  cmd->add_option("--expect-beams", o->expect_beams,
                  "Beams of the expected-refinement case, timed for models with refine_reads = decisions (0: skip)")
      ->check(CLI::Range(0, model::kMaxExpectBeams));
  cmd->add_flag("!--no-train", o->train, "Skip the training probe");
  cmd->add_option("--seed", o->seed, "Seed of the weights and the synthetic frames");
  cmd->callback([o] { run_engine_bench(*o); });
}

}  // namespace cvla::app
