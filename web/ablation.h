// Ablation tables laid out from a campaign's sweep axes (the shapes of the paper's Tables 2, 4, 5
// and 6): an axis is a setting (or the agent) whose value differs between the campaign's variants.
//
// Contract:
// - sweep_axes() lists, in key order, every key of the runs' variant_config ("agent" and each
//   settings key) that takes at least two distinct values; a campaign of one variant has none.
// - ablation_tables() writes one table per axis: a row per variant, ordered by the axis value
//   (numerically when every value is a number), with the other axes' values, DS and SR as
//   mean ± std over seeds and n. Under a table whose axis is one the paper ablates (refinement
//   steps, noise sigma, critic epochs, critic mode), the paper's rows follow, labelled
//   "CARLA (paper)". All text is escaped.
#pragma once
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "results/scoring.h"
#include "results/store.h"

namespace cvla::web {

std::vector<std::string> sweep_axes(const std::vector<RunInfo>& runs);

// The variants laid out along one axis (a settings key such as "agent.steps", or "agent"): the
// axis value of each variant that has a run (text; "" when the variant does not set it), ordered
// numerically when every value is a number, else as text (stable). `number` is NaN for text.
struct AxisRow {
  std::string value;
  double number = kNaN;
  const VariantSummary* variant = nullptr;
};
std::vector<AxisRow> axis_rows(const std::vector<RunInfo>& runs, const std::vector<VariantSummary>& variants,
                               const std::string& axis);

// `paper`: the parsed paper_results.json, or null for no reference rows.
std::string ablation_tables(const std::vector<RunInfo>& runs, const std::vector<VariantSummary>& variants,
                            const nlohmann::json* paper);

}  // namespace cvla::web
