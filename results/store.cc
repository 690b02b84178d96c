// The SQLite results store (the implementation behind results/store.h).
//
// Durability: journal_mode=WAL with synchronous=FULL by default. Each write is one BEGIN
// IMMEDIATE transaction; WAL makes a commit atomic (a process killed mid-transaction leaves only
// uncommitted WAL frames, which recovery ignores), and FULL fsyncs the WAL at every commit, so a
// result whose put_result() returned survives a process crash and also a power loss or OS crash.
// WAL with synchronous=NORMAL (StoreOptions::sync_full = false) also survives any process crash
// but may lose the last commits on power loss; results arrive once per route (seconds apart), so
// the fsync per commit costs nothing that matters and FULL is the default.
//
// Schema (PRAGMA user_version; application_id marks our files):
//   v1  campaigns, runs, jobs (run x route), results (record JSON + status and the 3 scores).
//   v2  campaigns.tags; results gain every indexed figure (route id, scenario name and type,
//       efficiency, comfort, num_infractions, a count per infraction kind, outside-lanes metres
//       and percent, route length, durations, route points, first junction point, attempt,
//       stored_at), back-filled from the stored records; frames (MessagePack blobs); indexes.
//   v3  analyses (kind, name, created_utc, json): the reports of `criticvla analyze ... --db`.
// A new file is created by running every migration from 0, so the migration path is the only
// path. A file of a newer version is refused before anything is written; ReadOnly refuses a file
// older than kOldestReadOnly (it cannot migrate) and asks for one read-write open. A v2 file is
// read as it is: v3 only adds a table, and a v2 file has no analyses.
#include "results/store.h"

#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <ctime>
#include <map>
#include <mutex>

#include "core/clock.h"
#include "results/sqlite_db.h"

namespace cvla {

namespace {

using sqlite::Stmt;
using sqlite::Txn;

constexpr int kSchemaVersion = 3;
constexpr int kOldestReadOnly = 2;  // ReadOnly reads v2 files without migrating (no analyses)
constexpr int kApplicationId = 0x43564c41;  // "CVLA"

const char* kSchemaV1 = R"sql(
CREATE TABLE campaigns(
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL,
  spec_text TEXT NOT NULL,
  code_version TEXT NOT NULL,
  host TEXT NOT NULL,
  started TEXT NOT NULL,
  finished TEXT NOT NULL DEFAULT '');
CREATE TABLE runs(
  id INTEGER PRIMARY KEY,
  campaign_id INTEGER NOT NULL REFERENCES campaigns(id),
  variant TEXT NOT NULL,
  variant_config TEXT NOT NULL,
  config_hash TEXT NOT NULL,
  seed INTEGER NOT NULL,
  suite TEXT NOT NULL,
  source TEXT NOT NULL);
CREATE TABLE jobs(
  run_id INTEGER NOT NULL REFERENCES runs(id),
  route_index INTEGER NOT NULL,
  PRIMARY KEY(run_id, route_index)) WITHOUT ROWID;
CREATE TABLE results(
  id INTEGER PRIMARY KEY,
  run_id INTEGER NOT NULL REFERENCES runs(id),
  route_index INTEGER NOT NULL,
  attempt INTEGER NOT NULL,
  record TEXT NOT NULL,
  status TEXT NOT NULL,
  score_route REAL NOT NULL,
  score_penalty REAL NOT NULL,
  score_composed REAL NOT NULL,
  success INTEGER NOT NULL,
  UNIQUE(run_id, route_index));
)sql";

std::string count_column(int k) {
  return std::string("n_") + kB2dInfractionKeys[k];
}

std::string schema_v2_ddl() {
  std::string s =
      "ALTER TABLE campaigns ADD COLUMN tags TEXT NOT NULL DEFAULT '[]';\n"
      "ALTER TABLE results ADD COLUMN route_id TEXT NOT NULL DEFAULT '';\n"
      "ALTER TABLE results ADD COLUMN scenario_name TEXT NOT NULL DEFAULT '';\n"
      "ALTER TABLE results ADD COLUMN scenario_type TEXT NOT NULL DEFAULT '';\n"
      "ALTER TABLE results ADD COLUMN efficiency REAL;\n"
      "ALTER TABLE results ADD COLUMN comfort REAL;\n"
      "ALTER TABLE results ADD COLUMN num_infractions INTEGER NOT NULL DEFAULT 0;\n";
  for (int k = 0; k < kB2dInfractionKinds; ++k)
    s += "ALTER TABLE results ADD COLUMN " + count_column(k) + " INTEGER NOT NULL DEFAULT 0;\n";
  s += "ALTER TABLE results ADD COLUMN outside_lanes_m REAL NOT NULL DEFAULT 0;\n"
       "ALTER TABLE results ADD COLUMN outside_lanes_pct REAL NOT NULL DEFAULT 0;\n"
       "ALTER TABLE results ADD COLUMN route_length REAL NOT NULL DEFAULT 0;\n"
       "ALTER TABLE results ADD COLUMN duration_game REAL NOT NULL DEFAULT 0;\n"
       "ALTER TABLE results ADD COLUMN duration_system REAL NOT NULL DEFAULT 0;\n"
       "ALTER TABLE results ADD COLUMN route_points INTEGER NOT NULL DEFAULT 0;\n"
       "ALTER TABLE results ADD COLUMN first_junction_point INTEGER NOT NULL DEFAULT -1;\n"
       "ALTER TABLE results ADD COLUMN has_criticvla INTEGER NOT NULL DEFAULT 0;\n"
       "ALTER TABLE results ADD COLUMN stored_at TEXT NOT NULL DEFAULT '';\n"
       "CREATE TABLE frames(\n"
       "  run_id INTEGER NOT NULL REFERENCES runs(id),\n"
       "  route_index INTEGER NOT NULL,\n"
       "  data BLOB NOT NULL,\n"
       "  PRIMARY KEY(run_id, route_index)) WITHOUT ROWID;\n"
       "CREATE INDEX runs_by_campaign ON runs(campaign_id);\n"
       "CREATE INDEX results_by_type ON results(scenario_type);\n";
  return s;
}

const char* kSchemaV3 = R"sql(
CREATE TABLE analyses(
  id INTEGER PRIMARY KEY,
  kind TEXT NOT NULL,
  name TEXT NOT NULL,
  created_utc TEXT NOT NULL,
  json TEXT NOT NULL);
CREATE INDEX analyses_by_kind ON analyses(kind, id);
)sql";

// The figure columns of results (v2), in bind order after run_id, route_index, attempt, record.
const std::vector<std::string>& figure_columns() {
  static const std::vector<std::string> cols = [] {
    std::vector<std::string> c = {"status",     "score_route", "score_penalty",  "score_composed",
                                  "success",    "route_id",    "scenario_name",  "scenario_type",
                                  "efficiency", "comfort",     "num_infractions"};
    for (int k = 0; k < kB2dInfractionKinds; ++k) c.push_back(count_column(k));
    for (const char* x :
         {"outside_lanes_m", "outside_lanes_pct", "route_length", "duration_game",
          "duration_system", "route_points", "first_junction_point", "has_criticvla"})
      c.push_back(x);
    return c;
  }();
  return cols;
}

// Binds the figure columns starting at parameter `first`; returns the next free index.
int bind_figures(Stmt& s, int first, const RouteFigures& f) {
  int i = first;
  s.bind(i++, f.status);
  s.bind(i++, f.route_completion);
  s.bind(i++, f.penalty);
  s.bind(i++, f.score);
  s.bind(i++, f.success ? 1 : 0);
  s.bind(i++, f.route_id);
  s.bind(i++, f.scenario_name);
  s.bind(i++, f.scenario_type);
  s.bind_opt(i++, f.efficiency);
  s.bind_opt(i++, f.comfort);
  s.bind(i++, f.num_infractions);
  for (int k = 0; k < kB2dInfractionKinds; ++k) s.bind(i++, f.counts[k]);
  s.bind(i++, f.outside_lanes_m);
  s.bind(i++, f.outside_lanes_pct);
  s.bind(i++, f.route_length);
  s.bind(i++, f.duration_game);
  s.bind(i++, f.duration_system);
  s.bind(i++, f.route_points);
  s.bind(i++, f.first_junction_point);
  s.bind(i++, f.has_criticvla ? 1 : 0);
  return i;
}

// Reads the figure columns starting at column `first` (plus route_index, attempt given).
RouteFigures read_figures(const Stmt& s, int first) {
  RouteFigures f;
  int i = first;
  f.status = s.text(i++);
  f.route_completion = s.f64(i++);
  f.penalty = s.f64(i++);
  f.score = s.f64(i++);
  f.success = s.i32(i++) != 0;
  f.route_id = s.text(i++);
  f.scenario_name = s.text(i++);
  f.scenario_type = s.text(i++);
  f.efficiency = s.f64_or(i++, -1);
  f.comfort = s.f64_or(i++, -1);
  f.num_infractions = s.i32(i++);
  for (int k = 0; k < kB2dInfractionKinds; ++k) f.counts[k] = s.i32(i++);
  f.outside_lanes_m = s.f64(i++);
  f.outside_lanes_pct = s.f64(i++);
  f.route_length = s.f64(i++);
  f.duration_game = s.f64(i++);
  f.duration_system = s.f64(i++);
  f.route_points = s.i32(i++);
  f.first_junction_point = s.i32(i++);
  f.has_criticvla = s.i32(i++) != 0;
  return f;
}

std::string join(const std::vector<std::string>& v, const std::string& sep) {
  std::string out;
  for (size_t i = 0; i < v.size(); ++i) out += (i ? sep : "") + v[i];
  return out;
}


// JSON text for storage; invalid UTF-8 is replaced (U+FFFD) instead of throwing, so a result with
// a bad byte in a message is still stored.
std::string dump_text(const nlohmann::json& j) {
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

bool file_exists(const std::string& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0;
}

class SqliteStore final : public Store {
 public:
  SqliteStore(std::string path, Mode mode, StoreOptions opt)
      : path_(std::move(path)), mode_(mode), opt_(opt) {}
  ~SqliteStore() override {
    cache_.clear();  // finalize every statement before closing
    if (db_) sqlite3_close(db_);
  }

  Status open() {
    if (mode_ == Mode::ReadOnly && !file_exists(path_)) return err("no such file");
    int flags =
        mode_ == Mode::ReadOnly ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE;
    int rc = sqlite3_open_v2(path_.c_str(), &db_, flags | SQLITE_OPEN_NOMUTEX, nullptr);
    if (rc != SQLITE_OK)
      return err(std::string("cannot open (") + (db_ ? sqlite3_errmsg(db_) : sqlite3_errstr(rc)) +
                 ")");
    sqlite3_extended_result_codes(db_, 1);
    sqlite3_busy_timeout(db_, opt_.busy_timeout_ms);

    // Probe: header and schema readable? (a non-SQLite file fails here, before any write)
    int64_t app_id = 0, tables = 0;
    if (Status s = scalar("PRAGMA application_id", &app_id); !s) return not_a_db(s);
    if (Status s = scalar("PRAGMA user_version", &version_); !s) return not_a_db(s);
    if (Status s = scalar("SELECT count(*) FROM sqlite_master", &tables); !s) return not_a_db(s);
    if (app_id != 0 && app_id != kApplicationId)
      return err(fmt::format("not a criticvla results database (application_id {})", app_id));
    if (app_id == 0 && (version_ != 0 || tables != 0))
      return err("not a criticvla results database (a SQLite file with other contents)");
    if (version_ > kSchemaVersion)
      return err(
          fmt::format("schema version {} is newer than this build's {}", version_, kSchemaVersion));
    if (mode_ == Mode::ReadOnly) {
      if (version_ == 0) return err("not a criticvla results database (empty)");
      if (version_ < kOldestReadOnly)
        return err(
            fmt::format("schema version {} is older than this build's {}; open it "
                        "read-write once to migrate",
                        version_, kSchemaVersion));
      if (Status s = sqlite::exec(db_, "PRAGMA query_only=1"); !s) return err(s.message());
      return Status::ok();
    }
    // Read-write: WAL, durability, foreign keys, then the migrations.
    std::string jm;
    {
      Status st;
      Stmt s(db_, "PRAGMA journal_mode=WAL", &st);
      if (!st) return err(st.message());
      if (s.step()) jm = s.text(0);
      if (!s.status()) return err(s.status().message());
    }
    if (jm != "wal") return err("cannot switch to WAL (journal_mode is '" + jm + "')");
    if (Status s = sqlite::exec(
            db_, opt_.sync_full ? "PRAGMA synchronous=FULL" : "PRAGMA synchronous=NORMAL");
        !s)
      return err(s.message());
    if (Status s = sqlite::exec(db_, "PRAGMA foreign_keys=ON"); !s) return err(s.message());
    return migrate();
  }

  int schema_version() const override { return static_cast<int>(version_); }

  Result<int64_t> create_campaign(const CampaignInfo& c) override {
    Session g(*this);
    if (Status s = writable(); !s) return s;
    Txn t(db_);
    if (!t.begun()) return err(t.begun().message());
    Stmt& s = stmt(
        "INSERT INTO campaigns(name, spec_text, code_version, host, tags, started, "
        "finished) VALUES(?,?,?,?,?,?,?)");
    s.bind(1, c.name).bind(2, c.spec_text).bind(3, c.code_version).bind(4, c.host);
    s.bind(5, dump_text(nlohmann::json(c.tags))).bind(6, c.started.empty() ? utc_now() : c.started);
    s.bind(7, c.finished);
    if (Status st = s.run(); !st) return err(st.message());
    int64_t id = sqlite3_last_insert_rowid(db_);
    if (Status st = t.commit(); !st) return err(st.message());
    return id;
  }

  Result<int64_t> add_run(const RunInfo& r) override {
    Session g(*this);
    if (Status s = writable(); !s) return s;
    Txn t(db_);
    if (!t.begun()) return err(t.begun().message());
    if (Status st = require_campaign(r.campaign_id); !st) return st;
    Stmt& s = stmt(
        "INSERT INTO runs(campaign_id, variant, variant_config, config_hash, seed, "
        "suite, source) VALUES(?,?,?,?,?,?,?)");
    s.bind(1, r.campaign_id).bind(2, r.variant).bind(3, dump_text(r.variant_config));
    s.bind(4, r.config_hash).bind(5, static_cast<int64_t>(r.seed)).bind(6, r.suite);
    s.bind(7, r.source);
    if (Status st = s.run(); !st) return err(st.message());
    int64_t id = sqlite3_last_insert_rowid(db_);
    Stmt& j = stmt("INSERT OR IGNORE INTO jobs(run_id, route_index) VALUES(?,?)");
    for (int route : r.routes) {
      j.reset().bind(1, id).bind(2, route);
      if (Status st = j.run(); !st) return err(st.message());
    }
    if (Status st = t.commit(); !st) return err(st.message());
    return id;
  }

  Status finish_campaign(int64_t campaign_id) override {
    Session g(*this);
    if (Status s = writable(); !s) return s;
    Txn t(db_);
    if (!t.begun()) return err(t.begun().message());
    Stmt& s = stmt("UPDATE campaigns SET finished=? WHERE id=?");
    s.bind(1, utc_now()).bind(2, campaign_id);
    if (Status st = s.run(); !st) return err(st.message());
    if (sqlite3_changes(db_) == 0)
      return err(fmt::format("campaign {} does not exist", campaign_id));
    if (Status st = t.commit(); !st) return err(st.message());
    return Status::ok();
  }

  Result<bool> put_result(int64_t run_id, int route_index, const nlohmann::json& record,
                          int attempt) override {
    auto fig = checked_figures(run_id, route_index, record);
    if (!fig) return fig.status();
    std::string text = dump_text(record);
    Session g(*this);
    if (Status s = writable(); !s) return s;
    Txn t(db_);
    if (!t.begun()) return err(t.begun().message());
    auto stored = insert_result(run_id, route_index, text, *fig, attempt);
    if (!stored) return stored;
    if (Status st = t.commit(); !st) return err(st.message());
    return stored;
  }

  Result<std::vector<bool>> put_results(int64_t run_id,
                                        const std::vector<ResultPut>& batch) override {
    // One run's results: the general batch with no keyframe logs.
    std::vector<ResultWrite> all;
    all.reserve(batch.size());
    for (const auto& b : batch) all.push_back({run_id, b.route_index, b.record, b.attempt, nullptr});
    return put_result_batch(all);
  }

  Result<std::vector<bool>> put_result_batch(const std::vector<ResultWrite>& batch) override {
    std::vector<RouteFigures> figs;
    std::vector<std::string> texts;
    std::vector<std::vector<uint8_t>> blobs;
    for (const auto& b : batch) {
      auto fig = checked_figures(b.run_id, b.route_index, b.record);
      if (!fig) return fig.status();
      figs.push_back(std::move(*fig));
      texts.push_back(dump_text(b.record));
      blobs.push_back(b.frames.is_null() ? std::vector<uint8_t>{} : nlohmann::json::to_msgpack(b.frames));
    }
    Session g(*this);
    if (Status s = writable(); !s) return s;
    Txn t(db_);
    if (!t.begun()) return err(t.begun().message());
    std::vector<bool> out;
    for (size_t i = 0; i < batch.size(); ++i) {
      const ResultWrite& b = batch[i];
      auto stored = insert_result(b.run_id, b.route_index, texts[i], figs[i], b.attempt);
      if (!stored) return stored.status();
      out.push_back(*stored);
      if (*stored && !b.frames.is_null()) {
        Stmt& s = stmt(
            "INSERT INTO frames(run_id, route_index, data) VALUES(?,?,?) "
            "ON CONFLICT(run_id, route_index) DO NOTHING");
        s.bind(1, b.run_id).bind(2, b.route_index).bind_blob(3, blobs[i]);
        if (Status st = s.run(); !st) return err(st.message());
      }
    }
    if (Status st = t.commit(); !st) return err(st.message());
    return out;
  }

  Status put_frames(const FrameLog& f) override {
    std::vector<uint8_t> blob = nlohmann::json::to_msgpack(f.frames);
    Session g(*this);
    if (Status s = writable(); !s) return s;
    Txn t(db_);
    if (!t.begun()) return err(t.begun().message());
    if (Status s = check_planned(f.run_id, f.route_index); !s) return s;
    Stmt& s = stmt(
        "INSERT INTO frames(run_id, route_index, data) VALUES(?,?,?) "
        "ON CONFLICT(run_id, route_index) DO NOTHING");
    s.bind(1, f.run_id).bind(2, f.route_index).bind_blob(3, blob);
    if (Status st = s.run(); !st) return err(st.message());
    if (Status st = t.commit(); !st) return err(st.message());
    return Status::ok();
  }

  Result<std::vector<CampaignInfo>> campaigns() override {
    Session g(*this);
    Stmt& s = stmt(campaign_select() + " ORDER BY id");
    std::vector<CampaignInfo> out;
    while (s.step()) out.push_back(read_campaign(s));
    if (!s.status()) return err(s.status().message());
    return out;
  }

  Result<CampaignInfo> campaign(int64_t id) override {
    Session g(*this);
    Stmt& s = stmt(campaign_select() + " WHERE id=?");
    s.bind(1, id);
    if (s.step()) return read_campaign(s);
    if (!s.status()) return err(s.status().message());
    return err(fmt::format("campaign {} does not exist", id));
  }

  Result<std::optional<CampaignInfo>> find_campaign(const std::string& name) override {
    Session g(*this);
    Stmt& s = stmt(campaign_select() + " WHERE name=? ORDER BY id DESC LIMIT 1");
    s.bind(1, name);
    if (s.step()) return std::optional<CampaignInfo>(read_campaign(s));
    if (!s.status()) return err(s.status().message());
    return std::optional<CampaignInfo>();
  }

  Result<std::vector<RunInfo>> runs(int64_t campaign_id) override {
    Session g(*this);
    if (Status st = require_campaign(campaign_id); !st) return st;
    Stmt& s = stmt(run_select() + " WHERE campaign_id=? ORDER BY id");
    s.bind(1, campaign_id);
    std::vector<RunInfo> out;
    while (s.step()) out.push_back(read_run(s));
    if (!s.status()) return err(s.status().message());
    for (auto& r : out)
      if (Status st = load_routes(&r); !st) return st;
    return out;
  }

  Result<RunInfo> run(int64_t run_id) override {
    Session g(*this);
    Stmt& s = stmt(run_select() + " WHERE id=?");
    s.bind(1, run_id);
    if (!s.step()) {
      if (!s.status()) return err(s.status().message());
      return err(fmt::format("run {} does not exist", run_id));
    }
    RunInfo r = read_run(s);
    if (Status st = load_routes(&r); !st) return st;
    return r;
  }

  Result<std::vector<JobInfo>> jobs(int64_t campaign_id) override {
    return jobs_where(campaign_id, false);
  }
  Result<std::vector<JobInfo>> pending_jobs(int64_t campaign_id) override {
    return jobs_where(campaign_id, true);
  }

  Result<std::vector<StoredResult>> results(int64_t run_id) override {
    Session g(*this);
    if (Status st = require_run(run_id); !st) return st;
    Stmt& s = stmt(
        "SELECT route_index, attempt, record FROM results WHERE run_id=? "
        "ORDER BY route_index");
    s.bind(1, run_id);
    std::vector<StoredResult> out;
    while (s.step()) {
      StoredResult r;
      r.run_id = run_id;
      r.route_index = s.i32(0);
      r.attempt = s.i32(1);
      try {
        r.record = nlohmann::json::parse(s.text(2));
      } catch (const std::exception& e) {
        return err(
            fmt::format("run {} route {}: stored record is not JSON", run_id, r.route_index));
      }
      out.push_back(std::move(r));
    }
    if (!s.status()) return err(s.status().message());
    return out;
  }

  Result<std::optional<FrameLog>> frames(int64_t run_id, int route_index) override {
    Session g(*this);
    Stmt& s = stmt("SELECT data FROM frames WHERE run_id=? AND route_index=?");
    s.bind(1, run_id).bind(2, route_index);
    if (!s.step()) {
      if (!s.status()) return err(s.status().message());
      return std::optional<FrameLog>();
    }
    FrameLog f;
    f.run_id = run_id;
    f.route_index = route_index;
    try {
      f.frames = nlohmann::json::from_msgpack(s.blob(0));
    } catch (const std::exception& e) {
      return err(
          fmt::format("run {} route {}: stored frame log is unreadable", run_id, route_index));
    }
    return std::optional<FrameLog>(std::move(f));
  }

  Result<std::vector<RouteFigures>> figures(int64_t run_id) override {
    Session g(*this);
    if (Status st = require_run(run_id); !st) return st;
    static const std::string sql = "SELECT route_index, attempt, " + join(figure_columns(), ", ") +
                                   " FROM results WHERE run_id=? ORDER BY route_index";
    Stmt& s = stmt(sql);
    s.bind(1, run_id);
    std::vector<RouteFigures> out;
    while (s.step()) {
      RouteFigures f = read_figures(s, 2);
      f.route_index = s.i32(0);
      f.attempt = s.i32(1);
      out.push_back(std::move(f));
    }
    if (!s.status()) return err(s.status().message());
    return out;
  }

  Result<int64_t> put_analysis(const StoredAnalysis& a) override {
    if (Status st = check_analysis(a); !st) return err(st.message());
    std::string text = dump_text(a.json);
    Session g(*this);
    if (Status s = writable(); !s) return s;
    Txn t(db_);
    if (!t.begun()) return err(t.begun().message());
    Stmt& s = stmt("INSERT INTO analyses(kind, name, created_utc, json) VALUES(?,?,?,?)");
    s.bind(1, a.kind).bind(2, a.name).bind(3, a.created_utc.empty() ? utc_now() : a.created_utc);
    s.bind(4, text);
    if (Status st = s.run(); !st) return err(st.message());
    int64_t id = sqlite3_last_insert_rowid(db_);
    if (Status st = t.commit(); !st) return err(st.message());
    return id;
  }

  Result<std::optional<StoredAnalysis>> newest_analysis(const std::string& kind) override {
    if (version_ < 3) return std::optional<StoredAnalysis>();  // a v2 file read as it is
    Session g(*this);
    Stmt& s = stmt(
        "SELECT id, kind, name, created_utc, json FROM analyses WHERE kind=? ORDER BY id DESC "
        "LIMIT 1");
    s.bind(1, kind);
    if (!s.step()) {
      if (!s.status()) return err(s.status().message());
      return std::optional<StoredAnalysis>();
    }
    StoredAnalysis a;
    a.id = s.i64(0);
    a.kind = s.text(1);
    a.name = s.text(2);
    a.created_utc = s.text(3);
    try {
      a.json = nlohmann::json::parse(s.text(4));
    } catch (const std::exception&) {
      return err(fmt::format("analysis {}: stored report is not JSON", a.id));
    }
    return std::optional<StoredAnalysis>(std::move(a));
  }

 private:
  Status err(const std::string& what) const { return Status::error("db " + path_ + ": " + what); }
  Status not_a_db(const Status& s) const {
    return err("not a readable SQLite database (" + s.message() + ")");
  }
  Status writable() const {
    if (mode_ == Mode::ReadOnly) return err("opened read-only");
    return Status::ok();
  }

  // A cached prepared statement, reset and unbound.
  // One public call: holds the lock and, at its end, resets every statement it used, so no
  // statement stopped before SQLITE_DONE keeps a read transaction (and an old snapshot) open.
  class Session {
   public:
    explicit Session(SqliteStore& s) : s_(s), g_(s.m_) {}
    ~Session() {
      for (Stmt* st : s_.used_) st->reset();
      s_.used_.clear();
    }

   private:
    SqliteStore& s_;
    std::lock_guard<std::mutex> g_;
  };

  // A cached prepared statement, reset and unbound; reset again when the Session ends.
  Stmt& stmt(const std::string& sql) {
    auto it = cache_.find(sql);
    if (it == cache_.end()) {
      Status st;  // a failed prepare is cached too: its step() fails and status() says why
      it = cache_.emplace(sql, Stmt(db_, sql, &st)).first;
    }
    used_.push_back(&it->second);
    return it->second.reset();
  }

  Status scalar(const std::string& sql, int64_t* out) {
    Status st;
    Stmt s(db_, sql, &st);
    if (!st) return st;
    if (s.step()) *out = s.i64(0);
    return s.status();
  }

  // OK when `sql` (one id parameter) returns a row; "<what> does not exist" when not.
  Status require(const std::string& sql, int64_t id, const std::string& what) {
    Stmt& s = stmt(sql);
    s.bind(1, id);
    if (s.step()) return Status::ok();
    if (!s.status()) return err(s.status().message());
    return err(what + " does not exist");
  }
  Status require_campaign(int64_t id) {
    return require("SELECT 1 FROM campaigns WHERE id=?", id, fmt::format("campaign {}", id));
  }
  Status require_run(int64_t id) {
    return require("SELECT 1 FROM runs WHERE id=?", id, fmt::format("run {}", id));
  }

  // The record's figures, checked against the (run, route) it is filed under.
  Result<RouteFigures> checked_figures(int64_t run_id, int route_index,
                                       const nlohmann::json& record) const {
    auto fig = route_figures(record);
    if (!fig) return err(fmt::format("run {} route {}: {}", run_id, route_index, fig.message()));
    if (fig->route_index != route_index)
      return err(fmt::format("run {} route {}: the record is route {} ({})", run_id, route_index,
                             fig->route_index, fig->route_id));
    return fig;
  }

  // Inside a transaction: true when inserted, false when (run, route) already has a result.
  Result<bool> insert_result(int64_t run_id, int route_index, const std::string& text,
                             const RouteFigures& fig, int attempt) {
    if (Status s = check_planned(run_id, route_index); !s) return s;
    static const std::string sql = [] {
      const auto& cols = figure_columns();
      std::string q = "INSERT INTO results(run_id, route_index, attempt, record, stored_at, " +
                      join(cols, ", ") + ") VALUES(?,?,?,?,?";
      for (size_t i = 0; i < cols.size(); ++i) q += ",?";
      return q + ") ON CONFLICT(run_id, route_index) DO NOTHING";
    }();
    Stmt& s = stmt(sql);
    s.bind(1, run_id).bind(2, route_index).bind(3, attempt).bind(4, text).bind(5, utc_now());
    bind_figures(s, 6, fig);
    if (Status st = s.run(); !st) return err(st.message());
    return sqlite3_changes(db_) == 1;
  }

  Status check_planned(int64_t run_id, int route_index) {
    Stmt& s = stmt("SELECT 1 FROM jobs WHERE run_id=? AND route_index=?");
    s.bind(1, run_id).bind(2, route_index);
    if (s.step()) return Status::ok();
    if (!s.status()) return err(s.status().message());
    if (Status st = require_run(run_id); !st) return st;
    return err(fmt::format("run {} has no planned route {}", run_id, route_index));
  }

  static std::string campaign_select() {
    return "SELECT id, name, spec_text, code_version, host, tags, started, finished FROM campaigns";
  }
  static CampaignInfo read_campaign(const Stmt& s) {
    CampaignInfo c;
    c.id = s.i64(0);
    c.name = s.text(1);
    c.spec_text = s.text(2);
    c.code_version = s.text(3);
    c.host = s.text(4);
    try {
      for (const auto& t : nlohmann::json::parse(s.text(5)))
        if (t.is_string()) c.tags.push_back(t.get<std::string>());
    } catch (const std::exception&) {
    }
    c.started = s.text(6);
    c.finished = s.text(7);
    return c;
  }
  static std::string run_select() {
    return "SELECT id, campaign_id, variant, variant_config, config_hash, seed, suite, source "
           "FROM runs";
  }
  static RunInfo read_run(const Stmt& s) {
    RunInfo r;
    r.id = s.i64(0);
    r.campaign_id = s.i64(1);
    r.variant = s.text(2);
    try {
      r.variant_config = nlohmann::json::parse(s.text(3));
    } catch (const std::exception&) {
      r.variant_config = nlohmann::json::object();
    }
    r.config_hash = s.text(4);
    r.seed = static_cast<uint64_t>(s.i64(5));
    r.suite = s.text(6);
    r.source = s.text(7);
    return r;
  }
  Status load_routes(RunInfo* r) {
    Stmt& s = stmt("SELECT route_index FROM jobs WHERE run_id=? ORDER BY route_index");
    s.bind(1, r->id);
    while (s.step()) r->routes.push_back(s.i32(0));
    if (!s.status()) return err(s.status().message());
    return Status::ok();
  }

  Result<std::vector<JobInfo>> jobs_where(int64_t campaign_id, bool pending_only) {
    Session g(*this);
    if (Status st = require_campaign(campaign_id); !st) return st;
    Stmt& s = stmt(
        "SELECT j.run_id, j.route_index, r.id IS NOT NULL FROM jobs j "
        "JOIN runs u ON u.id = j.run_id "
        "LEFT JOIN results r ON r.run_id = j.run_id AND r.route_index = j.route_index "
        "WHERE u.campaign_id=? ORDER BY j.run_id, j.route_index");
    s.bind(1, campaign_id);
    std::vector<JobInfo> out;
    while (s.step()) {
      JobInfo j;
      j.run_id = s.i64(0);
      j.route_index = s.i32(1);
      j.done = s.i32(2) != 0;
      if (!pending_only || !j.done) out.push_back(j);
    }
    if (!s.status()) return err(s.status().message());
    return out;
  }

  // Forward migrations, one transaction each; user_version moves with the step.
  Status migrate() {
    while (version_ < kSchemaVersion) {
      Txn t(db_);
      if (!t.begun()) return err("migration: " + t.begun().message());
      int64_t v = 0;
      if (Status s = scalar("PRAGMA user_version", &v); !s) return err(s.message());
      if (v >= kSchemaVersion) {  // another process migrated meanwhile
        version_ = v;
        break;
      }
      Status s = migrate_step(static_cast<int>(v));
      if (!s) return err(fmt::format("migration to schema version {}: {}", v + 1, s.message()));
      if (Status st = sqlite::exec(db_, fmt::format("PRAGMA user_version={}", v + 1)); !st)
        return err(st.message());
      if (Status st = t.commit(); !st) return err(st.message());
      version_ = v + 1;
    }
    return Status::ok();
  }

  Status migrate_step(int from) {
    switch (from) {
      case 0:
        if (Status s = sqlite::exec(db_, fmt::format("PRAGMA application_id={}", kApplicationId));
            !s)
          return s;
        return sqlite::exec(db_, kSchemaV1);
      case 1: {
        if (Status s = sqlite::exec(db_, schema_v2_ddl()); !s) return s;
        // Back-fill the new columns from the stored records.
        Status st;
        Stmt rd(db_, "SELECT id, record FROM results ORDER BY id", &st);
        if (!st) return st;
        std::string set;
        for (const auto& c : figure_columns()) set += (set.empty() ? "" : ", ") + c + "=?";
        Stmt up(db_, "UPDATE results SET " + set + " WHERE id=?", &st);
        if (!st) return st;
        while (rd.step()) {
          int64_t id = rd.i64(0);
          nlohmann::json rec;
          try {
            rec = nlohmann::json::parse(rd.text(1));
          } catch (const std::exception&) {
            return Status::error(fmt::format("result {}: stored record is not JSON", id));
          }
          auto f = route_figures(rec);
          if (!f) return Status::error(fmt::format("result {}: {}", id, f.message()));
          up.reset();
          int next = bind_figures(up, 1, *f);
          up.bind(next, id);
          if (Status s = up.run(); !s) return s;
        }
        return rd.status();
      }
      case 2:
        return sqlite::exec(db_, kSchemaV3);
    }
    return Status::error(fmt::format("no migration from version {}", from));
  }

  std::string path_;
  Mode mode_;
  StoreOptions opt_;
  sqlite3* db_ = nullptr;
  int64_t version_ = 0;
  std::mutex m_;
  std::map<std::string, Stmt> cache_;
  std::vector<Stmt*> used_;
};

}  // namespace

Result<std::unique_ptr<Store>> Store::open(const std::string& path, Mode mode) {
  return open(path, mode, StoreOptions());
}

Result<std::unique_ptr<Store>> Store::open(const std::string& path, Mode mode,
                                           const StoreOptions& options) {
  auto s = std::make_unique<SqliteStore>(path, mode, options);
  if (Status st = s->open(); !st) return st;
  return std::unique_ptr<Store>(std::move(s));
}

int Store::current_schema_version() {
  return kSchemaVersion;
}

Result<std::vector<RouteFigures>> Store::figures(int64_t run_id) {
  auto rs = results(run_id);
  if (!rs) return rs.status();
  std::vector<RouteFigures> out;
  for (const auto& r : *rs) {
    auto f = route_figures(r.record);
    if (!f) return f.status();
    f->route_index = r.route_index;
    f->attempt = r.attempt;
    out.push_back(std::move(*f));
  }
  return out;
}

Result<std::vector<bool>> Store::put_results(int64_t run_id, const std::vector<ResultPut>& batch) {
  for (const auto& b : batch) {
    auto f = route_figures(b.record);
    if (!f)
      return Status::error(fmt::format("run {} route {}: {}", run_id, b.route_index, f.message()));
  }
  std::vector<bool> out;
  for (const auto& b : batch) {
    auto ok = put_result(run_id, b.route_index, b.record, b.attempt);
    if (!ok) return ok.status();
    out.push_back(*ok);
  }
  return out;
}

// Without a transaction spanning the batch: one write per element, in order.
Result<std::vector<bool>> Store::put_result_batch(const std::vector<ResultWrite>& batch) {
  for (const auto& b : batch) {
    auto f = route_figures(b.record);
    if (!f)
      return Status::error(fmt::format("run {} route {}: {}", b.run_id, b.route_index, f.message()));
  }
  std::vector<bool> out;
  for (const auto& b : batch) {
    auto ok = put_result(b.run_id, b.route_index, b.record, b.attempt);
    if (!ok) return ok.status();
    if (*ok && !b.frames.is_null())
      if (Status st = put_frames(FrameLog{b.run_id, b.route_index, b.frames}); !st) return st;
    out.push_back(*ok);
  }
  return out;
}

Result<int64_t> Store::put_analysis(const StoredAnalysis& a) {
  return Status::error("this store keeps no analyses (cannot store " + a.kind + ")");
}

Result<std::optional<StoredAnalysis>> Store::newest_analysis(const std::string&) {
  return std::optional<StoredAnalysis>();
}

Result<std::vector<JobInfo>> Store::pending_jobs(int64_t campaign_id) {
  auto js = jobs(campaign_id);
  if (!js) return js.status();
  std::vector<JobInfo> out;
  for (const auto& j : *js)
    if (!j.done) out.push_back(j);
  return out;
}

}  // namespace cvla
