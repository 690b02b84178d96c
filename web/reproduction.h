// The "Reproduction" page of the report (reproduction.html) and its Markdown twin
// (`criticvla report reproduction --db F --markdown`): the paper's experimental section rebuilt
// from the study's campaigns in ONE store, each table beside the paper's published numbers (rows
// "CARLA (paper)" from paper_results.json), with a verdict on each of the paper's findings.
//
// Contract:
// - study_campaigns() is the study: the campaign names of the shipped specs
//   (campaigns/<name>.toml). compute_reproduction() reads the newest campaign of each name
//   (Store::find_campaign). A missing one (or one without runs) is "not run"; one whose planned
//   routes lack results is "incomplete: n of m routes": its tables show what is there (DS and SR
//   count a missing route as 0, as score_run does) and every finding that reads it is "not run".
//   Table 2's Stage-1 and Full rows are b2d220_main's stage1 and criticvla runs (the ablation
//   campaign adds only the implicit and Base-critic rows); the findings on the critic read them too.
// - Every number comes from the existing scoring (score_stored_run, summarize_variants,
//   score_run for the core-route restriction): mean ± sample std over the runs (seeds), n runs.
// - verdict() is the one rule (kVerdictRule, stated on the page); see there.
// - compute_reproduction() builds every table, chart, histogram and finding as plain text;
//   reproduction_html() and reproduction_markdown() only lay them out (escaping every text), so
//   the page and the Markdown always show the same numbers.
// - The theorem section shows the newest stored analysis of kind "theorem" (results/analyses.h);
//   a stored report that fails check_theorem_json() is named as such, never drawn.
// - A missing or unreadable paper file only drops the reference rows (noted).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "core/status.h"
#include "results/scoring.h"
#include "results/store.h"
#include "web/html.h"

namespace cvla::web {

struct StudyCampaign {
  const char* name;   // the campaign's (and its spec's) name
  const char* table;  // what it reproduces
  const char* paper;  // its table in paper_results.json
  const char* axis;   // the sweep axis (a settings key), "" for named variants
};
// b2d220_main, b2d220_critic_ablation, core44_steps, core44_noise, core44_epochs (the order of
// scripts/study.sh).
const std::vector<StudyCampaign>& study_campaigns();

enum class Verdict { Holds, DoesNotHold, Inconclusive, NotRun };
// "holds", "does not hold", "inconclusive at this seed spread", "not run".
const char* verdict_text(Verdict v);

// What a finding claims about a (the first side) against b.
enum class Claim {
  Above,  // a's mean is above b's
  Below,  // a's mean is below b's
  Close,  // a adds little: |mean a - mean b| within the seed spread
};

// The rule, as the page states it.
extern const char* const kVerdictRule;
// Per-seed values of the two sides (NaN skipped, as seed_stat does). Not run: a side without
// values. Inconclusive: a side with one value (no spread to judge by). Otherwise a difference is
// clear when it passes the nightly regression rule (compare_seeds: Welch p < 0.05 AND larger than
// max(std a, std b)); Above / Below: holds when clear in the claimed direction, does not hold when
// clear in the other, else inconclusive; Close: holds when |mean a - mean b| <= max(std a, std b),
// does not hold when clear, else inconclusive.
Verdict verdict(Claim claim, const std::vector<double>& a, const std::vector<double>& b);

// A table as text; cells are plain text (the renderers escape them).
struct TableRow {
  bool paper = false;  // a "CARLA (paper)" reference row
  std::vector<std::string> cells;
};
struct Table {
  std::string id, caption;
  std::vector<std::string> columns;
  std::vector<TableRow> rows;
};

struct Histogram {
  std::string id, name;
  double lo = 0, hi = 1;
  std::vector<int64_t> counts;
  struct Marker {
    double at;
    std::string label;
  };
  std::vector<Marker> markers;  // vertical lines (the bound used, the paper's estimate)
};

struct Section {
  std::string id, title;
  std::string campaign;  // the study campaign it reads ("" for none)
  std::string status;    // "" when complete; "not run"; "incomplete: n of m routes"; or why the
                         // section cannot be shown (e.g. an unreadable stored analysis)
  std::vector<std::string> notes;
  std::vector<Table> tables;
  std::vector<BarChart> charts;
  std::vector<Histogram> histograms;
};

struct Finding {
  std::string claim;   // e.g. "Refinement beats Stage-1"
  std::string metric;  // "DS" or "SR (%)"
  std::string source;  // e.g. "b2d220_main: criticvla vs stage1"
  Claim kind = Claim::Above;
  SeedStat a, b;  // scaled for display (SR in %)
  double p = 1;   // Welch's p of a vs b
  double paper_a = kNaN, paper_b = kNaN;
  Verdict verdict = Verdict::NotRun;
  std::string note;              // why not run; the trend
  std::string evidence() const;  // the claim and the numbers behind the verdict, one line
  std::string line() const;      // evidence() and the verdict
};

struct CampaignState {
  std::string name;
  bool found = false;
  int64_t id = 0;
  std::string started;
  int runs = 0, routes_done = 0, routes_planned = 0;
  std::string status() const;  // "" when complete, "not run", "incomplete: n of m routes"
};

struct Reproduction {
  std::string paper_note;                // why reference rows are missing, "" when they are there
  std::vector<CampaignState> campaigns;  // study order
  std::vector<Section> sections;
  std::vector<Finding> findings;
};

struct ReproductionOptions {
  std::string paper_results = "/work/shared/data/paper_results.json";
  // The b2d220 route index of each core44 route (scenarios/b2d_routes.h core44_indices(); the app
  // passes it, web does not depend on scenarios). Empty: the core-route restriction is skipped.
  std::vector<int> core_indices;
};

Result<Reproduction> compute_reproduction(Store& store, const ReproductionOptions& opt = {});

// The page's body (the caller wraps it with page()).
std::string reproduction_html(const Reproduction& r);
// Findings and every table, as Markdown (charts and histograms are on the page only).
std::string reproduction_markdown(const Reproduction& r);
// The campaigns' state and one line per finding, plain text.
std::string reproduction_text(const Reproduction& r);

}  // namespace cvla::web
