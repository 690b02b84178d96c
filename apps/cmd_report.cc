// criticvla report / nightly compare / bench report.
//
//   criticvla report --db F --out DIR [--paper FILE] [--no-route-pages]
//     Writes the static site (web/site.h). The database is opened ReadOnly.
//   criticvla report reproduction --db F [--markdown] [--paper FILE]
//     The reproduction page's findings (web/reproduction.h) as text, one line each; with
//     --markdown the findings and every table as Markdown (for the README's results section).
//   criticvla nightly compare --db F [--metric ds|sr|efficiency|comfort|<run_figures name>]
//     Newest nightly campaign vs the previous one; one line per metric; exit 1 on a regression.
//   criticvla bench report [--routes N]
//     Times build_site() over N synthetic route records (default 10000).
// Bad input (missing, corrupt or newer-schema database, ...) -> "criticvla: <reason>", exit 2.
#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "apps/commands.h"
#include "results/abilities.h"
#include "results/figures.h"
#include "results/scoring.h"
#include "results/store.h"
#include "scenarios/b2d_routes.h"
#include "web/reproduction.h"
#include "web/site.h"

namespace cvla::app {

namespace {

std::string metric_name(const std::string& m) {
  if (m == "ds") return "driving_score";
  if (m == "sr") return "success_rate";
  if (m == "comfortness") return "comfort";
  return m;
}

void run_report(const std::string& db, const std::string& out, const std::string& paper,
                bool no_routes) {
  auto opened = Store::open(db, Store::Mode::ReadOnly);
  if (!opened) return fail(kExitBadInput, opened.message());
  web::SiteOptions opt;
  if (!paper.empty()) opt.paper_results = paper;
  opt.route_pages = !no_routes;
  opt.core_indices = core44_indices();
  auto st = web::build_site(**opened, out, opt);
  if (!st) return fail(kExitBadInput, st.message());
  std::printf("report: %d campaigns, %d runs, %d routes, %d pages -> %s\n", st->campaigns,
              st->runs, st->routes, st->pages, out.c_str());
}

void run_reproduction(const std::string& db, const std::string& paper, bool markdown) {
  auto opened = Store::open(db, Store::Mode::ReadOnly);
  if (!opened) return fail(kExitBadInput, opened.message());
  web::ReproductionOptions opt;
  if (!paper.empty()) opt.paper_results = paper;
  opt.core_indices = core44_indices();
  auto r = web::compute_reproduction(**opened, opt);
  if (!r) return fail(kExitBadInput, r.message());
  std::fputs((markdown ? web::reproduction_markdown(*r) : web::reproduction_text(*r)).c_str(), stdout);
}

void run_compare(const std::string& db, const std::string& metric) {
  auto opened = Store::open(db, Store::Mode::ReadOnly);
  if (!opened) return fail(kExitBadInput, opened.message());
  Store& store = **opened;
  auto cs = store.campaigns();
  if (!cs) return fail(kExitBadInput, cs.message());
  std::vector<CampaignInfo> nightly;
  for (const auto& c : *cs)
    if (std::find(c.tags.begin(), c.tags.end(), "nightly") != c.tags.end()) nightly.push_back(c);
  std::sort(nightly.begin(), nightly.end(), [](const CampaignInfo& a, const CampaignInfo& b) {
    return a.started != b.started ? a.started < b.started : a.id < b.id;
  });
  if (nightly.size() < 2)
    return fail(kExitBadInput, fmt::format("need two nightly campaigns, found {}", nightly.size()));
  const CampaignInfo& prev = nightly[nightly.size() - 2];
  const CampaignInfo& now = nightly.back();
  std::vector<std::string> metrics;
  if (metric.empty())
    metrics = {"driving_score", "success_rate", "efficiency", "comfort"};
  else
    metrics = {metric_name(metric)};
  bool regression = false;
  for (const auto& m : metrics) {
    auto a = web::campaign_metric(store, prev.id, m);
    if (!a) return fail(kExitBadInput, a.message());
    auto b = web::campaign_metric(store, now.id, m);
    if (!b) return fail(kExitBadInput, b.message());
    web::Comparison c = web::compare_seeds(*a, *b);
    regression = regression || c.regression;
    std::printf("%s: campaign %lld %.4f ± %.4f (n=%d) -> campaign %lld %.4f ± %.4f (n=%d), "
                "welch p=%.4f: %s\n",
                m.c_str(), static_cast<long long>(prev.id), c.prev_mean, c.prev_std, c.prev_n,
                static_cast<long long>(now.id), c.new_mean, c.new_std, c.new_n, c.p,
                c.regression ? "REGRESSION" : "ok");
  }
  exit_code() = regression ? kExitFailed : kExitOk;
}


// A valid Bench2Drive record without our object: Perfect, or Failed at RC 40..90 with no
// infractions (P = 1).
nlohmann::json synthetic_record(int route, const std::string& type, bool ok, double rc) {
  nlohmann::json inf = nlohmann::json::object();
  for (const char* k : kB2dInfractionKeys) inf[k] = nlohmann::json::array();
  std::string name = fmt::format("{}_{}", type, route);
  nlohmann::json j;
  j["index"] = route;
  j["route_id"] = fmt::format("RouteScenario_{}_rep0", route);
  j["scenario_name"] = name;
  j["weather_id"] = "3";
  j["save_name"] = fmt::format("RouteScenario_{}_rep0_Town12_{}_3", route, name);
  j["status"] = ok ? "Perfect" : "Failed - TickRuntime";
  j["num_infractions"] = 0;
  j["infractions"] = inf;
  j["scores"] = {{"score_route", ok ? 100.0 : rc}, {"score_penalty", 1.0},
                 {"score_composed", ok ? 100.0 : rc}};
  j["meta"] = {{"route_length", 1000.0}, {"duration_game", 60.0}, {"duration_system", 5.0}};
  j["town_name"] = "Town12";
  return j;
}

void run_bench_report(int routes) {
  namespace fs = std::filesystem;
  fs::path dir = fs::temp_directory_path() / fmt::format("cvla-bench-report-{}", getpid());
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::string db = (dir / "bench.db").string();
  {
    StoreOptions so;
    so.sync_full = false;
    auto s = Store::open(db, Store::Mode::ReadWrite, so);
    if (!s) return fail(kExitFailed, s.message());
    CampaignInfo c;
    c.name = "bench-report";
    c.tags = {"nightly"};
    c.started = "2026-01-01T00:00:00Z";
    auto cid = (*s)->create_campaign(c);
    if (!cid) return fail(kExitFailed, cid.message());
    const int runs = 10, per_run = std::max(1, routes / runs);
    const auto& types = b2d_scenario_types();
    for (int k = 0; k < runs; ++k) {
      RunInfo r;
      r.campaign_id = *cid;
      r.variant = fmt::format("variant_{}", k / 2);
      r.variant_config = {{"agent", "synthetic"}};
      r.config_hash = "0000000000000000";
      r.seed = k % 2;
      r.suite = "synthetic";
      for (int i = 0; i < per_run; ++i) r.routes.push_back(i);
      auto rid = (*s)->add_run(r);
      if (!rid) return fail(kExitFailed, rid.message());
      std::vector<ResultPut> batch;
      for (int i = 0; i < per_run; ++i) {
        bool ok = (i * 7 + k) % 10 < 7;
        batch.push_back({i, synthetic_record(i, types[i % types.size()], ok, 40 + (i % 50)), 1});
      }
      auto put = (*s)->put_results(*rid, batch);
      if (!put) return fail(kExitFailed, put.message());
    }
  }
  auto s = Store::open(db, Store::Mode::ReadOnly);
  if (!s) return fail(kExitFailed, s.message());
  auto t0 = std::chrono::steady_clock::now();
  auto st = web::build_site(**s, (dir / "site").string());
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!st) return fail(kExitFailed, st.message());
  std::printf("bench report: %d route records, %d pages in %.3f s (target < 5 s)\n", st->routes,
              st->pages, secs);
  s->reset();
  fs::remove_all(dir);
}

}  // namespace

void add_report_commands(CLI::App& app) {
  {
    auto* cmd = app.add_subcommand("report", "Write the static HTML report site (report --db F --out DIR)");
    auto db = std::make_shared<std::string>();
    auto out = std::make_shared<std::string>();
    auto paper = std::make_shared<std::string>();
    auto no_routes = std::make_shared<bool>(false);
    // --db and --out are required unless a subcommand runs instead (checked in the callback).
    cmd->add_option("--db", *db, "results database (required)");
    cmd->add_option("--out", *out, "output directory (required)");
    cmd->add_option("--paper", *paper, "paper_results.json for the reference rows");
    cmd->add_flag("--no-route-pages", *no_routes, "skip the per-route pages");
    auto* repro = cmd->add_subcommand("reproduction", "The paper's findings with verdicts, from the study campaigns");
    auto rdb = std::make_shared<std::string>();
    auto rpaper = std::make_shared<std::string>();
    auto markdown = std::make_shared<bool>(false);
    repro->add_option("--db", *rdb, "results database")->required();
    repro->add_option("--paper", *rpaper, "paper_results.json for the reference rows");
    repro->add_flag("--markdown", *markdown, "the findings and every table as Markdown");
    repro->callback([=] { run_reproduction(*rdb, *rpaper, *markdown); });
    cmd->callback([=] {
      if (repro->parsed()) return;
      if (db->empty()) throw CLI::RequiredError("--db");
      if (out->empty()) throw CLI::RequiredError("--out");
      run_report(*db, *out, *paper, *no_routes);
    });
  }
  {
    auto* nightly = app.add_subcommand("nightly", "Nightly campaigns");
    nightly->require_subcommand(1);
    auto* cmd = nightly->add_subcommand("compare", "Newest nightly vs previous; exit 1 on regression");
    auto db = std::make_shared<std::string>();
    auto metric = std::make_shared<std::string>();
    cmd->add_option("--db", *db, "results database")->required();
    cmd->add_option("--metric", *metric, "ds, sr, efficiency, comfort (default: all four)");
    cmd->callback([=] { run_compare(*db, *metric); });
  }
  {  // bench report (after add_bench_commands)
    CLI::App* bench = app.get_subcommand("bench");
    auto* cmd = bench->add_subcommand("report", "Time the report site over synthetic records");
    auto routes = std::make_shared<int>(10000);
    cmd->add_option("--routes", *routes, "route records (default 10000)");
    cmd->callback([=] { run_bench_report(*routes); });
  }
}

}  // namespace cvla::app
