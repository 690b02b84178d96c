#include "core/settings.h"

#include <fmt/format.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <stdexcept>

namespace cvla {

const char* to_string(SettingType t) {
  switch (t) {
    case SettingType::Flag: return "flag";
    case SettingType::Integer: return "integer";
    case SettingType::Number: return "number";
    case SettingType::Choice: return "choice";
    case SettingType::Text: return "text";
  }
  return "?";
}

size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (size_t j = 1; j <= b.size(); ++j)
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

namespace {

std::string range_text(double lo, double hi, bool integer) {
  auto one = [&](double v) {
    if (std::isinf(v)) return std::string(v < 0 ? "-inf" : "inf");
    return integer ? fmt::format("{}", static_cast<int64_t>(v)) : fmt::format("{}", v);
  };
  return fmt::format("[{}, {}]", one(lo), one(hi));
}

std::string join(const std::vector<std::string>& v, const char* sep) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : sep) + s;
  return out;
}

[[noreturn]] void misuse(const std::string& what) { throw std::logic_error("settings: " + what); }

}  // namespace

Result<SettingValue> parse_setting(const SettingDef& def, const std::string& text, std::string* canonical) {
  switch (def.type) {
    case SettingType::Flag: {
      bool v;
      if (text == "true" || text == "1") v = true;
      else if (text == "false" || text == "0") v = false;
      else return Status::error(fmt::format("'{}' is not a flag (true or false)", text));
      *canonical = v ? "true" : "false";
      return SettingValue(v);
    }
    case SettingType::Integer: {
      errno = 0;
      char* end = nullptr;
      long long v = std::strtoll(text.c_str(), &end, 10);
      if (text.empty() || end == text.c_str() || *end != '\0') {
        // 3.0 is an integer written as a number (TOML floats, --set 3.0); 3.5 is not.
        char* fend = nullptr;
        double f = std::strtod(text.c_str(), &fend);
        if (text.empty() || *fend != '\0' || !std::isfinite(f) || f != std::floor(f) || std::fabs(f) > 9.0e15)
          return Status::error(fmt::format("'{}' is not an integer", text));
        v = static_cast<long long>(f);
      } else if (errno == ERANGE) {
        return Status::error(fmt::format("'{}' is outside {}", text, range_text(def.min, def.max, true)));
      }
      if (static_cast<double>(v) < def.min || static_cast<double>(v) > def.max)
        return Status::error(fmt::format("{} is outside {}", v, range_text(def.min, def.max, true)));
      *canonical = std::to_string(v);
      return SettingValue(static_cast<int64_t>(v));
    }
    case SettingType::Number: {
      char* end = nullptr;
      double v = std::strtod(text.c_str(), &end);
      if (text.empty() || end == text.c_str() || *end != '\0' || !std::isfinite(v))
        return Status::error(fmt::format("'{}' is not a number", text));
      if (!(v >= def.min && v <= def.max))
        return Status::error(fmt::format("{} is outside {}", v, range_text(def.min, def.max, false)));
      if (v == 0) v = 0;  // -0 and 0 are one setting
      *canonical = fmt::format("{}", v);
      return SettingValue(v);
    }
    case SettingType::Choice: {
      if (std::find(def.choices.begin(), def.choices.end(), text) == def.choices.end())
        return Status::error(fmt::format("'{}' is not one of {}", text, join(def.choices, ", ")));
      *canonical = text;
      return SettingValue(text);
    }
    case SettingType::Text: {
      if (text.empty()) return Status::error("must not be empty");
      *canonical = text;
      return SettingValue(text);
    }
  }
  return Status::error("unknown setting type");
}

// ---- Settings ----

namespace {
template <class V>
const V& get_as(const std::map<std::string, SettingValue>& values, const std::string& name, const char* want) {
  auto it = values.find(name);
  if (it == values.end()) misuse(fmt::format("'{}' is not set", name));
  if (auto* v = std::get_if<V>(&it->second)) return *v;
  misuse(fmt::format("'{}' is not a {}", name, want));
}
}  // namespace

bool Settings::flag(const std::string& name) const { return get_as<bool>(values_, name, "flag"); }
int64_t Settings::integer(const std::string& name) const { return get_as<int64_t>(values_, name, "integer"); }
double Settings::number(const std::string& name) const {
  auto it = values_.find(name);
  if (it != values_.end())
    if (auto* i = std::get_if<int64_t>(&it->second)) return static_cast<double>(*i);
  return get_as<double>(values_, name, "number");
}
const std::string& Settings::text(const std::string& name) const { return get_as<std::string>(values_, name, "text"); }

std::map<std::string, std::string> Settings::given_canonical() const {
  std::map<std::string, std::string> out;
  for (const auto& [k, v] : text_)
    if (given_.count(k)) out[prefix_ + k] = v;
  return out;
}

std::map<std::string, std::string> Settings::all_canonical() const {
  std::map<std::string, std::string> out;
  for (const auto& [k, v] : text_) out[prefix_ + k] = v;
  return out;
}

// ---- SettingsSchema ----

namespace {
SettingDef def_of(const std::string& name, SettingType type, double lo = -std::numeric_limits<double>::infinity(),
                  double hi = std::numeric_limits<double>::infinity()) {
  SettingDef d;
  d.name = name;
  d.type = type;
  d.min = lo;
  d.max = hi;
  return d;
}
}  // namespace

SettingsSchema& SettingsSchema::add(SettingDef d) {
  if (d.name.empty()) misuse("a setting needs a name");
  if (find(d.name)) misuse(fmt::format("{}{} declared twice", prefix_, d.name));
  if (d.default_value) {
    std::string canon;
    auto v = parse_setting(d, *d.default_value, &canon);
    if (!v) misuse(fmt::format("{}{}: default {}", prefix_, d.name, v.message()));
    d.default_value = canon;
  }
  defs_.push_back(std::move(d));
  return *this;
}

SettingsSchema& SettingsSchema::flag(const std::string& name, std::optional<bool> def, std::string doc) {
  SettingDef d = def_of(name, SettingType::Flag);
  if (def) d.default_value = *def ? "true" : "false";
  d.doc = std::move(doc);
  return add(std::move(d));
}

SettingsSchema& SettingsSchema::integer(const std::string& name, std::optional<int64_t> def, int64_t lo, int64_t hi,
                                        std::string doc) {
  SettingDef d = def_of(name, SettingType::Integer, static_cast<double>(lo), static_cast<double>(hi));
  if (def) d.default_value = std::to_string(*def);
  d.doc = std::move(doc);
  return add(std::move(d));
}

SettingsSchema& SettingsSchema::number(const std::string& name, std::optional<double> def, double lo, double hi,
                                       std::string doc) {
  SettingDef d = def_of(name, SettingType::Number, lo, hi);
  if (def) d.default_value = fmt::format("{}", *def);
  d.doc = std::move(doc);
  return add(std::move(d));
}

SettingsSchema& SettingsSchema::choice(const std::string& name, std::optional<std::string> def,
                                       std::vector<std::string> choices, std::string doc) {
  if (choices.empty()) misuse(fmt::format("{}{}: a choice needs words", prefix_, name));
  SettingDef d = def_of(name, SettingType::Choice);
  d.choices = std::move(choices);
  d.default_value = std::move(def);
  d.doc = std::move(doc);
  return add(std::move(d));
}

SettingsSchema& SettingsSchema::text(const std::string& name, std::optional<std::string> def, std::string doc) {
  SettingDef d = def_of(name, SettingType::Text);
  d.default_value = std::move(def);
  d.doc = std::move(doc);
  return add(std::move(d));
}

SettingsSchema& SettingsSchema::include(const SettingsSchema& other) {
  if (other.prefix_ != prefix_) misuse("include: another prefix");
  for (const auto& d : other.defs_) add(d);
  return *this;
}

const SettingDef* SettingsSchema::find(const std::string& name) const {
  for (const auto& d : defs_)
    if (d.name == name) return &d;
  return nullptr;
}

std::string SettingsSchema::closest(const std::string& full_key) const {
  std::string best;
  size_t best_d = std::string::npos;
  for (const auto& d : defs_) {
    std::string k = prefix_ + d.name;
    size_t dist = edit_distance(full_key, k);
    if (dist < best_d) best_d = dist, best = k;
  }
  // Close: a slip of a few characters, not a different word.
  size_t limit = std::max<size_t>(2, full_key.size() / 3);
  return best_d <= limit ? best : "";
}

Result<Settings> SettingsSchema::read(const std::map<std::string, std::string>& raw, std::string* bad_key) const {
  Settings s;
  s.prefix_ = prefix_;
  for (const auto& [name, text] : raw) {
    const std::string key = prefix_ + name;
    const SettingDef* d = find(name);
    if (!d) {
      if (bad_key) *bad_key = key;
      std::string near = closest(key);
      return Status::error(near.empty() ? fmt::format("{}: unknown setting of {} (criticvla agents show lists them)",
                                                      key, owner_)
                                        : fmt::format("{}: unknown setting of {}; did you mean {}?", key, owner_, near));
    }
    std::string canon;
    auto v = parse_setting(*d, text, &canon);
    if (!v) {
      if (bad_key) *bad_key = key;
      return Status::error(fmt::format("{}: {}", key, v.message()));
    }
    s.values_[name] = *v;
    s.text_[name] = canon;
    s.given_[name] = true;
  }
  for (const auto& d : defs_) {
    if (s.values_.count(d.name) || !d.default_value) continue;
    std::string canon;
    s.values_[d.name] = *parse_setting(d, *d.default_value, &canon);
    s.text_[d.name] = canon;
  }
  return s;
}

Result<Settings> SettingsSchema::read_full(const std::map<std::string, std::string>& raw, std::string* bad_key) const {
  std::map<std::string, std::string> names;
  for (const auto& [k, v] : raw) {
    if (k.rfind(prefix_, 0) != 0) {
      if (bad_key) *bad_key = k;
      return Status::error(fmt::format("{}: not a setting of {} (they start with {})", k, owner_, prefix_));
    }
    names[k.substr(prefix_.size())] = v;
  }
  return read(names, bad_key);
}

nlohmann::json SettingsSchema::to_json() const {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& d : defs_) {
    nlohmann::json j;
    j["key"] = prefix_ + d.name;
    j["type"] = to_string(d.type);
    j["default"] = d.default_value ? nlohmann::json(*d.default_value) : nlohmann::json(nullptr);
    if (d.type == SettingType::Integer || d.type == SettingType::Number) {
      j["min"] = std::isinf(d.min) ? nlohmann::json(nullptr) : nlohmann::json(d.min);
      j["max"] = std::isinf(d.max) ? nlohmann::json(nullptr) : nlohmann::json(d.max);
    }
    if (d.type == SettingType::Choice) j["choices"] = d.choices;
    j["doc"] = d.doc;
    out.push_back(std::move(j));
  }
  return out;
}

}  // namespace cvla
