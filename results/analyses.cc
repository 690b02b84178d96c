#include "results/analyses.h"

#include <fmt/format.h>

#include <cctype>

namespace cvla {

namespace {

bool is_iso_utc(const std::string& s) {
  // YYYY-MM-DDTHH:MM:SSZ
  static const char* shape = "dddd-dd-ddTdd:dd:ddZ";
  if (s.size() != 20) return false;
  for (size_t i = 0; i < s.size(); ++i)
    if (shape[i] == 'd' ? !std::isdigit(static_cast<unsigned char>(s[i])) : s[i] != shape[i]) return false;
  return true;
}

Status need_object(const nlohmann::json& j, const std::string& key, const nlohmann::json** out) {
  if (!j.contains(key) || !j[key].is_object()) return Status::error("field '" + key + "' is missing or not an object");
  *out = &j[key];
  return Status::ok();
}

Status need_numbers(const nlohmann::json& j, const std::string& where, std::initializer_list<const char*> keys) {
  for (const char* k : keys)
    if (!j.contains(k) || !j[k].is_number())
      return Status::error(fmt::format("field '{}.{}' is missing or not a number", where, k));
  return Status::ok();
}

Status need_counts(const nlohmann::json& j, const std::string& where, std::initializer_list<const char*> keys) {
  for (const char* k : keys)
    if (!j.contains(k) || !j[k].is_number_integer() || j[k].get<int64_t>() < 0)
      return Status::error(fmt::format("field '{}.{}' is missing or not a count (an integer >= 0)", where, k));
  return Status::ok();
}

}  // namespace

Status check_theorem_json(const nlohmann::json& j) {
  if (!j.is_object()) return Status::error("the theorem report is not a JSON object");
  const nlohmann::json* o = nullptr;
  for (const char* s : {"beta", "L_Q", "L_C"}) {
    if (Status st = need_object(j, s, &o); !st) return st;
    if (Status st = need_counts(*o, s, {"n"}); !st) return st;
    if (Status st = need_numbers(*o, s, {"mean", "median", "p05", "p95", "max"}); !st) return st;
  }
  const nlohmann::json* h = nullptr;
  if (Status st = need_object(j, "histograms", &h); !st) return st;
  for (const char* s : {"beta", "L_Q", "L_C"}) {
    std::string where = std::string("histograms.") + s;
    if (Status st = need_object(*h, s, &o); !st)
      return Status::error("field '" + where + "' is missing or not an object");
    if (Status st = need_numbers(*o, where, {"lo", "hi"}); !st) return st;
    if (!((*o)["lo"].get<double>() < (*o)["hi"].get<double>()))
      return Status::error(fmt::format("field '{}': lo must be below hi", where));
    if (!o->contains("counts") || !(*o)["counts"].is_array() || (*o)["counts"].empty())
      return Status::error(fmt::format("field '{}.counts' is missing or not a non-empty array", where));
    for (const auto& c : (*o)["counts"])
      if (!c.is_number_integer() || c.get<int64_t>() < 0)
        return Status::error(fmt::format("field '{}.counts' holds a value that is not a count", where));
  }
  if (Status st = need_object(j, "bound", &o); !st) return st;
  if (Status st = need_numbers(*o, "bound", {"beta", "L_Q", "L_C"}); !st) return st;
  if (Status st = need_object(j, "heldout_summary", &o); !st) return st;
  if (Status st = need_counts(*o, "heldout_summary", {"frames", "bound_holds", "improved", "same", "worse"}); !st)
    return st;
  if ((*o)["bound_holds"].get<int64_t>() > (*o)["frames"].get<int64_t>())
    return Status::error("field 'heldout_summary.bound_holds' exceeds 'heldout_summary.frames'");
  return Status::ok();
}

Status check_analysis(const StoredAnalysis& a) {
  if (a.kind.empty() || a.kind.size() > 32)
    return Status::error("analysis kind '" + a.kind + "': expected 1..32 characters [a-z0-9_]");
  for (char c : a.kind)
    if (!(std::islower(static_cast<unsigned char>(c)) || std::isdigit(static_cast<unsigned char>(c)) || c == '_'))
      return Status::error("analysis kind '" + a.kind + "': expected 1..32 characters [a-z0-9_]");
  if (a.name.size() > 1000) return Status::error("analysis name: longer than 1000 characters");
  if (!a.created_utc.empty() && !is_iso_utc(a.created_utc))
    return Status::error("analysis created_utc '" + a.created_utc + "': expected YYYY-MM-DDTHH:MM:SSZ");
  if (!a.json.is_object()) return Status::error("analysis " + a.kind + ": the report is not a JSON object");
  if (a.kind == kTheoremAnalysis)
    if (Status st = check_theorem_json(a.json); !st) return Status::error("analysis theorem: " + st.message());
  return Status::ok();
}

}  // namespace cvla
