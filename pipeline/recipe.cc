#include "pipeline/recipe.h"

#include <fmt/format.h>

#include <algorithm>
#include <fstream>
#include <set>
#include <sstream>
#include <toml++/toml.h>

#include "core/hash.h"
#include "core/toml_text.h"

namespace cvla::pipeline {

namespace {

struct RecipeError {
  std::string msg;
};

// Reads typed values out of one TOML document; every failure is RecipeError "FILE:LINE: KEY: why".
class Reader {
 public:
  explicit Reader(std::string file) : file_(std::move(file)) {}

  [[noreturn]] void fail(const toml::source_region& at, const std::string& key, const std::string& why) const {
    std::string where = file_.empty() ? "recipe" : file_;
    if (at.begin.line > 0) where += fmt::format(":{}", at.begin.line);
    throw RecipeError{fmt::format("{}: {}: {}", where, key, why)};
  }

  // Unknown keys of `t` (named `path.`) are errors listing the known ones.
  void known(const toml::table& t, const std::string& path, std::initializer_list<const char*> keys) const {
    for (auto&& [k, n] : t) {
      const std::string key(k.str());
      if (std::none_of(keys.begin(), keys.end(), [&](const char* x) { return key == x; })) {
        std::string list;
        for (const char* x : keys) list += (list.empty() ? "" : ", ") + std::string(x);
        fail(k.source(), path + key, "unknown key (known: " + list + ")");
      }
    }
  }

  const toml::node& need(const toml::table& t, const toml::source_region& at, const std::string& path,
                         const char* key) const {
    const toml::node* n = t.get(key);
    if (!n) fail(at, path + key, "missing (required)");
    return *n;
  }

  const toml::table& table(const toml::node& n, const std::string& key) const {
    if (!n.is_table()) fail(n.source(), key, "expected a table");
    return *n.as_table();
  }

  std::string text(const toml::node& n, const std::string& key, bool allow_empty = false) const {
    if (!n.is_string()) fail(n.source(), key, "expected a string");
    std::string v = n.as_string()->get();
    if (!allow_empty && v.empty()) fail(n.source(), key, "must not be empty");
    return v;
  }

  std::string choice(const toml::node& n, const std::string& key, std::initializer_list<const char*> allowed) const {
    std::string v = text(n, key);
    if (std::none_of(allowed.begin(), allowed.end(), [&](const char* x) { return v == x; })) {
      std::string list;
      for (const char* x : allowed) list += (list.empty() ? "" : ", ") + std::string(x);
      fail(n.source(), key, fmt::format("'{}' is not one of {}", v, list));
    }
    return v;
  }

  int64_t integer(const toml::node& n, const std::string& key, int64_t lo, int64_t hi) const {
    if (!n.is_integer()) fail(n.source(), key, "expected an integer");
    int64_t v = n.as_integer()->get();
    if (v < lo || v > hi) fail(n.source(), key, fmt::format("{} is outside [{}, {}]", v, lo, hi));
    return v;
  }

  double number(const toml::node& n, const std::string& key, double lo, double hi, bool open_lo = false) const {
    double v = 0;
    if (n.is_integer()) v = static_cast<double>(n.as_integer()->get());
    else if (n.is_floating_point()) v = n.as_floating_point()->get();
    else fail(n.source(), key, "expected a number");
    if (!(open_lo ? v > lo : v >= lo) || !(v <= hi))
      fail(n.source(), key, fmt::format("{} is outside {}{}, {}]", v, open_lo ? "(" : "[", lo, hi));
    return v;
  }

  const toml::array& array(const toml::node& n, const std::string& key, bool allow_empty) const {
    if (!n.is_array()) fail(n.source(), key, "expected an array");
    if (!allow_empty && n.as_array()->empty()) fail(n.source(), key, "empty list");
    return *n.as_array();
  }

  std::vector<uint64_t> seeds(const toml::node& n, const std::string& key) const {
    std::vector<uint64_t> out;
    std::set<uint64_t> seen;
    for (auto& e : array(n, key, false)) {
      const auto s = static_cast<uint64_t>(integer(e, key, 0, int64_t{1} << 62));
      if (!seen.insert(s).second) fail(e.source(), key, fmt::format("duplicate seed {}", s));
      out.push_back(s);
    }
    return out;
  }

  // A setting value as `--set` carries it.
  std::string scalar(const toml::node& n, const std::string& key) const {
    if (auto t = toml_scalar_text(n)) return *t;
    fail(n.source(), key, "expected a string, number or boolean");
  }

 private:
  std::string file_;
};

// The training options both stages share.
void read_training(const Reader& r, const toml::table& t, const std::string& path, TrainRun* run) {
  run->epochs = static_cast<int>(r.integer(r.need(t, t.source(), path, "epochs"), path + "epochs", 1, 10000));
  run->batch = static_cast<int>(r.integer(r.need(t, t.source(), path, "batch"), path + "batch", 1, 4096));
  run->lr = r.number(r.need(t, t.source(), path, "lr"), path + "lr", 0.0, 1.0, true);
  run->seed = static_cast<uint64_t>(r.integer(r.need(t, t.source(), path, "seed"), path + "seed", 0, int64_t{1} << 62));
  run->epoch_samples = r.integer(r.need(t, t.source(), path, "epoch_samples"), path + "epoch_samples",
                                 run->stage2 ? 1 : 0, int64_t{1} << 40);
  run->val_max = r.integer(r.need(t, t.source(), path, "val_max"), path + "val_max", 0, int64_t{1} << 40);
  run->log_every = static_cast<int>(r.integer(r.need(t, t.source(), path, "log_every"), path + "log_every", 0, 1000000));
}

Recipe parse(const std::string& text, const std::string& file) {
  Reader r(file);
  toml::table root;
  try {
    root = toml::parse(text, file);
  } catch (const toml::parse_error& e) {
    throw RecipeError{fmt::format("{}:{}: TOML: {}", file.empty() ? "recipe" : file, e.source().begin.line,
                                  e.description())};
  }
  const toml::source_region top{};
  r.known(root, "", {"format", "name", "description", "collect", "dataset", "dev", "stage1", "stage2"});
  Recipe rc;
  rc.file = file;
  const toml::node& fmt_n = r.need(root, top, "", "format");
  if (r.text(fmt_n, "format") != kRecipeFormat)
    r.fail(fmt_n.source(), "format", fmt::format("expected \"{}\"", kRecipeFormat));
  rc.name = r.text(r.need(root, top, "", "name"), "name");
  if (auto* n = root.get("description")) rc.description = r.text(*n, "description", true);

  // [[collect]]
  const toml::node& col = r.need(root, top, "", "collect");
  if (!col.is_array_of_tables()) r.fail(col.source(), "collect", "expected [[collect]] tables");
  std::set<std::string> specs;
  for (auto& e : *col.as_array()) {
    const toml::table& t = *e.as_table();
    const std::string p = "collect.";
    r.known(t, p, {"spec", "seeds", "settings"});
    CollectEntry c;
    const toml::node& spec_n = r.need(t, t.source(), p, "spec");
    c.spec = r.text(spec_n, p + "spec");
    if (!specs.insert(c.spec).second) r.fail(spec_n.source(), p + "spec", "the same spec twice");
    c.seeds = r.seeds(r.need(t, t.source(), p, "seeds"), p + "seeds");
    if (auto* s = t.get("settings")) {
      for (auto&& [k, n] : r.table(*s, p + "settings")) {
        const std::string key(k.str());
        if (key == "sim.collect.dir")
          r.fail(k.source(), p + "settings." + key, "set by the build (OUT/frames/<spec name>), not by the recipe");
        if (key.rfind("sim.", 0) != 0 && key.rfind("agent.", 0) != 0)
          r.fail(k.source(), p + "settings." + key, "a setting key must start with agent. or sim.");
        c.settings[key] = r.scalar(n, p + "settings." + key);
      }
    }
    rc.collect.push_back(std::move(c));
  }

  // [dataset]
  {
    const toml::table& t = r.table(r.need(root, top, "", "dataset"), "dataset");
    const std::string p = "dataset.";
    r.known(t, p, {"epas_per_frame", "val_fraction", "seed"});
    rc.dataset.epas_per_frame =
        static_cast<int>(r.integer(r.need(t, t.source(), p, "epas_per_frame"), p + "epas_per_frame", 1, 100));
    rc.dataset.val_fraction = r.number(r.need(t, t.source(), p, "val_fraction"), p + "val_fraction", 0.0, 0.5, true);
    rc.dataset.seed = static_cast<uint64_t>(r.integer(r.need(t, t.source(), p, "seed"), p + "seed", 0, int64_t{1} << 62));
  }

  // [dev]
  {
    const toml::table& t = r.table(r.need(root, top, "", "dev"), "dev");
    const std::string p = "dev.";
    r.known(t, p, {"name", "description", "seeds"});
    rc.dev.name = r.text(r.need(t, t.source(), p, "name"), p + "name");
    if (auto* n = t.get("description")) rc.dev.description = r.text(*n, p + "description", true);
    rc.dev.seeds = r.seeds(r.need(t, t.source(), p, "seeds"), p + "seeds");
  }

  // [stage1]
  {
    const toml::table& t = r.table(r.need(root, top, "", "stage1"), "stage1");
    const std::string p = "stage1.";
    r.known(t, p, {"epochs", "batch", "lr", "seed", "epoch_samples", "val_max", "log_every", "config"});
    rc.stage1.name = "stage1";
    read_training(r, t, p, &rc.stage1);
    if (auto* n = t.get("config"))
      for (auto& e : r.array(*n, p + "config", true)) {
        std::string kv = r.text(e, p + "config");
        if (kv.find('=') == std::string::npos || kv.front() == '=')
          r.fail(e.source(), p + "config", fmt::format("'{}': expected key=value", kv));
        rc.stage1.config.push_back(kv);
      }
  }

  // [stage2.NAME]
  const toml::node& s2 = r.need(root, top, "", "stage2");
  const toml::table& s2t = r.table(s2, "stage2");
  if (s2t.empty()) r.fail(s2.source(), "stage2", "no run: add a [stage2.NAME] table");
  std::vector<std::pair<toml::source_position, std::string>> order;  // file order
  for (auto&& [k, n] : s2t) order.emplace_back(k.source().begin, std::string(k.str()));
  std::sort(order.begin(), order.end(), [](const auto& a, const auto& b) {
    return std::tie(a.first.line, a.first.column) < std::tie(b.first.line, b.first.column);
  });
  std::set<std::string> ships;
  int defaults = 0;
  for (const auto& [pos, name] : order) {
    const std::string p = "stage2." + name + ".";
    for (char c : name)
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-'))
        r.fail(s2t.get(name)->source(), "stage2." + name, "a run name uses letters, digits, '_' and '-' only");
    const toml::table& t = r.table(*s2t.get(name), "stage2." + name);
    r.known(t, p, {"mix", "critic", "refine_reads", "epochs", "batch", "lr", "seed", "epoch_samples", "val_max",
                   "log_every", "keep_epochs", "ship"});
    TrainRun run;
    run.name = name;
    run.stage2 = true;
    run.mix = r.choice(r.need(t, t.source(), p, "mix"), p + "mix", {"full", "base"});
    run.critic = r.choice(r.need(t, t.source(), p, "critic"), p + "critic", {"language", "implicit"});
    if (const toml::node* n = t.get("refine_reads")) {
      if (run.critic == "implicit") r.fail(n->source(), p + "refine_reads", "an implicit critic reads no critique");
      run.refine_reads = r.choice(*n, p + "refine_reads", {"all", "decisions"});
    } else if (run.critic == "language") {
      r.fail(t.source(), p + "refine_reads", "missing (required for the language critic; the paper: \"all\")");
    }
    read_training(r, t, p, &run);
    if (auto* n = t.get("keep_epochs")) {
      std::set<int> seen;
      for (auto& e : r.array(*n, p + "keep_epochs", false)) {
        const int ep = static_cast<int>(r.integer(e, p + "keep_epochs", 0, run.epochs));
        if (!seen.insert(ep).second) r.fail(e.source(), p + "keep_epochs", fmt::format("duplicate epoch {}", ep));
        run.keep_epochs.push_back(ep);
      }
    }
    const toml::node& ship_n = r.need(t, t.source(), p, "ship");
    run.ship = r.text(ship_n, p + "ship");
    for (char c : run.ship)
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-'))
        r.fail(ship_n.source(), p + "ship", "a file name of letters, digits, '_' and '-'");
    if (run.ship == "stage1" || !ships.insert(run.ship).second)
      r.fail(ship_n.source(), p + "ship", fmt::format("'{}' is already shipped by another run", run.ship));
    defaults += run.ship == "default";
    rc.stage2.push_back(std::move(run));
  }
  if (defaults != 1) r.fail(s2.source(), "stage2", "exactly one run must ship as \"default\"");
  return rc;
}

}  // namespace

Result<Recipe> parse_recipe(const std::string& toml_text, const std::string& file) {
  try {
    return parse(toml_text, file);
  } catch (const RecipeError& e) {
    return Status::error(e.msg);
  }
}

Result<Recipe> load_recipe(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return Status::error(path + ": cannot read the recipe");
  std::stringstream ss;
  ss << f.rdbuf();
  auto r = parse_recipe(ss.str(), path);
  if (!r) return r;
  auto d = file_digest(path);
  if (!d) return d.status();
  r->digest = *d;
  return r;
}

}  // namespace cvla::pipeline
