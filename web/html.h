// Pieces every page of the report site shares (web/site.h, web/reproduction.h): the page frame
// with its one style sheet, writing a page, number formatting and the grouped bar chart.
//
// Contract: no scripts and no external resources; every text given (titles, labels) goes
// through html_escape() here, so callers pass plain text.
#pragma once
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/status.h"
#include "results/scoring.h"

namespace cvla::web {

// A whole HTML document: title, the site's style sheet, `body` (HTML) inside <body>.
std::string page(const std::string& title, const std::string& body);

Status write_file(const std::string& path, const std::string& text);

// v with dp decimals; "-" for NaN.
std::string num(double v, int dp = 2);
// "mean ± std" of a seed statistic times `scale`; "-" when it has no values.
std::string mean_pm(const SeedStat& s, double scale);

// Horizontal bars in groups (e.g. one group per scenario type, one bar per variant), values
// 0..100; NaN draws no bar and prints "-". values[g][s] is group g, series s.
struct BarChart {
  std::string id;          // the <svg> id
  std::string title;       // the line above the bars
  std::string aria_label;  // what a screen reader says
  std::vector<std::string> groups, series;
  std::vector<std::vector<double>> values;
};
std::string bar_chart(const BarChart& c);

// The paper's published tables (paper_results.json). A missing or unreadable file leaves `j` null
// and says why in `note` (the pages then show that note instead of the reference rows).
struct PaperFile {
  nlohmann::json j;
  std::string note;
  // The table under `key` when it has a "rows" array, else nullptr.
  const nlohmann::json* table(const std::string& key) const;
};
PaperFile read_paper_file(const std::string& path);

}  // namespace cvla::web
