// Settings, declared once and read by one reader.
//
// Every agent and the world declare their settings (`agent.*`, `sim.*`) as a list of definitions —
// name, type, range or choices, default, one line of doc — the way Box2D declares a body with a
// plain definition struct. A SettingsSchema holds the definitions; read() validates a raw
// `key=value` map (what `--set`, a campaign spec or a job carries) against it and returns typed,
// defaulted values. SettingsDecl<T> binds a schema to a plain struct whose member initialisers are
// the defaults, so an agent gets its settings as a struct and never parses a string itself.
//
// Contract of read(): every key must be declared ("agent.speedd: unknown setting of agent
// 'cruise'; did you mean agent.speed?"), every value must parse as its type and lie in its range
// or choices ("agent.steps: 'two' is not an integer"). Errors are one line starting with the full
// key, and name that key in `bad_key` so a caller can point at the file and line that set it.
// Canonical text: a value is carried on as the text of its parsed value (6, 6.0 and 6e0 are all
// "6"; true / 1 are "true"), so equal settings written differently compare and hash equal.
#pragma once
#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <variant>
#include <vector>

#include "core/status.h"

namespace cvla {

enum class SettingType { Flag, Integer, Number, Choice, Text };
const char* to_string(SettingType t);

struct SettingDef {
  std::string name;  // without the schema's prefix: "speed" for agent.speed
  SettingType type = SettingType::Text;
  double min = -std::numeric_limits<double>::infinity();  // Integer / Number, inclusive
  double max = std::numeric_limits<double>::infinity();
  std::vector<std::string> choices;          // Choice: the accepted words
  std::optional<std::string> default_value;  // canonical text; none: unset unless given
  std::string doc;                           // one line
};

// A setting's typed value: Flag -> bool, Integer -> int64_t, Number -> double, Choice / Text ->
// string.
using SettingValue = std::variant<bool, int64_t, double, std::string>;

// Validated values of one schema: every given key plus every default. Lookups of an undeclared or
// unset key are programming errors (they throw std::logic_error); has() asks first.
class Settings {
 public:
  bool has(const std::string& name) const { return values_.count(name) > 0; }
  // Set explicitly (not only by its default).
  bool given(const std::string& name) const { return given_.count(name) > 0; }
  bool flag(const std::string& name) const;
  int64_t integer(const std::string& name) const;
  double number(const std::string& name) const;  // an Integer reads as a number too
  const std::string& text(const std::string& name) const;  // Choice or Text
  // Canonical "prefix+name" -> text of the given values only / of every value (defaults filled).
  std::map<std::string, std::string> given_canonical() const;
  std::map<std::string, std::string> all_canonical() const;

 private:
  friend class SettingsSchema;
  std::string prefix_;
  std::map<std::string, SettingValue> values_;
  std::map<std::string, std::string> text_;  // canonical text of every value
  std::map<std::string, bool> given_;
};

class SettingsSchema {
 public:
  // `owner` names whose settings these are in messages ("agent 'cruise'", "the world");
  // `prefix` is the key prefix ("agent." or "sim.").
  SettingsSchema(std::string owner, std::string prefix) : owner_(std::move(owner)), prefix_(std::move(prefix)) {}

  // Declarations (a name declared twice is a programming error: std::logic_error).
  SettingsSchema& flag(const std::string& name, std::optional<bool> def, std::string doc);
  SettingsSchema& integer(const std::string& name, std::optional<int64_t> def, int64_t lo, int64_t hi, std::string doc);
  SettingsSchema& number(const std::string& name, std::optional<double> def, double lo, double hi, std::string doc);
  SettingsSchema& choice(const std::string& name, std::optional<std::string> def, std::vector<std::string> choices,
                         std::string doc);
  SettingsSchema& text(const std::string& name, std::optional<std::string> def, std::string doc);
  // Every definition of `other` (same prefix), appended.
  SettingsSchema& include(const SettingsSchema& other);

  const std::string& owner() const { return owner_; }
  const std::string& prefix() const { return prefix_; }
  const std::vector<SettingDef>& defs() const { return defs_; }
  const SettingDef* find(const std::string& name) const;

  // Validates `raw`, keyed by name without the prefix. On error, `bad_key` (when given) gets the
  // offending full key.
  Result<Settings> read(const std::map<std::string, std::string>& raw, std::string* bad_key = nullptr) const;
  // The same for full keys ("agent.speed"): keys without this schema's prefix are an error.
  Result<Settings> read_full(const std::map<std::string, std::string>& raw, std::string* bad_key = nullptr) const;
  // The declared key closest to `full_key` by edit distance, "" when none is close.
  std::string closest(const std::string& full_key) const;
  // [{"key", "type", "default", "min", "max", "choices", "doc"}, ...] in declaration order.
  nlohmann::json to_json() const;

 private:
  SettingsSchema& add(SettingDef d);
  std::string owner_, prefix_;
  std::vector<SettingDef> defs_;
};

// Parses one value as `def` declares it; on success `canonical` gets its canonical text.
// The error is the reason only ("'two' is not an integer"), without the key.
Result<SettingValue> parse_setting(const SettingDef& def, const std::string& text, std::string* canonical);

// A schema bound to a plain struct T: each declaration names a field (a member pointer, or a
// callable T& -> field&) and takes its default from a value-initialised T, so the struct's member
// initialisers are the one statement of the defaults. Fields: bool (Flag), any integer (Integer),
// double (Number), std::string (Text, "" = unset), enums (Choice, with a word per value),
// std::optional<X> (no default: unset unless given).
template <class T>
class SettingsDecl {
 public:
  SettingsDecl(std::string owner, std::string prefix) : schema_(std::move(owner), std::move(prefix)) {}

  template <class A>
  SettingsDecl& flag(const char* name, A field, const char* doc) {
    auto d = field_default(field);
    schema_.flag(name, opt_of(d), doc);
    return bind(name, field, [name](const Settings& s) { return s.flag(name); });
  }
  template <class A>
  SettingsDecl& integer(const char* name, A field, int64_t lo, int64_t hi, const char* doc) {
    auto d = field_default(field);
    std::optional<int64_t> def;
    if (auto o = opt_of(d)) def = static_cast<int64_t>(*o);
    schema_.integer(name, def, lo, hi, doc);
    using V = value_t<decltype(d)>;
    return bind(name, field, [name](const Settings& s) { return static_cast<V>(s.integer(name)); });
  }
  template <class A>
  SettingsDecl& number(const char* name, A field, double lo, double hi, const char* doc) {
    auto d = field_default(field);
    schema_.number(name, opt_of(d), lo, hi, doc);
    return bind(name, field, [name](const Settings& s) { return s.number(name); });
  }
  // Text: a std::string field; its default "" means unset.
  template <class A>
  SettingsDecl& text(const char* name, A field, const char* doc) {
    auto d = field_default(field);
    std::optional<std::string> def;
    if (auto o = opt_of(d); o && !o->empty()) def = *o;
    schema_.text(name, def, doc);
    return bind(name, field, [name](const Settings& s) { return s.text(name); });
  }
  // Choice over words; the field is a std::string (one of the words) or an enum with `values`.
  template <class A>
  SettingsDecl& choice(const char* name, A field, std::vector<std::string> words, const char* doc) {
    auto d = field_default(field);
    schema_.choice(name, opt_of(d), std::move(words), doc);
    return bind(name, field, [name](const Settings& s) { return s.text(name); });
  }
  template <class A, class E>
  SettingsDecl& choice(const char* name, A field, std::vector<std::pair<std::string, E>> values, const char* doc) {
    auto d = field_default(field);
    std::vector<std::string> words;
    std::optional<std::string> def;
    for (const auto& [w, v] : values) {
      words.push_back(w);
      if (auto o = opt_of(d); o && *o == v && !def) def = w;
    }
    schema_.choice(name, def, std::move(words), doc);
    return bind(name, field, [name, values](const Settings& s) {
      const std::string& w = s.text(name);
      for (const auto& [word, v] : values)
        if (word == w) return v;
      return values.front().second;  // unreachable: read() checked the word
    });
  }

  // Declarations without a field of T (read by someone else through the Settings), appended.
  SettingsDecl& include(const SettingsSchema& other) {
    schema_.include(other);
    return *this;
  }

  const SettingsSchema& schema() const { return schema_; }
  // Validates `raw` (names without the prefix) and fills a T: the defaults, then each set value.
  Result<T> read(const std::map<std::string, std::string>& raw, std::string* bad_key = nullptr) const {
    auto s = schema_.read(raw, bad_key);
    if (!s) return s.status();
    return from(*s);
  }
  T from(const Settings& s) const {
    T t{};
    for (const auto& set : setters_) set(t, s);
    return t;
  }

 private:
  template <class X>
  struct unopt { using type = X; };
  template <class X>
  struct unopt<std::optional<X>> { using type = X; };
  template <class X>
  using value_t = typename unopt<std::decay_t<X>>::type;

  template <class A>
  static auto& access(A field, T& t) {
    if constexpr (std::is_member_object_pointer_v<A>) return t.*field;
    else return field(t);
  }
  template <class A>
  static auto field_default(A field) {
    T t{};
    return std::decay_t<decltype(access(field, t))>(access(field, t));
  }
  template <class X>
  static std::optional<X> opt_of(const X& x) { return x; }
  template <class X>
  static std::optional<X> opt_of(const std::optional<X>& x) { return x; }

  template <class A, class Get>
  SettingsDecl& bind(const char* name, A field, Get get) {
    setters_.push_back([name, field, get](T& t, const Settings& s) {
      if (s.has(name)) access(field, t) = get(s);
    });
    return *this;
  }

  SettingsSchema schema_;
  std::vector<std::function<void(T&, const Settings&)>> setters_;
};

// Levenshtein distance (for suggestions).
size_t edit_distance(const std::string& a, const std::string& b);

}  // namespace cvla
