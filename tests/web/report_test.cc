// `criticvla report` and `criticvla nightly compare` end to end: a database built through the
// Store API with hand-made records (tests/results/records.h), the binary run on it, the HTML read.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include "tests/cli_run.h"
#include <sys/wait.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "results/store.h"
#include "tests/results/records.h"
#include "web/site.h"

namespace cvla {
namespace {

using testing::Rec;
using testing::TempDir;
namespace fs = std::filesystem;

using testing::Ran;
using testing::run_cmd;
using testing::slurp;

std::string q(const std::string& s) { return "'" + s + "'"; }

// A record with one vehicle collision at t = 12.5 s in criticvla.events.
nlohmann::json collision_record(int route, double rc) {
  Rec r;
  r.route = route;
  r.type = "ParkingCutIn";
  r.rc = rc;
  r.events = {{"collisions_vehicle", 1}};
  auto j = testing::record(r);
  j["criticvla"]["events"].push_back({{"kind", "collisions_vehicle"},
                                      {"time", 12.5},
                                      {"x", 1.0},
                                      {"y", 2.0},
                                      {"other_id", "7"},
                                      {"value", 0.0},
                                      {"source", 0},
                                      {"message", j["infractions"]["collisions_vehicle"][0]}});
  j["criticvla"]["agent_stats"] = {{"critiques", 7}, {"risks_flagged", {{"speed", 3}, {"collision", 1}}},
                                   {"note", "<b>x</b>"}};
  return j;
}

int64_t add_run(Store& s, int64_t campaign, const std::string& variant, uint64_t seed,
                std::vector<int> routes, nlohmann::json config = {{"agent", "cruise"}}) {
  RunInfo r;
  r.campaign_id = campaign;
  r.variant = variant;
  r.variant_config = std::move(config);
  r.config_hash = "0123456789abcdef";
  r.seed = seed;
  r.suite = "unit";
  r.routes = std::move(routes);
  auto id = s.add_run(r);
  EXPECT_TRUE(id) << id.message();
  return id ? *id : 0;
}

void put(Store& s, int64_t run, const nlohmann::json& rec) {
  auto ok = s.put_result(run, rec["index"].get<int>(), rec, 1);
  ASSERT_TRUE(ok) << ok.message();
}

const char* kHostile = "<script>alert(1)</script>";

// Campaign "main": variant "base" seeds 0 and 1 (DS 65 and 100 -> 82.50 ± 24.75; SR 50% and
// 100% -> 75.00 ± 35.36); the hostile variant, one seed, route 2 missing (incomplete).
std::string make_db(const TempDir& t) {
  std::string db = t.file("r.db");
  auto s = Store::open(db, Store::Mode::ReadWrite);
  EXPECT_TRUE(s) << s.message();
  CampaignInfo c;
  c.name = "main";
  c.code_version = "test";
  c.host = "h";
  c.started = "2026-12-01T00:00:00Z";
  auto cid = (*s)->create_campaign(c);
  EXPECT_TRUE(cid) << cid.message();
  Rec ok1;
  ok1.route = 1;
  int64_t r0 = add_run(**s, *cid, "base", 0, {1, 2});
  put(**s, r0, testing::record(ok1));
  put(**s, r0, collision_record(2, 50));  // 50 x 0.6 = 30
  int64_t r1 = add_run(**s, *cid, "base", 1, {1, 2});
  put(**s, r1, testing::record(ok1));
  Rec ok2;
  ok2.route = 2;
  ok2.type = "ParkingCutIn";
  put(**s, r1, testing::record(ok2));
  int64_t r2 = add_run(**s, *cid, kHostile, 0, {1, 2});
  put(**s, r2, testing::record(ok1));
  EXPECT_TRUE((*s)->finish_campaign(*cid));
  return db;
}

TEST(Report, WritesTablesChartAndRoutePages) {
  TempDir t;
  std::string db = make_db(t);
  std::string before = slurp(db);
  std::string out = t.file("site");
  Ran r = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(db), q(out)));
  ASSERT_EQ(r.rc, 0) << r.out;
  EXPECT_EQ(slurp(db), before) << "the report must not modify the database";
  std::string index = slurp(out + "/index.html");
  EXPECT_NE(index.find("campaign-1.html"), std::string::npos);
  EXPECT_NE(index.find("main"), std::string::npos);
  std::string page = slurp(out + "/campaign-1.html");
  EXPECT_NE(page.find("id=\"leaderboard\""), std::string::npos);
  EXPECT_NE(page.find("82.50 ± 24.75"), std::string::npos) << "DS mean ± std";
  EXPECT_NE(page.find("75.00 ± 35.36"), std::string::npos) << "SR mean ± std";
  EXPECT_NE(page.find("95.00 ± 0.00"), std::string::npos) << "efficiency";
  EXPECT_NE(page.find("incomplete"), std::string::npos);
  EXPECT_NE(page.find("CARLA (paper)"), std::string::npos);
  EXPECT_NE(page.find("88.02"), std::string::npos) << "CriticVLA's paper DS";
  EXPECT_NE(page.find("id=\"abilities\""), std::string::npos);
  EXPECT_NE(page.find("<svg id=\"scenario-chart\""), std::string::npos);
  EXPECT_NE(page.find("ParkingCutIn"), std::string::npos);
  EXPECT_EQ(page.find("http://"), page.find("http://www.w3.org/2000/svg"))
      << "no external resources";
  EXPECT_EQ(page.find("<script"), std::string::npos);
  std::string route = slurp(out + "/route-1-2.html");
  EXPECT_NE(route.find("Failed - TickRuntime"), std::string::npos);
  EXPECT_NE(route.find("id=\"timeline\""), std::string::npos);
  EXPECT_NE(route.find("12.50 s: collisions_vehicle"), std::string::npos);
  EXPECT_NE(route.find("<th>Agent: critiques</th><td>7</td>"), std::string::npos) << "agent statistics";
  EXPECT_NE(route.find("collision 1, speed 3"), std::string::npos);
  EXPECT_NE(route.find("&lt;b&gt;x&lt;/b&gt;"), std::string::npos);
  EXPECT_EQ(route.find("<b>x</b>"), std::string::npos);
  EXPECT_TRUE(fs::exists(out + "/nightly.html"));
}

// A variant planned with a setting that is not in the paper carries its departures in the run's
// variant_config (Variant::departures); the leaderboard marks it and leaves the paper's alone.
TEST(Report, AVariantThatDepartsFromThePaperIsMarked) {
  TempDir t;
  std::string db = t.file("d.db");
  {
    auto s = Store::open(db, Store::Mode::ReadWrite);
    ASSERT_TRUE(s) << s.message();
    CampaignInfo c;
    c.name = "departs";
    c.started = "2026-12-01T00:00:00Z";
    auto cid = (*s)->create_campaign(c);
    ASSERT_TRUE(cid);
    Rec ok;
    ok.route = 1;
    int64_t paper = add_run(**s, *cid, "paper", 0, {1}, {{"agent", "criticvla"}, {"settings", nlohmann::json::object()}});
    put(**s, paper, testing::record(ok));
    int64_t gated = add_run(**s, *cid, "gated", 0, {1},
                            {{"agent", "criticvla"},
                             {"settings", {{"agent.gate", "risk"}}},
                             {"departures", {"agent.gate=risk"}}});
    put(**s, gated, testing::record(ok));
    ASSERT_TRUE((*s)->finish_campaign(*cid));
  }
  std::string out = t.file("site");
  Ran r = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(db), q(out)));
  ASSERT_EQ(r.rc, 0) << r.out;
  std::string page = slurp(out + "/campaign-1.html");
  EXPECT_NE(page.find("gated <span class=\"inc\" title=\"agent.gate=risk\">departs from the paper: agent.gate=risk"),
            std::string::npos);
  EXPECT_EQ(page.find("paper <span"), std::string::npos) << "the paper's method is not marked";
  size_t n = 0;
  for (size_t at = page.find("departs from the paper"); at != std::string::npos; at = page.find("departs from the paper", at + 1)) ++n;
  EXPECT_EQ(n, 1u);
}

TEST(Report, HostileTextIsEscaped) {
  TempDir t;
  std::string db = make_db(t);
  std::string out = t.file("site");
  Ran r = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(db), q(out)));
  ASSERT_EQ(r.rc, 0) << r.out;
  for (const auto& e : fs::directory_iterator(out)) {
    std::string s = slurp(e.path().string());
    EXPECT_EQ(s.find("<script"), std::string::npos) << e.path();
  }
  std::string page = slurp(out + "/campaign-1.html");
  EXPECT_NE(page.find("&lt;script&gt;alert(1)&lt;/script&gt;"), std::string::npos);
  EXPECT_EQ(web::html_escape("a<b>&\"'"), "a&lt;b&gt;&amp;&quot;&#39;");
}

TEST(Report, BadInputIsOneLineExit2) {
  TempDir t;
  Ran r = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(t.file("none.db")),
                              q(t.file("o"))));
  EXPECT_EQ(r.rc, 2);
  EXPECT_EQ(r.out.rfind("criticvla: ", 0), 0u) << r.out;
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
  EXPECT_FALSE(fs::exists(t.file("none.db")));
  {
    std::ofstream f(t.file("bad.db"));
    f << "this is not sqlite at all, just some text padding padding padding padding padding";
  }
  r = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(t.file("bad.db")),
                          q(t.file("o"))));
  EXPECT_EQ(r.rc, 2);
  EXPECT_EQ(r.out.rfind("criticvla: ", 0), 0u) << r.out;
  // A newer schema version (set with Python's sqlite3 when available).
  std::string db = make_db(t);
  if (run_cmd("python3 -c 'import sqlite3'").rc == 0) {
    Ran p = run_cmd("python3 -c \"import sqlite3,sys; c=sqlite3.connect(sys.argv[1]); "
                    "c.execute('PRAGMA user_version=999'); c.commit()\" " + q(db));
    ASSERT_EQ(p.rc, 0) << p.out;
    r = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(db), q(t.file("o2"))));
    EXPECT_EQ(r.rc, 2) << r.out;
    EXPECT_EQ(r.out.rfind("criticvla: ", 0), 0u) << r.out;
    EXPECT_NE(r.out.find("newer"), std::string::npos) << r.out;
  }
}

// Nightly campaigns, one route per run; per-seed DS = RC (failed routes without infractions).
std::string nightly_db(const TempDir& t, const std::vector<std::vector<double>>& nights) {
  std::string db = t.file("n.db");
  auto s = Store::open(db, Store::Mode::ReadWrite);
  EXPECT_TRUE(s) << s.message();
  for (size_t i = 0; i < nights.size(); ++i) {
    CampaignInfo c;
    c.name = "nightly";
    c.tags = {"nightly"};
    c.started = fmt::format("2026-12-{:02d}T00:00:00Z", int(i) + 1);
    auto cid = (*s)->create_campaign(c);
    EXPECT_TRUE(cid) << cid.message();
    for (size_t k = 0; k < nights[i].size(); ++k) {
      int64_t run = add_run(**s, *cid, "base", k, {1});
      Rec rec;
      rec.route = 1;
      rec.rc = nights[i][k];
      put(**s, run, testing::record(rec));
    }
  }
  return db;
}

TEST(Nightly, CompareFlagsOnlyDropsBeyondNoise) {
  {
    TempDir t;
    std::string db = nightly_db(t, {{90, 92, 94}, {50, 52, 48}});
    Ran r = run_cmd(fmt::format("{} nightly compare --db {} --metric ds", CVLA_BINARY, q(db)));
    EXPECT_EQ(r.rc, 1) << r.out;
    EXPECT_NE(r.out.find("REGRESSION"), std::string::npos) << r.out;
    EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
    Ran site = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(db), q(t.file("s"))));
    ASSERT_EQ(site.rc, 0) << site.out;
    std::string n = slurp(t.file("s") + "/nightly.html");
    EXPECT_NE(n.find("Welch"), std::string::npos);
    EXPECT_NE(n.find("REGRESSION"), std::string::npos);
    EXPECT_NE(n.find("<polygon"), std::string::npos) << "seed band";
  }
  {
    TempDir t;
    std::string db = nightly_db(t, {{60, 70, 80}, {58, 68, 78}});
    Ran r = run_cmd(fmt::format("{} nightly compare --db {} --metric ds", CVLA_BINARY, q(db)));
    EXPECT_EQ(r.rc, 0) << r.out;
    EXPECT_NE(r.out.find("ok"), std::string::npos) << r.out;
    r = run_cmd(fmt::format("{} nightly compare --db {}", CVLA_BINARY, q(db)));
    EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 4) << r.out;
  }
}

TEST(Nightly, WelchMatchesReference) {
  // Welch: t = 2.2514, df = 5.5208, two-sided p = 0.06913 (numerical integration of the t pdf).
  double p = web::welch_p_value({1, 2, 3, 4}, {2, 4, 6, 8, 10});
  EXPECT_NEAR(p, 0.06913, 1e-4);
  EXPECT_DOUBLE_EQ(web::welch_p_value({1}, {2, 3}), 1.0);
  // Significant but within the noise: no regression.
  auto c = web::compare_seeds({10, 10.1, 9.9, 10, 10.05}, {9.95, 10.0, 9.9, 9.92, 9.97});
  EXPECT_FALSE(c.regression);
}

// Headless Chromium on a page of the site (no network, a fresh profile): its DOM after load,
// and a screenshot at 1200x900 that must be a real image.
std::string chromium_flags(const TempDir& t) {
  return fmt::format(
      "/usr/bin/chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run "
      "--disable-background-networking --disable-component-update --disable-sync "
      "--user-data-dir={}",
      q(t.file("profile")));
}
Ran chromium_dom(const TempDir& t, const std::string& file) {
  return run_cmd(fmt::format("timeout 120 {} --dump-dom {} 2>/dev/null", chromium_flags(t), q("file://" + file)));
}
void expect_screenshot(const TempDir& t, const std::string& file, const std::string& shot) {
  std::string log = shot + ".log";
  Ran s = run_cmd(fmt::format("timeout 120 {} --screenshot={} --window-size=1200,900 {} >{} 2>&1", chromium_flags(t),
                              q(shot), q("file://" + file), q(log)));
  EXPECT_EQ(s.rc, 0) << slurp(log);
  ASSERT_TRUE(fs::exists(shot)) << slurp(log);
  EXPECT_GT(fs::file_size(shot), 1000u);
}

TEST(Report, HeadlessChromiumRendersTablesAndChart) {
  if (!fs::exists("/usr/bin/chromium")) GTEST_SKIP() << "/usr/bin/chromium is not installed";
  TempDir t;
  std::string db = make_db(t);
  std::string out = t.file("site");
  Ran r = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(db), q(out)));
  ASSERT_EQ(r.rc, 0) << r.out;
  Ran dom = chromium_dom(t, out + "/campaign-1.html");
  ASSERT_EQ(dom.rc, 0) << dom.out;
  EXPECT_NE(dom.out.find("id=\"leaderboard\""), std::string::npos);
  EXPECT_NE(dom.out.find("id=\"abilities\""), std::string::npos);
  EXPECT_NE(dom.out.find("id=\"scenario-chart\""), std::string::npos);
  EXPECT_NE(dom.out.find("<rect class=\"bar\""), std::string::npos);
  EXPECT_NE(dom.out.find("82.50 ± 24.75"), std::string::npos);
  EXPECT_NE(dom.out.find("CARLA (paper)"), std::string::npos);
  EXPECT_EQ(dom.out.find("<script>alert"), std::string::npos);
  expect_screenshot(t, out + "/campaign-1.html", t.file("shot.png"));
}

}  // namespace
}  // namespace cvla

namespace cvla {
namespace {

// The front page: every campaign's leaderboard summary, newest first, links, and the nightly
// trend beside it (two nightly campaigns and "main" from make_db in one database).
std::string front_db(const TempDir& t) {
  std::string db = make_db(t);
  auto s = Store::open(db, Store::Mode::ReadWrite);
  EXPECT_TRUE(s) << s.message();
  for (int night = 0; night < 2; ++night) {
    CampaignInfo c;
    c.name = fmt::format("nightly-{}", night);
    c.tags = {"nightly"};
    c.started = fmt::format("2026-12-{:02d}T00:00:00Z", 10 + night);
    auto cid = (*s)->create_campaign(c);
    EXPECT_TRUE(cid) << cid.message();
    for (uint64_t seed = 0; seed < 2; ++seed) {
      int64_t run = add_run(**s, *cid, "nightly", seed, {1});
      Rec rec;
      rec.route = 1;
      rec.rc = 60 + 10 * night + 5 * seed;
      put(**s, run, testing::record(rec));
    }
    EXPECT_TRUE((*s)->finish_campaign(*cid));
  }
  return db;
}

TEST(Report, FrontPageShowsEachLeaderboardNewestFirstWithTheNightlyTrend) {
  TempDir t;
  std::string db = front_db(t);
  std::string out = t.file("site");
  Ran r = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(db), q(out)));
  ASSERT_EQ(r.rc, 0) << r.out;
  std::string index = slurp(out + "/index.html");
  size_t n1 = index.find("campaign-3.html"), n0 = index.find("campaign-2.html"), m = index.find("campaign-1.html");
  ASSERT_NE(m, std::string::npos);
  EXPECT_LT(n1, n0) << "newest first";
  EXPECT_LT(n0, m);
  EXPECT_NE(index.find("<td>base</td><td>criticvla (sim)</td><td>82.50 ± 24.75</td><td>75.00 ± 35.36</td><td>2 (0,1)</td>"
                       "<td>complete</td>"),
            std::string::npos)
      << "variant, source, DS, SR, seeds, status";
  EXPECT_NE(index.find("incomplete (1 of 1 runs; 1 of 2 routes missing)"), std::string::npos);
  EXPECT_NE(index.find("id=\"nightly-trend\""), std::string::npos);
  EXPECT_NE(index.find("<svg class=\"nightly\" id=\"trend-ds\""), std::string::npos);
  EXPECT_NE(index.find("newest 72.50 ± 3.54"), std::string::npos) << "DS of the newest night";
  EXPECT_NE(index.find("href=\"nightly.html\""), std::string::npos);
  EXPECT_EQ(index.find("<script"), std::string::npos);
  // No nightly campaigns: the aside says so.
  TempDir t2;
  std::string plain = make_db(t2);
  ASSERT_EQ(run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(plain), q(t2.file("s")))).rc, 0);
  EXPECT_NE(slurp(t2.file("s") + "/index.html").find("No campaigns tagged nightly."), std::string::npos);
}

TEST(Report, HeadlessChromiumRendersTheFrontPage) {
  if (!fs::exists("/usr/bin/chromium")) GTEST_SKIP() << "/usr/bin/chromium is not installed";
  TempDir t;
  std::string db = front_db(t);
  std::string out = t.file("site");
  Ran r = run_cmd(fmt::format("{} report --db {} --out {}", CVLA_BINARY, q(db), q(out)));
  ASSERT_EQ(r.rc, 0) << r.out;
  Ran dom = chromium_dom(t, out + "/index.html");
  ASSERT_EQ(dom.rc, 0) << dom.out;
  EXPECT_NE(dom.out.find("id=\"campaigns\""), std::string::npos);
  EXPECT_NE(dom.out.find("id=\"nightly-trend\""), std::string::npos);
  EXPECT_NE(dom.out.find("<polyline"), std::string::npos);
  EXPECT_NE(dom.out.find("82.50 ± 24.75"), std::string::npos);
  std::string shot = t.file("front.png");
  expect_screenshot(t, out + "/index.html", shot);
  if (const char* keep = std::getenv("CVLA_KEEP_SCREENSHOT")) fs::copy_file(shot, keep, fs::copy_options::overwrite_existing);
}

}  // namespace
}  // namespace cvla
