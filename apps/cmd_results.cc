// criticvla results / export b2d / import b2d: the results store from the command line.
//
//   criticvla results --db F [--campaign C] [--run R] [--json] [--summary]
//     Lists stored route results. --json prints a stable JSON array, one object per result
//     (ordered by campaign, run, route): campaign, campaign_name, run, variant, seed, suite,
//     source, route_index, route_id, scenario_type, status, score_route, score_penalty,
//     score_composed, success, efficiency (null when none), comfort (null when none),
//     num_infractions, infractions {12 Bench2Drive keys: count}, attempt.
//     Without --json: a table, then per run DS / SR over the suite divisor (missing routes 0)
//     with the stored records' mean beside, Efficiency / Comfortness / abilities (incomplete runs
//     flagged with their missing routes) and per variant mean ± std over seeds.
//     --summary --json prints {"runs": [one run_summary_json() object per run (results/
//     scoring.h): ds, sr, ds_stored, sr_stored, routes_stored, routes_missing, efficiency,
//     comfort, abilities, source, ...], "variants": [...]} instead of the rows.
//   criticvla export b2d --db F --run R [--out FILE] [--layout checkpoint|merged] [--no-extras]
//                        [--metric-dir DIR]
//     Bench2Drive's per-run checkpoint JSON (default; what merge_route_json.py reads) or its
//     merged.json (results/b2d_io.h). --metric-dir also writes DIR/<save_name>/metric_info.json
//     for every route (results/b2d_metric.h) by driving the route again with the run's agent,
//     settings and seed (a route's drive is deterministic; the motion is not stored): the drive
//     must give the stored record's status, scores and comfort, else nothing more is written and
//     the command fails naming the route. Imported runs have no drive to repeat.
//   criticvla import b2d FILE --db F [--campaign NAME] [--variant V] [--seed K]
//                        [--junction-completion J.json] [--suite-size N]
//     Loads a merged or checkpoint file as a new run (the database is created if missing) and
//     prints its figures as the report shows them.
// Read commands open the database ReadOnly (never modified). Every bad input — a missing,
// corrupt or newer-schema database, an unknown campaign or run, an unreadable or invalid file —
// is one line on stderr "criticvla: <reason>" and exit code 2.
#include <fmt/format.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "apps/commands.h"
#include "results/b2d_io.h"
#include "results/b2d_metric.h"
#include "results/scoring.h"
#include "results/store.h"
#include "sim/motion_sample.h"
#include "worker/route_job.h"

namespace cvla::app {

namespace {

using oj = nlohmann::ordered_json;

struct Selection {
  std::vector<CampaignInfo> campaigns;
  std::vector<std::vector<RunInfo>> runs;  // per campaign
};

// Resolves --campaign (an id, else a name) and --run into the campaigns and runs to show.
Result<Selection> select(Store& store, const std::string& campaign, int64_t run_id) {
  Selection sel;
  std::optional<CampaignInfo> only;
  if (!campaign.empty()) {
    char* end = nullptr;
    long long id = std::strtoll(campaign.c_str(), &end, 10);
    if (*end == 0 && end != campaign.c_str()) {
      auto c = store.campaign(id);
      if (c) only = *c;
    }
    if (!only) {
      auto c = store.find_campaign(campaign);
      if (!c) return c.status();
      if (!*c) return Status::error("unknown campaign '" + campaign + "'");
      only = **c;
    }
  }
  if (run_id > 0) {
    auto r = store.run(run_id);
    if (!r) return Status::error(fmt::format("unknown run {}", run_id));
    if (only && r->campaign_id != only->id)
      return Status::error(
          fmt::format("run {} is not in campaign '{}' (id {})", run_id, only->name, only->id));
    auto c = store.campaign(r->campaign_id);
    if (!c) return c.status();
    sel.campaigns.push_back(*c);
    sel.runs.push_back({*r});
    return sel;
  }
  if (only) {
    sel.campaigns.push_back(*only);
  } else {
    auto cs = store.campaigns();
    if (!cs) return cs.status();
    sel.campaigns = *cs;
  }
  for (const auto& c : sel.campaigns) {
    auto rs = store.runs(c.id);
    if (!rs) return rs.status();
    sel.runs.push_back(*rs);
  }
  return sel;
}

oj num_or_null(double v) {
  return v < 0 || std::isnan(v) ? oj(nullptr) : oj(v);
}

std::string fmt_opt(double v, const char* spec) {
  if (std::isnan(v) || v < 0) return "-";
  return fmt::format(fmt::runtime(spec), v);
}

// "veh=1 red=2" for the non-empty lists (min-speed entries left out).
std::string infraction_summary(const RouteFigures& f) {
  static const char* abbrev[] = {"layout", "ped", "veh",     "red", "stop",    "lanes",
                                 "minspd", "ev",  "timeout", "dev", "blocked", "rtimeout"};
  std::string s;
  for (int k = 0; k < kB2dInfractionKinds; ++k)
    if (k != kMinSpeedInfractions && f.counts[k] > 0)
      s += fmt::format("{}{}={}", s.empty() ? "" : " ", abbrev[k], f.counts[k]);
  return s.empty() ? "-" : s;
}

std::string ability_line(const RunScore& s) {
  std::string out;
  for (Ability a : kAllAbilities) {
    const AbilityScore& x = s.abilities[static_cast<int>(a)];
    out += fmt::format("{}={} ", ability_name(a), x.needs_map ? "needs-CARLA-map" : fmt_opt(x.value(), "{:.3f}"));
  }
  return out + "mean=" + fmt_opt(s.ability_mean, "{:.3f}") + (s.abilities_complete ? "" : " (partial)");
}

std::string mean_std(const SeedStat& st, double scale, const char* spec) {
  if (st.n == 0) return "-";
  return fmt::format(fmt::runtime(spec), st.mean * scale) + " ± " +
         fmt::format(fmt::runtime(spec), st.std * scale);
}

void list_results(const std::string& db, const std::string& campaign, int64_t run_id, bool json,
                  bool summary) {
  auto opened = Store::open(db, Store::Mode::ReadOnly);
  if (!opened) return fail(kExitBadInput, opened.message());
  Store& store = **opened;
  auto sel = select(store, campaign, run_id);
  if (!sel) return fail(kExitBadInput, sel.message());

  oj rows = oj::array(), run_summaries = oj::array(), variant_summaries = oj::array();
  std::string table;
  for (size_t ci = 0; ci < sel->campaigns.size(); ++ci) {
    const CampaignInfo& c = sel->campaigns[ci];
    table +=
        fmt::format("campaign {} '{}'  started {}{}\n", c.id, c.name, c.started.empty() ? "-" : c.started,
                    c.finished.empty() ? "  (not finished)" : "  finished " + c.finished);
    std::vector<RunEntry> entries;
    std::string run_lines;
    for (const RunInfo& r : sel->runs[ci]) {
      auto figs = store.figures(r.id);
      if (!figs) return fail(kExitBadInput, figs.message());
      table += fmt::format("  run {}  variant '{}'  seed {}  suite {}  source {}\n", r.id, r.variant, r.seed,
                           r.suite, r.source);
      if (!figs->empty())
        table += fmt::format("    {:>5}  {:<28} {:<38} {:>6} {:>8} {:>7} {:>3} {:>7} {:>6}  {:<3} {}\n",
                             "route", "scenario type", "status", "RC", "penalty", "DS", "ok", "eff%", "comf",
                             "att", "infractions");
      for (const RouteFigures& f : *figs) {
        oj row;
        row["campaign"] = c.id;
        row["campaign_name"] = c.name;
        row["run"] = r.id;
        row["variant"] = r.variant;
        row["seed"] = r.seed;
        row["suite"] = r.suite;
        row["source"] = r.source;
        row["route_index"] = f.route_index;
        row["route_id"] = f.route_id;
        row["scenario_type"] = f.scenario_type;
        row["status"] = f.status;
        row["score_route"] = f.route_completion;
        row["score_penalty"] = f.penalty;
        row["score_composed"] = f.score;
        row["success"] = f.success;
        row["efficiency"] = num_or_null(f.efficiency);
        row["comfort"] = num_or_null(f.comfort);
        row["num_infractions"] = f.num_infractions;
        oj inf = oj::object();
        for (int k = 0; k < kB2dInfractionKinds; ++k) inf[kB2dInfractionKeys[k]] = f.counts[k];
        row["infractions"] = inf;
        row["attempt"] = f.attempt;
        rows.push_back(std::move(row));
        table +=
            fmt::format("    {:>5}  {:<28} {:<38} {:>6.2f} {:>8.4f} {:>7.3f} {:>3} {:>7} {:>6}  {:<3} {}\n",
                        f.route_index, f.scenario_type, f.status, f.route_completion, f.penalty, f.score,
                        f.success ? "yes" : "no", fmt_opt(f.efficiency, "{:.2f}"),
                        fmt_opt(f.comfort, "{:.3f}"), f.attempt, infraction_summary(f));
      }
      auto scored = score_stored_run(store, r);
      if (!scored) return fail(kExitBadInput, scored.message());
      RunEntry e = std::move(*scored);
      const RunScore& s = e.score;
      std::string missing;
      for (size_t i = 0; i < s.missing.size() && i < 10; ++i)
        missing += (i ? "," : "") + std::to_string(s.missing[i]);
      if (s.missing.size() > 10) missing += ",...";
      if (missing.empty()) missing = "routes the file does not hold";
      run_lines += fmt::format(
          "  run {:<4} {:<24} seed {:<4} DS {:6.2f}  SR {:6.2f} % (x{}; stored records' mean DS {} SR {} %)  "
          "RC {:6.2f}  eff {:>7} % ({} routes)  comfort {} ({} routes)  {}/{} routes{}\n      abilities: {}\n",
          r.id, "'" + r.variant + "'", r.seed, s.driving_score, 100 * s.success_rate, s.suite_size,
          fmt_opt(s.driving_score_stored, "{:.2f}"), fmt_opt(100 * s.success_rate_stored, "{:.2f}"),
          s.route_completion, fmt_opt(s.efficiency, "{:.2f}"), s.efficiency_routes, fmt_opt(s.comfort, "{:.3f}"),
          s.comfort_routes, s.present, s.suite_size,
          s.complete ? "" : fmt::format("  INCOMPLETE ({} missing: {})", s.routes_missing, missing),
          ability_line(s));
      oj rs = run_summary_json(r, s);
      rs["campaign_name"] = c.name;
      run_summaries.push_back(std::move(rs));
      entries.push_back(std::move(e));
    }
    if (!entries.empty()) table += "  per run:\n" + run_lines;
    auto variants = summarize_variants(entries);
    if (!variants.empty()) table += "  per variant (mean ± sample std over seeds):\n";
    for (const auto& v : variants) {
      oj vj = variant_summary_json(v);
      vj["campaign"] = c.id;
      variant_summaries.push_back(std::move(vj));
      table += fmt::format(
          "    {:<24} n={}{}  DS {}  SR {} %  eff {} %  comfort {}  ability mean {}\n", "'" + v.variant + "'",
          v.runs.size(), v.incomplete_runs ? fmt::format(" ({} incomplete)", v.incomplete_runs) : "",
          mean_std(v.figure("driving_score"), 1, "{:.2f}"), mean_std(v.figure("success_rate"), 100, "{:.2f}"),
          mean_std(v.figure("efficiency"), 1, "{:.2f}"), mean_std(v.figure("comfort"), 1, "{:.3f}"),
          mean_std(v.figure("ability.mean"), 1, "{:.3f}"));
    }
  }
  if (json && summary) {
    oj out;
    out["runs"] = std::move(run_summaries);
    out["variants"] = std::move(variant_summaries);
    std::cout << out.dump(2, ' ', false, oj::error_handler_t::replace) << "\n";
  } else if (json) {
    std::cout << rows.dump(2, ' ', false, oj::error_handler_t::replace) << "\n";
  } else {
    std::cout << (table.empty() ? "no campaigns\n" : table);
  }
}

// Writes `text` to `path` through a temporary file and a rename.
Status write_file(const std::string& path, const std::string& text) {
  std::string tmp = path + ".tmp." + std::to_string(getpid());
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) return Status::error(path + ": cannot write");
    f << text;
    f.close();
    if (!f) return Status::error(path + ": cannot write");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    return Status::error(path + ": cannot write");
  }
  return Status::ok();
}


// The route settings of a run as its jobs got them (variant_config {"agent", "settings"}).
Result<RouteJob> job_of(const RunInfo& run, int route) {
  const nlohmann::json& c = run.variant_config;
  if (!c.is_object() || !c.contains("agent") || !c["agent"].is_string())
    return Status::error(fmt::format("run {}: its variant_config names no agent", run.id));
  RouteJob job;
  job.suite = run.suite;
  job.route = route;
  job.seed = run.seed;
  job.agent = c["agent"].get<std::string>();
  if (auto st = c.find("settings"); st != c.end() && st->is_object())
    for (const auto& [k, v] : st->items()) job.settings[k] = v.is_string() ? v.get<std::string>() : v.dump();
  return job;
}

// Drives every stored route of `run` again and writes its metric_info.json under `dir`. The drive
// must reproduce the stored record (status, scores, comfort); the first route that does not
// stops the export with an error naming it.
Status write_metric_dir(Store& store, const RunInfo& run, const std::string& dir) {
  if (is_imported(run))
    return Status::error(fmt::format("run {} was imported from {}: there is no drive to repeat for its "
                                     "metric files",
                                     run.id, run_source(run)));
  auto rs = store.results(run.id);
  if (!rs) return rs.status();
  for (const StoredResult& r : *rs) {
    auto stored = route_figures(r.record);
    if (!stored) return stored.status();
    std::string save_name = r.record.value("save_name", std::string());
    auto job = job_of(run, r.route_index);
    if (!job) return job.status();
    job->attempt = r.attempt;
    std::vector<MetricFrame> frames;
    auto rec = run_route_job(*job, [&](const World& w, const SensorFrame&, const AgentOutput* out) {
      if (!out) return;  // a tick without an agent step: the recorder writes nothing either
      const EgoState& e = w.ego();
      frames.push_back({motion_sample(e), e.position, e.yaw});
    });
    auto where = [&](const std::string& what) {
      return Status::error(fmt::format("run {} route {}: {}", run.id, r.route_index, what));
    };
    if (!rec) return where(rec.message());
    auto again = route_figures(to_json(*rec));
    if (!again) return where(again.message());
    if (again->status != stored->status || again->score != stored->score ||
        again->route_completion != stored->route_completion || again->comfort != stored->comfort)
      return where(fmt::format("driving it again gives {} DS {} comfort {}, the stored record {} DS {} comfort {} "
                               "(the code, model or settings changed since the run); no metric file written",
                               again->status, again->score, again->comfort, stored->status, stored->score,
                               stored->comfort));
    std::vector<MotionSample> samples;
    for (const auto& f : frames) samples.push_back(f.motion);
    if (stored->comfort >= 0 && comfort_route_score(samples) != stored->comfort)
      return where("the samples of the drive do not give the stored comfort; no metric file written");
    std::string path = b2d_metric_path(dir, save_name);
    std::error_code ec;
    std::filesystem::create_directories(std::filesystem::path(path).parent_path(), ec);
    if (ec) return Status::error(path + ": cannot create its folder (" + ec.message() + ")");
    if (Status st = write_file(path, b2d_metric_info(frames).dump(4) + "\n"); !st) return st;
  }
  return Status::ok();
}

}  // namespace

void add_results_commands(CLI::App& app) {
  // results
  {
    auto* cmd = app.add_subcommand("results", "List stored route results and their scores");
    struct Opts {
      std::string db, campaign;
      int64_t run = 0;
      bool json = false, summary = false;
    };
    auto o = std::make_shared<Opts>();
    cmd->add_option("--db", o->db, "Results database (SQLite)")->required();
    cmd->add_option("--campaign", o->campaign, "Campaign id or name");
    cmd->add_option("--run", o->run, "Run id")->check(CLI::PositiveNumber);
    cmd->add_flag("--json", o->json, "Print a JSON array of route results (stable for scripts)");
    cmd->add_flag("--summary", o->summary, "With --json: per-run and per-variant scores instead of rows");
    cmd->callback([o] { list_results(o->db, o->campaign, o->run, o->json, o->summary); });
  }
  // export b2d
  {
    auto* ex = app.add_subcommand("export", "Export stored results");
    ex->require_subcommand(1);
    auto* b2d = ex->add_subcommand("b2d", "A run as Bench2Drive JSON (merged.json or checkpoint layout)");
    struct Opts {
      std::string db, out, layout = "checkpoint", metric_dir;
      int64_t run = 0;
      bool no_extras = false;
    };
    auto o = std::make_shared<Opts>();
    b2d->add_option("--db", o->db, "Results database (SQLite)")->required();
    b2d->add_option("--run", o->run, "Run id")->required()->check(CLI::PositiveNumber);
    b2d->add_option("--out", o->out, "Output file (default: stdout)");
    b2d->add_option("--layout", o->layout, "checkpoint (default; merge_route_json.py reads it) or merged")
        ->check(CLI::IsMember({"merged", "checkpoint"}));
    b2d->add_flag("--no-extras", o->no_extras, "Drop our 'criticvla' object from the records");
    b2d->add_option("--metric-dir", o->metric_dir,
                    "Also write DIR/<save_name>/metric_info.json per route (drives each route again)");
    b2d->callback([o] {
      auto opened = Store::open(o->db, Store::Mode::ReadOnly);
      if (!opened) return fail(kExitBadInput, opened.message());
      auto run = (*opened)->run(o->run);
      if (!run) return fail(kExitBadInput, fmt::format("unknown run {}", o->run));
      auto j = export_b2d(**opened, o->run, o->layout == "merged" ? B2dLayout::Merged : B2dLayout::Checkpoint,
                          !o->no_extras);
      if (!j) return fail(kExitBadInput, j.message());
      std::string text = j->dump(4, ' ', false, oj::error_handler_t::replace) + "\n";
      if (!o->metric_dir.empty())
        if (Status s = write_metric_dir(**opened, *run, o->metric_dir); !s) return fail(kExitBadInput, s.message());
      if (o->out.empty()) {
        std::cout << text;
        return;
      }
      if (Status s = write_file(o->out, text); !s) return fail(kExitBadInput, s.message());
    });
  }
  // import b2d
  {
    auto* im = app.add_subcommand("import", "Import results from other tools");
    im->require_subcommand(1);
    auto* b2d = im->add_subcommand("b2d", "A Bench2Drive merged.json or checkpoint file as a new run");
    struct Opts {
      std::string file, db, campaign, variant, junction;
      uint64_t seed = 0;
      int suite_size = 0;
    };
    auto o = std::make_shared<Opts>();
    b2d->add_option("FILE", o->file, "Bench2Drive JSON file")->required();
    b2d->add_option("--db", o->db, "Results database (SQLite; created if missing)")->required();
    b2d->add_option("--campaign", o->campaign, "Campaign name (default: the file's name)");
    b2d->add_option("--variant", o->variant, "Variant name (default: the file's stem)");
    b2d->add_option("--seed", o->seed, "Seed to file the run under (default 0)");
    b2d->add_option("--junction-completion", o->junction,
                    "JSON route id -> junction completion from the CARLA map (exact Traffic_Signs)");
    b2d->add_option("--suite-size", o->suite_size, "Routes of the suite (default 220 for CARLA records)")
        ->check(CLI::PositiveNumber);
    b2d->callback([o] {
      B2dReadOptions ro;
      ro.suite_size = o->suite_size;
      auto file = read_b2d_file(o->file, ro);  // validated before the database is touched
      if (!file) return fail(kExitBadInput, file.message());
      std::map<int, double> jc;
      if (!o->junction.empty()) {
        auto j = read_junction_completion(o->junction, *file);
        if (!j) return fail(kExitBadInput, j.message());
        jc = std::move(*j);
      }
      auto opened = Store::open(o->db, Store::Mode::ReadWrite);
      if (!opened) return fail(kExitBadInput, opened.message());
      B2dImportOptions opt;
      opt.campaign = o->campaign;
      opt.variant = o->variant;
      opt.seed = o->seed;
      opt.junction_completion = jc;
      auto rep = import_b2d(**opened, *file, o->file, opt);
      if (!rep) return fail(kExitBadInput, rep.message());
      std::string declared;
      if (rep->declared_driving_score)
        declared = fmt::format("; the file says DS {:.3f} SR {:.2f} %", *rep->declared_driving_score,
                               100 * rep->declared_success_rate.value_or(0));
      if (rep->declared_total)
        declared = fmt::format("; the file's progress says {} routes", *rep->declared_total);
      const RunScore& s = rep->score;
      std::cout << fmt::format(
          "imported {}: {} records ({} layout) as run {} of campaign {} '{}'{}{}\n"
          "  DS {:.3f} SR {:.2f} % over the suite of {} ({} routes missing, counted 0); stored records' mean "
          "DS {} SR {} %\n  Bench2Drive's literal figures (x220): DS {:.3f} SR {:.2f} %\n  abilities: {}\n",
          o->file, rep->records, rep->layout == B2dLayout::Merged ? "merged" : "checkpoint", rep->run_id,
          rep->campaign_id, rep->campaign, rep->campaign_created ? " (new)" : "", declared, s.driving_score,
          100 * s.success_rate, s.suite_size, s.routes_missing, fmt_opt(s.driving_score_stored, "{:.3f}"),
          fmt_opt(100 * s.success_rate_stored, "{:.2f}"), rep->literal.driving_score,
          100 * rep->literal.success_rate, ability_line(s));
    });
  }
}

}  // namespace cvla::app
