#include "scenarios/suite_file.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <toml++/toml.h>

#include "core/hash.h"
#include "core/version.h"
#include "scenarios/b2d_routes.h"
#include "scenarios/weather.h"

namespace cvla {
namespace fs = std::filesystem;

std::string suite_data_dir() {
  if (const char* d = std::getenv("CRITICVLA_DATA_DIR"); d && *d) return d;
  return (fs::path(source_dir()) / "scenarios" / "data").string();
}

std::string suite_file_path(const std::string& suite) { return (fs::path(suite_data_dir()) / (suite + ".toml")).string(); }

namespace {

int line_of(const toml::node& n) { return static_cast<int>(n.source().begin.line); }

Status at(const std::string& path, int line, const std::string& why) {
  return Status::error(fmt::format("{}:{}: {}", path, line, why));
}

bool is_known_type(const std::string& t) {
  if (find_scenario_type(t)) return true;
  const auto& b = b2d220_types();
  return std::find(b.begin(), b.end(), t) != b.end();
}

std::string number_text(double v) {
  if (std::abs(v - std::round(v)) < 1e-9 && std::abs(v) < 1e15) return fmt::format("{}", static_cast<int64_t>(std::llround(v)));
  std::string s = fmt::format("{:.4f}", v);
  while (!s.empty() && s.back() == '0') s.pop_back();
  if (!s.empty() && s.back() == '.') s += "0";
  return s;
}

std::string quoted(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    o += c;
  }
  return o + "\"";
}

Result<SuiteRoute> parse_route(const toml::table& t, const std::string& path, int expected_index) {
  SuiteRoute r;
  r.line = line_of(t);
  std::string who = "route entry";
  auto need_int = [&](const char* key, int64_t lo, int64_t hi, int64_t* out) -> Status {
    const toml::node* n = t.get(key);
    if (!n) return at(path, r.line, fmt::format("{}: lacks '{}'", who, key));
    auto v = n->value<int64_t>();
    if (!n->is_integer() || !v) return at(path, line_of(*n), fmt::format("{}: '{}' must be an integer", who, key));
    if (*v < lo || *v > hi)
      return at(path, line_of(*n), fmt::format("{}: '{}' = {} outside [{}, {}]", who, key, *v, lo, hi));
    *out = *v;
    return Status::ok();
  };
  int64_t idx = 0, variant = 0, seed = 0, weather = 0;
  if (Status st = need_int("index", 0, 1000000, &idx); !st) return st;
  r.index = static_cast<int>(idx);
  if (r.index != expected_index)
    return at(path, line_of(*t.get("index")), fmt::format("route index {} out of order (expected {})", idx, expected_index));
  who = fmt::format("route {}", r.index);
  const toml::node* tn = t.get("type");
  if (!tn) return at(path, r.line, who + ": lacks 'type'");
  if (!tn->is_string()) return at(path, line_of(*tn), who + ": 'type' must be a string");
  r.type = **tn->as_string();
  if (!is_known_type(r.type)) return at(path, line_of(*tn), fmt::format("{}: unknown scenario type '{}'", who, r.type));
  if (Status st = need_int("variant", 0, 1000000, &variant); !st) return st;
  if (Status st = need_int("seed", 0, INT64_MAX, &seed); !st) return st;
  if (Status st = need_int("weather", 0, 1000, &weather); !st) return st;
  r.variant = static_cast<int>(variant);
  r.seed = static_cast<uint64_t>(seed);
  r.weather = static_cast<int>(weather);
  if (auto w = weather_preset(r.weather); !w) return at(path, line_of(*t.get("weather")), who + ": " + w.message());
  for (const auto& [k, v] : t) {
    static const char* known[] = {"index", "type", "variant", "seed", "weather", "params"};
    if (std::none_of(std::begin(known), std::end(known), [&](const char* x) { return k.str() == x; }))
      return at(path, line_of(v), fmt::format("{}: unknown field '{}'", who, std::string(k.str())));
  }
  const ScenarioType* type = find_scenario_type(r.type);
  if (const toml::node* pn = t.get("params")) {
    const toml::table* pt = pn->as_table();
    if (!pt) return at(path, line_of(*pn), who + ": 'params' must be a table");
    for (const auto& [k, v] : *pt) {
      std::string key(k.str());
      ScenarioParams one;
      if (v.is_string()) {
        r.str[key] = **v.as_string();
        one.str[key] = r.str[key];
      } else if (v.is_integer() || v.is_floating_point()) {
        r.num[key] = *v.value<double>();
        one.num[key] = r.num[key];
      } else {
        return at(path, line_of(v), fmt::format("{}: parameter '{}' must be a number or a string", who, key));
      }
      if (type) {
        if (Status st = check_params(*type, one); !st) return at(path, line_of(v), who + ": " + st.message());
      }
    }
  }
  return r;
}

}  // namespace

Result<SuiteFile> parse_suite_text(const std::string& text, const std::string& path) {
  toml::table doc;
  try {
    doc = toml::parse(text, path);
  } catch (const toml::parse_error& e) {
    return at(path, static_cast<int>(e.source().begin.line), std::string(e.description()));
  }
  SuiteFile s;
  s.path = path;
  auto fmt_node = doc.get("format");
  if (!fmt_node || !fmt_node->is_string() || **fmt_node->as_string() != "criticvla-suite")
    return at(path, fmt_node ? line_of(*fmt_node) : 1, "not a suite file (expected format = \"criticvla-suite\")");
  const toml::node* vn = doc.get("version");
  if (!vn || !vn->is_integer()) return at(path, vn ? line_of(*vn) : 1, "lacks an integer 'version'");
  s.version = static_cast<int>(**vn->as_integer());
  if (s.version != kSuiteFormatVersion)
    return at(path, line_of(*vn), fmt::format("suite format version {} is not supported (this build reads {})", s.version,
                                              kSuiteFormatVersion));
  const toml::node* sn = doc.get("suite");
  if (!sn || !sn->is_string()) return at(path, sn ? line_of(*sn) : 1, "lacks a string 'suite'");
  s.suite = **sn->as_string();
  if (auto d = doc.get("description"); d && d->is_string()) s.description = **d->as_string();
  if (auto g = doc.get("seed"); g && g->is_integer()) s.seed = static_cast<uint64_t>(**g->as_integer());
  for (const auto& [k, v] : doc) {
    static const char* known[] = {"format", "version", "suite", "description", "seed", "route", "base", "indices"};
    if (std::none_of(std::begin(known), std::end(known), [&](const char* x) { return k.str() == x; }))
      return at(path, line_of(v), fmt::format("unknown field '{}'", std::string(k.str())));
  }
  if (const toml::node* bn = doc.get("base")) {
    if (!bn->is_string()) return at(path, line_of(*bn), "'base' must be a string");
    s.base = **bn->as_string();
    const toml::node* in = doc.get("indices");
    if (!in || !in->is_array()) return at(path, in ? line_of(*in) : line_of(*bn), "a selection suite needs 'indices' = [...]");
    for (const auto& e : *in->as_array()) {
      if (!e.is_integer() || **e.as_integer() < 0) return at(path, line_of(e), "'indices' must hold non-negative integers");
      s.indices.push_back(static_cast<int>(**e.as_integer()));
    }
    if (doc.get("route")) return at(path, line_of(*doc.get("route")), "a selection suite has no [[route]] entries");
    return s;
  }
  const toml::node* rn = doc.get("route");
  if (!rn || !rn->is_array_of_tables()) return at(path, rn ? line_of(*rn) : 1, "no [[route]] entries");
  int i = 0;
  for (const auto& e : *rn->as_array()) {
    auto r = parse_route(*e.as_table(), path, i++);
    if (!r) return r.status();
    s.routes.push_back(std::move(r).value());
  }
  return s;
}

Result<SuiteFile> load_suite_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return Status::error(fmt::format("{}: cannot read suite file", path));
  std::stringstream ss;
  ss << f.rdbuf();
  auto s = parse_suite_text(ss.str(), path);
  if (!s || s->base.empty()) return s;
  fs::path base_path = fs::path(path).parent_path() / (s->base + ".toml");
  auto base = load_suite_file(base_path.string());
  if (!base) return base.status();
  if (!base->base.empty()) return Status::error(fmt::format("{}: base suite '{}' is itself a selection", path, s->base));
  for (size_t k = 0; k < s->indices.size(); ++k) {
    int bi = s->indices[k];
    if (bi >= static_cast<int>(base->routes.size()))
      return Status::error(fmt::format("{}: index {} is not a route of '{}' (0..{})", path, bi, s->base,
                                       base->routes.size() - 1));
    SuiteRoute r = base->routes[bi];
    r.base_index = bi;
    r.index = static_cast<int>(k);
    s->routes.push_back(r);
  }
  return s;
}

Result<const SuiteFile*> cached_suite(const std::string& suite) {
  static std::mutex mu;
  static std::map<std::string, std::unique_ptr<SuiteFile>> cache;
  std::lock_guard<std::mutex> lock(mu);
  auto it = cache.find(suite);
  if (it != cache.end()) return static_cast<const SuiteFile*>(it->second.get());
  auto s = load_suite_file(suite_file_path(suite));
  if (!s) return s.status();
  if (s->suite != suite) return Status::error(fmt::format("{}: declares suite '{}', expected '{}'", s->path, s->suite, suite));
  auto p = std::make_unique<SuiteFile>(std::move(s).value());
  const SuiteFile* out = p.get();
  cache[suite] = std::move(p);
  return out;
}

std::string suite_file_text(const SuiteFile& s) {
  std::string o;
  o += fmt::format("# criticvla suite '{}'. Generated by `criticvla scenarios generate --suite {}` (seed {});\n", s.suite,
                   s.suite, s.seed);
  o += "# the format is described in scenarios/suite_file.h. Loading validates every entry.\n";
  o += "format = \"criticvla-suite\"\n";
  o += fmt::format("version = {}\n", s.version);
  o += fmt::format("suite = {}\n", quoted(s.suite));
  if (!s.description.empty()) o += fmt::format("description = {}\n", quoted(s.description));
  o += fmt::format("seed = {}\n", s.seed);
  if (!s.base.empty()) {
    o += fmt::format("base = {}\n", quoted(s.base));
    o += "indices = [";
    for (size_t i = 0; i < s.indices.size(); ++i) o += (i ? ", " : "") + std::to_string(s.indices[i]);
    o += "]\n";
    return o;
  }
  for (const auto& r : s.routes) {
    o += "\n[[route]]\n";
    o += fmt::format("index = {}\ntype = {}\nvariant = {}\nseed = {}\nweather = {}\n", r.index, quoted(r.type), r.variant,
                     r.seed, r.weather);
    std::vector<std::string> items;
    for (const auto& [k, v] : r.num) items.push_back(k + " = " + number_text(v));
    for (const auto& [k, v] : r.str) items.push_back(k + " = " + quoted(v));
    std::sort(items.begin(), items.end());
    o += "params = {";
    for (size_t i = 0; i < items.size(); ++i) o += (i ? ", " : " ") + items[i];
    o += items.empty() ? "}\n" : " }\n";
  }
  return o;
}

const std::vector<std::string>& generated_suite_names() {
  static const std::vector<std::string> n = {"b2d220", "core44", "train"};
  return n;
}

void draw_params(const ScenarioType& t, Rng& rng, const B2dRouteFacts* original, SuiteRoute* out) {
  out->num.clear();
  out->str.clear();
  for (const auto& ps : t.params) {
    if (!ps.choices.empty()) {
      out->str[ps.name] = ps.choices[rng.integer(0, static_cast<int64_t>(ps.choices.size()) - 1)];
      continue;
    }
    double v;
    bool ints = std::floor(ps.lo) == ps.lo && std::floor(ps.hi) == ps.hi;
    if (ps.name == "turn") {
      double d = 0;
      if (original) {
        d = original->turn_deg;
      } else if (!rng.chance(0.65)) {
        d = std::round(rng.uniform(45, 170)) * (rng.chance(0.5) ? -1 : 1);
      } else {
        rng.next();  // keep the stream's length independent of the branch
      }
      v = std::clamp(d, ps.lo, ps.hi);
      if (original && (d < ps.lo || d > ps.hi)) v = std::clamp(0.0, ps.lo, ps.hi);
    } else if (ps.name == "length" && original && original->length >= ps.lo && original->length <= ps.hi) {
      v = std::round(original->length);
      rng.next();
    } else if (ints) {
      v = static_cast<double>(rng.integer(static_cast<int64_t>(ps.lo), static_cast<int64_t>(ps.hi)));
    } else {
      v = std::clamp(std::round(rng.uniform(ps.lo, ps.hi) * 100.0) / 100.0, ps.lo, ps.hi);
    }
    out->num[ps.name] = v;
  }
}

bool same_scenario(const SuiteRoute& a, const SuiteRoute& b) {
  return a.type == b.type && a.num == b.num && a.str == b.str;
}

namespace {

uint64_t route_seed(uint64_t suite_seed, const std::string& key) {
  return derive_seed(suite_seed, key) & ((1ULL << 48) - 1);  // 48 bits: readable, exact in TOML
}

SuiteFile draw_b2d220(uint64_t seed) {
  SuiteFile s;
  s.suite = "b2d220";
  s.description = "the 220 Bench2Drive routes re-created: route i has the type, length, turn and weather of "
                  "original route i; 5 variants per type with parameters drawn within the spec's ranges";
  s.seed = seed;
  std::map<std::string, int> variant;
  for (int i = 0; i < kB2d220Size; ++i) {
    const B2dRouteFacts& f = b2d220_route(i);
    SuiteRoute r;
    r.index = i;
    r.type = f.type;
    r.variant = variant[r.type]++;
    r.seed = route_seed(seed, fmt::format("b2d220/{}", i));
    r.weather = f.weather;
    if (const ScenarioType* t = find_scenario_type(r.type)) {
      Rng rng(r.seed, "params");
      draw_params(*t, rng, &f, &r);
    }
    s.routes.push_back(r);
  }
  return s;
}

}  // namespace

Result<SuiteFile> generate_suite(const std::string& name, uint64_t seed) {
  if (name == "b2d220") return draw_b2d220(seed ? seed : 220);
  if (name == "core44") {
    SuiteFile s;
    s.suite = "core44";
    s.description = "the Bench2Drive Core Set of the CriticVLA paper: one route per scenario type, 44 b2d220 routes";
    s.seed = 0;
    s.base = "b2d220";
    s.indices = core44_indices();
    return s;
  }
  if (name == "train") {
    seed = seed ? seed : 7;
    SuiteFile eval;
    auto loaded = load_suite_file(suite_file_path("b2d220"));
    eval = loaded ? std::move(loaded).value() : draw_b2d220(220);
    SuiteFile s;
    s.suite = "train";
    s.description = fmt::format("training routes: {} variants per scenario type with their own seeds, geometry and "
                                "weather; none equals an evaluation route",
                                kTrainVariantsPerType);
    s.seed = seed;
    int index = 0;
    for (const auto& type : b2d220_types()) {
      for (int v = 0; v < kTrainVariantsPerType; ++v) {
        SuiteRoute r;
        r.index = index++;
        r.type = type;
        r.variant = v;
        r.seed = route_seed(seed, fmt::format("train/{}/{}", type, v));
        Rng wr(r.seed, "weather");
        r.weather = draw_weather_id(wr);
        if (const ScenarioType* t = find_scenario_type(type)) {
          Rng rng(r.seed, "params");
          for (int attempt = 0; attempt < 100; ++attempt) {
            draw_params(*t, rng, nullptr, &r);
            bool clash = std::any_of(eval.routes.begin(), eval.routes.end(),
                                     [&](const SuiteRoute& e) { return same_scenario(e, r); });
            if (!clash) break;
          }
        }
        s.routes.push_back(r);
      }
    }
    return s;
  }
  std::string known;
  for (const auto& n : generated_suite_names()) known += (known.empty() ? "" : ", ") + n;
  return Status::error(fmt::format("no generator for suite '{}' (known: {})", name, known));
}

ScenarioParams to_params(const SuiteFile& s, const SuiteRoute& r, uint64_t run_seed) {
  ScenarioParams p;
  p.type = r.type;
  p.suite = s.suite;
  p.index = r.index;
  p.variant = r.variant;
  p.seed = r.seed;
  p.run_seed = run_seed;
  p.num = r.num;
  p.str = r.str;
  auto w = weather_preset(r.weather);
  if (w) p.weather = *w;
  p.weather_id = std::to_string(r.weather);
  return p;
}

}  // namespace cvla
