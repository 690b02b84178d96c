// Analyses kept in the results store beside the campaigns: the JSON reports of
// `criticvla analyze ...` (today kind "theorem": TheoremReport::to_json, engine/train/theorem.h),
// so the report reads a study's closed-loop results and its analyses from one database.
//
// Contract:
// - check_analysis() is the one validation of what Store::put_analysis() stores: a kind of 1..32
//   characters [a-z0-9_], a name of at most 1000 characters, created_utc empty (the store stamps
//   the time) or "YYYY-MM-DDTHH:MM:SSZ", and a JSON object; kind "theorem" must also have the
//   layout the report reads (check_theorem_json()). Errors are one line naming the field.
// - check_theorem_json(): the summaries beta, L_Q, L_C (numbers n >= 0, mean, median, p05, p95,
//   max), histograms.{beta,L_Q,L_C} (numbers lo < hi, a non-empty array of integer counts >= 0),
//   bound.{beta,L_Q,L_C} (numbers) and heldout_summary (integers frames, bound_holds, improved,
//   same, worse, all >= 0, bound_holds <= frames). Other fields are free.
#pragma once
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "core/status.h"

namespace cvla {

struct StoredAnalysis {
  int64_t id = 0;
  std::string kind;         // what produced it, e.g. "theorem"
  std::string name;         // what it is about, e.g. the model checkpoint
  std::string created_utc;  // ISO-8601 UTC
  nlohmann::json json;      // the analysis' report (an object)
};

constexpr const char* kTheoremAnalysis = "theorem";

Status check_analysis(const StoredAnalysis& a);
Status check_theorem_json(const nlohmann::json& j);

}  // namespace cvla
