// criticvla bench annotate: annotated trajectories per second on one core, ~10 actors per frame,
// for the critic alone (the four steps, suggestions, text, Q), for the JSON-lines path of
// `criticvla annotate` (parse + annotate + serialise), and EPAS perturbations per second.
#include <fmt/format.h>

#include <chrono>
#include <ctime>
#include <iostream>
#include <memory>
#include <sstream>

#include "apps/commands.h"
#include "engine/criticdrive/annotate_io.h"
#include "engine/criticdrive/perturb.h"
#include "engine/criticdrive/synthetic.h"

namespace cvla::app {

namespace {

struct AnnotateBenchOptions {
  int frames = 2000;
  int actors = 10;
  double seconds = 2.0;
  uint64_t seed = 1;
};

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

double thread_cpu_seconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

struct Rate {
  double per_cpu_second = 0;   // calls per second of this thread's CPU time: "per core"
  double per_wall_second = 0;  // calls per wall-clock second (lower when the machine is shared)
  long calls = 0;
};

// Runs `body(i)` for frames i = 0, 1, ... (cycling) for at least `seconds` of wall time, after a
// warm-up that is not counted.
template <class F>
Rate rate(double seconds, size_t n, F&& body) {
  for (size_t i = 0; i < std::min<size_t>(n, 200); ++i) body(i);
  Rate r;
  auto t0 = Clock::now();
  double c0 = thread_cpu_seconds(), el = 0;
  do {
    for (int k = 0; k < 256; ++k, ++r.calls) body(static_cast<size_t>(r.calls) % n);
    el = seconds_since(t0);
  } while (el < seconds);
  r.per_wall_second = r.calls / el;
  r.per_cpu_second = r.calls / std::max(thread_cpu_seconds() - c0, 1e-9);
  return r;
}

nlohmann::json to_input_json(const criticdrive::CriticInput& in) {
  using nlohmann::json;
  auto pts = [](const auto& a) {
    json j = json::array();
    for (const auto& p : a) j.push_back({p.x(), p.y()});
    return j;
  };
  json actors = json::array();
  for (const auto& a : in.actors) {
    json f = json::array();
    for (const auto& p : a.future) f.push_back({p.p.x(), p.p.y(), p.yaw});
    actors.push_back({{"id", a.id},
                      {"class", criticdrive::to_string(a.cls)},
                      {"length", 2 * a.half_length},
                      {"width", 2 * a.half_width},
                      {"now", {a.now.p.x(), a.now.p.y(), a.now.yaw}},
                      {"future", f}});
  }
  return {{"rough", {{"route", pts(in.rough.route)}, {"speed", pts(in.rough.speed)}}},
          {"expert", {{"route", pts(in.expert.route)}, {"speed", pts(in.expert.speed)}}},
          {"ego",
           {{"speed", in.ego_speed},
            {"length", 2 * in.ego_half_length},
            {"width", 2 * in.ego_half_width},
            {"wheelbase", in.wheelbase},
            {"speed_limit", in.speed_limit}}},
          {"actors", actors},
          {"traffic_light", criticdrive::to_string(in.traffic_light)},
          {"stop_sign", in.stop_sign},
          {"weather",
           {{"rain", in.weather.precipitation}, {"fog", in.weather.fog_density}, {"night", false},
            {"wetness", in.weather.wetness}}}};
}

}  // namespace

void add_bench_annotate_command(CLI::App& bench) {
  auto* cmd = bench.add_subcommand(
      "annotate", "CriticDrive critic: annotated trajectories per second on one core (~10 actors per frame)");
  auto o = std::make_shared<AnnotateBenchOptions>();
  cmd->add_option("--frames", o->frames, "Distinct synthetic frames cycled through")->check(CLI::Range(1, 1000000));
  cmd->add_option("--actors", o->actors, "Actors per frame")->check(CLI::Range(0, 1000));
  cmd->add_option("--seconds", o->seconds, "Seconds per measurement")->check(CLI::Range(0.1, 600.0));
  cmd->add_option("--seed", o->seed, "Seed of the synthetic frames");
  cmd->callback([o] {
    using namespace criticdrive;
    std::vector<CriticInput> frames;
    frames.reserve(o->frames);
    for (int i = 0; i < o->frames; ++i) frames.push_back(synthetic_frame(o->seed * 1000003ULL + i, o->actors));
    // 1. The critic alone: what the dataset builder calls per trajectory.
    Critique c;
    long risks[kRiskCount] = {}, box_tests = 0, pairs = 0, counted = 0;
    double sink = 0;  // keeps the timed loop's results alive
    Rate critic = rate(o->seconds, frames.size(), [&](size_t i) {
      annotate(frames[i], &c);
      sink += c.q;
    });
    // The statistics from one more pass, outside the timed loop.
    for (size_t i = 0; i < frames.size(); ++i) {
      annotate(frames[i], &c);
      ++counted;
      for (int r = 0; r < kRiskCount; ++r) risks[r] += c.risks[r];
      box_tests += c.col.box_tests;
      pairs += c.col.pairs;
    }
    // 2. The JSON-lines path of `criticvla annotate`, in memory.
    std::vector<std::string> lines;
    for (size_t i = 0; i < std::min<size_t>(frames.size(), 500); ++i) lines.push_back(to_input_json(frames[i]).dump());
    size_t out_bytes = 0;
    Rate json_rate = rate(std::min(o->seconds, 1.0), lines.size(), [&](size_t i) {
      auto p = parse_annotate_line(lines[i]);
      if (!p) throw std::runtime_error(p.message());
      annotate(p->input, &c);
      out_bytes = annotation_to_json(*p, c).dump().size();
    });
    // 3. EPAS: perturbations (sampled and re-tracked, not annotated) per second.
    std::vector<AdjacentZone> zones = {{ZoneKind::SameDirectionLane, 3.5, 3.5, "l"},
                                       {ZoneKind::OppositeLane, 7.0, 3.5, "o"},
                                       {ZoneKind::ParkingLane, -3.0, 2.5, "p"},
                                       {ZoneKind::Sidewalk, -5.5, 2.0, "s"}};
    long made = 0, frames_done = 0;
    Rate epas = rate(std::min(o->seconds, 1.0), frames.size(), [&](size_t i) {
      made += static_cast<long>(sample_perturbations(frames[i], zones, i).size());
      ++frames_done;
    });
    double per_frame = frames_done ? static_cast<double>(made) / frames_done : 0.0;
    std::cout << fmt::format("criticdrive annotate benchmark: {} synthetic frames, {} actors each, one thread\n",
                             frames.size(), o->actors);
    std::cout << fmt::format("  critic (4 steps + suggestions + text + Q): {:.0f} annotated trajectories/s per core "
                             "({:.2f} us of CPU each; {:.0f}/s wall clock, {} annotations)\n",
                             critic.per_cpu_second, 1e6 / critic.per_cpu_second, critic.per_wall_second,
                             critic.calls);
    std::cout << fmt::format("    box pairs per trajectory {:.1f}, past the bounding circles {:.2f}\n",
                             static_cast<double>(pairs) / counted, static_cast<double>(box_tests) / counted);
    std::cout << "    risk shares:";
    for (int r = 0; r < kRiskCount; ++r)
      std::cout << fmt::format(" {} {:.1f} %", risk_name(r), 100.0 * risks[r] / counted);
    std::cout << "\n";
    std::cout << fmt::format("  JSON lines (parse + annotate + serialise, ~{} bytes out): {:.0f} lines/s per core "
                             "({:.0f}/s wall clock)\n",
                             out_bytes, json_rate.per_cpu_second, json_rate.per_wall_second);
    std::cout << fmt::format("  EPAS (sample + re-track, {:.1f} per frame): {:.0f} perturbations/s per core "
                             "({:.0f}/s wall clock)\n",
                             per_frame, epas.per_cpu_second * per_frame, epas.per_wall_second * per_frame);
    if (sink < 0) std::cout << "";
    std::cout << fmt::format("  target >= 100000 annotated trajectories/s per core: {}\n",
                             critic.per_cpu_second >= 100000 ? "met" : "NOT met");
  });
}

}  // namespace cvla::app
