#include "pipeline/build.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <ostream>
#include <set>
#include <sstream>
#include <thread>
#include <toml++/toml.h>

#include "core/clock.h"
#include "core/hash.h"
#include "core/version.h"
#include "engine/dataset/dataset_file.h"

namespace cvla::pipeline {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// ------------------------------------------------------------------------------ estimates
// CPU seconds on this project's shared 2-core machine, one thread, as measured:
// docs/criticdrive_format.md "Measured": collect_train 1437.9 s for 1760 jobs on one worker,
// 144,670 frames in 598 MB of shards; the gt+epas build 185 s.
constexpr double kCollectSecondsPerJob = 1437.9 / 1760;
constexpr double kFramesPerJob = 144670.0 / 1760;
constexpr double kShardBytesPerFrame = 598e6 / 144670;
constexpr double kBuildGtEpasSecondsPerFrame = 185.0 / 144670;
// models/MODEL_CARD.md: the Stage-2 build (MGS from Stage-1) 428.7 s for 144,670 frames; Stage-1
// 66.7 min for 13 x 132,642 draws; Stage-2 with the language critic about 190 samples/s (the
// fourth model's 13 x 40,000 draws); the implicit critic 13 x 20,000 draws in about 30 min.
constexpr double kBuildFullSecondsPerFrame = 428.7 / 144670;
constexpr double kStage1SecondsPerDraw = 66.7 * 60 / (13.0 * 132642);
constexpr double kStage2SecondsPerDraw = 1.0 / 190;
constexpr double kImplicitSecondsPerDraw = 30.0 * 60 / (13.0 * 20000);
constexpr int kPaperCollectJobs = 1760;  // when the spec cannot be counted (no hook)

std::string hms(double s) {
  if (!std::isfinite(s) || s < 0) s = 0;
  const long t = static_cast<long>(s + 0.5);
  return fmt::format("{}:{:02d}:{:02d}", t / 3600, (t / 60) % 60, t % 60);
}


std::string join(const std::vector<std::string>& v, const std::string& sep = " ") {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : sep) + x;
  return s;
}

std::string quoted(const std::vector<std::string>& argv) {
  std::vector<std::string> q;
  for (const auto& a : argv)
    q.push_back(a.find_first_of(" \t\"'$\\") == std::string::npos && !a.empty() ? a : json(a).dump());
  return join(q);
}

Status write_atomic(const std::string& path, const std::string& text) {
  std::error_code ec;
  fs::create_directories(fs::path(path).parent_path(), ec);
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    f << text;
    f.flush();
    if (!f) return Status::error(path + ": cannot write");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) return Status::error(path + ": cannot rename into place");
  return Status::ok();
}

Result<std::string> slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return Status::error(path + ": cannot read");
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// ------------------------------------------------------------------------------ planning

// The recipe's collection spec with its seeds and settings, and sim.collect.dir = `frames`.
Result<std::string> derive_spec(const CollectEntry& c, const std::string& frames, const std::string& recipe_file,
                                std::string* name) {
  auto text = slurp(c.spec);
  if (!text) return Status::error(fmt::format("{}: collect.spec: {}", recipe_file, text.message()));
  toml::table root;
  try {
    root = toml::parse(*text, c.spec);
  } catch (const toml::parse_error& e) {
    return Status::error(fmt::format("{}:{}: TOML: {}", c.spec, e.source().begin.line, e.description()));
  }
  auto n = root["name"].value<std::string>();
  if (!n || n->empty()) return Status::error(c.spec + ": name: missing (required)");
  *name = *n;
  toml::array seeds;
  for (uint64_t s : c.seeds) seeds.push_back(static_cast<int64_t>(s));
  root.insert_or_assign("seeds", std::move(seeds));
  if (!root["settings"].is_table()) root.insert_or_assign("settings", toml::table{});
  toml::table& st = *root["settings"].as_table();
  for (const auto& [k, v] : c.settings) st.insert_or_assign(k, v);
  st.insert_or_assign("sim.collect.dir", frames);
  std::ostringstream os;
  os << "# Written by `criticvla models build` from " << c.spec << " and the recipe " << recipe_file
     << "\n# (its seeds and settings; sim.collect.dir = this build's folder). Do not edit: the build rewrites it.\n"
     << toml::toml_formatter(root) << "\n";
  return os.str();
}

double stage1_draws(const TrainRun& r, double frames, double val_fraction) {
  const double per_epoch = r.epoch_samples > 0 ? static_cast<double>(r.epoch_samples) : frames * (1 - val_fraction);
  return per_epoch * r.epochs;
}

std::vector<std::string> training_args(const TrainRun& r) {
  std::vector<std::string> a = {"--epochs",        std::to_string(r.epochs),    "--batch",    std::to_string(r.batch),
                                "--lr",            fmt::format("{}", r.lr),     "--seed",     std::to_string(r.seed),
                                "--epoch-samples", std::to_string(r.epoch_samples), "--val-max", std::to_string(r.val_max),
                                "--log-every",     std::to_string(r.log_every)};
  for (const auto& kv : r.config) a.insert(a.end(), {"--config", kv});
  return a;
}

std::string epoch_file(const std::string& dir, int e) { return fmt::format("{}/epoch_{:02d}.ckpt", dir, e); }

void set_estimates(std::vector<Step>* steps, const Recipe& rc, double frames) {
  for (Step& s : *steps) {
    if (s.id == "dataset.stage1") s.estimate_s = frames * kBuildGtEpasSecondsPerFrame;
    if (s.id == "dataset.stage2") s.estimate_s = frames * kBuildFullSecondsPerFrame;
    if (s.id == "train.stage1") s.estimate_s = stage1_draws(rc.stage1, frames, rc.dataset.val_fraction) * kStage1SecondsPerDraw;
    for (const TrainRun& r : rc.stage2)
      if (s.id == "train." + r.name)
        s.estimate_s = static_cast<double>(r.epoch_samples) * r.epochs *
                       (r.critic == "implicit" ? kImplicitSecondsPerDraw : kStage2SecondsPerDraw);
  }
}

// Frames in the collection's folders so far (by their size; 0 when none yet).
double frames_on_disk(const std::vector<Step>& steps) {
  double bytes = 0;
  std::error_code ec;
  for (const Step& s : steps)
    if (s.id.rfind("collect.", 0) == 0 && fs::is_directory(s.outputs[0], ec))
      for (const auto& e : fs::directory_iterator(s.outputs[0], ec))
        if (e.is_regular_file(ec)) bytes += static_cast<double>(e.file_size(ec));
  return bytes / kShardBytesPerFrame;
}

}  // namespace

Result<std::string> path_digest(const std::string& path) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(path, ec))
      if (e.is_regular_file(ec) && e.path().extension() != ".tmp") names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    uint64_t h = fnv1a64("dir");
    for (const auto& n : names) {
      auto d = file_digest(path + "/" + n);
      if (!d) return d.status();
      h = fnv1a64(n + '\0' + *d + '\n', h);
    }
    return "dir:fnv1a64:" + hex64(h);
  }
  if (!fs::exists(path, ec)) return Status::error(path + ": no such file or folder");
  return file_digest(path);
}

Result<std::vector<Step>> plan_build(const Recipe& rc, const BuildOptions& opt, const BuildHooks& hooks) {
  const std::string out = fs::absolute(opt.out).lexically_normal().string();
  const std::string& exe = opt.exe;
  const json prov_base = {{"recipe", {{"name", rc.name}, {"path", fs::absolute(rc.file).lexically_normal().string()},
                                      {"digest", rc.digest}}},
                          {"build", {{"out", out}}},
                          {"dev_split", {{"name", rc.dev.name},
                                         {"rule", fmt::format("the route units the dataset files hold out "
                                                              "(dataset::split_of, seed {}, val_fraction {})",
                                                              rc.dataset.seed, rc.dataset.val_fraction)}}}};
  std::vector<Step> steps;
  std::vector<std::string> frames_dirs, collect_ids;
  std::set<std::string> names;
  int jobs_total = 0;
  for (const CollectEntry& c : rc.collect) {
    std::string name;
    Step s;
    // The name decides the folder; read it first.
    auto probe = derive_spec(c, "", rc.file, &name);
    if (!probe) return probe.status();
    if (!names.insert(name).second)
      return Status::error(fmt::format("{}: collect: two specs are named '{}' (their frames would share a folder)",
                                       rc.file, name));
    const std::string frames = out + "/frames/" + name, spec = out + "/collect/" + name + ".toml",
                      db = out + "/collect/" + name + ".db";
    auto text = derive_spec(c, frames, rc.file, &name);
    if (!text) return text.status();
    int jobs = kPaperCollectJobs;
    if (hooks.count_jobs) {
      auto n = hooks.count_jobs(*text, spec);
      if (!n) return Status::error(fmt::format("{}: collect.spec {}: {}", rc.file, c.spec, n.message()));
      jobs = *n;
    }
    jobs_total += jobs;
    s.id = "collect." + name;
    s.what = fmt::format("collection campaign {} ({}), seeds {}: {} jobs", name, c.spec,
                         join([&] {
                           std::vector<std::string> v;
                           for (auto x : c.seeds) v.push_back(std::to_string(x));
                           return v;
                         }(), ","),
                         jobs);
    s.argv = {exe, "campaign", "run", spec, "--db", db, "--workers", std::to_string(std::max(1, opt.jobs)), "--resume",
              "--quiet"};
    s.inputs = {spec};
    s.outputs = {frames};
    s.scratch = {db};
    s.slots = std::max(1, opt.jobs);
    s.estimate_s = jobs * kCollectSecondsPerJob;
    s.writes = {{spec, *text}};
    frames_dirs.push_back(frames);
    collect_ids.push_back(s.id);
    steps.push_back(std::move(s));
  }
  const std::string gt = out + "/data/criticdrive_gt_epas.h5", full = out + "/data/criticdrive_full.h5";
  const std::string s1dir = out + "/train/stage1", s1 = s1dir + "/last.ckpt";
  auto build_args = [&](const std::string& file, const std::string& mix) {
    std::vector<std::string> a = {exe, "dataset", "build", "--frames"};
    a.insert(a.end(), frames_dirs.begin(), frames_dirs.end());
    a.insert(a.end(), {"--out", file, "--mix", mix, "--epas-per-frame", std::to_string(rc.dataset.epas_per_frame),
                       "--val-fraction", fmt::format("{}", rc.dataset.val_fraction), "--seed",
                       std::to_string(rc.dataset.seed), "--quiet"});
    return a;
  };
  {
    Step s;
    s.id = "dataset.stage1";
    s.what = "CriticDrive GT + EPAS from the collected frames (Stage-1 reads the GT frames)";
    s.argv = build_args(gt, "gt+epas");
    s.inputs = frames_dirs;
    s.outputs = {gt};
    s.after = collect_ids;
    steps.push_back(std::move(s));
  }
  auto provenance = [&](const std::string& id) {
    json p = prov_base;
    p["build"]["step"] = id;
    return std::make_pair(out + "/steps/" + id + ".provenance.json", p.dump(2) + "\n");
  };
  {
    Step s;
    s.id = "train.stage1";
    s.what = "Stage-1 on the GT frames";
    s.argv = {exe, "train", "stage1", "--data", gt, "--out", s1dir};
    for (auto& a : training_args(rc.stage1)) s.argv.push_back(a);
    s.writes = {provenance(s.id)};
    s.argv.insert(s.argv.end(), {"--provenance", s.writes[0].first});
    s.inputs = {gt};
    s.outputs = {s1};
    s.scratch = {s1dir};
    s.train_dir = s1dir;
    s.after = {"dataset.stage1"};
    steps.push_back(std::move(s));
  }
  {
    Step s;
    s.id = "dataset.stage2";
    s.what = "CriticDrive Full: GT, MGS (the Stage-1 model's plan on every frame) and EPAS";
    s.argv = build_args(full, "full");
    s.argv.insert(s.argv.begin() + 4 + static_cast<std::ptrdiff_t>(frames_dirs.size()), {"--stage1", s1});
    s.inputs = frames_dirs;
    s.inputs.push_back(s1);
    s.outputs = {full};
    s.after = {"train.stage1"};
    s.after.insert(s.after.end(), collect_ids.begin(), collect_ids.end());
    steps.push_back(std::move(s));
  }
  {
    Step s;
    s.id = "dev";
    s.kind = StepKind::Dev;
    s.what = fmt::format("the development split '{}': the route units both dataset files hold out", rc.dev.name);
    s.argv = {"(in-process)", "dev", gt, full};
    s.inputs = {gt, full};
    s.outputs = {out + "/dev/dev_routes.json", out + "/dev/dev.toml"};
    s.after = {"dataset.stage2"};
    s.estimate_s = 5;
    steps.push_back(std::move(s));
  }
  std::vector<std::string> ship_inputs = {s1}, train_ids;
  for (const TrainRun& r : rc.stage2) {
    Step s;
    const std::string dir = out + "/train/" + r.name;
    s.id = "train." + r.name;
    s.what = fmt::format("Stage-2 {}: {} critic on {} CriticDrive{}", r.name, r.critic, r.mix == "full" ? "Full" : "Base",
                         r.refine_reads.empty() ? "" : ", refinement reads " + r.refine_reads);
    s.argv = {exe, "train", "stage2", "--data", full, "--init", s1, "--mix", r.mix, "--critic", r.critic};
    if (!r.refine_reads.empty()) s.argv.insert(s.argv.end(), {"--refine-reads", r.refine_reads});
    s.argv.insert(s.argv.end(), {"--out", dir});
    for (auto& a : training_args(r)) s.argv.push_back(a);
    s.writes = {provenance(s.id)};
    s.argv.insert(s.argv.end(), {"--provenance", s.writes[0].first});
    s.inputs = {full, s1};
    s.outputs = {dir + "/last.ckpt"};
    for (int e : r.keep_epochs) s.outputs.push_back(epoch_file(dir, e));
    s.scratch = {dir};
    s.train_dir = dir;
    s.after = {"dataset.stage2", "train.stage1"};
    ship_inputs.insert(ship_inputs.end(), s.outputs.begin(), s.outputs.end());
    train_ids.push_back(s.id);
    steps.push_back(std::move(s));
  }
  {
    Step s;
    s.id = "ship";
    s.kind = StepKind::Ship;
    s.what = "the shipped checkpoints, copied into OUT/models with SHIPPED.json";
    s.argv = {"(in-process)", "ship"};
    s.inputs = ship_inputs;
    s.outputs = {out + "/models/stage1.ckpt"};
    for (const TrainRun& r : rc.stage2) {
      s.outputs.push_back(out + "/models/" + r.ship + ".ckpt");
      const std::string sub = r.ship == "default" ? "critic_epochs" : r.ship + "_epochs";
      for (int e : r.keep_epochs) s.outputs.push_back(epoch_file(out + "/models/" + sub, e));
    }
    s.outputs.push_back(out + "/models/SHIPPED.json");
    s.after = train_ids;
    s.after.push_back("train.stage1");
    s.after.push_back("dev");
    s.estimate_s = 1;
    steps.push_back(std::move(s));
  }
  set_estimates(&steps, rc, jobs_total * kFramesPerJob);
  return steps;
}

namespace {

// ------------------------------------------------------------------------------ running

// The step's identity: what it runs, less how many processes it may use.
std::vector<std::string> identity(const Step& s) {
  std::vector<std::string> id;
  for (size_t i = 0; i < s.argv.size(); ++i) {
    if (s.argv[i] == "--workers" && i + 1 < s.argv.size()) {
      ++i;
      continue;
    }
    id.push_back(i == 0 && s.kind == StepKind::Exec ? "criticvla" : s.argv[i]);
  }
  return id;
}

Result<json> digests(const std::vector<std::string>& paths) {
  json j = json::object();
  for (const auto& p : paths) {
    auto d = path_digest(p);
    if (!d) return d.status();
    j[p] = *d;
  }
  return j;
}

std::string manifest_path(const std::string& out, const Step& s) { return out + "/steps/" + s.id + ".json"; }

json read_json(const std::string& path) {
  std::ifstream f(path);
  if (!f) return json();
  try {
    return json::parse(f);
  } catch (const std::exception&) {
    return json();
  }
}

// Moves `path` aside to PATH.stale-K (the first free K).
Status move_aside(const std::string& path, std::ostream& log) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return Status::ok();
  for (int k = 1;; ++k) {
    const std::string to = fmt::format("{}.stale-{}", path, k);
    if (fs::exists(to, ec)) continue;
    fs::rename(path, to, ec);
    if (ec) return Status::error(fmt::format("{}: cannot move aside to {}: {}", path, to, ec.message()));
    log << fmt::format("models build:   moved {} aside to {}\n", path, to);
    return Status::ok();
  }
}

Status copy_atomic(const std::string& from, const std::string& to) {
  std::error_code ec;
  fs::create_directories(fs::path(to).parent_path(), ec);
  const std::string tmp = to + ".tmp";
  fs::copy_file(from, tmp, fs::copy_options::overwrite_existing, ec);
  if (ec) return Status::error(fmt::format("{} -> {}: {}", from, to, ec.message()));
  if (std::rename(tmp.c_str(), to.c_str()) != 0) return Status::error(to + ": cannot rename into place");
  return Status::ok();
}

// The dev step: the held-out route units of both files, which must agree.
Status run_dev(const Step& s, const Recipe& rc, const std::string& out) {
  std::map<std::string, bool> held;  // unit -> held out, from the first file
  for (size_t f = 0; f < 2; ++f) {
    auto d = dataset::DatasetFile::open(s.inputs[f]);
    if (!d) return Status::error("dev: " + d.message());
    std::map<std::string, bool> mine;
    for (int64_t r = 0; r < (*d)->routes(); ++r)
      mine[(*d)->route_unit_at(r)] = (*d)->route_split(r) == dataset::Split::Val;
    if (f == 0) held = mine;
    else if (mine != held)
      return Status::error(fmt::format("dev: {} and {} hold out different route units (rebuild both with the same "
                                       "[dataset] seed and val_fraction)", s.inputs[0], s.inputs[1]));
  }
  std::string suite;
  std::vector<int> routes;
  for (const auto& [unit, val] : held) {
    const auto slash = unit.rfind('/');
    const std::string su = unit.substr(0, slash);
    if (suite.empty()) suite = su;
    if (su != suite)
      return Status::error(fmt::format("dev: the data mixes suites {} and {}; the dev split needs one", suite, su));
    if (val) routes.push_back(std::stoi(unit.substr(slash + 1)));
  }
  if (suite == "core44" || suite == "b2d220")
    return Status::error(fmt::format("dev: the held-out routes are of {}, an evaluation suite: selection must never "
                                     "read it (collect on the train suite)", suite));
  if (routes.empty()) return Status::error("dev: the dataset files hold out no route");
  std::sort(routes.begin(), routes.end());
  const std::string rule = fmt::format("the route units the dataset files hold out: dataset::split_of(unit, seed {}, "
                                       "val_fraction {})", rc.dataset.seed, rc.dataset.val_fraction);
  json j = {{"name", rc.dev.name}, {"description", rc.dev.description}, {"suite", suite}, {"routes", routes},
            {"units", held.size()}, {"rule", rule}, {"seeds", rc.dev.seeds}, {"recipe_digest", rc.digest},
            {"from", s.inputs}};
  if (Status st = write_atomic(s.outputs[0], j.dump(2) + "\n"); !st) return st;
  std::string rl, sl;
  for (int r : routes) rl += (rl.empty() ? "" : ", ") + std::to_string(r);
  for (auto x : rc.dev.seeds) sl += (sl.empty() ? "" : ", ") + std::to_string(x);
  std::string spec = fmt::format(
      "# The development split '{}' of recipe {} ({}): {}.\n"
      "# Selection between candidates reads these routes, never core44 or b2d220. Written by models build.\n"
      "name = \"dev_{}\"\n"
      "description = \"{} held-out {} routes: Stage-1 and the default model of {}\"\n"
      "suite = \"{}\"\nroutes = [{}]\nseeds = [{}]\nagent = \"stage1\"\nretries = 2\njob_timeout_s = 900\n\n"
      "[[variant]]\nname = \"stage1\"\nagent = \"stage1\"\nsettings = {{ \"agent.model\" = \"{}/models/stage1.ckpt\" }}\n\n"
      "[[variant]]\nname = \"criticvla\"\nagent = \"criticvla\"\nsettings = {{ \"agent.model\" = \"{}/models/default.ckpt\" }}\n",
      rc.dev.name, rc.name, rc.digest, rule, rc.dev.name, routes.size(), suite, out, suite, rl, sl, out, out);
  return write_atomic(s.outputs[1], spec);
}

Status run_ship(const Step& s, const Recipe& rc, const std::string& out) {
  json files = json::object();
  auto ship = [&](const std::string& from, const std::string& to) -> Status {
    if (Status st = copy_atomic(from, to); !st) return st;
    auto d = file_digest(to);
    if (!d) return d.status();
    files[fs::relative(to, out + "/models").string()] = {{"from", from}, {"digest", *d}};
    return Status::ok();
  };
  if (Status st = ship(out + "/train/stage1/last.ckpt", out + "/models/stage1.ckpt"); !st) return st;
  for (const TrainRun& r : rc.stage2) {
    const std::string dir = out + "/train/" + r.name;
    if (Status st = ship(dir + "/last.ckpt", out + "/models/" + r.ship + ".ckpt"); !st) return st;
    const std::string sub = r.ship == "default" ? "critic_epochs" : r.ship + "_epochs";
    for (int e : r.keep_epochs)
      if (Status st = ship(epoch_file(dir, e), epoch_file(out + "/models/" + sub, e)); !st) return st;
  }
  json j = {{"recipe", {{"name", rc.name}, {"path", rc.file}, {"digest", rc.digest}}},
            {"code_version", std::string(version()) + " (" + git_version() + ")"},
            {"files", files}};
  return write_atomic(s.outputs.back(), j.dump(2) + "\n");
}

struct Running {
  pid_t pid = -1;
  size_t step = 0;
  std::chrono::steady_clock::time_point t0;
  json manifest;
};

// Starts argv with stdout and stderr appended to `log`; the child dies with this process.
Result<pid_t> spawn(const std::vector<std::string>& argv, const std::string& log) {
  std::error_code ec;
  fs::create_directories(fs::path(log).parent_path(), ec);
  const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) return Status::error(log + ": cannot open the step's log");
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fd);
    return Status::error("fork failed");
  }
  if (pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(127);
    const int in = ::open("/dev/null", O_RDONLY);
    if (in >= 0) ::dup2(in, 0);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    std::vector<char*> a;
    for (const auto& s : argv) a.push_back(const_cast<char*>(s.c_str()));
    a.push_back(nullptr);
    ::execv(a[0], a.data());
    ::_exit(127);
  }
  ::close(fd);
  return pid;
}

std::string last_line(const std::string& path) {
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) return "";
  const std::streamoff size = f.tellg();
  const std::streamoff from = std::max<std::streamoff>(0, size - 4096);
  f.seekg(from);
  std::string tail((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  for (char& c : tail)
    if (c == '\r') c = '\n';
  while (!tail.empty() && tail.back() == '\n') tail.pop_back();
  const auto nl = tail.rfind('\n');
  return nl == std::string::npos ? tail : tail.substr(nl + 1);
}

class Builder {
 public:
  Builder(const Recipe& rc, const BuildOptions& opt, std::vector<Step> steps, std::string out, std::ostream& log)
      : rc_(rc), opt_(opt), steps_(std::move(steps)), out_(std::move(out)), log_(log), state_(steps_.size(), kPending) {}

  Status run() {
    for (const Step& s : steps_)
      for (const auto& [path, text] : s.writes)
        if (Status st = write_atomic(path, text); !st) return st;
    log_ << fmt::format("models build: recipe {} ({}, {}) -> {}: {} steps, about {} of CPU (--jobs {})\n", rc_.name,
                        rc_.file, rc_.digest, out_, steps_.size(), hms(remaining()), opt_.jobs)
         << std::flush;
    auto last_report = std::chrono::steady_clock::now();
    Status first_error;  // ok until a step fails; then nothing more starts
    while (true) {
      // Start what is ready, in plan order, while slots are free (none after a failure).
      for (size_t i = 0; first_error && i < steps_.size(); ++i) {
        if (state_[i] != kPending || !ready(i)) continue;
        const int need = std::min(steps_[i].slots, std::max(1, opt_.jobs));
        if (busy_ + need > std::max(1, opt_.jobs)) continue;
        Status st = start(i);
        if (!st) first_error = st;
      }
      if (running_.empty()) break;
      int status = 0;
      const pid_t pid = ::waitpid(-1, &status, WNOHANG);
      if (pid > 0) {
        auto it = std::find_if(running_.begin(), running_.end(), [&](const Running& r) { return r.pid == pid; });
        if (it == running_.end()) continue;
        Running r = *it;
        running_.erase(it);
        const int rc = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
        Status st = finish(r, rc);
        if (!st && first_error) first_error = st;
        continue;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      const auto now = std::chrono::steady_clock::now();
      if (opt_.progress_every_s > 0 && std::chrono::duration<double>(now - last_report).count() >= opt_.progress_every_s) {
        last_report = now;
        for (const Running& r : running_) {
          const std::string tail = last_line(log_path(steps_[r.step]));
          log_ << fmt::format("models build: [{}/{}] {}: running {} | {}\n", r.step + 1, steps_.size(), steps_[r.step].id,
                              hms(std::chrono::duration<double>(now - r.t0).count()), tail.empty() ? "(no output yet)" : tail)
               << std::flush;
        }
      }
    }
    if (!first_error) return first_error;
    for (size_t i = 0; i < steps_.size(); ++i)
      if (state_[i] != kDone) return Status::error(fmt::format("step {} did not run (a step it needs is missing)", steps_[i].id));
    log_ << fmt::format("models build: done: {} (shipped checkpoints in {}/models, step records in {}/steps)\n", out_,
                        out_, out_);
    return Status::ok();
  }

 private:
  enum State { kPending, kRunning, kDone };

  bool ready(size_t i) const {
    for (const auto& a : steps_[i].after)
      for (size_t j = 0; j < steps_.size(); ++j)
        if (steps_[j].id == a && state_[j] != kDone) return false;
    return true;
  }

  std::string log_path(const Step& s) const { return out_ + "/logs/" + s.id + ".log"; }

  double remaining() const {
    double left = 0;
    const auto now = std::chrono::steady_clock::now();
    for (size_t i = 0; i < steps_.size(); ++i) {
      if (state_[i] == kDone) continue;
      double e = steps_[i].estimate_s;
      for (const Running& r : running_)
        if (r.step == i) e = std::max(0.0, e - std::chrono::duration<double>(now - r.t0).count());
      left += e;
    }
    return left;
  }

  std::string tag(size_t i) const { return fmt::format("[{}/{}] {}", i + 1, steps_.size(), steps_[i].id); }

  // Decides skip / continue / redo and starts the step (in-process steps run to the end here).
  Status start(size_t i) {
    const Step& s = steps_[i];
    const std::string mpath = manifest_path(out_, s);
    const json was = read_json(mpath);
    auto inputs = digests(s.inputs);
    if (!inputs) return Status::error(fmt::format("{}: input: {}", s.id, inputs.message()));
    const json id = identity(s);
    const bool same = was.is_object() && was.value("identity", json()) == id && was.value("inputs", json()) == *inputs;
    if (same && was.value("status", "") == "done") {
      auto outs = digests(s.outputs);
      if (outs && was.value("outputs", json()) == *outs) {
        state_[i] = kDone;
        log_ << fmt::format("models build: {}: skipped (done {}; identity and inputs unchanged, outputs as recorded)\n",
                            tag(i), was.value("finished", "?"))
             << std::flush;
        after_collect(i);
        return Status::ok();
      }
    }
    std::vector<std::string> argv = s.argv;
    bool continued = false;
    if (same && was.value("status", "") != "done") {
      continued = true;  // an interrupted or failed run of the same step: continue it
      std::error_code ec;
      if (!s.train_dir.empty() && fs::exists(s.train_dir + "/trainer.state", ec)) argv.push_back("--resume");
    } else {
      std::vector<std::string> old = s.scratch;  // a training folder first: its outputs go with it
      old.insert(old.end(), s.outputs.begin(), s.outputs.end());
      for (const auto& p : old)
        if (Status st = move_aside(p, log_); !st) return st;
    }
    json m = {{"step", s.id},
              {"what", s.what},
              {"identity", id},
              {"inputs", *inputs},
              {"outputs", json::object()},
              {"status", "running"},
              {"recipe_digest", rc_.digest},
              {"code_version", std::string(version()) + " (" + git_version() + ")"},
              {"log", log_path(s)},
              {"started", utc_now()},
              {"runs", continued && was.contains("runs") ? was["runs"] : json::array()}};
    m["runs"].push_back({{"argv", argv}, {"started", m["started"]}});
    if (Status st = write_atomic(mpath, m.dump(2) + "\n"); !st) return st;
    log_ << fmt::format("models build: {}: {} ({}; estimate {} CPU, left about {})\n", tag(i),
                        continued ? "continuing" : "start", s.what, hms(s.estimate_s), hms(remaining()))
         << std::flush;
    Running r;
    r.step = i;
    r.t0 = std::chrono::steady_clock::now();
    r.manifest = m;
    state_[i] = kRunning;
    if (s.kind != StepKind::Exec) {
      Status st = s.kind == StepKind::Dev ? run_dev(s, rc_, out_) : run_ship(s, rc_, out_);
      if (!st) {
        std::ofstream(log_path(s), std::ios::app) << st.message() << "\n";
        return finish(r, 1, st.message());
      }
      return finish(r, 0);
    }
    auto pid = spawn(argv, log_path(s));
    if (!pid) return finish(r, 127, pid.message());
    r.pid = *pid;
    busy_ += std::min(s.slots, std::max(1, opt_.jobs));
    running_.push_back(r);
    return Status::ok();
  }

  Status finish(Running& r, int rc, const std::string& why = "") {
    const Step& s = steps_[r.step];
    if (r.pid > 0) busy_ -= std::min(s.slots, std::max(1, opt_.jobs));
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - r.t0).count();
    json& m = r.manifest;
    m["runs"].back()["seconds"] = secs;
    m["runs"].back()["exit_code"] = rc;
    m["finished"] = utc_now();
    Status result;
    if (rc == 0) {
      auto outs = digests(s.outputs);
      if (outs) {
        m["outputs"] = *outs;
        m["status"] = "done";
      } else {
        result = Status::error(fmt::format("{}: exited 0 but {}", s.id, outs.message()));
      }
    } else {
      result = Status::error(fmt::format("{} failed (exit code {}{}); its log: {}", s.id, rc, why.empty() ? "" : ": " + why,
                                         log_path(s)));
    }
    if (!result) m["status"] = "failed";
    double total = 0;
    for (const auto& run : m["runs"]) total += run.value("seconds", 0.0);
    m["seconds"] = total;
    if (Status st = write_atomic(manifest_path(out_, s), m.dump(2) + "\n"); !st && result) result = st;
    state_[r.step] = result ? kDone : kPending;
    if (!result) {
      state_[r.step] = kRunning;  // never restarted in this call
      log_ << fmt::format("models build: {}: FAILED after {}: {}\n", tag(r.step), hms(secs), result.message())
           << std::flush;
      return result;
    }
    after_collect(r.step);
    log_ << fmt::format("models build: {}: done in {} (left about {})\n", tag(r.step), hms(secs), hms(remaining()))
         << std::flush;
    return result;
  }

  // Once the collections are done their frames are known: the later estimates follow them.
  void after_collect(size_t i) {
    if (steps_[i].id.rfind("collect.", 0) != 0) return;
    for (size_t j = 0; j < steps_.size(); ++j)
      if (steps_[j].id.rfind("collect.", 0) == 0 && state_[j] != kDone) return;
    set_estimates(&steps_, rc_, frames_on_disk(steps_));
  }

  const Recipe& rc_;
  const BuildOptions& opt_;
  std::vector<Step> steps_;
  std::string out_;
  std::ostream& log_;
  std::vector<State> state_;
  std::vector<Running> running_;
  int busy_ = 0;
};

void print_plan(const Recipe& rc, const std::vector<Step>& steps, const std::string& out, const BuildOptions& opt,
                std::ostream& os) {
  double total = 0;
  for (const Step& s : steps) total += s.estimate_s;
  os << fmt::format("models build --dry-run: recipe {} ({}, {}) -> {}: {} steps, about {} of CPU\n", rc.name, rc.file,
                    rc.digest, out, steps.size(), hms(total));
  for (size_t i = 0; i < steps.size(); ++i) {
    const Step& s = steps[i];
    const json was = read_json(manifest_path(out, s));
    const std::string rec = was.is_object() ? fmt::format(" [recorded: {}]", was.value("status", "?")) : "";
    os << fmt::format("[{}/{}] {}: {} (estimate {} CPU){}\n", i + 1, steps.size(), s.id, s.what, hms(s.estimate_s), rec);
    os << "      run:    " << (s.kind == StepKind::Exec ? quoted(s.argv) : join(s.argv)) << "\n";
    if (!s.inputs.empty()) os << "      reads:  " << join(s.inputs) << "\n";
    std::vector<std::string> w = s.outputs;
    w.insert(w.end(), s.scratch.begin(), s.scratch.end());
    for (const auto& [p, t] : s.writes) w.push_back(p);
    os << "      writes: " << join(w) << " " << out + "/steps/" + s.id + ".json" << "\n";
    if (!s.after.empty()) os << "      after:  " << join(s.after) << "\n";
  }
  (void)opt;
}

}  // namespace

Status run_build(const BuildOptions& opt, const BuildHooks& hooks, std::ostream& os, bool* input_error) {
  if (input_error) *input_error = true;
  if (opt.jobs < 1) return Status::error(fmt::format("--jobs {}: must be >= 1", opt.jobs));
  if (opt.out.empty()) return Status::error("--out: a folder is required");
  auto rc = load_recipe(opt.recipe);
  if (!rc) return rc.status();
  const std::string out = fs::absolute(opt.out).lexically_normal().string();
  auto steps = plan_build(*rc, opt, hooks);
  if (!steps) return steps.status();
  if (opt.dry_run) {
    print_plan(*rc, *steps, out, opt, os);
    return Status::ok();
  }
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) return Status::error(fmt::format("--out {}: {}", out, ec.message()));
  const int lock = ::open((out + "/.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock < 0 || ::flock(lock, LOCK_EX | LOCK_NB) != 0)
    return Status::error(fmt::format("--out {}: another models build is running there ({}/.lock)", out, out));
  const std::string bpath = out + "/build.json";
  const json was = read_json(bpath);
  if (fs::exists(bpath, ec)) {
    if (!opt.resume)
      return Status::error(fmt::format("--out {}: already holds a build ({}); pass --resume to continue it or choose "
                                       "another folder", out, bpath));
    if (!was.is_object() || was.value("recipe_digest", "") != rc->digest)
      return Status::error(fmt::format("--resume: {} was built from recipe {} ({}), not {} ({}): a changed recipe "
                                       "needs a new --out", out, was.value("recipe", "?"), was.value("recipe_digest", "?"),
                                       opt.recipe, rc->digest));
  } else {
    json b = {{"recipe", opt.recipe}, {"recipe_name", rc->name}, {"recipe_digest", rc->digest},
              {"created", utc_now()}, {"code_version", std::string(version()) + " (" + git_version() + ")"}};
    if (Status st = write_atomic(bpath, b.dump(2) + "\n"); !st) return st;
    if (Status st = copy_atomic(opt.recipe, out + "/recipe.toml"); !st) return st;
  }
  if (input_error) *input_error = false;
  Builder b(*rc, opt, std::move(*steps), out, os);
  Status st = b.run();
  ::close(lock);
  return st;
}

}  // namespace cvla::pipeline
