#include "coordinator/plan.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/file.h>
#include <unistd.h>

#include <cstring>
#include <ctime>
#include <map>
#include <set>

#include "coordinator/coordinator.h"
#include "core/clock.h"
#include "core/version.h"
#include "protocol/protocol.h"
#include "results/scoring.h"
#include "results/store.h"

namespace cvla {

namespace {


Result<int64_t> add_run(Store& store, const CampaignSpec& spec, int64_t campaign_id, const Variant& v, uint64_t seed) {
  RunInfo r;
  r.campaign_id = campaign_id;
  r.variant = v.name;
  r.variant_config = v.config();
  r.config_hash = v.config_hash();
  r.seed = seed;
  r.suite = spec.suite;
  r.routes = spec.routes;
  auto id = store.add_run(r);
  if (!id) return Status::error("store: " + id.message());
  return *id;
}

// --resume: the stored runs of the campaign must be the spec's; those it lacks are added (the
// earlier coordinator died before recording them). The (run, route) pairs already done go to `done`.
Status match_stored_runs(Store& store, const CampaignSpec& spec, const std::string& db_path,
                         const std::vector<PlannedRun>& runs, Plan* plan, std::set<std::pair<int64_t, int>>* done,
                         int* exit_code) {
  auto stored = store.runs(plan->campaign_id);
  if (!stored) return Status::error("store: " + stored.message());
  std::map<std::pair<std::string, uint64_t>, const RunInfo*> by_key;
  for (const auto& r : *stored) by_key[{r.variant, r.seed}] = &r;
  std::set<int64_t> matched;
  for (const auto& pr : runs) {
    const Variant& v = spec.variants[pr.variant];
    auto it = by_key.find({v.name, pr.seed});
    if (it == by_key.end()) {
      auto id = add_run(store, spec, plan->campaign_id, v, pr.seed);
      if (!id) return id.status();
      plan->run_ids.push_back(*id);
      continue;
    }
    const RunInfo& r = *it->second;
    if (r.config_hash != v.config_hash() || r.routes != spec.routes || r.suite != spec.suite) {
      *exit_code = 2;
      std::string what = r.config_hash != v.config_hash() ? config_difference(r.variant_config, v.config())
                         : r.suite != spec.suite ? fmt::format("suite {} then, {} now", r.suite, spec.suite)
                                                 : std::string("another route list");
      if (what.empty()) what = fmt::format("config hash {} then, {} now", r.config_hash, v.config_hash());
      return Status::error(fmt::format("--resume: run '{}' seed {} of campaign '{}' in {} was planned with "
                                       "another configuration or route list ({}); give the spec another name or use another --db",
                                       v.name, pr.seed, spec.name, db_path, what));
    }
    matched.insert(r.id);
    plan->run_ids.push_back(r.id);
  }
  for (const auto& r : *stored)
    if (!matched.count(r.id)) {
      *exit_code = 2;
      return Status::error(fmt::format("--resume: campaign '{}' in {} has run '{}' seed {} that the spec does "
                                       "not plan; give the spec another name",
                                       spec.name, db_path, r.variant, r.seed));
    }
  auto jobs = store.jobs(plan->campaign_id);
  if (!jobs) return Status::error("store: " + jobs.message());
  for (const auto& j : *jobs)
    if (j.done) done->insert({j.run_id, j.route_index});
  return Status::ok();
}

}  // namespace

Result<int> lock_database(const std::string& db_path) {
  std::string path = db_path + ".lock";
  int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) return Status::error(fmt::format("--db {}: cannot create {}: {}", db_path, path, strerror(errno)));
  if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
    close(fd);
    return Status::error(
        fmt::format("--db {}: another coordinator is using this database (lock {} is held)", db_path, path));
  }
  return fd;
}

Result<Plan> plan_campaign(Store& store, const CampaignSpec& spec, const std::string& db_path, bool resume,
                           int* exit_code, const std::function<void(const std::string&)>& note) {
  *exit_code = 1;
  auto existing = store.find_campaign(spec.name);
  if (!existing) return Status::error("store: " + existing.message());
  auto runs = expand_runs(spec);
  Plan plan;
  std::set<std::pair<int64_t, int>> done;
  if (existing->has_value()) {
    if (!resume) {
      *exit_code = 2;
      return Status::error(fmt::format("campaign '{}' is already in {} (started {}); pass --resume to finish it "
                                       "or give the spec another name",
                                       spec.name, db_path, (*existing)->started));
    }
    plan.campaign_id = (*existing)->id;
    if (Status st = match_stored_runs(store, spec, db_path, runs, &plan, &done, exit_code); !st) return st;
  } else {
    if (resume) note(fmt::format("--resume: campaign '{}' is new in {}; planning it", spec.name, db_path));
    CampaignInfo c;
    c.name = spec.name;
    c.spec_text = spec.text;
    c.code_version = git_version();
    c.host = proto::host_name();
    c.tags = spec.tags;
    c.started = utc_now();
    auto id = store.create_campaign(c);
    if (!id) return Status::error("store: " + id.message());
    plan.campaign_id = *id;
    for (const auto& pr : runs) {
      auto rid = add_run(store, spec, plan.campaign_id, spec.variants[pr.variant], pr.seed);
      if (!rid) return rid.status();
      plan.run_ids.push_back(*rid);
    }
  }
  for (size_t i = 0; i < runs.size(); ++i) {
    const Variant& v = spec.variants[runs[i].variant];
    for (int route : spec.routes) {
      if (done.count({plan.run_ids[i], route})) {
        ++plan.already_done;
        continue;
      }
      PlannedJob pj;
      pj.run_id = plan.run_ids[i];
      pj.variant = v.name;
      pj.job.id = proto::job_id(plan.run_ids[i], route);
      pj.job.kind = spec.kind;
      pj.job.suite = spec.suite;
      pj.job.route = route;
      pj.job.seed = runs[i].seed;
      pj.job.agent = v.agent;
      pj.job.settings = v.settings;
      pj.job.timeout_s = spec.job_timeout_s;
      plan.jobs.push_back(std::move(pj));
    }
  }
  return plan;
}

Result<std::string> campaign_summary(Store& store, int64_t campaign_id) {

  auto runs = store.runs(campaign_id);
  if (!runs) return runs.status();
  std::vector<RunEntry> entries;
  for (const auto& r : *runs) {
    auto e = score_stored_run(store, r.id);
    if (!e) return e.status();
    entries.push_back(std::move(*e));
  }
  auto sums = summarize_variants(entries);
  size_t w = 7;
  for (const auto& v : sums) w = std::max(w, v.variant.size());
  std::string out = "summary (DS: mean over planned routes of score_composed; SR: share of successful routes; mean ± std "
                    "over seeds)\n";
  out += fmt::format("  {:<{}}  seeds  routes  {:<17}  {}\n", "variant", w, "DS mean ± std", "SR mean ± std");
  for (const auto& v : sums) {
    SeedStat ds = v.figure("driving_score"), sr = v.figure("success_rate");
    int routes = 0;
    for (const auto& e : entries)
      if (e.variant == v.variant) routes = e.score.planned;
    std::string ds_s = fmt::format("{:6.2f} ± {:.2f}", ds.mean, ds.std);
    std::string sr_s = fmt::format("{:6.2f} ± {:.2f} %", 100 * sr.mean, 100 * sr.std);
    out += fmt::format("  {:<{}}  {:5d}  {:6d}  {:<17}  {}{}\n", v.variant, w, v.seeds.size(), routes, ds_s, sr_s,
                       v.incomplete_runs ? fmt::format("  ({} incomplete runs)", v.incomplete_runs) : "");
  }
  // Which model a remote variant's policy server served (pinned at planning: agent.server_name).
  for (const auto& v : sums)
    for (const auto& r : *runs) {
      if (r.variant != v.variant || !r.variant_config.is_object()) continue;
      const auto set = r.variant_config.value("settings", nlohmann::json::object());
      if (!set.is_object() || !set.contains("agent.server_name")) continue;
      out += fmt::format("  {} served by {} {} ({})\n", v.variant, set.value("agent.server_name", std::string()),
                         set.value("agent.server_version", std::string()), set.value("agent.url", std::string()));
      break;
    }
  return out;
}

}  // namespace cvla
