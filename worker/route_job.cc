#include "worker/route_job.h"

#include <fmt/format.h>

#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "core/hash.h"
#include "engine/agents.h"
#include "engine/dataset/collector.h"
#include "scenarios/suite.h"
#include "worker/world_settings.h"

namespace cvla {

namespace {

// OpenCV INTER_AREA, as the model's own area resize (engine/model/vla.cc) for integer factors.
void area_resize(const Image& in, int height, int width, Image* out) {
  out->width = width;
  out->height = height;
  out->channels = 3;
  out->data.assign(static_cast<size_t>(width) * height * 3, 0);
  if (in.width == width && in.height == height && in.channels == 3) {
    out->data = in.data;
    return;
  }
  cv::Mat src(in.height, in.width, CV_8UC(in.channels), const_cast<uint8_t*>(in.data.data()));
  cv::Mat bgr = src;
  if (in.channels == 4) cv::cvtColor(src, bgr, cv::COLOR_BGRA2BGR);
  if (in.channels == 1) cv::cvtColor(src, bgr, cv::COLOR_GRAY2BGR);
  cv::Mat dst(height, width, CV_8UC3, out->data.data());
  cv::resize(bgr, dst, cv::Size(width, height), 0, 0, cv::INTER_AREA);
}

// The variant part of a shard's name: a short hash of the job's own settings other than
// sim.collect.* ("" when there are none), so variants of one route and seed never share a file.
// The driver (sim.collect.driver*) counts: its drive is another variant of the route.
std::string variant_hash(const std::map<std::string, std::string>& settings) {
  std::string canon;
  for (const auto& [k, v] : settings)
    if (!dataset::is_collect_key(k) || dataset::is_driver_key(k)) canon += k + "=" + v + "\n";
  return canon.empty() ? std::string() : hex64(fnv1a64(canon)).substr(0, 8);
}

}  // namespace

RouteRecord job_record(const proto::Job& job) {
  RouteRecord r;
  r.suite = job.suite;
  r.route_index = job.route;
  r.seed = job.seed;
  r.agent = job.agent;
  r.attempt = job.attempt;
  return r;
}

Result<RouteRecord> run_route_job(const RouteJob& job,
                                  const std::function<void(const World&, const SensorFrame&, const AgentOutput*)>& on_tick) {
  auto def = make_route(job.suite, job.route, job.seed);
  if (!def) return def.status();
  auto agent = make_agent(job.agent);
  if (!agent) return agent.status();
  RunOptions opt;
  opt.seed = job.seed;
  opt.agent = job.agent;
  opt.settings = def->default_settings;
  for (const auto& [k, v] : job.settings) opt.settings[k] = v;
  if (Status st = apply_world_settings(opt.settings, &opt); !st) return st;
  opt.attempt = job.attempt;
  opt.cache_dir = job.cache_dir.empty() ? default_cache_dir() : job.cache_dir;
  opt.on_tick = on_tick;
  // Collection (sim.collect.*): the expert wrapped so it keeps its frames, one shard per job.
  auto collect = dataset::parse_collect_settings(opt.settings);
  if (!collect) return collect.status();
  std::unique_ptr<dataset::CollectingAgent> collector;
  if (*collect) {
    if (job.agent != "expert")
      return Status::error(fmt::format("sim.collect.dir: collection needs the privileged expert agent, not '{}'",
                                       job.agent));
    if (!opt.render_camera) return Status::error("sim.collect.dir: collection needs the front camera (sim.camera=on)");
    if ((**collect).every % std::max(1, (*agent)->tick_interval()) != 0)
      return Status::error(fmt::format("sim.collect.every: {} is not a multiple of the agent's {} ticks per step",
                                       (**collect).every, (*agent)->tick_interval()));
    std::unique_ptr<Agent> driver;
    if (!(**collect).driver.empty()) {
      auto d = make_agent((**collect).driver);
      if (!d) return Status::error("sim.collect.driver: " + d.message());
      if ((*d)->tick_interval() != (*agent)->tick_interval())
        return Status::error(fmt::format("sim.collect.driver: {} steps every {} ticks, the expert every {}",
                                         (**collect).driver, (*d)->tick_interval(), (*agent)->tick_interval()));
      driver = std::move(*d);
    }
    std::error_code ec;
    std::filesystem::create_directories((**collect).dir, ec);
    if (ec) return Status::error(fmt::format("sim.collect.dir: {}: {}", (**collect).dir, ec.message()));
    dataset::ShardInfo info;
    info.suite = job.suite;
    info.route = job.route;
    info.seed = job.seed;
    info.variant = variant_hash(job.settings);
    info.route_key = dataset::route_key(job.suite, job.route, job.seed, info.variant);
    info.scenario_type = def->meta.scenario_type;
    info.scenario_name = def->meta.scenario_name;
    info.town = def->meta.town;
    info.weather_id = def->meta.weather_id;
    info.agent = (**collect).driver.empty() ? job.agent : (**collect).driver;  // who drove; labels: the expert
    info.settings = nlohmann::json(job.settings).dump();
    collector = std::make_unique<dataset::CollectingAgent>(std::move(*agent), **collect, std::move(info), area_resize,
                                                           std::move(driver));
  }
  std::unique_ptr<ScenarioHooks> hooks = def->make_hooks ? def->make_hooks() : nullptr;
  Agent& driver = collector ? static_cast<Agent&>(*collector) : **agent;
  RouteRecord rec = run_route(def->setup, def->meta, driver, hooks.get(), opt);
  if (collector) {
    std::string path = collector->shard_path();
    dataset::Shard shard = collector->finish(rec.ticks, rec.status());
    rec.agent_stats["collect_frames"] = shard.frames.size();
    rec.agent_stats["collect_perturbations"] = shard.info.perturbations;
    rec.agent_stats["collect_file"] = path;
    Status st = dataset::write_shard(path, shard);
    if (!st) {
      // The route ran but its data is lost: a failure the campaign retries.
      rec.end = RouteEnd::SimulationCrashed;
      rec.agent_stats["error"] = "collect: " + st.message();
    }
  }
  return rec;
}

}  // namespace cvla
