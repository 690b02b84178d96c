// criticvla campaign run|plan|slurm|k8s: campaigns from a TOML spec (coordinator/spec.h).
//   run    plans the campaign into the store and shards it over local and/or remote workers
//          (coordinator/coordinator.h), then prints the per-variant summary.
//   plan   prints the expansion (variants, settings, runs, jobs) without running anything.
//   slurm  prints a job-array script, k8s a Deployment manifest, that start remote workers.
// This file wires the simulator-side pieces the coordinator does not link: the suite and agent
// catalog, the record check and the "Failed - Simulation crashed" record.
#include <fmt/format.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <sstream>
#include <thread>
#include <unistd.h>

#include "apps/commands.h"
#include "coordinator/coordinator.h"
#include "coordinator/launchers.h"
#include "coordinator/spec.h"
#include "core/version.h"
#include "engine/agents.h"
#include "engine/model/model_agent.h"
#include "engine/remote/remote_agent.h"
#include "scenarios/suite.h"
#include "sim/route_record.h"
#include "worker/job_exec.h"
#include "worker/route_job.h"
#include "worker/world_settings.h"

namespace cvla::app {
namespace fs = std::filesystem;

namespace {

Catalog catalog() {
  Catalog c;
  for (const auto& s : list_suites()) c.suites[s.name] = s.size;
  c.agents = agent_names();
  // Every variant's settings checked against the agent's and the world's declarations at plan time,
  // never first on a worker.
  c.check = [](const std::string& agent, std::map<std::string, std::string>* settings,
               std::map<std::string, std::string>* resolved, std::string* bad_key) -> Status {
    auto r = check_settings(agent, *settings, bad_key);
    if (!r) return r.status();
    *settings = r->given;
    *resolved = r->resolved;
    return Status::ok();
  };
  // A model variant's config names its weights' digest, not only their path; a remote variant's
  // names the served model's metadata digest, not only its URL.
  c.pin = [](const std::string& agent, std::map<std::string, std::string>* settings) {
    if (Status st = model::pin_model(agent, settings); !st) return st;
    return remote::pin_remote(agent, settings);
  };
  c.departures = model::setting_departures;
  return c;
}

nlohmann::json failed_record(const proto::Job& job, int attempts, const std::string& why) {
  RouteRecord r = job_record(job);
  std::map<std::string, std::string> settings;
  if (auto def = make_route(job.suite, job.route, job.seed)) {
    r.scenario_type = def->meta.scenario_type;
    r.scenario_name = def->meta.scenario_name;
    r.town = def->meta.town;
    r.weather_id = def->meta.weather_id;
    settings = def->default_settings;
  }
  for (const auto& [k, v] : without_fault_hooks(job.settings)) settings[k] = v;
  r.config_hash = config_hash(job.agent, settings);
  r.attempt = attempts;
  r.end = RouteEnd::SimulationCrashed;
  r.code_version = git_version();
  r.wall_time = wall_time_now();
  r.agent_stats["error"] = why;
  return nlohmann::json::parse(to_json(r).dump());
}

Status check_record(const proto::Job& job, const nlohmann::json& j) {
  auto r = record_from_json(j);
  if (!r) return r.status();
  if (r->suite != job.suite || r->route_index != job.route || r->seed != job.seed)
    return Status::error(fmt::format("record is {} route {} seed {}, not the job's {} route {} seed {}", r->suite,
                                     r->route_index, r->seed, job.suite, job.route, job.seed));
  return Status::ok();
}

std::string self_exe() {
  std::error_code ec;
  auto p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("criticvla") : p.string();
}

// One campaign of the orchestration benchmark in a fresh temporary store, quiet; its outcome.
CampaignOutcome bench_campaign(const std::string& toml, int workers, const std::string& dir, const std::string& tag) {
  CampaignOutcome bad;
  bad.exit_code = 2;
  auto spec = parse_campaign(toml, "<bench " + tag + ">", catalog());
  if (!spec) {
    bad.message = spec.message();
    return bad;
  }
  CoordinatorOptions o;
  o.db_path = dir + "/" + tag + ".db";
  o.local_workers = workers;
  o.worker_exe = self_exe();
  o.quiet = true;
  o.sync_full = false;
  std::ostringstream sink;
  o.out = &sink;
  CampaignHooks hooks;
  hooks.failed_record = failed_record;
  hooks.check_record = check_record;
  auto oc = run_campaign(*spec, o, hooks);
  if (oc.exit_code != 0 && oc.message.empty()) oc.message = sink.str();
  return oc;
}

}  // namespace

void add_campaign_commands(CLI::App& app) {
  auto* campaign = app.add_subcommand("campaign", "Campaigns: suites x seeds x variants on worker processes");
  campaign->require_subcommand(1);

  // --- run ---
  auto* run = campaign->add_subcommand("run", "Plan a campaign into the store and run it on workers");
  struct RunOpts {
    std::string spec, db, worker_log, curve_secret, curve_allowed;
    int workers = -1;
    std::vector<std::string> binds;
    bool resume = false, quiet = false;
    std::string progress = "auto", sync = "full";
    int prefetch = 0;
  };
  auto ro = std::make_shared<RunOpts>();
  run->add_option("spec", ro->spec, "Campaign spec (TOML)")->required();
  run->add_option("--db", ro->db, "Results store (SQLite file; created when missing)")->required();
  run->add_option("--workers", ro->workers, "Local worker processes (default: one per core; 0: remote only)")
      ->check(CLI::Range(0, 1024));
  run->add_option("--bind", ro->binds, "Also listen here for remote workers, e.g. tcp://*:5555");
  run->add_flag("--resume", ro->resume, "Finish a campaign of the same name in --db: run only jobs without a result");
  run->add_option("--curve-secret", ro->curve_secret, "CURVE: the coordinator's secret key file (criticvla keys)");
  run->add_option("--curve-allowed", ro->curve_allowed, "CURVE: folder of the allowed workers' *.pub keys");
  run->add_option("--worker-log", ro->worker_log, "Local workers' log (default: <db>.workers.log)");
  run->add_flag("--quiet", ro->quiet, "No line per job; only problems and the summary (= --progress quiet)");
  run->add_option("--progress", ro->progress,
                  "bar: a live bar (done, failed, running, DS, SR, ETA); lines: a line per job; quiet; "
                  "auto (default): bar on a terminal, lines otherwise")
      ->check(CLI::IsMember({"auto", "bar", "lines", "quiet"}));
  run->add_option("--sync", ro->sync,
                  "full (default): a stored result survives power loss (fsync per commit); normal: it survives "
                  "any process crash")
      ->check(CLI::IsMember({"full", "normal"}));
  run->add_option("--prefetch", ro->prefetch,
                  "Jobs a worker may hold at once, running + queued, up to what it announces (worker --slots); "
                  "0 (default): auto, more only while its jobs are short")
      ->check(CLI::Range(0, proto::kMaxSlots));
  run->callback([ro] {
    auto spec = load_campaign(ro->spec, catalog());
    if (!spec) return fail(kExitBadInput, spec.message());
    CoordinatorOptions o;
    o.db_path = ro->db;
    o.binds = ro->binds;
    o.local_workers = ro->workers >= 0 ? ro->workers : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    o.worker_exe = self_exe();
    o.worker_log = ro->worker_log;
    o.resume = ro->resume;
    o.curve_secret_file = ro->curve_secret;
    o.curve_allowed_dir = ro->curve_allowed;
    o.quiet = ro->quiet || ro->progress == "quiet";
    o.sync_full = ro->sync == "full";
    o.prefetch = ro->prefetch;
    o.bar = !o.quiet && (ro->progress == "bar" || (ro->progress == "auto" && isatty(STDOUT_FILENO)));
    if (fs::path(o.db_path).has_parent_path()) {
      std::error_code ec;
      fs::create_directories(fs::path(o.db_path).parent_path(), ec);
    }
    CampaignHooks hooks;
    hooks.failed_record = failed_record;
    hooks.check_record = check_record;
    auto oc = run_campaign(*spec, o, hooks);
    if (oc.exit_code != 0) {
      std::cout << std::flush;
      return fail(oc.exit_code, oc.message);
    }
  });

  // --- plan ---
  auto* plan = campaign->add_subcommand("plan", "Print a campaign's variants, runs and jobs without running them");
  struct PlanOpts {
    std::string spec;
    bool json = false;
  };
  auto po = std::make_shared<PlanOpts>();
  plan->add_option("spec", po->spec, "Campaign spec (TOML)")->required();
  plan->add_flag("--json", po->json, "JSON: {name, suite, routes, seeds, runs, jobs, variants: [{name, agent, "
                                     "config_hash, settings, resolved}]}");
  plan->callback([po] {
    auto spec = load_campaign(po->spec, catalog());
    if (!spec) return fail(kExitBadInput, spec.message());
    if (po->json) {
      nlohmann::json j = {{"name", spec->name},   {"suite", spec->suite},
                          {"routes", spec->routes}, {"seeds", spec->seeds},
                          {"runs", spec->variants.size() * spec->seeds.size()}, {"jobs", planned_jobs(*spec)}};
      j["variants"] = nlohmann::json::array();
      for (const auto& v : spec->variants)
        j["variants"].push_back({{"name", v.name}, {"agent", v.agent}, {"config_hash", v.config_hash()},
                                 {"settings", v.settings}, {"resolved", v.resolved}, {"departures", v.departures}});
      std::cout << j.dump(2) << "\n";
      return;
    }
    std::cout << fmt::format("campaign {}: suite {} ({} routes), {} seeds, {} variants, {} runs, {} jobs, retries {}, "
                             "job_timeout_s {}\n",
                             spec->name, spec->suite, spec->routes.size(), spec->seeds.size(), spec->variants.size(),
                             spec->variants.size() * spec->seeds.size(), planned_jobs(*spec), spec->retries,
                             spec->job_timeout_s);
    for (const auto& v : spec->variants) {
      std::string settings;
      for (const auto& [k, val] : v.settings) settings += fmt::format(" {}={}", k, val);
      std::string departs;
      for (const auto& d : v.departures) departs += (departs.empty() ? "" : ", ") + d;
      std::cout << fmt::format("variant {}: agent {} config {}{}{}\n", v.name, v.agent, v.config_hash(),
                               settings.empty() ? "" : " settings" + settings,
                               departs.empty() ? "" : " [departs from the paper: " + departs + "]");
    }
  });

  // --- slurm / k8s ---
  struct LaunchOpts {
    std::string spec;
    LauncherOptions l;
  };
  auto add_launch = [&](const char* name, const char* help, bool slurm) {
    auto* c = campaign->add_subcommand(name, help);
    auto lo = std::make_shared<LaunchOpts>();
    c->add_option("spec", lo->spec, "Campaign spec (TOML)")->required();
    c->add_option("--connect", lo->l.connect, "The coordinator's endpoint as workers see it, e.g. tcp://head:5555")
        ->required();
    c->add_option("--workers", lo->l.workers, "Workers to start (default: min(jobs, 32))")->check(CLI::Range(1, 100000));
    if (slurm) lo->l.exe = self_exe();  // a node finds the same binary (and its shipped model) by this path
    c->add_option("--exe", lo->l.exe,
                  slurm ? "criticvla on the nodes (default: this binary's absolute path)" : "criticvla in the image");
    c->add_option("--idle-exit", lo->l.idle_exit_s, "A worker exits after this many seconds without a coordinator");
    if (slurm) {
      c->add_option("--curve-secret", lo->l.curve_secret, "CURVE: the worker secret key file on the nodes");
      c->add_option("--curve-server", lo->l.curve_server, "CURVE: the coordinator's public key file on the nodes");
      c->add_option("--partition", lo->l.partition, "Slurm partition");
      c->add_option("--time", lo->l.time_limit,
                    "Slurm time limit per array task (default: ceil(jobs / workers) x job_timeout_s + 10 min)");
      c->add_option("--mem", lo->l.mem, "Slurm memory per array task");
      c->add_option("--max-running", lo->l.max_running, "At most this many array tasks at once (--array=0-N%M)")
          ->check(CLI::Range(1, 100000));
      c->add_option("--chdir", lo->l.workdir,
                    "The tasks' working folder, where relative paths in the spec's settings resolve (default: this one)");
      c->add_option("--log-dir", lo->l.log_dir, "One log per array task here (default: the --chdir folder)");
    } else {
      c->add_option("--image", lo->l.image, "Container image with criticvla");
      c->add_option("--namespace", lo->l.k8s_namespace, "Kubernetes namespace");
      c->add_option("--curve-secret-name", lo->l.curve_k8s_secret,
                    "CURVE: Kubernetes Secret with worker.secret and coordinator.pub");
    }
    c->callback([lo, slurm] {
      auto spec = load_campaign(lo->spec, catalog());
      if (!spec) return fail(kExitBadInput, spec.message());
      if (lo->l.connect.rfind("tcp://", 0) != 0)
        return fail(kExitBadInput, "--connect " + lo->l.connect + ": remote workers need a tcp:// endpoint");
      if (slurm && lo->l.curve_secret.empty() != lo->l.curve_server.empty())
        return fail(kExitBadInput, "--curve-secret and --curve-server go together");
      if (!slurm) {
        std::cout << k8s_manifest(*spec, lo->l);
        return;
      }
      // Absolute paths: a task starts in --chdir on some node, not where this command ran.
      LauncherOptions l = lo->l;
      std::error_code ec;
      auto absolute = [&](const std::string& p) { return p.empty() ? p : fs::absolute(p, ec).lexically_normal().string(); };
      if (l.exe.find('/') != std::string::npos) l.exe = absolute(l.exe);
      l.workdir = absolute(l.workdir.empty() ? fs::current_path(ec).string() : l.workdir);
      l.log_dir = absolute(l.log_dir);
      if (const char* h = std::getenv("SUMO_HOME"); h && *h) l.sumo_home = absolute(h);
      if (const char* m = std::getenv("CRITICVLA_MODEL"); m && *m) l.model = absolute(m);
      for (const std::string* p : {&l.workdir, &l.log_dir})
        if (p->find_first_of(" \t\n'\"") != std::string::npos)
          return fail(kExitBadInput, (p == &l.workdir ? "--chdir " : "--log-dir ") + *p +
                                         ": sbatch directives take no spaces or quotes");
      std::cout << slurm_script(*spec, l);
    });
  };
  add_launch("slurm", "Print a Slurm job-array script that starts workers for this campaign", true);
  add_launch("k8s", "Print a Kubernetes Deployment manifest that starts workers for this campaign", false);

  // --- bench orchestration ---
  {  // add_bench_commands ran first (main.cc)
    auto* bench = app.get_subcommand("bench");
    struct BenchOpts {
      int jobs = 20000, workers = 2, real_routes = 16;
      bool json = false;
    };
    auto bo = std::make_shared<BenchOpts>();
    auto* b = bench->add_subcommand(
        "orchestration", "Jobs/s dispatched with no-op jobs, and the speed-up of a real route campaign on N workers over 1");
    b->add_option("--jobs", bo->jobs, "No-op jobs to dispatch")->check(CLI::Range(100, 1000000));
    b->add_option("--workers", bo->workers, "Local workers for both measurements")->check(CLI::Range(2, 64));
    b->add_option("--real-routes", bo->real_routes,
                  "b2d220 routes 0..N-1 driven by the expert in the real campaign (default 16; 0: skip it)")
        ->check(CLI::Range(0, 220));
    b->add_flag("--json", bo->json, "One JSON object");
    b->callback([bo] {
      std::string dir = (fs::temp_directory_path() / fmt::format("criticvla-bench-orch-{}", getpid())).string();
      fs::create_directories(dir);
      struct Cleanup {
        std::string d;
        ~Cleanup() {
          std::error_code ec;
          fs::remove_all(d, ec);
        }
      } cleanup{dir};
      // No-op jobs: 26 smoke routes x as many seeds as needed.
      int seeds = (bo->jobs + 25) / 26;
      auto noop = bench_campaign(fmt::format("name = \"bench_noop\"\nsuite = \"smoke\"\nseeds = {}\nagent = \"cruise\"\n"
                                             "kind = \"noop\"\n", seeds),
                                 bo->workers, dir, "noop");
      if (noop.exit_code != 0) return fail(kExitFailed, "bench orchestration: no-op campaign: " + noop.message);
      double noop_rate = noop.stored / std::max(noop.loop_s, 1e-9);
      // The same without the workers' process start (loading the binary), which a long campaign
      // pays once: the rate of dispatching itself.
      double running_s = noop.loop_s - noop.start_s;
      double running_rate = noop.stored / std::max(running_s, 1e-9);
      nlohmann::ordered_json j;
      j["noop"] = {{"jobs", noop.stored},          {"workers", bo->workers},
                   {"seconds", noop.loop_s},       {"jobs_per_s", noop_rate},
                   {"start_s", noop.start_s},      {"jobs_per_s_after_start", running_rate},
                   {"target_jobs_per_s", 5000}};
      if (bo->real_routes > 0) {
        std::string routes;
        for (int i = 0; i < bo->real_routes; ++i) routes += (i ? ", " : "") + std::to_string(i);
        std::string toml = "name = \"bench_real\"\nsuite = \"b2d220\"\nroutes = [" + routes +
                           "]\nseeds = [0]\nagent = \"expert\"\n";
        auto one = bench_campaign(toml, 1, dir, "real1");
        if (one.exit_code != 0) return fail(kExitFailed, "bench orchestration: real campaign on 1 worker: " + one.message);
        auto many = bench_campaign(toml, bo->workers, dir, "realN");
        if (many.exit_code != 0) return fail(kExitFailed, "bench orchestration: real campaign: " + many.message);
        j["real"] = {{"jobs", one.stored},
                     {"seconds_1_worker", one.loop_s},
                     {"seconds_n_workers", many.loop_s},
                     {"workers", bo->workers},
                     {"speedup", one.loop_s / std::max(many.loop_s, 1e-9)},
                     {"target_speedup", 1.8}};
      }
      if (bo->json) {
        std::cout << j.dump() << "\n";
        return;
      }
      std::cout << fmt::format("no-op jobs: {} jobs on {} workers in {:.2f} s = {:.0f} jobs/s (target >= 5000); "
                               "without the {:.2f} s until the first job was sent (workers starting): {:.0f} jobs/s\n",
                               noop.stored, bo->workers, noop.loop_s, noop_rate, noop.start_s, running_rate);
      if (j.contains("real"))
        std::cout << fmt::format("real campaign ({} b2d220 routes, expert): 1 worker {:.2f} s, {} workers {:.2f} s, "
                                 "speed-up {:.2f}x (target >= 1.8x)\n",
                                 j["real"]["jobs"].get<int>(), j["real"]["seconds_1_worker"].get<double>(), bo->workers,
                                 j["real"]["seconds_n_workers"].get<double>(), j["real"]["speedup"].get<double>());
    });
  }
}

}  // namespace cvla::app
