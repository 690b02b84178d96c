// criticvla results / export b2d / import b2d: the results store from the command line.
//
//   criticvla results --db F [--campaign C] [--run R] [--json] [--summary]
//     Lists stored route results. --json prints a stable JSON array, one object per result
//     (ordered by campaign, run, route): campaign, campaign_name, run, variant, seed, suite,
//     source, route_index, route_id, scenario_type, status, score_route, score_penalty,
//     score_composed, success, efficiency (null when none), comfort (null when none),
//     num_infractions, infractions {12 Bench2Drive keys: count}, attempt.
//     Without --json: a table, then per run DS / SR / Efficiency / Comfortness / abilities
//     (incomplete runs flagged with their missing routes) and per variant mean ± std over seeds.
//     --summary --json prints {"runs": [...], "variants": [...]} instead of the rows.
//   criticvla export b2d --db F --run R [--out FILE] [--layout merged|checkpoint] [--no-extras]
//     Bench2Drive's merged.json (default) or per-run checkpoint JSON (results/b2d_io.h).
//   criticvla import b2d FILE --db F [--campaign NAME] [--variant V] [--seed K]
//     Loads a merged or checkpoint file as a new run (the database is created if missing).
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
#include "results/scoring.h"
#include "results/store.h"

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
  for (Ability a : kAllAbilities)
    out +=
        fmt::format("{}={} ", ability_name(a), fmt_opt(s.abilities[static_cast<int>(a)].value(), "{:.3f}"));
  return out + "mean=" + fmt_opt(s.ability_mean, "{:.3f}");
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
      RunEntry e;
      e.run_id = r.id;
      e.variant = r.variant;
      e.seed = r.seed;
      e.score = score_run(*figs, r.routes);
      const RunScore& s = e.score;
      std::string missing;
      for (size_t i = 0; i < s.missing.size() && i < 10; ++i)
        missing += (i ? "," : "") + std::to_string(s.missing[i]);
      if (s.missing.size() > 10) missing += ",...";
      run_lines += fmt::format(
          "  run {:<4} {:<24} seed {:<4} DS {:6.2f}  SR {:6.2f} %  RC {:6.2f}  eff {:>7} % ({} routes)  "
          "comfort {} ({} routes)  {}/{} routes{}\n      abilities: {}\n",
          r.id, "'" + r.variant + "'", r.seed, s.driving_score, 100 * s.success_rate, s.route_completion,
          fmt_opt(s.efficiency, "{:.2f}"), s.efficiency_routes, fmt_opt(s.comfort, "{:.3f}"),
          s.comfort_routes, s.present, s.planned, s.complete ? "" : "  INCOMPLETE (missing " + missing + ")",
          ability_line(s));
      oj rs;
      rs["campaign"] = c.id;
      rs["run"] = r.id;
      rs["variant"] = r.variant;
      rs["seed"] = r.seed;
      rs["suite"] = r.suite;
      rs["source"] = r.source;
      rs["score"] = run_score_json(s);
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
      std::string db, out, layout = "merged";
      int64_t run = 0;
      bool no_extras = false;
    };
    auto o = std::make_shared<Opts>();
    b2d->add_option("--db", o->db, "Results database (SQLite)")->required();
    b2d->add_option("--run", o->run, "Run id")->required()->check(CLI::PositiveNumber);
    b2d->add_option("--out", o->out, "Output file (default: stdout)");
    b2d->add_option("--layout", o->layout, "merged (default) or checkpoint")
        ->check(CLI::IsMember({"merged", "checkpoint"}));
    b2d->add_flag("--no-extras", o->no_extras, "Drop our 'criticvla' object from the records");
    b2d->callback([o] {
      auto opened = Store::open(o->db, Store::Mode::ReadOnly);
      if (!opened) return fail(kExitBadInput, opened.message());
      auto run = (*opened)->run(o->run);
      if (!run) return fail(kExitBadInput, fmt::format("unknown run {}", o->run));
      auto j = export_b2d(**opened, o->run, o->layout == "merged" ? B2dLayout::Merged : B2dLayout::Checkpoint,
                          !o->no_extras);
      if (!j) return fail(kExitBadInput, j.message());
      std::string text = j->dump(4, ' ', false, oj::error_handler_t::replace) + "\n";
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
      std::string file, db, campaign, variant;
      uint64_t seed = 0;
    };
    auto o = std::make_shared<Opts>();
    b2d->add_option("FILE", o->file, "Bench2Drive JSON file")->required();
    b2d->add_option("--db", o->db, "Results database (SQLite; created if missing)")->required();
    b2d->add_option("--campaign", o->campaign, "Campaign name (default: the file's name)");
    b2d->add_option("--variant", o->variant, "Variant name (default: the file's stem)");
    b2d->add_option("--seed", o->seed, "Seed to file the run under (default 0)");
    b2d->callback([o] {
      auto file = read_b2d_file(o->file);  // validated before the database is touched
      if (!file) return fail(kExitBadInput, file.message());
      auto opened = Store::open(o->db, Store::Mode::ReadWrite);
      if (!opened) return fail(kExitBadInput, opened.message());
      B2dImportOptions opt;
      opt.campaign = o->campaign;
      opt.variant = o->variant;
      opt.seed = o->seed;
      auto rep = import_b2d(**opened, *file, o->file, opt);
      if (!rep) return fail(kExitBadInput, rep.message());
      std::string declared;
      if (rep->declared_driving_score)
        declared = fmt::format("; the file says DS {:.3f} SR {:.2f} %", *rep->declared_driving_score,
                               100 * rep->declared_success_rate.value_or(0));
      if (rep->declared_total)
        declared = fmt::format("; the file's progress says {} routes", *rep->declared_total);
      std::cout << fmt::format(
          "imported {}: {} records ({} layout) as run {} of campaign {} '{}'{}; {} stored, {} duplicates "
          "skipped; Bench2Drive's literal figures (x220): DS {:.3f} SR {:.2f} %{}\n",
          o->file, rep->records, rep->layout == B2dLayout::Merged ? "merged" : "checkpoint", rep->run_id,
          rep->campaign_id, rep->campaign, rep->campaign_created ? " (new)" : "", rep->stored,
          rep->duplicates, rep->literal.driving_score, 100 * rep->literal.success_rate, declared);
    });
  }
}

}  // namespace cvla::app
