// The SQLite store: create / plan / put / duplicate / reopen / pending jobs; a v1 database made
// by hand migrates forward; a newer schema, a corrupt file, a foreign SQLite file and a missing
// file are refused with one line and left untouched; ReadOnly never writes (and reads a v2 file as
// it is); analyses are validated, put and read back newest first; a writer killed
// with SIGKILL mid-loop leaves an intact file holding every result it had acknowledged.
#include "results/store.h"

#include <fcntl.h>
#include <gtest/gtest.h>

#include "tests/cli_run.h"
#include <signal.h>
#include <sqlite3.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <set>

#include "records.h"
#include "theorem_report.h"
#include "results/scoring.h"

using namespace cvla;
using cvla::testing::Rec;
using cvla::testing::record;
using cvla::testing::TempDir;

namespace {

std::unique_ptr<Store> open_rw(const std::string& path, StoreOptions o = StoreOptions()) {
  auto s = Store::open(path, Store::Mode::ReadWrite, o);
  EXPECT_TRUE(s.is_ok()) << s.message();
  return s.is_ok() ? std::move(s).value() : nullptr;
}

int64_t make_campaign(Store& s, const std::string& name = "c1") {
  CampaignInfo c;
  c.name = name;
  c.spec_text = "suite = \"smoke\"\n";
  c.code_version = "v-test";
  c.host = "host-a";
  c.tags = {"nightly"};
  auto id = s.create_campaign(c);
  EXPECT_TRUE(id.is_ok()) << id.message();
  return id.is_ok() ? *id : 0;
}

int64_t make_run(Store& s, int64_t campaign, std::vector<int> routes, uint64_t seed = 0,
                 const std::string& variant = "base") {
  RunInfo r;
  r.campaign_id = campaign;
  r.variant = variant;
  r.variant_config = {{"agent", "cruise"}, {"speed", 8}};
  r.config_hash = "abc";
  r.seed = seed;
  r.suite = "unit";
  r.routes = std::move(routes);
  auto id = s.add_run(r);
  EXPECT_TRUE(id.is_ok()) << id.message();
  return id.is_ok() ? *id : 0;
}

RunInfo run_of(int64_t campaign) {
  RunInfo r;
  r.campaign_id = campaign;
  return r;
}

Rec rec(int route, double rc = 100) {
  Rec r;
  r.route = route;
  r.rc = rc;
  return r;
}

using cvla::testing::slurp;

struct FileState {
  bool exists = false;
  off_t size = 0;
  struct timespec mtime {};
  std::string bytes;
  bool operator==(const FileState& o) const {
    return exists == o.exists && size == o.size && mtime.tv_sec == o.mtime.tv_sec &&
           mtime.tv_nsec == o.mtime.tv_nsec && bytes == o.bytes;
  }
};
FileState state(const std::string& path) {
  FileState s;
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return s;
  s.exists = true;
  s.size = st.st_size;
  s.mtime = st.st_mtim;
  s.bytes = slurp(path);
  return s;
}

// Raw SQLite access for the tests that build or inspect files by hand.
struct Raw {
  sqlite3* db = nullptr;
  explicit Raw(const std::string& path) { sqlite3_open(path.c_str(), &db); }
  ~Raw() { sqlite3_close(db); }
  void exec(const std::string& sql) {
    char* err = nullptr;
    ASSERT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK) << (err ? err : "");
  }
  std::string text(const std::string& sql) {
    sqlite3_stmt* s = nullptr;
    std::string out;
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr) == SQLITE_OK && sqlite3_step(s) == SQLITE_ROW &&
        sqlite3_column_text(s, 0))
      out = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
    sqlite3_finalize(s);
    return out;
  }
};

}  // namespace

TEST(Store, CreatePlanPutDuplicateReopenPending) {
  TempDir t;
  std::string db = t.file("r.db");
  int64_t cid, rid;
  {
    auto s = open_rw(db);
    ASSERT_TRUE(s);
    EXPECT_EQ(s->schema_version(), Store::current_schema_version());
    cid = make_campaign(*s);
    rid = make_run(*s, cid, {0, 1, 2, 3}, 7);
    auto ok = s->put_result(rid, 1, record(rec(1)), 1);
    ASSERT_TRUE(ok.is_ok()) << ok.message();
    EXPECT_TRUE(*ok);
    // A duplicate (run, route) returns false and changes nothing.
    Rec other = rec(1, 40);
    auto dup = s->put_result(rid, 1, record(other), 2);
    ASSERT_TRUE(dup.is_ok()) << dup.message();
    EXPECT_FALSE(*dup);
    EXPECT_TRUE(*s->put_result(rid, 3, record(rec(3, 30)), 2));
    // Errors: unknown run, unplanned route, a record of another route, an invalid record.
    auto e1 = s->put_result(999, 0, record(rec(0)), 1);
    EXPECT_NE(e1.message().find("run 999 does not exist"), std::string::npos) << e1.message();
    auto e2 = s->put_result(rid, 9, record(rec(9)), 1);
    EXPECT_NE(e2.message().find("has no planned route 9"), std::string::npos) << e2.message();
    auto e3 = s->put_result(rid, 2, record(rec(0)), 1);
    EXPECT_NE(e3.message().find("the record is route 0"), std::string::npos) << e3.message();
    nlohmann::json bad = record(rec(2));
    bad.erase("scores");
    auto e4 = s->put_result(rid, 2, bad, 1);
    EXPECT_NE(e4.message().find("field 'scores' is missing"), std::string::npos) << e4.message();
    EXPECT_NE(s->add_run(run_of(4242)).message().find("campaign 4242 does not exist"), std::string::npos);
  }
  auto s = Store::open(db, Store::Mode::ReadWrite);
  ASSERT_TRUE(s.is_ok()) << s.message();
  Store& st = **s;
  auto cs = st.campaigns();
  ASSERT_TRUE(cs.is_ok());
  ASSERT_EQ(cs->size(), 1u);
  EXPECT_EQ((*cs)[0].name, "c1");
  EXPECT_EQ((*cs)[0].tags, std::vector<std::string>({"nightly"}));
  EXPECT_EQ((*cs)[0].host, "host-a");
  EXPECT_FALSE((*cs)[0].started.empty());
  EXPECT_TRUE((*cs)[0].finished.empty());
  auto found = st.find_campaign("c1");
  ASSERT_TRUE(found.is_ok() && found->has_value());
  EXPECT_EQ((**found).id, cid);
  EXPECT_FALSE(st.find_campaign("nope")->has_value());
  auto run = st.run(rid);
  ASSERT_TRUE(run.is_ok());
  EXPECT_EQ(run->routes, std::vector<int>({0, 1, 2, 3}));
  EXPECT_EQ(run->seed, 7u);
  EXPECT_EQ(run->variant_config["speed"], 8);
  EXPECT_EQ(run->source, "criticvla");
  auto rs = st.results(rid);
  ASSERT_TRUE(rs.is_ok());
  ASSERT_EQ(rs->size(), 2u);
  EXPECT_EQ((*rs)[0].route_index, 1);
  EXPECT_EQ((*rs)[0].attempt, 1);  // the first result stayed
  EXPECT_EQ((*rs)[0].record, record(rec(1)));
  EXPECT_EQ((*rs)[1].attempt, 2);
  auto jobs = st.jobs(cid);
  ASSERT_TRUE(jobs.is_ok());
  ASSERT_EQ(jobs->size(), 4u);
  EXPECT_FALSE((*jobs)[0].done);
  EXPECT_TRUE((*jobs)[1].done);
  auto pending = st.pending_jobs(cid);
  ASSERT_TRUE(pending.is_ok());
  std::vector<int> p;
  for (const auto& j : *pending) p.push_back(j.route_index);
  EXPECT_EQ(p, std::vector<int>({0, 2}));
  // The indexed figures equal the ones read from the records.
  auto fs = st.figures(rid);
  ASSERT_TRUE(fs.is_ok());
  ASSERT_EQ(fs->size(), 2u);
  auto direct = route_figures((*rs)[1].record);
  EXPECT_EQ((*fs)[1].score, direct->score);
  EXPECT_EQ((*fs)[1].status, "Failed - TickRuntime");
  EXPECT_EQ((*fs)[1].route_points, 200);
  EXPECT_EQ((*fs)[1].efficiency, direct->efficiency);
  EXPECT_EQ((*fs)[1].attempt, 2);
  // Scored: 2 of 4 planned -> incomplete.
  auto e = score_stored_run(st, rid);
  ASSERT_TRUE(e.is_ok());
  EXPECT_FALSE(e->score.complete);
  EXPECT_DOUBLE_EQ(e->score.driving_score, (100 + 30) / 4.0);
  EXPECT_TRUE(st.finish_campaign(cid).is_ok());
  EXPECT_FALSE(st.campaign(cid)->finished.empty());
  EXPECT_NE(st.campaign(77).message().find("campaign 77 does not exist"), std::string::npos);
  EXPECT_NE(st.run(77).message().find("run 77 does not exist"), std::string::npos);
  EXPECT_NE(st.jobs(77).message().find("campaign 77 does not exist"), std::string::npos);
}

TEST(Store, BatchIsAllOrNothing) {
  TempDir t;
  auto s = open_rw(t.file("r.db"));
  int64_t rid = make_run(*s, make_campaign(*s), {0, 1, 2, 3});
  ASSERT_TRUE(*s->put_result(rid, 0, record(rec(0)), 1));
  std::vector<ResultPut> batch = {
      {1, record(rec(1)), 1}, {0, record(rec(0)), 2}, {2, record(rec(2)), 1}, {2, record(rec(2, 50)), 3}};
  auto ok = s->put_results(rid, batch);
  ASSERT_TRUE(ok.is_ok()) << ok.message();
  EXPECT_EQ(*ok, std::vector<bool>({true, false, true, false}));
  EXPECT_EQ(s->results(rid)->size(), 3u);
  // One unplanned route (or an invalid record) and nothing of the batch is written.
  std::vector<ResultPut> bad = {{3, record(rec(3)), 1}, {7, record(rec(7)), 1}};
  EXPECT_NE(s->put_results(rid, bad).message().find("no planned route 7"), std::string::npos);
  nlohmann::json broken = record(rec(3));
  broken["status"] = "Done";
  EXPECT_FALSE(s->put_results(rid, {{3, broken, 1}}).is_ok());
  EXPECT_EQ(s->results(rid)->size(), 3u);
  EXPECT_EQ(s->pending_jobs(1)->size(), 1u);
}

// The coordinator's batch: results of several runs with their keyframe logs in one transaction;
// duplicates (stored before, or twice in the batch) are false and keep the first log.
TEST(Store, ResultBatchAcrossRunsWithFramesIsAllOrNothing) {
  TempDir t;
  auto s = open_rw(t.file("r.db"));
  int64_t cid = make_campaign(*s);
  int64_t a = make_run(*s, cid, {0, 1, 2}), b = make_run(*s, cid, {0, 1}, 8);
  ASSERT_TRUE(*s->put_result(a, 0, record(rec(0)), 1));
  nlohmann::json f1 = {{"version", 1}, {"n", 1}}, f2 = {{"version", 1}, {"n", 2}};
  std::vector<ResultWrite> batch = {{a, 1, record(rec(1)), 1, f1},
                                    {b, 0, record(rec(0)), 1, nullptr},
                                    {a, 0, record(rec(0)), 2, f2},
                                    {b, 1, record(rec(1)), 1, f1},
                                    {b, 1, record(rec(1, 50)), 2, f2}};
  auto ok = s->put_result_batch(batch);
  ASSERT_TRUE(ok.is_ok()) << ok.message();
  EXPECT_EQ(*ok, std::vector<bool>({true, true, false, true, false}));
  EXPECT_EQ(s->results(a)->size(), 2u);
  EXPECT_EQ(s->results(b)->size(), 2u);
  EXPECT_EQ((*s->frames(a, 1))->frames["n"], 1);
  EXPECT_FALSE(s->frames(a, 0)->has_value());  // its result was a duplicate: no log from it
  EXPECT_FALSE(s->frames(b, 0)->has_value());
  EXPECT_EQ((*s->frames(b, 1))->frames["n"], 1);  // the first log is kept
  // One unplanned route and nothing of the batch is written.
  std::vector<ResultWrite> bad = {{a, 2, record(rec(2)), 1, f1}, {b, 7, record(rec(7)), 1, nullptr}};
  EXPECT_NE(s->put_result_batch(bad).message().find("no planned route 7"), std::string::npos);
  EXPECT_EQ(s->results(a)->size(), 2u);
  EXPECT_FALSE(s->frames(a, 2)->has_value());
}

TEST(Store, InvalidUtf8InARecordIsStoredNotThrown) {
  TempDir t;
  auto s = open_rw(t.file("r.db"));
  int64_t rid = make_run(*s, make_campaign(*s), {0});
  Rec r = rec(0);
  r.events = {{"collisions_layout", 1}};
  nlohmann::json j = record(r);
  j["infractions"]["collisions_layout"][0] = std::string("Agent collided against \xff\xfe");
  auto ok = s->put_result(rid, 0, j, 1);
  ASSERT_TRUE(ok.is_ok()) << ok.message();
  EXPECT_TRUE(*ok);
  auto back = s->results(rid);
  ASSERT_TRUE(back.is_ok()) << back.message();
  EXPECT_NE((*back)[0].record["infractions"]["collisions_layout"][0].get<std::string>().find("\xEF\xBF\xBD"),
            std::string::npos);  // U+FFFD
}

TEST(Store, FindCampaignReturnsTheNewestOfAName) {
  TempDir t;
  auto s = open_rw(t.file("r.db"));
  make_campaign(*s, "nightly");
  int64_t second = make_campaign(*s, "nightly");
  EXPECT_EQ((**s->find_campaign("nightly")).id, second);
}

TEST(Store, FramesAreCompactAndKeptOnce) {
  TempDir t;
  auto s = open_rw(t.file("r.db"));
  int64_t rid = make_run(*s, make_campaign(*s), {0, 1});
  FrameLog f;
  f.run_id = rid;
  f.route_index = 0;
  for (int i = 0; i < 50; ++i)
    f.frames.push_back(
        {{"t", i * 0.5}, {"rough", {{1.0, 2.0}, {3.0, 4.0}}}, {"critique", "slow down: pedestrian ahead"}});
  ASSERT_TRUE(s->put_frames(f).is_ok());
  FrameLog g = f;
  g.frames = nlohmann::json::array({1, 2, 3});
  ASSERT_TRUE(s->put_frames(g).is_ok());  // the first log stays
  auto back = s->frames(rid, 0);
  ASSERT_TRUE(back.is_ok() && back->has_value());
  EXPECT_EQ((**back).frames, f.frames);
  EXPECT_FALSE(s->frames(rid, 1)->has_value());
  EXPECT_FALSE(s->put_frames(FrameLog{rid, 5, nlohmann::json::array()}).is_ok());
  // MessagePack is smaller than the JSON text.
  EXPECT_LT(nlohmann::json::to_msgpack(f.frames).size(), f.frames.dump().size());
}

TEST(Store, MigratesAVersion1DatabaseMadeByHand) {
  TempDir t;
  std::string db = t.file("v1.db");
  nlohmann::json r0 = record(rec(0));
  Rec hit = rec(1, 60);
  hit.events = {{"collisions_vehicle", 1}};
  hit.type = "ParkingCutIn";
  nlohmann::json r1 = record(hit);
  {
    Raw raw(db);
    raw.exec(R"sql(
PRAGMA application_id=1129729089;
CREATE TABLE campaigns(id INTEGER PRIMARY KEY, name TEXT NOT NULL, spec_text TEXT NOT NULL,
  code_version TEXT NOT NULL, host TEXT NOT NULL, started TEXT NOT NULL,
  finished TEXT NOT NULL DEFAULT '');
CREATE TABLE runs(id INTEGER PRIMARY KEY, campaign_id INTEGER NOT NULL REFERENCES campaigns(id),
  variant TEXT NOT NULL, variant_config TEXT NOT NULL, config_hash TEXT NOT NULL,
  seed INTEGER NOT NULL, suite TEXT NOT NULL, source TEXT NOT NULL);
CREATE TABLE jobs(run_id INTEGER NOT NULL REFERENCES runs(id), route_index INTEGER NOT NULL,
  PRIMARY KEY(run_id, route_index)) WITHOUT ROWID;
CREATE TABLE results(id INTEGER PRIMARY KEY, run_id INTEGER NOT NULL REFERENCES runs(id),
  route_index INTEGER NOT NULL, attempt INTEGER NOT NULL, record TEXT NOT NULL,
  status TEXT NOT NULL, score_route REAL NOT NULL, score_penalty REAL NOT NULL,
  score_composed REAL NOT NULL, success INTEGER NOT NULL, UNIQUE(run_id, route_index));
INSERT INTO campaigns VALUES(1, 'old', '', 'v0', 'h', '2024-01-01T00:00:00Z', '');
INSERT INTO runs VALUES(1, 1, 'base', '{}', 'x', 3, 'unit', 'criticvla');
INSERT INTO jobs VALUES(1, 0), (1, 1), (1, 2);
PRAGMA user_version=1;
)sql");
    for (auto [idx, r] : {std::pair<int, nlohmann::json*>{0, &r0}, {1, &r1}}) {
      sqlite3_stmt* s = nullptr;
      sqlite3_prepare_v2(raw.db,
                         "INSERT INTO results(run_id, route_index, attempt, record, status, "
                         "score_route, score_penalty, score_composed, success) "
                         "VALUES(1, ?, 1, ?, ?, ?, ?, ?, ?)",
                         -1, &s, nullptr);
      std::string text = r->dump();
      sqlite3_bind_int(s, 1, idx);
      sqlite3_bind_text(s, 2, text.c_str(), -1, SQLITE_TRANSIENT);
      std::string status = (*r)["status"];
      sqlite3_bind_text(s, 3, status.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_double(s, 4, (*r)["scores"]["score_route"].get<double>());
      sqlite3_bind_double(s, 5, (*r)["scores"]["score_penalty"].get<double>());
      sqlite3_bind_double(s, 6, (*r)["scores"]["score_composed"].get<double>());
      sqlite3_bind_int(s, 7, idx == 0);
      ASSERT_EQ(sqlite3_step(s), SQLITE_DONE);
      sqlite3_finalize(s);
    }
  }
  // ReadOnly cannot migrate: refused, file untouched.
  FileState before = state(db);
  auto ro = Store::open(db, Store::Mode::ReadOnly);
  ASSERT_FALSE(ro.is_ok());
  EXPECT_EQ(ro.message(), "db " + db +
                              ": schema version 1 is older than this build's 3; open it "
                              "read-write once to migrate");
  EXPECT_TRUE(state(db) == before);

  auto s = open_rw(db);
  ASSERT_TRUE(s);
  EXPECT_EQ(s->schema_version(), Store::current_schema_version());
  EXPECT_TRUE(s->campaigns()->at(0).tags.empty());
  auto fs = s->figures(1);
  ASSERT_TRUE(fs.is_ok()) << fs.message();
  ASSERT_EQ(fs->size(), 2u);
  EXPECT_EQ((*fs)[1].scenario_type, "ParkingCutIn");  // back-filled from the record
  EXPECT_EQ((*fs)[1].counts[kCollisionsVehicle], 1);
  EXPECT_DOUBLE_EQ((*fs)[1].efficiency, 95);
  EXPECT_DOUBLE_EQ((*fs)[1].comfort, 1.0);
  EXPECT_EQ((*fs)[1].route_points, 200);
  EXPECT_EQ((*fs)[0].route_id, "RouteScenario_0_rep0");
  // The migrated database takes v2 writes (frames) and keeps its v1 rows.
  EXPECT_TRUE(*s->put_result(1, 2, record(rec(2)), 1));
  EXPECT_TRUE(s->put_frames(FrameLog{1, 2, nlohmann::json::array({1})}).is_ok());
  s.reset();
  Raw raw(db);
  EXPECT_EQ(raw.text("PRAGMA user_version"), std::to_string(Store::current_schema_version()));
  EXPECT_EQ(raw.text("PRAGMA integrity_check"), "ok");
}

TEST(Store, AFailedMigrationLeavesTheOldVersion) {
  TempDir t;
  std::string db = t.file("v1bad.db");
  {
    auto s = open_rw(db);  // build v2, then turn it back into a v1 file holding a bad record
  }
  {
    Raw raw(db);
    raw.exec("DROP TABLE frames; DROP INDEX runs_by_campaign; DROP INDEX results_by_type;");
    raw.exec(
        "CREATE TABLE results_v1(id INTEGER PRIMARY KEY, run_id INTEGER, route_index INTEGER, "
        "attempt INTEGER, record TEXT, status TEXT, score_route REAL, score_penalty REAL, "
        "score_composed REAL, success INTEGER, UNIQUE(run_id, route_index));"
        "DROP TABLE results; ALTER TABLE results_v1 RENAME TO results;"
        "CREATE TABLE c2(id INTEGER PRIMARY KEY, name TEXT, spec_text TEXT, code_version TEXT, "
        "host TEXT, started TEXT, finished TEXT); DROP TABLE campaigns;"
        "ALTER TABLE c2 RENAME TO campaigns;"
        "INSERT INTO campaigns VALUES(1,'c','','','','','');"
        "INSERT INTO runs VALUES(1,1,'v','{}','h',0,'s','criticvla');"
        "INSERT INTO jobs VALUES(1,0);"
        "INSERT INTO results VALUES(1,1,0,1,'{\"route_id\": 5}','Perfect',100,1,100,1);"
        "PRAGMA user_version=1;");
  }
  auto s = Store::open(db, Store::Mode::ReadWrite);
  ASSERT_FALSE(s.is_ok());
  EXPECT_NE(s.message().find("migration to schema version 2: result 1:"), std::string::npos) << s.message();
  EXPECT_EQ(s.message().find('\n'), std::string::npos);
  Raw raw(db);
  EXPECT_EQ(raw.text("PRAGMA user_version"), "1");
  EXPECT_EQ(raw.text("SELECT count(*) FROM pragma_table_info('results')"), "10");
}

TEST(Store, RefusesANewerSchemaWithoutTouchingTheFile) {
  TempDir t;
  std::string db = t.file("new.db");
  { open_rw(db); }
  { Raw(db).exec("PRAGMA user_version=99"); }
  FileState before = state(db);
  for (auto mode : {Store::Mode::ReadWrite, Store::Mode::ReadOnly}) {
    auto s = Store::open(db, mode);
    ASSERT_FALSE(s.is_ok());
    EXPECT_EQ(s.message(), "db " + db + ": schema version 99 is newer than this build's 3");
    EXPECT_TRUE(state(db) == before);
  }
}

TEST(Store, RefusesCorruptForeignAndMissingFiles) {
  TempDir t;
  std::string junk = t.file("junk.db");
  {
    std::ofstream f(junk, std::ios::binary);
    for (int i = 0; i < 512; ++i) f << "this is not a database ";
  }
  FileState before = state(junk);
  for (auto mode : {Store::Mode::ReadWrite, Store::Mode::ReadOnly}) {
    auto s = Store::open(junk, mode);
    ASSERT_FALSE(s.is_ok());
    EXPECT_EQ(s.message().rfind("db " + junk + ": not a readable SQLite database", 0), 0u) << s.message();
    EXPECT_EQ(s.message().find('\n'), std::string::npos);
    EXPECT_TRUE(state(junk) == before);
  }
  // A real store whose header was damaged.
  std::string hurt = t.file("hurt.db");
  {
    auto s = open_rw(hurt);
    make_run(*s, make_campaign(*s), {0});
  }
  {
    std::fstream f(hurt, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(0);
    f.write("garbage-garbage!", 16);
  }
  auto h = Store::open(hurt, Store::Mode::ReadOnly);
  ASSERT_FALSE(h.is_ok());
  EXPECT_NE(h.message().find("not a readable SQLite database"), std::string::npos) << h.message();
  // Another program's SQLite file.
  std::string foreign = t.file("foreign.db");
  { Raw(foreign).exec("CREATE TABLE songs(title TEXT)"); }
  auto fo = Store::open(foreign, Store::Mode::ReadWrite);
  ASSERT_FALSE(fo.is_ok());
  EXPECT_NE(fo.message().find("not a criticvla results database"), std::string::npos);
  { Raw(foreign).exec("PRAGMA application_id=7"); }
  EXPECT_NE(Store::open(foreign, Store::Mode::ReadWrite).message().find("application_id 7"),
            std::string::npos);
  // Missing: ReadOnly fails and creates nothing.
  std::string missing = t.file("missing.db");
  auto m = Store::open(missing, Store::Mode::ReadOnly);
  ASSERT_FALSE(m.is_ok());
  EXPECT_EQ(m.message(), "db " + missing + ": no such file");
  EXPECT_FALSE(std::filesystem::exists(missing));
  // A directory.
  EXPECT_FALSE(Store::open(t.path.string(), Store::Mode::ReadWrite).is_ok());
}

TEST(Store, ReadOnlyNeverWrites) {
  TempDir t;
  std::string db = t.file("ro.db");
  int64_t cid, rid;
  {
    auto s = open_rw(db);
    cid = make_campaign(*s);
    rid = make_run(*s, cid, {0, 1, 2});
    for (int i = 0; i < 2; ++i) ASSERT_TRUE(*s->put_result(rid, i, record(rec(i)), 1));
    ASSERT_TRUE(s->put_frames(FrameLog{rid, 0, nlohmann::json::array({1, 2})}).is_ok());
  }
  FileState before = state(db);
  ASSERT_TRUE(before.exists);
  {
    auto s = Store::open(db, Store::Mode::ReadOnly);
    ASSERT_TRUE(s.is_ok()) << s.message();
    Store& st = **s;
    EXPECT_EQ(st.campaigns()->size(), 1u);
    EXPECT_EQ(st.runs(cid)->size(), 1u);
    EXPECT_EQ(st.results(rid)->size(), 2u);
    EXPECT_EQ(st.figures(rid)->size(), 2u);
    EXPECT_EQ(st.pending_jobs(cid)->size(), 1u);
    EXPECT_TRUE(st.frames(rid, 0)->has_value());
    EXPECT_TRUE(score_stored_run(st, rid).is_ok());
    // Every write is refused.
    EXPECT_NE(st.put_result(rid, 2, record(rec(2)), 1).message().find("opened read-only"), std::string::npos);
    EXPECT_FALSE(st.create_campaign(CampaignInfo()).is_ok());
    EXPECT_FALSE(st.add_run(run_of(cid)).is_ok());
    EXPECT_FALSE(st.finish_campaign(cid).is_ok());
    EXPECT_FALSE(st.put_frames(FrameLog{rid, 1, nlohmann::json::array()}).is_ok());
    EXPECT_NE(st.put_analysis(StoredAnalysis{0, "theorem", "m", "", cvla::testing::theorem_report()}).message().find(
                  "opened read-only"),
              std::string::npos);
  }
  EXPECT_TRUE(state(db) == before);  // size, mtime and bytes
  auto again = open_rw(db);
  EXPECT_EQ(again->results(rid)->size(), 2u);
}

TEST(Store, AnalysesArePutAndTheNewestOfAKindIsRead) {
  TempDir t;
  std::string db = t.file("an.db");
  {
    auto s = open_rw(db);
    auto none = s->newest_analysis("theorem");
    ASSERT_TRUE(none.is_ok()) << none.message();
    EXPECT_FALSE(none->has_value());
    auto a = s->put_analysis({0, "theorem", "first.ckpt", "", cvla::testing::theorem_report("first.ckpt")});
    ASSERT_TRUE(a.is_ok()) << a.message();
    auto b = s->put_analysis({0, "theorem", "second.ckpt", "2026-01-02T03:04:05Z",
                              cvla::testing::theorem_report("second.ckpt")});
    ASSERT_TRUE(b.is_ok()) << b.message();
    EXPECT_GT(*b, *a);
    ASSERT_TRUE(s->put_analysis({0, "other_kind", "x", "", nlohmann::json{{"k", 1}}}).is_ok());
  }
  auto s = Store::open(db, Store::Mode::ReadOnly);
  ASSERT_TRUE(s.is_ok()) << s.message();
  auto got = (*s)->newest_analysis("theorem");
  ASSERT_TRUE(got.is_ok()) << got.message();
  ASSERT_TRUE(got->has_value());
  EXPECT_EQ((*got)->name, "second.ckpt");
  EXPECT_EQ((*got)->created_utc, "2026-01-02T03:04:05Z");
  EXPECT_EQ((*got)->json, cvla::testing::theorem_report("second.ckpt"));
  EXPECT_EQ((*got)->json["heldout_summary"]["bound_holds"], 258);
  EXPECT_FALSE((*s)->newest_analysis("nothing_here")->has_value());
}

TEST(Store, AnalysesAreValidatedAndABadOneChangesNothing) {
  TempDir t;
  std::string db = t.file("bad.db");
  auto s = open_rw(db);
  auto expect_refused = [&](const StoredAnalysis& a, const std::string& why) {
    auto r = s->put_analysis(a);
    ASSERT_FALSE(r.is_ok()) << why;
    EXPECT_NE(r.message().find(why), std::string::npos) << r.message();
    EXPECT_EQ(r.message().find('\n'), std::string::npos);
  };
  nlohmann::json good = cvla::testing::theorem_report();
  expect_refused({0, "", "m", "", good}, "analysis kind ''");
  expect_refused({0, "Theorem", "m", "", good}, "expected 1..32 characters");
  expect_refused({0, "theorem", "m", "yesterday", good}, "expected YYYY-MM-DDTHH:MM:SSZ");
  expect_refused({0, "theorem", "m", "", nlohmann::json::array({1, 2})}, "not a JSON object");
  nlohmann::json j = good;
  j.erase("L_C");
  expect_refused({0, "theorem", "m", "", j}, "field 'L_C' is missing");
  j = good;
  j["beta"]["mean"] = "high";
  expect_refused({0, "theorem", "m", "", j}, "field 'beta.mean' is missing or not a number");
  j = good;
  j["histograms"]["L_Q"]["counts"] = nlohmann::json::array({1, -2});
  expect_refused({0, "theorem", "m", "", j}, "histograms.L_Q.counts");
  j = good;
  j["histograms"]["beta"]["hi"] = -2.0;
  expect_refused({0, "theorem", "m", "", j}, "lo must be below hi");
  j = good;
  j["heldout_summary"]["bound_holds"] = 301;
  expect_refused({0, "theorem", "m", "", j}, "exceeds");
  EXPECT_FALSE(s->newest_analysis("theorem")->has_value());
  EXPECT_TRUE(check_theorem_json(good).is_ok());
}

TEST(Store, AVersion2FileIsReadAsItIsAndMigratesToAnalyses) {
  TempDir t;
  std::string db = t.file("v2.db");
  int64_t rid;
  {
    auto s = open_rw(db);
    rid = make_run(*s, make_campaign(*s), {0});
    ASSERT_TRUE(*s->put_result(rid, 0, record(rec(0)), 1));
  }
  {
    Raw raw(db);  // back to v2: v3 only added the analyses table
    raw.exec("DROP INDEX analyses_by_kind; DROP TABLE analyses; PRAGMA user_version=2;");
  }
  FileState before = state(db);
  {
    auto ro = Store::open(db, Store::Mode::ReadOnly);
    ASSERT_TRUE(ro.is_ok()) << ro.message();
    EXPECT_EQ((*ro)->schema_version(), 2);
    EXPECT_EQ((*ro)->figures(rid)->size(), 1u);
    auto none = (*ro)->newest_analysis("theorem");
    ASSERT_TRUE(none.is_ok()) << none.message();
    EXPECT_FALSE(none->has_value());
  }
  EXPECT_TRUE(state(db) == before);
  auto s = open_rw(db);
  EXPECT_EQ(s->schema_version(), 3);
  EXPECT_TRUE(s->put_analysis({0, "theorem", "m", "", cvla::testing::theorem_report()}).is_ok());
  EXPECT_EQ(s->figures(rid)->size(), 1u);
}

TEST(Store, ReadersSeeNewResultsWhileTheWriterRuns) {
  TempDir t;
  std::string db = t.file("live.db");
  auto w = open_rw(db);
  int64_t rid = make_run(*w, make_campaign(*w), {0, 1, 2});
  ASSERT_TRUE(*w->put_result(rid, 0, record(rec(0)), 1));
  auto r = Store::open(db, Store::Mode::ReadOnly);
  ASSERT_TRUE(r.is_ok()) << r.message();
  EXPECT_EQ((*r)->results(rid)->size(), 1u);
  ASSERT_TRUE(*w->put_result(rid, 1, record(rec(1)), 1));
  EXPECT_EQ((*r)->results(rid)->size(), 2u);
  EXPECT_EQ((*r)->pending_jobs(1)->size(), 1u);
}

// The child opens the store, writes results in a loop and reports each acknowledged route on a
// pipe; the parent SIGKILLs it mid-loop. Three rounds resume the same file.
static void crash_rounds(bool sync_full) {
  TempDir t;
  std::string db = t.file("crash.db");
  const int kRoutes = 100000;
  int64_t rid;
  {
    auto s = open_rw(db);
    std::vector<int> routes(kRoutes);
    for (int i = 0; i < kRoutes; ++i) routes[i] = i;
    rid = make_run(*s, make_campaign(*s), routes);
  }
  std::set<int> acked;
  for (int round = 0; round < 3; ++round) {
    int fds[2];
    ASSERT_EQ(pipe(fds), 0);
    pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      close(fds[0]);
      StoreOptions o;
      o.sync_full = sync_full;
      auto s = Store::open(db, Store::Mode::ReadWrite, o);
      if (!s) _exit(3);
      auto pending = (*s)->pending_jobs(1);
      if (!pending) _exit(4);
      for (const auto& j : *pending) {
        Rec r;
        r.route = j.route_index;
        r.events = {{"collisions_vehicle", j.route_index % 3}};
        auto ok = (*s)->put_result(rid, j.route_index, record(r), 1);
        if (!ok || !*ok) _exit(5);
        int32_t v = j.route_index;  // acknowledged: put_result returned
        if (write(fds[1], &v, sizeof v) != sizeof v) _exit(6);
      }
      _exit(0);
    }
    close(fds[1]);
    // Let it write a while (a varying number of results), then kill it without warning.
    int got = 0, want = 40 + 37 * round;
    int32_t v;
    while (got < want && read(fds[0], &v, sizeof v) == sizeof v) {
      acked.insert(v);
      ++got;
    }
    kill(pid, SIGKILL);
    while (read(fds[0], &v, sizeof v) == sizeof v) acked.insert(v);  // written before death
    close(fds[0]);
    int status = 0;
    waitpid(pid, &status, 0);
    ASSERT_TRUE(WIFSIGNALED(status)) << "child exited early with " << WEXITSTATUS(status);
    ASSERT_EQ(WTERMSIG(status), SIGKILL);

    // Reopen: the file is intact and every acknowledged result is there.
    {
      Raw raw(db);
      EXPECT_EQ(raw.text("PRAGMA integrity_check"), "ok");
    }
    auto s = Store::open(db, Store::Mode::ReadOnly);
    ASSERT_TRUE(s.is_ok()) << s.message();
    auto rs = (*s)->results(rid);
    ASSERT_TRUE(rs.is_ok()) << rs.message();
    std::set<int> stored;
    for (const auto& r : *rs) {
      stored.insert(r.route_index);
      ASSERT_TRUE(route_figures(r.record).is_ok());
    }
    for (int a : acked) ASSERT_TRUE(stored.count(a)) << "acknowledged route " << a << " lost";
    // At most the one in flight beyond the acknowledged ones.
    EXPECT_LE(stored.size(), acked.size() + 1);
    EXPECT_GE(acked.size(), static_cast<size_t>(want));
    auto figs = (*s)->figures(rid);
    ASSERT_TRUE(figs.is_ok());
    EXPECT_EQ(figs->size(), stored.size());
    for (int r : stored) acked.insert(r);  // a stored-but-unacknowledged one is a result too
  }
}

TEST(Store, CrashConsistencyUnderSigkillSyncFull) {
  crash_rounds(true);
}
TEST(Store, CrashConsistencyUnderSigkillSyncNormal) {
  crash_rounds(false);
}

// Measurement, not a test (run with --gtest_also_run_disabled_tests): put_result rows/s.
TEST(Store, DISABLED_PutResultRate) {
  for (bool full : {true, false}) {
    TempDir t;
    StoreOptions o;
    o.sync_full = full;
    auto s = open_rw(t.file("rate.db"), o);
    const int n = 2000;
    std::vector<int> routes(n);
    for (int i = 0; i < n; ++i) routes[i] = i;
    int64_t rid = make_run(*s, make_campaign(*s), routes);
    nlohmann::json real = cvla::testing::real_record(7);
    std::vector<nlohmann::json> recs;
    for (int i = 0; i < n; ++i) {
      nlohmann::json r = real;
      r["route_id"] = "RouteScenario_" + std::to_string(i) + "_rep0";
      recs.push_back(r);
    }
    auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < n; ++i) ASSERT_TRUE(*s->put_result(rid, i, recs[i], 1));
    double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    int64_t rid2 = make_run(*s, 1, routes);
    std::vector<ResultPut> batch;
    for (int i = 0; i < n; ++i) batch.push_back({i, recs[i], 1});
    auto tb = std::chrono::steady_clock::now();
    ASSERT_TRUE(s->put_results(rid2, batch).is_ok());
    double db = std::chrono::duration<double>(std::chrono::steady_clock::now() - tb).count();
    std::printf("synchronous=%s: put_results (one transaction) %.0f rows/s\n", full ? "FULL" : "NORMAL",
                n / db);
    auto t1 = std::chrono::steady_clock::now();
    auto figs = s->figures(rid);
    double df = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
    auto t2 = std::chrono::steady_clock::now();
    auto rs = s->results(rid);
    double dr = std::chrono::duration<double>(std::chrono::steady_clock::now() - t2).count();
    std::printf(
        "synchronous=%s: put_result %.0f rows/s (%d real records of %zu bytes); "
        "figures() %.0f rows/s; results() %.0f rows/s\n",
        full ? "FULL" : "NORMAL", n / dt, n, real.dump().size(), n / df, n / dr);
  }
}
