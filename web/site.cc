#include "web/site.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "results/abilities.h"
#include "results/scoring.h"
#include "web/ablation.h"
#include "web/drilldown.h"
#include "web/html.h"
#include "web/reproduction.h"

namespace cvla::web {

namespace fs = std::filesystem;

std::string html_escape(const std::string& s) {
  std::string o;
  o.reserve(s.size() + 8);
  for (char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      case '\'': o += "&#39;"; break;
      default: o += c;
    }
  }
  return o;
}

namespace {

using H = std::string;
H esc(const std::string& s) { return html_escape(s); }

std::string route_page_name(int64_t run, int route) {
  return fmt::format("route-{}-{}.html", run, route);
}

// The site's campaign pages need the paper's Tables 1 and 3.
struct Paper : PaperFile {
  bool ok = false;
};

Paper load_paper(const std::string& path) {
  Paper p;
  static_cast<PaperFile&>(p) = read_paper_file(path);
  p.ok = p.table("table1_main") && p.table("table3_multi_ability");
  if (!p.ok && p.note.empty()) p.note = "reference rows unavailable (unexpected layout of " + path + ")";
  return p;
}

std::string cell(const nlohmann::json& v) {
  if (v.is_number()) return num(v.get<double>());
  if (v.is_string()) return esc(v.get<std::string>());
  return "-";
}

// One column of the per-scenario chart and table: a variant of the campaign (mean over its
// seeds) or an imported run beside it.
struct ScenarioSeries {
  std::string name;
  std::map<std::string, SeedStat> sr;  // scenario type -> success rate (fraction) over seeds
  std::map<std::string, int> routes;   // scenario type -> routes (summed over seeds)
};

ScenarioSeries variant_series(const VariantSummary& v, const std::vector<RunEntry>& entries) {
  ScenarioSeries s;
  s.name = v.variant;
  for (const auto& [name, st] : v.figures)
    if (name.rfind("scenario.", 0) == 0 && name.size() > 22 &&
        name.compare(name.size() - 13, 13, ".success_rate") == 0)
      s.sr[name.substr(9, name.size() - 9 - 13)] = st;
  for (const auto& e : entries)
    if (std::find(v.runs.begin(), v.runs.end(), e.run_id) != v.runs.end())
      for (const auto& [type, sc] : e.score.scenarios) s.routes[type] += sc.routes;
  return s;
}

ScenarioSeries imported_series(const RunInfo& run, const RunScore& score) {
  ScenarioSeries s;
  s.name = fmt::format("CARLA: {} (run {})", run_source(run), run.id);
  for (const auto& [type, sc] : score.scenarios) {
    s.sr[type] = seed_stat({sc.success_rate()});
    s.routes[type] = sc.routes;
  }
  return s;
}

// The scenario success chart (groups per scenario type, one bar per series) and the same as a
// table; imported runs sit beside our variants, matched by scenario type (never by route id:
// a CARLA route and ours share a type, not an id).
H scenario_section(const std::vector<ScenarioSeries>& series) {
  std::set<std::string> types;
  for (const auto& v : series)
    for (const auto& [t, st] : v.sr) types.insert(t);
  if (types.empty() || series.empty()) return "<p>No scenario results.</p>";
  BarChart c;
  c.id = "scenario-chart";
  c.title = "success rate (%), mean over seeds";
  c.aria_label = "Per-scenario success rate";
  c.groups.assign(types.begin(), types.end());
  for (const auto& v : series) c.series.push_back(v.name);
  H table = "<div class=\"wrap\"><table id=\"scenario-table\"><thead><tr><th>Scenario type</th>";
  for (const auto& v : series) table += "<th>" + esc(v.name) + " SR (%)</th><th>routes</th>";
  table += "</tr></thead><tbody>";
  for (const auto& t : c.groups) {
    c.values.emplace_back();
    table += "<tr><td>" + esc(t) + "</td>";
    for (const auto& v : series) {
      auto it = v.sr.find(t);
      SeedStat st = it == v.sr.end() ? SeedStat() : it->second;
      c.values.back().push_back(st.n == 0 ? NAN : (std::isnan(st.mean) ? 0 : st.mean * 100));
      auto r = v.routes.find(t);
      table += "<td>" + (st.n ? num(st.mean * 100) : std::string("-")) + "</td><td>" +
               (r == v.routes.end() ? std::string("0") : std::to_string(r->second)) + "</td>";
    }
    table += "</tr>";
  }
  return "<div class=\"wrap\">" + bar_chart(c) + "</div>" + table + "</tbody></table></div>";
}

struct CampaignData {
  CampaignInfo info;
  std::vector<RunInfo> runs;
  std::vector<RunEntry> entries;
  std::vector<VariantSummary> variants;
};

Result<CampaignData> load_campaign(Store& store, const CampaignInfo& c) {
  CampaignData d;
  d.info = c;
  auto rs = store.runs(c.id);
  if (!rs) return rs.status();
  d.runs = *rs;
  for (const auto& r : d.runs) {
    auto e = score_stored_run(store, r);
    if (!e) return e.status();
    d.entries.push_back(std::move(*e));
  }
  d.variants = summarize_variants(d.entries);
  return d;
}

bool imported_campaign(const CampaignData& d) {
  return !d.runs.empty() &&
         std::all_of(d.runs.begin(), d.runs.end(), [](const RunInfo& r) { return is_imported(r); });
}

// The runs of a variant with their scores.
std::vector<std::pair<const RunInfo*, const RunScore*>> variant_runs(const CampaignData& d,
                                                                     const VariantSummary& v) {
  std::vector<std::pair<const RunInfo*, const RunScore*>> out;
  for (size_t i = 0; i < d.runs.size(); ++i)
    if (std::find(v.runs.begin(), v.runs.end(), d.runs[i].id) != v.runs.end())
      out.emplace_back(&d.runs[i], &d.entries[i].score);
  return out;
}

// "criticvla (sim)" or "CARLA (imported: FILE)" for a variant's runs.
std::string variant_source(const CampaignData& d, const VariantSummary& v) {
  std::set<std::string> files;
  bool ours = false;
  for (const auto& [run, score] : variant_runs(d, v)) {
    if (is_imported(*run))
      files.insert(run_source(*run));
    else
      ours = true;
  }
  if (files.empty()) {
    // A policy server's model, as pinned at planning (agent.server_name / server_version).
    for (const auto& [run, score] : variant_runs(d, v)) {
      const auto& c = run->variant_config;
      if (!c.is_object() || !c.contains("settings") || !c["settings"].is_object()) continue;
      const auto& set = c["settings"];
      if (set.contains("agent.server_name") && set["agent.server_name"].is_string())
        return "criticvla (sim), served: " + set["agent.server_name"].get<std::string>() +
               (set.contains("agent.server_version") && set["agent.server_version"].is_string()
                    ? " " + set["agent.server_version"].get<std::string>()
                    : "");
    }
    return "criticvla (sim)";
  }
  std::string f;
  for (const auto& x : files) f += (f.empty() ? "" : ", ") + x;
  return (ours ? "mixed: criticvla (sim), imported " : "CARLA (imported: ") + f + (ours ? "" : ")");
}

// "0 of 220" (the most any run of the variant misses, of its suite divisor).
std::string variant_missing(const CampaignData& d, const VariantSummary& v) {
  int missing = 0, suite = 0;
  for (const auto& [run, score] : variant_runs(d, v)) {
    missing = std::max(missing, score->routes_missing);
    suite = std::max(suite, score->suite_size);
  }
  return fmt::format("{} of {}", missing, suite);
}

bool variant_needs_map(const CampaignData& d, const VariantSummary& v) {
  for (const auto& [run, score] : variant_runs(d, v))
    if (score->abilities[static_cast<int>(Ability::TrafficSigns)].needs_map) return true;
  return false;
}

bool variant_abilities_partial(const CampaignData& d, const VariantSummary& v) {
  for (const auto& [run, score] : variant_runs(d, v))
    if (!score->abilities_complete) return true;
  return false;
}

// How a variant's method departs from the paper's, as planned (Variant::departures, kept in the
// run's variant_config): "" for the paper's method.
std::string variant_departures(const CampaignData& d, const VariantSummary& v) {
  std::set<std::string> lines;
  for (const auto& [run, score] : variant_runs(d, v)) {
    const auto& c = run->variant_config;
    if (c.is_object() && c.contains("departures") && c["departures"].is_array())
      for (const auto& x : c["departures"])
        if (x.is_string()) lines.insert(x.get<std::string>());
  }
  std::string out;
  for (const auto& x : lines) out += (out.empty() ? "" : "; ") + x;
  return out;
}

H campaign_page(const CampaignData& d, const Paper& paper, const std::vector<ScenarioSeries>& beside) {
  H b = fmt::format("<p><a href=\"index.html\">All campaigns</a></p><h1>Campaign {} — {}</h1>",
                    d.info.id, esc(d.info.name));
  std::string tags;
  for (const auto& t : d.info.tags) tags += (tags.empty() ? "" : ", ") + t;
  b += fmt::format("<p>code {} · host {} · started {} · {} · tags: {}</p>", esc(d.info.code_version),
                   esc(d.info.host), esc(d.info.started),
                   d.info.finished.empty() ? "<span class=\"inc\">not finished</span>"
                                           : "finished " + esc(d.info.finished),
                   tags.empty() ? "-" : esc(tags));
  // Table 1.
  b += "<h2>Leaderboard (Table 1 shape)</h2><p>Our rows: mean ± std (sample, n−1) over seeds; "
       "n = runs (seeds). DS and SR as Bench2Drive computes them: over the whole suite (220 for "
       "Bench2Drive's suites and imported runs, else the planned routes), a missing route "
       "counting 0. The stored records' mean is beside them, labelled. Efficiency/Comfortness as "
       "in Bench2Drive; SR and Comfortness in %.</p>";
  b += "<div class=\"wrap\"><table id=\"leaderboard\"><thead><tr><th>Method / variant</th>"
       "<th>Source</th><th>DS</th><th>SR (%)</th><th>DS (stored records' mean)</th>"
       "<th>SR (stored records' mean, %)</th><th>Efficiency</th><th>Comfortness</th>"
       "<th>n</th><th>Routes missing</th><th>Status</th></tr></thead><tbody>";
  for (const auto& v : d.variants) {
    int n = int(v.runs.size());
    const std::string departs = variant_departures(d, v);
    const H name = departs.empty() ? esc(v.variant)
                                   : esc(v.variant) + " <span class=\"inc\" title=\"" + esc(departs) +
                                         "\">departs from the paper: " + esc(departs) + "</span>";
    b += fmt::format(
        "<tr class=\"ours\"><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>"
        "<td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
        name, esc(variant_source(d, v)), mean_pm(v.figure("driving_score"), 1),
        mean_pm(v.figure("success_rate"), 100), mean_pm(v.figure("driving_score_stored"), 1),
        mean_pm(v.figure("success_rate_stored"), 100), mean_pm(v.figure("efficiency"), 1),
        mean_pm(v.figure("comfort"), 100), n, variant_missing(d, v),
        v.incomplete_runs ? fmt::format("<span class=\"inc\">incomplete ({} of {} runs)</span>",
                                        v.incomplete_runs, n)
                          : "complete");
  }
  if (paper.ok) {
    const auto& t = paper.j["table1_main"];
    for (const auto& row : t["rows"]) {
      if (!row.is_array() || row.size() < 7) continue;
      b += fmt::format(
          "<tr class=\"ref\"><td>{}</td><td>CARLA (paper)</td><td>{}</td><td>{}</td><td>-</td><td>-</td>"
          "<td>{}</td><td>{}</td><td>3</td><td>-</td><td>reference</td></tr>",
          cell(row[0]), cell(row[3]), cell(row[4]), cell(row[5]), cell(row[6]));
    }
  }
  b += "</tbody></table></div>";
  if (!paper.ok) b += "<p>" + esc(paper.note) + "</p>";
  // Table 3.
  b += "<h2>Multi-ability (Table 3 shape, %)</h2><div class=\"wrap\"><table id=\"abilities\">"
       "<thead><tr><th>Method / variant</th><th>Source</th>";
  const std::vector<std::string> order = {"Merging", "Overtaking", "Emergency_Brake", "Give_Way",
                                          "Traffic_Signs"};
  for (const auto& a : order) b += "<th>" + esc(a) + "</th>";
  b += "<th>Mean</th></tr></thead><tbody>";
  for (const auto& v : d.variants) {
    b += "<tr class=\"ours\"><td>" + esc(v.variant) + "</td><td>" + esc(variant_source(d, v)) + "</td>";
    for (const auto& a : order)
      b += "<td>" +
           (a == "Traffic_Signs" && variant_needs_map(d, v) ? std::string("needs CARLA map")
                                                            : mean_pm(v.figure("ability." + a), 100)) +
           "</td>";
    b += "<td>" + mean_pm(v.figure("ability.mean"), 100) +
         (variant_abilities_partial(d, v) ? " <span class=\"inc\">partial</span>" : "") + "</td></tr>";
  }
  if (paper.ok) {
    for (const auto& row : paper.j["table3_multi_ability"]["rows"]) {
      if (!row.is_array() || row.size() < 7) continue;
      b += "<tr class=\"ref\"><td>" + cell(row[0]) + "</td><td>CARLA (paper)</td>";
      for (int i = 1; i <= 6; ++i) b += "<td>" + cell(row[i]) + "</td>";
      b += "</tr>";
    }
  }
  b += "</tbody></table></div>";
  if (std::any_of(d.variants.begin(), d.variants.end(), [&](const VariantSummary& v) { return variant_needs_map(d, v); }))
    b += "<p class=\"note\">needs CARLA map: Bench2Drive credits a failed Traffic_Signs route that passed "
         "its first junction without a red light or stop; where that junction lies comes from the CARLA "
         "map, which an imported file does not carry. Import with --junction-completion "
         "(docs/bench2drive_interop.md) for the exact value; Mean is then over the other abilities "
         "(partial).</p>";
  b += ablation_tables(d.runs, d.variants, paper.ok ? &paper.j : nullptr);
  // Chart and table, imported CARLA runs beside ours by scenario type.
  std::vector<ScenarioSeries> series;
  for (const auto& v : d.variants) series.push_back(variant_series(v, d.entries));
  series.insert(series.end(), beside.begin(), beside.end());
  b += "<h2>Per-scenario success</h2>";
  if (!beside.empty())
    b += "<p class=\"note\">Imported CARLA runs of this database beside ours, matched by scenario "
         "type (their route ids are Bench2Drive's, ours are our suite's).</p>";
  b += scenario_section(series);
  // Runs and routes.
  b += "<h2>Runs</h2>";
  for (const auto& e : d.entries) {
    const RunScore& s = e.score;
    b += fmt::format(
        "<h3>Run {} — {} seed {}</h3><p>DS {} · SR {}% over {} routes · stored records' mean DS {} · "
        "SR {}% · {}/{} routes{}</p>",
        e.run_id, esc(e.variant), e.seed, num(s.driving_score), num(s.success_rate * 100), s.suite_size,
        num(s.driving_score_stored), num(s.success_rate_stored * 100), s.present, s.suite_size,
        s.complete ? "" : fmt::format(" <span class=\"inc\">incomplete: {} missing</span>", s.routes_missing));
  }
  return b;
}

H route_timeline(const nlohmann::json& events, double duration) {
  double tmax = duration;
  for (const auto& e : events)
    if (e.contains("time") && e["time"].is_number()) tmax = std::max(tmax, e["time"].get<double>());
  if (tmax <= 0) tmax = 1;
  const int left = 20, width = 660;
  int h = 70 + 16 * int(events.size());
  H s = fmt::format(
      "<svg id=\"timeline\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 720 {}\" "
      "width=\"720\" height=\"{}\" role=\"img\" aria-label=\"Infraction timeline\">"
      "<line x1=\"{}\" y1=\"30\" x2=\"{}\" y2=\"30\" stroke=\"#444\"/>"
      "<text x=\"{}\" y=\"48\" font-size=\"11\">0 s</text>"
      "<text x=\"{}\" y=\"48\" font-size=\"11\" text-anchor=\"end\">{} s</text>",
      h, h, left, left + width, left, left + width, num(tmax, 1));
  int i = 0;
  for (const auto& e : events) {
    double t = e.contains("time") && e["time"].is_number() ? e["time"].get<double>() : 0;
    std::string kind = e.contains("kind") && e["kind"].is_string() ? e["kind"].get<std::string>() : "?";
    double x = left + width * t / tmax;
    s += fmt::format(
        "<circle class=\"event\" cx=\"{:.1f}\" cy=\"30\" r=\"5\" fill=\"#d62728\"><title>{} at {} s"
        "</title></circle><text x=\"{}\" y=\"{}\" font-size=\"11\">{} s: {}</text>",
        x, esc(kind), num(t, 2), left, 66 + 16 * i, num(t, 2), esc(kind));
    ++i;
  }
  return s + "</svg>";
}

H route_page(const RunInfo& run, const CampaignInfo& c, const StoredResult& r,
             const RouteFigures& f, const nlohmann::json& frames) {
  H b = fmt::format("<p><a href=\"campaign-{}.html\">Campaign {}</a></p>", c.id, esc(c.name));
  b += fmt::format("<h1>Route {} — {}</h1><p>run {} · variant {} · seed {} · attempt {}</p>",
                   r.route_index, esc(f.route_id), run.id, esc(run.variant), run.seed, r.attempt);
  b += "<div class=\"wrap\"><table id=\"figures\"><tbody>";
  auto row = [&](const std::string& k, const std::string& v) {
    b += "<tr><th>" + esc(k) + "</th><td>" + esc(v) + "</td></tr>";
  };
  row("Status", f.status);
  row("Scenario", f.scenario_name + " (" + f.scenario_type + ")");
  row("Driving score", num(f.score));
  row("Route completion", num(f.route_completion));
  row("Penalty", num(f.penalty, 4));
  row("Success", f.success ? "yes" : "no");
  row("Efficiency", f.efficiency < 0 ? "-" : num(f.efficiency));
  row("Comfort", f.comfort < 0 ? "-" : num(f.comfort * 100));
  row("Infractions", std::to_string(f.num_infractions));
  row("Route length (m)", num(f.route_length, 1));
  row("Game time (s)", num(f.duration_game, 1));
  if (r.record.contains("criticvla") && r.record["criticvla"].is_object() &&
      r.record["criticvla"].contains("agent_stats") && r.record["criticvla"]["agent_stats"].is_object())
    for (const auto& [k, v] : r.record["criticvla"]["agent_stats"].items()) {
      std::string text;
      if (v.is_object())
        for (const auto& [k2, v2] : v.items()) text += (text.empty() ? "" : ", ") + k2 + " " + (v2.is_string() ? v2.get<std::string>() : v2.dump());
      else
        text = v.is_string() ? v.get<std::string>() : v.dump();
      row("Agent: " + k, text);
    }
  b += "</tbody></table></div>";
  nlohmann::json events = nlohmann::json::array();
  if (r.record.contains("criticvla") && r.record["criticvla"].is_object() &&
      r.record["criticvla"].contains("events") && r.record["criticvla"]["events"].is_array())
    events = r.record["criticvla"]["events"];
  b += "<h2>Infraction timeline</h2>";
  if (events.empty())
    b += "<p>No events recorded.</p>";
  b += "<div class=\"wrap\">" + route_timeline(events, f.duration_game) + "</div>";
  if (r.record.contains("infractions") && r.record["infractions"].is_object()) {
    b += "<h2>Infraction messages</h2><ul>";
    for (const auto& [k, list] : r.record["infractions"].items())
      if (list.is_array())
        for (const auto& m : list)
          if (m.is_string()) b += "<li>" + esc(k) + ": " + esc(m.get<std::string>()) + "</li>";
    b += "</ul>";
  }
  return b + keyframe_section(frames);
}

double incbeta_cf(double a, double b, double x) {
  const double eps = 1e-14, tiny = 1e-300;
  double qab = a + b, qap = a + 1, qam = a - 1, c = 1, d = 1 - qab * x / qap;
  if (std::fabs(d) < tiny) d = tiny;
  d = 1 / d;
  double h = d;
  for (int m = 1; m <= 300; ++m) {
    int m2 = 2 * m;
    double aa = m * (b - m) * x / ((qam + m2) * (a + m2));
    d = 1 + aa * d;
    if (std::fabs(d) < tiny) d = tiny;
    c = 1 + aa / c;
    if (std::fabs(c) < tiny) c = tiny;
    d = 1 / d;
    h *= d * c;
    aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
    d = 1 + aa * d;
    if (std::fabs(d) < tiny) d = tiny;
    c = 1 + aa / c;
    if (std::fabs(c) < tiny) c = tiny;
    d = 1 / d;
    double del = d * c;
    h *= del;
    if (std::fabs(del - 1) < eps) break;
  }
  return h;
}

// Regularized incomplete beta I_x(a, b).
double incbeta(double a, double b, double x) {
  if (x <= 0) return 0;
  if (x >= 1) return 1;
  double bt = std::exp(std::lgamma(a + b) - std::lgamma(a) - std::lgamma(b) + a * std::log(x) +
                       b * std::log(1 - x));
  if (x < (a + 1) / (a + b + 2)) return bt * incbeta_cf(a, b, x) / a;
  return 1 - bt * incbeta_cf(b, a, 1 - x) / b;
}

// One metric over the nightly campaigns (oldest first): per-seed values and their statistic.
struct Trend {
  std::vector<SeedStat> st;
  std::vector<std::vector<double>> vals;
};

Trend nightly_trend(const std::vector<CampaignData>& nightly, const std::string& metric, double scale) {
  Trend t;
  for (const auto& d : nightly) {
    std::vector<double> v;
    for (const auto& e : d.entries)
      for (const auto& [k, x] : run_figures(e.score))
        if (k == metric && !std::isnan(x)) v.push_back(x * scale);
    t.st.push_back(seed_stat(v));
    t.vals.push_back(v);
  }
  return t;
}

// The trend as a line with its mean ± std band, a date under each campaign; W x Hh plot area.
H trend_svg(const Trend& t, const std::vector<CampaignData>& nightly, int W, int Hh, const std::string& id) {
  const auto& st = t.st;
  double lo = 1e300, hi = -1e300;
  for (const auto& s : st)
    if (s.n) lo = std::min(lo, s.mean - s.std), hi = std::max(hi, s.mean + s.std);
  if (lo > hi) lo = 0, hi = 1;
  if (hi - lo < 1e-9) lo -= 1, hi += 1;
  const int L = 50, T = 10;
  size_t n = nightly.size();
  auto X = [&](size_t i) { return L + (n == 1 ? W / 2.0 : double(W) * i / (n - 1)); };
  auto Y = [&](double v) { return T + Hh - Hh * (v - lo) / (hi - lo); };
  H svg = fmt::format(
      "<svg class=\"nightly\"{} xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {} {}\" "
      "width=\"{}\" height=\"{}\"><text x=\"4\" y=\"{}\" font-size=\"10\">{}</text>"
      "<text x=\"4\" y=\"{}\" font-size=\"10\">{}</text>",
      id.empty() ? "" : " id=\"" + id + "\"", W + L + 40, Hh + 50, W + L + 40, Hh + 50, T + 8, num(hi), T + Hh,
      num(lo));
  std::string band_up, band_dn, line;
  for (size_t i = 0; i < n; ++i) {
    if (!st[i].n) continue;
    band_up += fmt::format("{:.1f},{:.1f} ", X(i), Y(st[i].mean + st[i].std));
    band_dn = fmt::format("{:.1f},{:.1f} ", X(i), Y(st[i].mean - st[i].std)) + band_dn;
    line += fmt::format("{:.1f},{:.1f} ", X(i), Y(st[i].mean));
  }
  svg += "<polygon points=\"" + band_up + band_dn + "\" fill=\"#1f77b4\" opacity=\"0.2\"/>";
  svg += "<polyline points=\"" + line + "\" fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"2\"/>";
  for (size_t i = 0; i < n; ++i)
    svg += fmt::format("<text x=\"{:.1f}\" y=\"{}\" font-size=\"9\" text-anchor=\"middle\">{}</text>",
                       X(i), T + Hh + 20, esc(nightly[i].info.started.substr(0, 10)));
  return svg + "</svg>";
}

H nightly_page(const std::vector<CampaignData>& nightly) {
  H b = "<p><a href=\"index.html\">All campaigns</a></p><h1>Nightly dashboard</h1>";
  b += "<p>Regression rule: a metric regresses when the newest nightly campaign's mean is below "
       "the previous one's, Welch's t-test on the per-seed values gives p &lt; 0.05, AND the drop "
       "is larger than max(the two seed standard deviations). Band: mean ± std over seeds. DS and "
       "SR over the whole suite, a missing route counting 0.</p>";
  if (nightly.empty()) return b + "<p>No campaigns tagged nightly.</p>";
  struct M { const char* name; const char* label; double scale; };
  const M metrics[] = {{"driving_score", "DS", 1}, {"success_rate", "SR (%)", 100},
                       {"efficiency", "Efficiency", 1}, {"comfort", "Comfortness (%)", 100}};
  size_t n = nightly.size();
  for (const auto& m : metrics) {
    Trend t = nightly_trend(nightly, m.name, m.scale);
    b += "<h2>" + esc(m.label) + "</h2><div class=\"wrap\">" + trend_svg(t, nightly, 640, 200, "") + "</div>";
    if (n >= 2) {
      Comparison c = compare_seeds(t.vals[n - 2], t.vals[n - 1]);
      b += fmt::format("<p class=\"{}\">newest {} vs previous {}: p = {}, {}</p>",
                       c.regression ? "bad" : "ok", mean_pm(t.st[n - 1], 1), mean_pm(t.st[n - 2], 1),
                       num(c.p, 4), c.regression ? "REGRESSION" : "no regression");
    }
  }
  return b;
}

// The front page: every campaign's leaderboard summary, newest first, and the nightly DS trend
// beside it when there are nightly campaigns.
H index_page(const std::vector<CampaignData>& all, const std::vector<CampaignData>& nightly) {
  std::vector<const CampaignData*> order;
  for (const auto& d : all) order.push_back(&d);
  std::stable_sort(order.begin(), order.end(), [](const CampaignData* a, const CampaignData* b) {
    return a->info.started != b->info.started ? a->info.started > b->info.started : a->info.id > b->info.id;
  });
  H main = "<main><h2>Campaigns, newest first</h2>";
  if (order.empty()) main += "<p>No campaigns stored.</p>";
  main += "<div class=\"wrap\"><table id=\"campaigns\"><thead><tr><th>Campaign</th><th>Variant</th><th>Source</th>"
          "<th>DS</th><th>SR (%)</th><th>Seeds</th><th>Status</th></tr></thead><tbody>";
  for (const CampaignData* d : order) {
    std::string tags;
    for (const auto& t : d->info.tags) tags += (tags.empty() ? "" : ", ") + t;
    H head = fmt::format("<a href=\"campaign-{}.html\">{}</a><br><span class=\"note\">#{} · {} · {}{}</span>",
                         d->info.id, esc(d->info.name), d->info.id, esc(d->info.started.substr(0, 10)),
                         d->info.finished.empty() ? "running" : "finished",
                         tags.empty() ? "" : " · " + esc(tags));
    size_t rows = std::max<size_t>(1, d->variants.size());
    H first = fmt::format("<tr class=\"camp\"><td rowspan=\"{}\">{}</td>", rows, head);
    if (d->variants.empty()) main += first + "<td colspan=\"6\">no runs</td></tr>";
    for (size_t i = 0; i < d->variants.size(); ++i) {
      const VariantSummary& v = d->variants[i];
      std::string seeds;  // how many, then which: "3 (0,1,2)"
      for (size_t k = 0; k < v.seeds.size(); ++k) seeds += (k ? "," : "") + std::to_string(v.seeds[k]);
      seeds = fmt::format("{} ({})", v.seeds.size(), seeds);
      int n = int(v.runs.size());
      std::string status = v.incomplete_runs
                               ? fmt::format("<span class=\"inc\">incomplete ({} of {} runs; {} routes "
                                             "missing)</span>",
                                             v.incomplete_runs, n, variant_missing(*d, v))
                               : (d->info.finished.empty() ? std::string("running") : std::string("complete"));
      main += (i == 0 ? first : H("<tr>")) +
              fmt::format("<td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>", esc(v.variant),
                          esc(variant_source(*d, v)), mean_pm(v.figure("driving_score"), 1),
                          mean_pm(v.figure("success_rate"), 100), esc(seeds), status);
    }
  }
  main += "</tbody></table></div><p class=\"note\">DS and SR: mean ± std over seeds, over the whole "
          "suite (a missing route counts 0), as on each campaign's leaderboard.</p></main>";
  H aside = "<aside id=\"nightly-trend\"><h2>Nightly</h2>";
  if (nightly.empty()) {
    aside += "<p>No campaigns tagged nightly.</p>";
  } else {
    Trend t = nightly_trend(nightly, "driving_score", 1);
    const SeedStat& last = t.st.back();
    aside += fmt::format("<p>DS over {} nightly campaigns; newest {}.</p>", nightly.size(), mean_pm(last, 1)) +
             trend_svg(t, nightly, 220, 90, "trend-ds");
    if (nightly.size() >= 2) {
      Comparison c = compare_seeds(t.vals[t.vals.size() - 2], t.vals.back());
      aside += fmt::format("<p class=\"{}\">{}</p>", c.regression ? "bad" : "ok",
                           c.regression ? "REGRESSION against the previous night" : "no regression");
    }
    aside += "<p><a href=\"nightly.html\">Nightly dashboard</a></p>";
  }
  aside += "</aside>";
  return "<h1>criticvla results</h1><p><a href=\"nightly.html\">Nightly dashboard</a> · "
         "<a href=\"reproduction.html\">Reproduction of the paper</a></p><div class=\"front\">" +
         main + aside + "</div>";
}

bool has_tag(const CampaignInfo& c, const std::string& t) {
  return std::find(c.tags.begin(), c.tags.end(), t) != c.tags.end();
}

}  // namespace

double welch_p_value(const std::vector<double>& a, const std::vector<double>& b) {
  SeedStat sa = seed_stat(a), sb = seed_stat(b);
  if (sa.n < 2 || sb.n < 2) return 1;
  double va = sa.std * sa.std / sa.n, vb = sb.std * sb.std / sb.n;
  double diff = sa.mean - sb.mean;
  if (va + vb <= 0) return std::fabs(diff) > 0 ? 0 : 1;
  double t = diff / std::sqrt(va + vb);
  double df = (va + vb) * (va + vb) /
              (va * va / (sa.n - 1) + vb * vb / (sb.n - 1));
  return incbeta(df / 2, 0.5, df / (df + t * t));
}

Comparison compare_seeds(const std::vector<double>& prev, const std::vector<double>& now,
                         double alpha) {
  Comparison c;
  SeedStat a = seed_stat(prev), b = seed_stat(now);
  c.prev_mean = a.mean, c.new_mean = b.mean, c.prev_std = a.std, c.new_std = b.std;
  c.prev_n = a.n, c.new_n = b.n;
  c.p = welch_p_value(prev, now);
  double drop = a.mean - b.mean;
  c.regression = a.n >= 2 && b.n >= 2 && drop > 0 && c.p < alpha && drop > std::max(a.std, b.std);
  return c;
}

Result<std::vector<double>> campaign_metric(Store& store, int64_t campaign_id,
                                            const std::string& metric) {
  auto rs = store.runs(campaign_id);
  if (!rs) return rs.status();
  std::vector<double> out;
  bool known = false;
  for (const auto& r : *rs) {
    auto e = score_stored_run(store, r.id);
    if (!e) return e.status();
    for (const auto& [k, v] : run_figures(e->score))
      if (k == metric) {
        known = true;
        if (!std::isnan(v)) out.push_back(v);
      }
  }
  if (!known && !rs->empty()) return Status::error("unknown metric '" + metric + "'");
  return out;
}

Result<SiteStats> build_site(Store& store, const std::string& out_dir, const SiteOptions& opt) {
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) return Status::error("cannot create " + out_dir + ": " + ec.message());
  SiteStats stats;
  Paper paper = load_paper(opt.paper_results);
  auto cs = store.campaigns();
  if (!cs) return cs.status();
  std::vector<CampaignData> all;
  for (const auto& c : *cs) {
    auto d = load_campaign(store, c);
    if (!d) return d.status();
    all.push_back(std::move(*d));
  }
  // Imported CARLA runs go beside our campaigns' per-scenario results.
  std::vector<ScenarioSeries> imported;
  for (const auto& d : all)
    for (size_t i = 0; i < d.runs.size(); ++i)
      if (is_imported(d.runs[i])) imported.push_back(imported_series(d.runs[i], d.entries[i].score));
  std::vector<CampaignData> nightly;
  for (const auto& d : all) {
    const CampaignInfo& c = d.info;
    H body = campaign_page(d, paper, imported_campaign(d) ? std::vector<ScenarioSeries>() : imported);
    // Route links per run (replaces the empty run tables' placeholder).
    H links;
    for (const auto& r : d.runs) {
      auto results = store.results(r.id);
      if (!results) return results.status();
      links += fmt::format("<h3>Routes of run {} ({} seed {})</h3><div class=\"wrap\"><table "
                           "class=\"routes\"><thead><tr><th>Route</th><th>Route id</th><th>Scenario</th>"
                           "<th>Town</th><th>Status</th><th>DS</th><th>RC</th><th>Infractions</th></tr></thead><tbody>",
                           r.id, esc(r.variant), r.seed);
      for (const auto& res : *results) {
        auto f = route_figures(res.record);
        if (!f) continue;
        links += fmt::format(
            "<tr><td><a href=\"{}\">{}</a></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>"
            "<td>{}</td></tr>",
            route_page_name(r.id, res.route_index), res.route_index, esc(f->route_id), esc(f->scenario_name),
            esc(res.record.value("town_name", std::string())), esc(f->status), num(f->score),
            num(f->route_completion), f->num_infractions);
        if (opt.route_pages) {
          auto log = store.frames(r.id, res.route_index);
          if (!log) return log.status();
          Status w = write_file(fs::path(out_dir) / route_page_name(r.id, res.route_index),
                                page("Route " + f->route_id, route_page(r, c, res, *f, *log ? (*log)->frames : nlohmann::json())));
          if (!w) return w;
          ++stats.pages;
        }
        ++stats.routes;
      }
      links += "</tbody></table></div>";
      ++stats.runs;
    }
    Status w = write_file(fs::path(out_dir) / fmt::format("campaign-{}.html", c.id),
                          page("Campaign " + c.name, body + "<h2>Routes</h2>" + links));
    if (!w) return w;
    ++stats.pages;
    ++stats.campaigns;
    if (has_tag(c, "nightly")) nightly.push_back(d);
  }
  std::sort(nightly.begin(), nightly.end(), [](const CampaignData& a, const CampaignData& b) {
    return a.info.started != b.info.started ? a.info.started < b.info.started : a.info.id < b.info.id;
  });
  Status w = write_file(fs::path(out_dir) / "index.html", page("criticvla results", index_page(all, nightly)));
  if (!w) return w;
  w = write_file(fs::path(out_dir) / "nightly.html", page("Nightly dashboard", nightly_page(nightly)));
  if (!w) return w;
  ReproductionOptions ro;
  ro.paper_results = opt.paper_results;
  ro.core_indices = opt.core_indices;
  auto repro = compute_reproduction(store, ro);
  if (!repro) return repro.status();
  w = write_file(fs::path(out_dir) / "reproduction.html",
                 page("Reproduction of the CriticVLA paper", reproduction_html(*repro)));
  if (!w) return w;
  stats.pages += 3;
  return stats;
}

}  // namespace cvla::web
