// Bench2Drive JSON in and out of the store (spec 5.1-5.3).
//
// Export contract:
// - Merged layout (tools/merge_route_json.py's merged.json): {"_checkpoint": {"records": [...]},
//   "driving score", "success rate", "eval num"}; records without "index", sorted by route_id
//   as a string, descending; the header is what that tool writes: sum of score_composed / 220,
//   successes / 220 (a fraction), and the number of records.
// - Checkpoint layout (the leaderboard's per-run file; the default of `export b2d`, since
//   merge_route_json.py pops "index" from every record it reads): {"_checkpoint":
//   {"global_record", "progress": [done, suite size], "records" (with "index", by route)},
//   "entry_status", "eligible", "sensors", "values", "labels"}; global_record (spec 5.2) is {}
//   until every route of the suite divisor (results/scoring.h run_suite_size) has a result. A
//   record's "index" is its own (an imported checkpoint record's), else its route index.
// - Records keep Bench2Drive's key order; our "criticvla" object follows "town_name" unless
//   keep_extras is false (the B2D tools read records by key and ignore it; keeping it makes an
//   export -> import round trip lossless: comfort and the Traffic_Signs inputs survive).
// Import contract:
// - A merged or a checkpoint file (told apart by its keys) is validated completely before
//   anything is written: the layout's own fields, then every record (route_figures()); the first
//   problem is a one-line error "FILE: ...". The records become one new run (source
//   "import:<FILE>") of the campaign named after the file (its base name; reused when it
//   exists, created otherwise), planned over the routes present. Refused: two records of one
//   route (route_id field 1, as the ability tool matches them), more routes than the suite
//   size, and a checkpoint whose progress names another suite size. The suite size (the DS/SR
//   divisor, kept in the run's variant_config) is B2dReadOptions::suite_size when given, else
//   220 for CARLA records (any record without our "criticvla" object: Bench2Drive's merge tool
//   divides by 220 whatever the file holds), else our export's progress total, else the routes
//   present. The records go in with one put_results() transaction, so a run never holds part
//   of a file (a crash between the add_run and that transaction leaves an empty run, which
//   scores as incomplete).
// - Junction completions (`import b2d --junction-completion J.json`): a JSON object, XML route
//   id (a string of digits) -> the fraction (c + 8) / N that ability_benchmark.py computes from
//   the CARLA map, in [0, 1]. Every key must be a route of the file, and every failed
//   Traffic_Signs route of the file whose credit needs it (no red light or stop entry) must be
//   named; the map goes into the run's variant_config and score_stored_run() applies it.
#pragma once
#include <cstdint>
#include <nlohmann/json.hpp>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/status.h"
#include "results/scoring.h"
#include "results/store.h"

namespace cvla {

// A record in Bench2Drive's key order, "index" first when given (else dropped); unknown keys
// (our "criticvla") last, or dropped when !keep_extras.
nlohmann::ordered_json b2d_ordered_record(const nlohmann::json& record, std::optional<int> index,
                                          bool keep_extras);

// merged.json from records (any order; sorted here). Records must pass route_figures().
Result<nlohmann::ordered_json> b2d_merged(const std::vector<nlohmann::json>& records,
                                          bool keep_extras);
// The global record of spec 5.2 over a run's results, `planned` routes.
nlohmann::ordered_json b2d_global_record(const std::vector<RouteFigures>& results, int planned);
// The per-run checkpoint file; `results` are (route index, record) pairs; `suite_size` routes.
Result<nlohmann::ordered_json> b2d_checkpoint(const std::vector<StoredResult>& results,
                                              int suite_size, bool keep_extras);

enum class B2dLayout { Merged, Checkpoint };
Result<nlohmann::ordered_json> export_b2d(Store& store, int64_t run_id,
                                          B2dLayout layout = B2dLayout::Checkpoint,
                                          bool keep_extras = true);

struct B2dFile {
  B2dLayout layout = B2dLayout::Merged;
  std::vector<nlohmann::json> records;
  std::vector<RouteFigures> figures;  // per record, validated
  // merged.json header
  std::optional<double> driving_score, success_rate;
  std::optional<int> eval_num;
  // checkpoint
  std::optional<int> progress_done, progress_total;
  std::string entry_status;
  bool carla = false;  // some record lacks our "criticvla" object (a CARLA leaderboard record)
  int suite_size = 0;  // the DS/SR divisor (see the import contract)
};
struct B2dReadOptions {
  int suite_size = 0;  // > 0: the suite's route count, instead of the default
};
// Validates a parsed file; `name` prefixes the errors.
Result<B2dFile> parse_b2d(const nlohmann::json& j, const std::string& name,
                          const B2dReadOptions& options = B2dReadOptions());
Result<B2dFile> read_b2d_file(const std::string& path,
                              const B2dReadOptions& options = B2dReadOptions());
// Reads and validates a junction-completion file against the records of `file`.
Result<std::map<int, double>> read_junction_completion(const std::string& path,
                                                       const B2dFile& file);

struct B2dImportOptions {
  std::string campaign;  // default: the file's base name
  std::string variant;   // default: the file's stem
  uint64_t seed = 0;
  std::map<int, double> junction_completion;  // read_junction_completion(); empty: none given
};
struct B2dImportReport {
  int64_t campaign_id = 0, run_id = 0;
  std::string campaign;
  bool campaign_created = false;
  B2dLayout layout = B2dLayout::Merged;
  int records = 0, stored = 0;
  B2dLiteral literal;  // the file's records scored as Bench2Drive's merge tool would (x220)
  std::optional<double> declared_driving_score, declared_success_rate;  // merged header
  std::optional<int> declared_total;                                    // checkpoint progress
  int suite_size = 0;
  RunScore score;  // the stored run as the report scores it (score_stored_run)
};
Result<B2dImportReport> import_b2d(Store& store, const std::string& path,
                                   const B2dImportOptions& options = B2dImportOptions());
// The same for a file already read and validated (read_b2d_file); `path` names the source.
Result<B2dImportReport> import_b2d(Store& store, const B2dFile& file, const std::string& path,
                                   const B2dImportOptions& options = B2dImportOptions());

}  // namespace cvla
