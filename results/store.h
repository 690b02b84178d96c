// The results store: one SQLite file (WAL) holding campaigns, their runs (variant x seed), the
// planned jobs (run x route), every route result and a compact frame log for drill-downs.
//
// Contract:
// - One writer per database (the coordinator); any number of readers (report, `results`).
// - Every write is one transaction with prepared statements; a crash at any instant leaves the
//   file consistent and every result whose put_result() returned is present.
// - A result that arrives twice for the same (run, route) is stored once (put_result -> false).
// - Route records are the JSON of `criticvla route run --json` (Bench2Drive layout plus the
//   "criticvla" object); the store keeps the whole record and indexes its key figures.
// - The schema is versioned (PRAGMA user_version) and migrated forward on open; a database of a
//   newer schema than this build knows is refused with a one-line error.
// Details of the SQLite implementation (results/store.cc):
// - WAL, synchronous=FULL by default (StoreOptions), foreign keys on, one BEGIN IMMEDIATE
//   transaction per write, every statement prepared and bound.
// - Errors are one line, "db <path>: <reason>": "no such file" (ReadOnly), "not a readable SQLite
//   database (...)", "not a criticvla results database (...)", "schema version N is newer than
//   this build's M"; ReadOnly also refuses an older version it cannot read
//   without migrating (below v2) and every write.
// - ReadOnly opens with SQLITE_OPEN_READONLY and query_only: the database file is never written.
//   (SQLite may create the empty -wal/-shm companions a WAL reader needs; a later read-write
//   open removes them.)
// - put_result() validates the record (results/figures.h route_figures) and that the run planned
//   the route and that the record is that route; errors change nothing.
// - find_campaign() returns the newest campaign of that name; put_frames() keeps the first log of
//   a (run, route), like put_result(), and needs a planned route.
// - Analyses (schema v3; results/analyses.h): put_analysis() validates with check_analysis() and
//   stamps an empty created_utc with the current time; newest_analysis() is the one stored last
//   of a kind. ReadOnly also opens a v2 file (v3 only adds the analyses table): it has none.
#pragma once
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/status.h"
#include "results/analyses.h"
#include "results/figures.h"

namespace cvla {

struct CampaignInfo {
  int64_t id = 0;
  std::string name;
  std::string spec_text;     // the campaign spec as given (TOML)
  std::string code_version;  // git describe of the build that ran it
  std::string host;
  std::vector<std::string> tags;  // e.g. "nightly"
  std::string started, finished;  // ISO-8601 UTC; finished empty while running
};

struct RunInfo {
  int64_t id = 0;
  int64_t campaign_id = 0;
  std::string variant;             // variant name, e.g. "refinement_steps=2"
  nlohmann::json variant_config;   // agent name + every setting of the variant
  std::string config_hash;
  uint64_t seed = 0;
  std::string suite;               // suite the run's routes come from
  std::vector<int> routes;         // planned route indices (the denominator)
  std::string source = "criticvla";  // or "import:<file>" for imported Bench2Drive results
};

// One planned route of a run, with its result status.
struct JobInfo {
  int64_t run_id = 0;
  int route_index = 0;
  bool done = false;
};

// One element of a batch for put_results().
struct ResultPut {
  int route_index = 0;
  nlohmann::json record;
  int attempt = 1;
};

// One element of a batch for put_result_batch(): a result of any run, with its keyframe log.
struct ResultWrite {
  int64_t run_id = 0;
  int route_index = 0;
  nlohmann::json record;
  int attempt = 1;
  nlohmann::json frames;  // null: no keyframe log; stored only when the result is (first log kept)
};

struct StoredResult {
  int64_t run_id = 0;
  int route_index = 0;
  int attempt = 1;
  nlohmann::json record;  // the route record
};

// Sampled keyframes of one route for the report's drill-down (plans, critique, actors).
struct FrameLog {
  int64_t run_id = 0;
  int route_index = 0;
  nlohmann::json frames;  // any JSON; campaigns store the worker/keyframes.h layout
};

// Open options beyond the mode (added; open(path, mode) uses the defaults).
struct StoreOptions {
  // synchronous=FULL (default): an acknowledged result survives a process crash AND a power loss
  // or OS crash (WAL fsync on every commit). false -> synchronous=NORMAL: survives any process
  // crash (SIGKILL included), but the last commits may be lost on power loss.
  bool sync_full = true;
  int busy_timeout_ms = 10000;  // wait this long for another connection's lock
};

class Store {
 public:
  enum class Mode { ReadWrite, ReadOnly };
  // ReadWrite creates the file (and migrates it); ReadOnly never modifies it and fails on a
  // missing file.
  static Result<std::unique_ptr<Store>> open(const std::string& path, Mode mode);
  static Result<std::unique_ptr<Store>> open(const std::string& path, Mode mode,
                                             const StoreOptions& options);
  // The schema version this build creates and migrates to.
  static int current_schema_version();
  virtual ~Store() = default;

  virtual int schema_version() const = 0;

  // Planning (the coordinator records the whole plan before the first job is sent).
  virtual Result<int64_t> create_campaign(const CampaignInfo& c) = 0;
  virtual Result<int64_t> add_run(const RunInfo& r) = 0;  // also plans its jobs (r.routes)
  virtual Status finish_campaign(int64_t campaign_id) = 0;

  // Results. Returns true when stored, false when (run, route) already had a result.
  virtual Result<bool> put_result(int64_t run_id, int route_index, const nlohmann::json& record,
                                  int attempt) = 0;
  virtual Status put_frames(const FrameLog& f) = 0;

  // Queries.
  virtual Result<std::vector<CampaignInfo>> campaigns() = 0;
  virtual Result<CampaignInfo> campaign(int64_t id) = 0;
  virtual Result<std::optional<CampaignInfo>> find_campaign(const std::string& name) = 0;
  virtual Result<std::vector<RunInfo>> runs(int64_t campaign_id) = 0;
  virtual Result<RunInfo> run(int64_t run_id) = 0;
  virtual Result<std::vector<JobInfo>> jobs(int64_t campaign_id) = 0;  // all planned jobs
  virtual Result<std::vector<StoredResult>> results(int64_t run_id) = 0;
  virtual Result<std::optional<FrameLog>> frames(int64_t run_id, int route_index) = 0;

  // Added queries (with defaults built on the ones above, so a test double need not implement
  // them; the SQLite store answers them from its indexed columns without parsing records).
  // The key figures of every result of a run, by route index.
  virtual Result<std::vector<RouteFigures>> figures(int64_t run_id);
  // The planned jobs of a campaign that have no result yet.
  virtual Result<std::vector<JobInfo>> pending_jobs(int64_t campaign_id);
  // Many results of one run at once (imports, benchmarks): every record is validated first and
  // the SQLite store writes the batch in ONE transaction (all or nothing; one fsync). Element i
  // is true when stored, false for a duplicate (including a repeat inside the batch).
  virtual Result<std::vector<bool>> put_results(int64_t run_id, const std::vector<ResultPut>& batch);
  // Results of any runs with their keyframe logs at once (the coordinator groups the results that
  // arrived together): the SQLite store writes them in ONE transaction, so when this returns every
  // element is durable (one fsync under synchronous=FULL) and none is when it fails. Element i is
  // true when stored, false for a duplicate (including a repeat inside the batch).
  virtual Result<std::vector<bool>> put_result_batch(const std::vector<ResultWrite>& batch);
  // Analyses (`criticvla analyze ... --db`): the new row's id; the newest of a kind, if any. The
  // defaults keep none (put_analysis fails), for test doubles.
  virtual Result<int64_t> put_analysis(const StoredAnalysis& a);
  virtual Result<std::optional<StoredAnalysis>> newest_analysis(const std::string& kind);
};

}  // namespace cvla
