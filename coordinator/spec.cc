#include "coordinator/spec.h"

#include <fmt/format.h>

#include <algorithm>
#include <fstream>
#include <set>
#include <sstream>
#include <toml++/toml.h>

#include "core/hash.h"
#include "core/toml_text.h"

namespace cvla {

nlohmann::json Variant::config() const {
  nlohmann::json j;
  j["agent"] = agent;
  j["settings"] = settings;
  if (!departures.empty()) j["departures"] = departures;
  return j;
}

std::string Variant::config_hash() const {
  nlohmann::json j;
  j["agent"] = agent;
  j["settings"] = resolved.empty() ? settings : resolved;
  return hex64(fnv1a64(j.dump()));
}

std::string config_difference(const nlohmann::json& then, const nlohmann::json& now) {
  auto text = [](const nlohmann::json& j, const char* key) -> std::string {
    if (!j.is_object() || !j.contains(key)) return "(unset)";
    return j[key].is_string() ? j[key].get<std::string>() : j[key].dump();
  };
  if (text(then, "agent") != text(now, "agent"))
    return fmt::format("agent: {} then, {} now", text(then, "agent"), text(now, "agent"));
  static const nlohmann::json none = nlohmann::json::object();
  const auto& a = then.is_object() && then.contains("settings") ? then["settings"] : none;
  const auto& b = now.is_object() && now.contains("settings") ? now["settings"] : none;
  std::set<std::string> keys;
  for (const auto* side : {&a, &b})
    if (side->is_object())
      for (const auto& [k, v] : side->items()) keys.insert(k);
  for (const auto& k : keys)
    if (text(a, k.c_str()) != text(b, k.c_str()))
      return fmt::format("{}: {} then, {} now", k, text(a, k.c_str()), text(b, k.c_str()));
  return "";
}

namespace {

// Thrown inside the parser only; parse_campaign turns it into the one-line Status.
struct SpecError {
  std::string msg;
};

using Regions = std::map<std::string, toml::source_region>;

class Parser {
 public:
  Parser(std::string file, const Catalog& cat) : file_(std::move(file)), cat_(cat) {}

  [[noreturn]] void fail(const toml::source_region& at, const std::string& key, const std::string& why) const {
    std::string where = file_.empty() ? "spec" : file_;
    if (at.begin.line > 0) where += fmt::format(":{}", at.begin.line);
    throw SpecError{fmt::format("{}: {}: {}", where, key, why)};
  }
  [[noreturn]] void fail_top(const std::string& key, const std::string& why) const { fail({}, key, why); }
  // "FILE:LINE: message" (the message names its key itself).
  [[noreturn]] void fail_line(const toml::source_region& at, const std::string& message) const {
    std::string where = file_.empty() ? "spec" : file_;
    if (at.begin.line > 0) where += fmt::format(":{}", at.begin.line);
    throw SpecError{fmt::format("{}: {}", where, message)};
  }

  // Keys of a table in the order they appear in the file.
  static std::vector<std::pair<std::string, const toml::node*>> ordered(const toml::table& t) {
    std::vector<std::tuple<uint32_t, uint32_t, std::string, const toml::node*>> v;
    for (auto&& [k, n] : t) v.emplace_back(k.source().begin.line, k.source().begin.column, std::string(k.str()), &n);
    std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) {
      return std::tie(std::get<0>(a), std::get<1>(a)) < std::tie(std::get<0>(b), std::get<1>(b));
    });
    std::vector<std::pair<std::string, const toml::node*>> out;
    for (auto& [l, c, k, n] : v) out.emplace_back(k, n);
    return out;
  }

  void only_keys(const toml::table& t, const std::string& prefix, const std::vector<std::string>& known) const {
    for (auto&& [k, n] : t) {
      std::string key(k.str());
      if (std::find(known.begin(), known.end(), key) == known.end()) {
        std::string list;
        for (const auto& x : known) list += (list.empty() ? "" : ", ") + x;
        fail(k.source(), prefix + key, "unknown key (known: " + list + ")");
      }
    }
  }

  std::string str(const toml::node& n, const std::string& key, bool allow_empty = false) const {
    auto* s = n.as_string();
    if (!s) fail(n.source(), key, "expected a string");
    std::string v = s->get();
    if (!allow_empty && v.empty()) fail(n.source(), key, "must not be empty");
    return v;
  }

  int64_t integer(const toml::node& n, const std::string& key, int64_t lo, int64_t hi) const {
    auto* i = n.as_integer();
    if (!i) fail(n.source(), key, "expected an integer");
    int64_t v = i->get();
    if (v < lo || v > hi) fail(n.source(), key, fmt::format("{} is outside [{}, {}]", v, lo, hi));
    return v;
  }

  double number(const toml::node& n, const std::string& key, double lo, double hi) const {
    double v;
    if (auto* i = n.as_integer()) v = static_cast<double>(i->get());
    else if (auto* f = n.as_floating_point()) v = f->get();
    else fail(n.source(), key, "expected a number");
    if (!(v >= lo && v <= hi)) fail(n.source(), key, fmt::format("{} is outside [{}, {}]", v, lo, hi));
    return v;
  }

  // A setting value as the string `--set` would carry.
  std::string scalar(const toml::node& n, const std::string& key) const {
    if (auto t = toml_scalar_text(n)) return *t;
    fail(n.source(), key, "expected a string, number or boolean");
  }

  static bool setting_key(const std::string& k) {
    return (k.rfind("agent.", 0) == 0 && k.size() > 6) || (k.rfind("sim.", 0) == 0 && k.size() > 4);
  }

  // Flattens a settings table: nested tables join with '.'; every key must be agent.* or sim.*.
  // `at` (when given) gets where each key was set.
  void settings(const toml::table& t, const std::string& where, const std::string& prefix,
                std::map<std::string, std::string>* out, Regions* at) const {
    for (auto& [k, n] : ordered(t)) {
      std::string key = prefix.empty() ? k : prefix + "." + k;
      if (auto* sub = n->as_table()) {
        settings(*sub, where, key, out, at);
        continue;
      }
      if (!setting_key(key)) fail(n->source(), where + "." + key, "a setting key must start with agent. or sim.");
      (*out)[key] = scalar(*n, where + "." + key);
      if (at) (*at)[key] = n->source();
    }
  }

  std::string check_agent(const toml::node& n, const std::string& key) const {
    std::string a = str(n, key);
    if (!cat_.agents.empty() && std::find(cat_.agents.begin(), cat_.agents.end(), a) == cat_.agents.end()) {
      std::string list;
      for (const auto& x : cat_.agents) list += (list.empty() ? "" : ", ") + x;
      fail(n.source(), key, fmt::format("unknown agent '{}' (known: {})", a, list));
    }
    return a;
  }

  CampaignSpec parse(const std::string& text) {
    toml::table root;
    try {
      root = toml::parse(text, file_);
    } catch (const toml::parse_error& e) {
      std::string where = file_.empty() ? "spec" : file_;
      throw SpecError{fmt::format("{}:{}: TOML: {}", where, e.source().begin.line, e.description())};
    }
    CampaignSpec s;
    s.file = file_;
    s.text = text;
    only_keys(root, "", {"name", "description", "tags", "suite", "routes", "seeds", "agent", "checkpoint", "settings",
                         "sweep", "variant", "retries", "job_timeout_s", "heartbeat_s", "dead_after_beats",
                         "kind"});
    auto need = [&](const char* key) -> const toml::node& {
      auto* n = root.get(key);
      if (!n) fail_top(key, "missing (required)");
      return *n;
    };
    s.name = str(need("name"), "name");
    for (char c : s.name)
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.'))
        fail(need("name").source(), "name", "use letters, digits, '_', '-', '.' only");
    if (auto* n = root.get("description")) s.description = str(*n, "description", true);
    if (auto* n = root.get("tags")) {
      auto* a = n->as_array();
      if (!a) fail(n->source(), "tags", "expected an array of strings");
      std::set<std::string> seen;
      for (auto& e : *a) {
        std::string t = str(e, "tags");
        if (!seen.insert(t).second) fail(e.source(), "tags", fmt::format("duplicate tag '{}'", t));
        s.tags.push_back(t);
      }
    }
    // Suite and routes.
    const toml::node& suite_n = need("suite");
    s.suite = str(suite_n, "suite");
    auto it = cat_.suites.find(s.suite);
    if (it == cat_.suites.end()) {
      std::string list;
      for (const auto& [k, v] : cat_.suites) list += (list.empty() ? "" : ", ") + k;
      fail(suite_n.source(), "suite", fmt::format("unknown suite '{}' (known: {})", s.suite, list));
    }
    int size = it->second;
    if (auto* n = root.get("routes")) {
      auto* a = n->as_array();
      if (!a) fail(n->source(), "routes", "expected an array of route indices");
      if (a->empty()) fail(n->source(), "routes", "empty list (leave it out for every route of the suite)");
      std::set<int> seen;
      for (auto& e : *a) {
        int r = static_cast<int>(integer(e, "routes", 0, size - 1));
        if (!seen.insert(r).second) fail(e.source(), "routes", fmt::format("duplicate route {}", r));
        s.routes.push_back(r);
      }
    } else {
      for (int i = 0; i < size; ++i) s.routes.push_back(i);
    }
    if (s.routes.empty()) fail(suite_n.source(), "suite", "the suite has no routes");
    // Seeds.
    const toml::node& seeds_n = need("seeds");
    if (auto* a = seeds_n.as_array()) {
      if (a->empty()) fail(seeds_n.source(), "seeds", "empty list");
      std::set<uint64_t> seen;
      for (auto& e : *a) {
        uint64_t v = static_cast<uint64_t>(integer(e, "seeds", 0, INT64_MAX));
        if (!seen.insert(v).second) fail(e.source(), "seeds", fmt::format("duplicate seed {}", v));
        s.seeds.push_back(v);
      }
    } else if (seeds_n.as_integer()) {
      int64_t n = integer(seeds_n, "seeds", 1, 100000);
      for (int64_t i = 0; i < n; ++i) s.seeds.push_back(static_cast<uint64_t>(i));
    } else {
      fail(seeds_n.source(), "seeds", "expected an array of non-negative integers or a count");
    }
    // Agent and common settings.
    s.agent = check_agent(need("agent"), "agent");
    Regions base_at;  // where each setting of every variant was set; a variant's own override it
    std::vector<Regions> variant_at;
    if (auto* n = root.get("checkpoint")) {
      s.checkpoint = str(*n, "checkpoint");
      base_at["agent.checkpoint"] = n->source();
    }
    if (auto* n = root.get("settings")) {
      auto* t = n->as_table();
      if (!t) fail(n->source(), "settings", "expected a table of agent.* / sim.* keys");
      settings(*t, "settings", "", &s.settings, &base_at);
    }
    if (auto* n = root.get("kind")) {
      s.kind = str(*n, "kind");
      if (s.kind != "route" && s.kind != "noop") fail(n->source(), "kind", "expected \"route\" or \"noop\", got '" + s.kind + "'");
    }
    if (auto* n = root.get("retries")) s.retries = static_cast<int>(integer(*n, "retries", 1, 100));
    if (auto* n = root.get("job_timeout_s")) s.job_timeout_s = number(*n, "job_timeout_s", 1, 7 * 86400);
    if (auto* n = root.get("heartbeat_s")) s.heartbeat_s = number(*n, "heartbeat_s", 0.05, 60);
    if (auto* n = root.get("dead_after_beats"))
      s.dead_after_beats = static_cast<int>(integer(*n, "dead_after_beats", 2, 1000));

    auto base = [&](const std::string& agent, const std::string& checkpoint) {
      Variant v;
      v.agent = agent;
      v.settings = s.settings;
      if (!checkpoint.empty()) v.settings["agent.checkpoint"] = checkpoint;
      return v;
    };
    const toml::node* sweep = root.get("sweep");
    const toml::node* variants = root.get("variant");
    if (sweep && variants)
      fail(variants->source(), "variant", "[sweep] and [[variant]] are exclusive: use one of them");
    if (sweep) {
      auto* t = sweep->as_table();
      if (!t) fail(sweep->source(), "sweep", "expected a table of axis = [values]");
      if (t->empty()) fail(sweep->source(), "sweep", "empty sweep (give at least one axis)");
      struct Axis {
        std::string name, key;
        std::vector<std::string> values;
        toml::source_region at;
      };
      std::vector<Axis> axes;
      std::set<std::string> keys;
      for (auto& [k, n] : ordered(*t)) {
        Axis ax;
        ax.name = k;
        ax.at = n->source();
        std::string where = "sweep." + k;
        if (n->as_table()) fail(n->source(), where, "expected a list of values (write \"agent.x\" = [..] in quotes)");
        ax.key = setting_key(k) ? k : (k.find('.') == std::string::npos ? "agent." + k : "");
        if (ax.key.empty()) fail(n->source(), where, "an axis is a bare agent setting name or an agent.*/sim.* key");
        if (!keys.insert(ax.key).second) fail(n->source(), where, fmt::format("duplicate axis for {}", ax.key));
        auto* a = n->as_array();
        if (!a) fail(n->source(), where, "expected a list of values");
        if (a->empty()) fail(n->source(), where, "empty list (a sweep axis needs at least one value)");
        std::set<std::string> seen;
        for (auto& e : *a) {
          std::string v = scalar(e, where);
          if (!seen.insert(v).second) fail(e.source(), where, fmt::format("duplicate value {}", v));
          ax.values.push_back(v);
        }
        axes.push_back(std::move(ax));
      }
      // Cartesian product, first axis slowest.
      size_t total = 1;
      for (const auto& ax : axes) total *= ax.values.size();
      if (total > 10000) fail(sweep->source(), "sweep", fmt::format("{} variants (at most 10000)", total));
      for (size_t i = 0; i < total; ++i) {
        Variant v = base(s.agent, s.checkpoint);
        size_t rest = i;
        std::vector<size_t> idx(axes.size());
        for (size_t a = axes.size(); a-- > 0;) {
          idx[a] = rest % axes[a].values.size();
          rest /= axes[a].values.size();
        }
        Regions at = base_at;
        for (size_t a = 0; a < axes.size(); ++a) {
          v.name += (a ? "," : "") + axes[a].name + "=" + axes[a].values[idx[a]];
          v.settings[axes[a].key] = axes[a].values[idx[a]];
          at[axes[a].key] = axes[a].at;
        }
        s.variants.push_back(std::move(v));
        variant_at.push_back(std::move(at));
      }
    } else if (variants) {
      auto* arr = variants->as_array();
      if (!arr || !arr->is_array_of_tables())
        fail(variants->source(), "variant", "expected [[variant]] tables");
      if (arr->empty()) fail(variants->source(), "variant", "empty list of variants");
      std::set<std::string> names;
      for (size_t i = 0; i < arr->size(); ++i) {
        const toml::table& t = *arr->get(i)->as_table();
        std::string where = fmt::format("variant[{}]", i);
        only_keys(t, where + ".", {"name", "agent", "checkpoint", "settings"});
        auto* nn = t.get("name");
        if (!nn) fail(arr->get(i)->source(), where + ".name", "missing (required)");
        std::string name = str(*nn, where + ".name");
        if (!names.insert(name).second) fail(nn->source(), where + ".name", fmt::format("duplicate variant '{}'", name));
        std::string agent = t.get("agent") ? check_agent(*t.get("agent"), where + ".agent") : s.agent;
        std::string ck = t.get("checkpoint") ? str(*t.get("checkpoint"), where + ".checkpoint") : s.checkpoint;
        Variant v = base(agent, ck);
        v.name = name;
        Regions at = base_at;
        if (auto* cn = t.get("checkpoint")) at["agent.checkpoint"] = cn->source();
        if (auto* sn = t.get("settings")) {
          auto* st = sn->as_table();
          if (!st) fail(sn->source(), where + ".settings", "expected a table of agent.* / sim.* keys");
          settings(*st, where + ".settings", "", &v.settings, &at);
        }
        s.variants.push_back(std::move(v));
        variant_at.push_back(std::move(at));
      }
    } else {
      Variant v = base(s.agent, s.checkpoint);
      v.name = "default";
      s.variants.push_back(std::move(v));
      variant_at.push_back(base_at);
    }
    for (size_t i = 0; i < s.variants.size(); ++i) {
      Variant& v = s.variants[i];
      v.resolved = v.settings;
      if (cat_.check) {
        std::string bad;
        if (Status st = cat_.check(v.agent, &v.settings, &v.resolved, &bad); !st) {
          auto it = variant_at[i].find(bad);
          // The key's own line; a key the file did not set (none should fail) names the variant.
          if (it != variant_at[i].end()) fail_line(it->second, st.message());
          fail_top(fmt::format("variant '{}'", v.name), st.message());
        }
      }
      if (cat_.pin) {
        if (Status st = cat_.pin(v.agent, &v.settings); !st) fail_top(fmt::format("variant '{}'", v.name), st.message());
        for (const auto& [k, val] : v.settings) v.resolved[k] = val;
      }
      if (cat_.departures) v.departures = cat_.departures(v.agent, v.resolved);
    }
    return s;
  }

 private:
  std::string file_;
  const Catalog& cat_;
};

}  // namespace

Result<CampaignSpec> parse_campaign(const std::string& toml_text, const std::string& file, const Catalog& catalog) {
  try {
    return Parser(file, catalog).parse(toml_text);
  } catch (const SpecError& e) {
    return Status::error(e.msg);
  }
}

Result<CampaignSpec> load_campaign(const std::string& path, const Catalog& catalog) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return Status::error(path + ": cannot read the campaign spec");
  std::stringstream ss;
  ss << f.rdbuf();
  return parse_campaign(ss.str(), path, catalog);
}

std::vector<PlannedRun> expand_runs(const CampaignSpec& spec) {
  std::vector<PlannedRun> out;
  for (size_t v = 0; v < spec.variants.size(); ++v)
    for (uint64_t seed : spec.seeds) out.push_back({static_cast<int>(v), seed});
  return out;
}

}  // namespace cvla
