// criticvla models build|show: the model pipeline from one recipe (pipeline/build.h), and what a
// checkpoint is: its provenance, validation numbers and departures from the paper's method
// (engine/model/departures.h).
//   models build --recipe models/recipe.toml --out runs/R [--resume] [--dry-run] [--jobs N]
//   models show CKPT [--json]
#include <fmt/format.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "apps/commands.h"
#include "coordinator/spec.h"
#include "core/hash.h"
#include "engine/agents.h"
#include "engine/model/departures.h"
#include "engine/model/engine.h"
#include "engine/model/model_agent.h"
#include "pipeline/build.h"
#include "scenarios/suite.h"

namespace cvla::app {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

std::string self_binary() {
  std::error_code ec;
  auto p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("criticvla") : p.string();
}

// A derived collection spec as `campaign run` parses it; its job count.
Result<int> count_campaign_jobs(const std::string& text, const std::string& file) {
  Catalog c;
  for (const auto& s : list_suites()) c.suites[s.name] = s.size;
  c.agents = agent_names();
  c.pin = model::pin_model;
  auto spec = parse_campaign(text, file, c);
  if (!spec) return spec.status();
  return static_cast<int>(expand_runs(*spec).size() * spec->routes.size());
}

struct ShowOpts {
  std::string path;
  bool json = false;
};

// What `models show` reports, from the checkpoint's header (no weights are loaded).
Result<json> describe(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return Status::error(path + ": cannot open");
  std::string magic, line;
  std::getline(f, magic);
  if (magic != "criticvla-checkpoint 1") return Status::error(path + ": not a criticvla checkpoint");
  std::getline(f, line);
  json h;
  try {
    h = json::parse(line);
  } catch (const std::exception&) {
    return Status::error(path + ": header (line 2) is not valid JSON");
  }
  uint64_t w = fnv1a64("");  // the weights: the payload after the header
  char buf[1 << 16];
  while (f) {
    f.read(buf, sizeof buf);
    w = fnv1a64(std::string_view(buf, static_cast<size_t>(f.gcount())), w);
  }
  auto cfg = model::ModelConfig::from_json(h.value("config", json::object()));
  if (!cfg) return Status::error(path + ": " + cfg.message());
  model::CheckpointMeta meta;
  meta.stage = h.value("stage", "");
  meta.manifest = h.value("manifest", json::object());
  meta.metrics = h.value("metrics", json::object());
  auto digest = file_digest(path);
  if (!digest) return digest.status();
  const json prov = meta.manifest.value("provenance", json::object());
  const json data = meta.manifest.value("dataset", json::object());
  json out = {{"path", path},
              {"file_digest", *digest},
              {"weights_digest", "fnv1a64:" + hex64(w)},
              {"stage", meta.stage},
              {"code_version", h.value("code_version", "")},
              {"recipe", prov.contains("recipe") ? prov["recipe"] : json()},
              {"step", prov.value("build", json::object()).value("step", "")},
              {"build", prov.contains("build") ? prov["build"].value("out", "") : ""},
              {"dev_split", prov.contains("dev_split") ? prov["dev_split"] : json()},
              {"data", {{"path", data.value("path", "")}, {"digest", data.value("digest", "")}}},
              {"command", prov.contains("command") ? prov["command"] : json()},
              {"epoch", meta.metrics.value("epoch", -1)},
              {"validation", meta.metrics.value("val", json::object())},
              {"train_options", meta.manifest.value("train_options", json::object())},
              {"departures", model::departures(*cfg, meta)},
              {"paper_ablations", model::paper_ablations(meta)}};
  if (meta.stage == "stage2") {
    const json init = meta.manifest.value("init", json::object());
    const json iprov = init.value("manifest", json::object()).value("provenance", json::object());
    out["stage1"] = {{"path", init.value("path", "")},
                     {"recipe_digest", iprov.value("recipe", json::object()).value("digest", "")},
                     {"data_digest",
                      init.value("manifest", json::object()).value("dataset", json::object()).value("digest", "")}};
  }
  return out;
}

std::string text_of(const json& v) {
  if (v.is_null()) return "-";
  if (v.is_string()) return v.get<std::string>().empty() ? "-" : v.get<std::string>();
  return v.dump();
}

void print_text(const json& d) {
  auto row = [](const std::string& k, const std::string& v) { std::cout << fmt::format("{:<12}{}\n", k, v); };
  row("checkpoint", fmt::format("{} ({}; weights {})", text_of(d["path"]), text_of(d["file_digest"]),
                                text_of(d["weights_digest"])));
  row("stage", fmt::format("{}, epoch {}", text_of(d["stage"]), d["epoch"].get<int>()));
  const json& r = d["recipe"];
  row("recipe", r.is_object() ? fmt::format("{} {} ({}), step {}, build {}", text_of(r["name"]), text_of(r["digest"]),
                                            text_of(r["path"]), text_of(d["step"]), text_of(d["build"]))
                              : "- (not built from a recipe)");
  row("data", fmt::format("{} {}", text_of(d["data"]["path"]), text_of(d["data"]["digest"])));
  if (d.contains("stage1"))
    row("stage1", fmt::format("{} (recipe {})", text_of(d["stage1"]["path"]), text_of(d["stage1"]["recipe_digest"])));
  row("code", text_of(d["code_version"]));
  std::string cmd = "-";
  if (d["command"].is_array()) {
    cmd.clear();
    for (const auto& a : d["command"]) cmd += (cmd.empty() ? "" : " ") + a.get<std::string>();
  }
  row("command", cmd);
  row("validation", text_of(d["validation"]));
  if (d["departures"].empty()) {
    row("departures", "none: the paper's method");
  } else {
    for (size_t i = 0; i < d["departures"].size(); ++i) row(i == 0 ? "departures" : "", d["departures"][i]);
  }
  for (size_t i = 0; i < d["paper_ablations"].size(); ++i)
    row(i == 0 ? "ablation" : "", d["paper_ablations"][i]);
}

}  // namespace

void add_models_commands(CLI::App& app) {
  auto* md = app.add_subcommand("models", "The model pipeline from one recipe (build) and what a checkpoint is (show)");
  md->require_subcommand(1);

  auto bo = std::make_shared<pipeline::BuildOptions>();
  auto* b = md->add_subcommand("build", "Run a recipe end to end: collect, build CriticDrive, train Stage-1, build "
                                        "MGS, train the Stage-2 runs, ship; resumable, one record per step");
  b->add_option("--recipe", bo->recipe, "The recipe (TOML), e.g. models/recipe.toml")->required();
  b->add_option("--out", bo->out, "The build's folder (frames, data, train, dev, models, steps, logs)")->required();
  b->add_flag("--resume", bo->resume, "Continue the build in --out: finished steps with unchanged inputs are skipped");
  b->add_flag("--dry-run", bo->dry_run, "Print the steps, their commands and what each would write; run nothing");
  b->add_option("--jobs", bo->jobs, "Processes at once: collection workers, trainings side by side (default 1)")
      ->check(CLI::Range(1, 64));
  b->add_option("--progress-every", bo->progress_every_s,
                "Seconds between progress lines of the running steps (default 60; 0: only at starts and ends)")
      ->check(CLI::Range(0.0, 86400.0));
  b->callback([bo] {
    bo->exe = self_binary();
    pipeline::BuildHooks hooks;
    hooks.count_jobs = count_campaign_jobs;
    // A bad recipe, spec or folder is bad input (exit 2); a step that fails is a failed run (exit 1).
    bool input_error = false;
    if (Status st = pipeline::run_build(*bo, hooks, std::cout, &input_error); !st)
      return fail(input_error ? kExitBadInput : kExitFailed, st.message());
  });

  auto so = std::make_shared<ShowOpts>();
  auto* s = md->add_subcommand("show", "A checkpoint's provenance (recipe, data, code, command), validation numbers "
                                       "and departures from the paper's method");
  s->add_option("checkpoint", so->path, "A checkpoint file")->required();
  s->add_flag("--json", so->json, "One JSON object");
  s->callback([so] {
    auto d = describe(so->path);
    if (!d) return fail(kExitBadInput, "models show: " + d.message());
    if (so->json)
      std::cout << d->dump(2) << "\n";
    else
      print_text(*d);
  });
}

}  // namespace cvla::app
