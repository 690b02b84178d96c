#include "web/ablation.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

#include "web/site.h"

namespace cvla::web {

namespace {

// The value of `key` in a variant config, as display text ("" when absent).
std::string value_of(const nlohmann::json& config, const std::string& key) {
  const nlohmann::json* v = nullptr;
  if (key == "agent") {
    if (config.contains("agent")) v = &config["agent"];
  } else if (config.contains("settings") && config["settings"].is_object() && config["settings"].contains(key)) {
    v = &config["settings"][key];
  }
  if (!v) return "";
  return v->is_string() ? v->get<std::string>() : v->dump();
}

bool numeric(const std::string& s, double* out) {
  if (s.empty()) return false;
  char* end = nullptr;
  double x = std::strtod(s.c_str(), &end);
  if (*end || std::isnan(x)) return false;
  *out = x;
  return true;
}

std::string pm(const SeedStat& s, double scale) {
  if (s.n == 0 || std::isnan(s.mean)) return "-";
  return fmt::format("{:.2f} ± {:.2f}", s.mean * scale, std::isnan(s.std) ? 0.0 : s.std * scale);
}

std::string cell(const nlohmann::json& v) {
  if (v.is_number_integer()) return std::to_string(v.get<int64_t>());
  if (v.is_number()) return fmt::format("{:.2f}", v.get<double>());
  if (v.is_string()) return html_escape(v.get<std::string>());
  return "-";
}

bool ends_with(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

// The paper table a setting key corresponds to, by the key's last component.
const char* paper_table(const std::string& key) {
  std::string last = key.substr(key.rfind('.') == std::string::npos ? 0 : key.rfind('.') + 1);
  if (last == "steps" || last == "refine_steps") return "table4_refinement_steps_core44";
  if (last == "noise" || last == "sigma" || last == "noise_sigma") return "table5_quality_of_A0_core44";
  if (last == "epochs" || last == "epoch" || last == "critic_epochs" || last == "checkpoint_epoch") return "table6_critic_epochs_core44";
  if (last == "mode") return "table2_critic_ablation";
  return nullptr;
}

}  // namespace

std::vector<std::string> sweep_axes(const std::vector<RunInfo>& runs) {
  std::map<std::string, std::set<std::string>> values;
  std::set<std::string> keys = {"agent"};
  for (const auto& r : runs)
    if (r.variant_config.contains("settings") && r.variant_config["settings"].is_object())
      for (const auto& [k, v] : r.variant_config["settings"].items())
        // A content pin (agent.model_digest) changes with the setting that chose the file; it is
        // not an axis of its own.
        if (!ends_with(k, "_digest")) keys.insert(k);
  for (const auto& r : runs)
    for (const auto& k : keys) values[k].insert(value_of(r.variant_config, k));
  std::vector<std::string> axes;
  for (const auto& [k, vs] : values)
    if (vs.size() >= 2) axes.push_back(k);
  return axes;
}

std::vector<AxisRow> axis_rows(const std::vector<RunInfo>& runs, const std::vector<VariantSummary>& variants,
                               const std::string& axis) {
  std::map<std::string, const RunInfo*> first_run;  // variant -> one of its runs (same config)
  for (const auto& r : runs) first_run.emplace(r.variant, &r);
  std::vector<AxisRow> rows;
  bool all_numeric = true;
  for (const auto& v : variants) {
    auto it = first_run.find(v.variant);
    if (it == first_run.end()) continue;
    AxisRow row;
    row.value = value_of(it->second->variant_config, axis);
    row.variant = &v;
    double x;
    if (numeric(row.value, &x))
      row.number = x;
    else
      all_numeric = false;
    rows.push_back(std::move(row));
  }
  std::stable_sort(rows.begin(), rows.end(), [&](const AxisRow& a, const AxisRow& c) {
    if (all_numeric) return a.number < c.number;
    return a.value < c.value;
  });
  return rows;
}

std::string ablation_tables(const std::vector<RunInfo>& runs, const std::vector<VariantSummary>& variants,
                            const nlohmann::json* paper) {
  auto axes = sweep_axes(runs);
  if (axes.empty()) return "";
  std::map<std::string, const RunInfo*> first_run;  // variant -> one of its runs (same config)
  for (const auto& r : runs) first_run.emplace(r.variant, &r);
  std::string b = "<h2>Ablations (from the sweep axes)</h2><p>One table per setting that differs between "
                  "variants; DS and SR (%) as mean ± std over seeds.</p>";
  for (const auto& axis : axes) {
    std::vector<AxisRow> rows = axis_rows(runs, variants, axis);
    std::vector<std::string> others;
    for (const auto& o : axes)
      if (o != axis) others.push_back(o);
    b += fmt::format("<h3>{}</h3><div class=\"wrap\"><table class=\"ablation\" data-axis=\"{}\"><thead><tr><th>{}</th>",
                     html_escape(axis), html_escape(axis), html_escape(axis));
    for (const auto& o : others) b += "<th>" + html_escape(o) + "</th>";
    b += "<th>Variant</th><th>Source</th><th>DS</th><th>SR (%)</th><th>n</th></tr></thead><tbody>";
    for (const auto& r : rows) {
      b += "<tr class=\"ours\"><td>" + html_escape(r.value.empty() ? "(default)" : r.value) + "</td>";
      const RunInfo* ri = first_run.at(r.variant->variant);
      for (const auto& o : others) {
        std::string ov = value_of(ri->variant_config, o);
        b += "<td>" + html_escape(ov.empty() ? "(default)" : ov) + "</td>";
      }
      b += fmt::format("<td>{}</td><td>criticvla (sim)</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                       html_escape(r.variant->variant), pm(r.variant->figure("driving_score"), 1),
                       pm(r.variant->figure("success_rate"), 100), r.variant->runs.size());
    }
    const char* table = paper_table(axis);
    if (paper && table && paper->contains(table) && (*paper)[table].contains("rows")) {
      const auto& t = (*paper)[table];
      bool with_pm = t.contains("columns") && t["columns"].size() == 5;  // variant, DS, DS_pm, SR, SR_pm
      for (const auto& row : t["rows"]) {
        if (!row.is_array() || row.size() < 3) continue;
        b += "<tr class=\"ref\"><td>" + cell(row[0]) + "</td>";
        for (size_t i = 0; i < others.size(); ++i) b += "<td></td>";
        if (with_pm && row.size() >= 5)
          b += "<td></td><td>CARLA (paper)</td><td>" + cell(row[1]) + " ± " + cell(row[2]) + "</td><td>" + cell(row[3]) +
               " ± " + cell(row[4]) + "</td><td>3</td></tr>";
        else
          b += "<td></td><td>CARLA (paper)</td><td>" + cell(row[1]) + "</td><td>" + cell(row[2]) + "</td><td>-</td></tr>";
      }
    }
    b += "</tbody></table></div>";
  }
  return b;
}

}  // namespace cvla::web
