// `criticvla models build` and `models show` through the binary, real processes throughout:
// the dry run lists every step of models/recipe.toml; a small recipe (3 smoke routes, a tiny
// model, 13 epochs of 16 draws) runs end to end, and a second build SIGKILLed in the middle of a
// Stage-2 training and resumed ships the same weights as the uninterrupted one; `models show`
// reports the provenance and no departures for the paper's method, and departures for a
// checkpoint trained otherwise. CPU: about a minute on one core.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "core/hash.h"
#include "tests/cli_run.h"

extern char** environ;

using namespace cvla;
using cvla::testing::run_cli;
using cvla::testing::slurp;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

std::string temp_dir(const std::string& tag) {
  static int n = 0;
  fs::path p = fs::temp_directory_path() / ("cvla-models-" + std::to_string(::getpid()) + "-" + std::to_string(n++) + "-" + tag);
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

const char* kTiny =
    R"(["image_height=32", "image_width=64", "conv_channels=8,16", "d_model=32", "n_heads=2", "n_layers=2", "d_ff=64",
 "state_hidden=32", "head_hidden=32", "lora_rank=4", "lora_alpha=8", "enc_hidden1=32", "enc_hidden2=64", "adaptor_hidden=32"])";

// A small recipe of the paper's method: 3 smoke routes of the expert, a tiny model, 13 epochs
// of a few draws; its collection spec beside it. Returns the recipe's path.
std::string small_recipe(const std::string& dir, const std::string& refine_reads = "all") {
  std::ofstream(dir + "/collect_small.toml") << R"(name = "collect_small"
suite = "smoke"
routes = [0, 2, 4]
seeds = [5]
agent = "expert"
retries = 2
job_timeout_s = 120
[settings]
"sim.collect.dir" = "/nowhere"
"sim.collect.every" = 5
)";
  std::string s2;
  for (const auto& [name, mix, critic, ship, keep] :
       std::vector<std::tuple<std::string, std::string, std::string, std::string, std::string>>{
           {"full", "full", "language", "default", "keep_epochs = [0, 5, 9, 13]\n"},
           {"base", "base", "language", "criticvla_base", ""},
           {"implicit", "base", "implicit", "criticvla_implicit", ""}}) {
    s2 += "[stage2." + name + "]\nmix = \"" + mix + "\"\ncritic = \"" + critic + "\"\n";
    if (critic == "language") s2 += "refine_reads = \"" + refine_reads + "\"\n";
    s2 += "epochs = 13\nbatch = 8\nlr = 3e-3\nseed = 2\nepoch_samples = 16\nval_max = 16\nlog_every = 0\n" + keep +
          "ship = \"" + ship + "\"\n";
  }
  const std::string path = dir + "/recipe.toml";
  std::ofstream(path) << "format = \"criticvla-recipe 1\"\nname = \"small\"\n[[collect]]\nspec = \"" << dir
                      << "/collect_small.toml\"\nseeds = [0]\nsettings = { \"sim.max_ticks\" = 240 }\n"
                      << "[dataset]\nepas_per_frame = 10\nval_fraction = 0.3\nseed = 0\n"
                      << "[dev]\nname = \"dev\"\nseeds = [0]\n"
                      << "[stage1]\nepochs = 13\nbatch = 8\nlr = 3e-3\nseed = 1\nepoch_samples = 16\nval_max = 16\n"
                      << "log_every = 0\nconfig = " << kTiny << "\n"
                      << s2;
  return path;
}

json show(const std::string& ckpt) {
  auto r = run_cli("models show " + ckpt + " --json");
  EXPECT_EQ(r.code, 0) << r.err;
  try {
    return json::parse(r.out);
  } catch (const std::exception&) {
    ADD_FAILURE() << "not JSON: " << r.out;
    return json::object();
  }
}

const std::vector<std::string> kShipped = {"stage1.ckpt",
                                           "default.ckpt",
                                           "criticvla_base.ckpt",
                                           "criticvla_implicit.ckpt",
                                           "critic_epochs/epoch_00.ckpt",
                                           "critic_epochs/epoch_05.ckpt",
                                           "critic_epochs/epoch_09.ckpt",
                                           "critic_epochs/epoch_13.ckpt"};

pid_t start_build(const std::vector<std::string>& args, const std::string& log) {
  std::vector<std::string> argv = {CVLA_BINARY};
  argv.insert(argv.end(), args.begin(), args.end());
  std::vector<char*> a;
  for (auto& s : argv) a.push_back(s.data());
  a.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  pid_t pid = -1;
  EXPECT_EQ(posix_spawn(&pid, a[0], &fa, nullptr, a.data(), environ), 0);
  posix_spawn_file_actions_destroy(&fa);
  return pid;
}

// Processes whose command line names `path`.
int processes_naming(const std::string& path) {
  int n = 0;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator("/proc", ec)) {
    const std::string cmd = slurp(e.path().string() + "/cmdline");
    if (!cmd.empty() && cmd.find(path) != std::string::npos) ++n;
  }
  return n;
}

std::string step_status(const std::string& out, const std::string& id) {
  std::ifstream f(out + "/steps/" + id + ".json");
  if (!f) return "(none)";
  return json::parse(f).value("status", "?");
}

}  // namespace

TEST(ModelsBuild, DryRunListsEveryStepAndWritesNothing) {
  const std::string out = temp_dir("dry") + "/R";
  // Relative spec paths are the repository root's: run from there.
  // (CRITICVLA_DATA_DIR: the suites' files, wherever the binary was compiled from.)
  auto rr = cvla::testing::run_cmd(std::string("cd ") + CVLA_SOURCE_DIR + " && CRITICVLA_DATA_DIR=" + CVLA_SOURCE_DIR +
                                   "/scenarios/data " + CVLA_BINARY + " models build --recipe models/recipe.toml --out " + out + " --dry-run --jobs 2");
  ASSERT_EQ(rr.rc, 0) << rr.out;
  int n = 0;
  for (const char* id : {"collect.collect_train", "dataset.stage1", "train.stage1", "dataset.stage2", "dev",
                         "train.full", "train.base", "train.implicit", "ship"}) {
    ++n;
    EXPECT_NE(rr.out.find("[" + std::to_string(n) + "/9] " + id + ":"), std::string::npos) << id << "\n" << rr.out;
  }
  for (const char* want : {"1760 jobs", "--refine-reads all", "--critic implicit", out.c_str(), "models/default.ckpt",
                           "critic_epochs/epoch_05.ckpt", "writes:", "estimate"})
    EXPECT_NE(rr.out.find(want), std::string::npos) << want;
  EXPECT_FALSE(fs::exists(out));  // a dry run writes nothing
}

TEST(ModelsBuild, BadRecipesAndFoldersAreOneLineErrors) {
  const std::string dir = temp_dir("bad");
  std::ofstream(dir + "/r.toml") << "format = \"criticvla-recipe 1\"\nname = \"x\"\nflavour = 1\n";
  auto r = run_cli("models build --recipe " + dir + "/r.toml --out " + dir + "/R --dry-run");
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(r.err, "criticvla: " + dir + "/r.toml:3: flavour: unknown key (known: format, name, description, collect, "
                   "dataset, dev, stage1, stage2)\n");
  auto m = run_cli("models show " + dir + "/r.toml");
  EXPECT_EQ(m.code, 2);
  EXPECT_NE(m.err.find("not a criticvla checkpoint"), std::string::npos) << m.err;
  EXPECT_EQ(m.err.find('\n'), m.err.size() - 1);
}

TEST(ModelsBuild, EndToEndThenKilledAndResumedGivesTheSameWeights) {
  const std::string dir = temp_dir("e2e");
  const std::string recipe = small_recipe(dir);
  const std::string a = dir + "/A", b = dir + "/B";

  // A: uninterrupted, one job at a time.
  auto ra = cvla::testing::run_cmd(std::string(CVLA_BINARY) + " models build --recipe " + recipe + " --out " + a +
                                   " --jobs 1 --progress-every 0");
  ASSERT_EQ(ra.rc, 0) << ra.out;
  for (const char* id : {"collect.collect_small", "dataset.stage1", "train.stage1", "dataset.stage2", "dev",
                         "train.full", "train.base", "train.implicit", "ship"})
    EXPECT_EQ(step_status(a, id), "done") << id;
  for (const auto& f : kShipped) EXPECT_TRUE(fs::exists(a + "/models/" + f)) << f;

  // Each step's record: its exact argv, its inputs' and outputs' digests.
  json m = json::parse(slurp(a + "/steps/train.full.json"));
  EXPECT_EQ(m["runs"].size(), 1u);
  EXPECT_EQ(m["runs"][0]["exit_code"], 0);
  EXPECT_EQ(m["inputs"][a + "/data/criticdrive_full.h5"], *file_digest(a + "/data/criticdrive_full.h5"));
  EXPECT_EQ(m["outputs"][a + "/train/full/last.ckpt"], *file_digest(a + "/train/full/last.ckpt"));
  // The collection ran through the coordinator into the build's own folder, with the recipe's seeds.
  const std::string spec = slurp(a + "/collect/collect_small.toml");
  EXPECT_NE(spec.find(a + "/frames/collect_small"), std::string::npos) << spec;
  EXPECT_EQ(spec.find("/nowhere"), std::string::npos);
  EXPECT_GT(std::distance(fs::directory_iterator(a + "/frames/collect_small"), fs::directory_iterator()), 2);
  // The dev split: held-out smoke routes, listed with a campaign for them.
  json dev = json::parse(slurp(a + "/dev/dev_routes.json"));
  EXPECT_EQ(dev["suite"], "smoke");
  EXPECT_GE(dev["routes"].size(), 1u);
  EXPECT_LT(dev["routes"].size(), 3u);
  EXPECT_NE(slurp(a + "/dev/dev.toml").find("suite = \"smoke\""), std::string::npos);
  auto plan = run_cli("campaign plan " + a + "/dev/dev.toml");
  EXPECT_EQ(plan.code, 0) << plan.err;
  EXPECT_NE(plan.out.find("2 variants"), std::string::npos) << plan.out;

  // Provenance of the shipped default: the recipe's digest, the data's, the command, the code,
  // the validation numbers; the paper's method has no departures.
  const std::string digest = *file_digest(recipe);
  json d = show(a + "/models/default.ckpt");
  EXPECT_EQ(d["recipe"]["digest"], digest);
  EXPECT_EQ(d["recipe"]["name"], "small");
  EXPECT_EQ(d["step"], "train.full");
  EXPECT_EQ(d["data"]["digest"], *file_digest(a + "/data/criticdrive_full.h5"));
  EXPECT_EQ(d["stage1"]["recipe_digest"], digest);
  EXPECT_EQ(d["stage1"]["data_digest"], *file_digest(a + "/data/criticdrive_gt_epas.h5"));
  ASSERT_TRUE(d["command"].is_array());
  EXPECT_EQ(d["command"][1], "train");
  EXPECT_EQ(d["command"][2], "stage2");
  EXPECT_FALSE(d["code_version"].get<std::string>().empty());
  EXPECT_TRUE(d["validation"].contains("route_l2"));
  EXPECT_TRUE(d["validation"].contains("critique_token_acc"));
  EXPECT_EQ(d["epoch"], 13);
  EXPECT_TRUE(d["departures"].is_array());
  EXPECT_TRUE(d["departures"].empty()) << d["departures"].dump();
  EXPECT_TRUE(d["paper_ablations"].empty()) << d["paper_ablations"].dump();
  // Every shipped checkpoint: the same recipe digest, no departures; the ablation rows say which.
  for (const auto& f : kShipped) {
    json s = show(a + "/models/" + f);
    EXPECT_EQ(s["recipe"]["digest"], digest) << f;
    EXPECT_TRUE(s["departures"].empty()) << f << ": " << s["departures"].dump();
  }
  EXPECT_EQ(show(a + "/models/criticvla_base.ckpt")["paper_ablations"],
            json::array({"mix=base (Table 2: Base CriticDrive)"}));
  EXPECT_EQ(show(a + "/models/criticvla_implicit.ckpt")["paper_ablations"],
            json::array({"mix=base (Table 2: Base CriticDrive)", "critic=implicit (Table 2: implicit critic)"}));
  EXPECT_EQ(show(a + "/models/critic_epochs/epoch_05.ckpt")["paper_ablations"],
            json::array({"epoch=5 of 13 (the critic-epochs ablation)"}));
  auto text = run_cli("models show " + a + "/models/default.ckpt");
  EXPECT_NE(text.out.find("departures  none: the paper's method"), std::string::npos) << text.out;

  // B: two jobs at a time, SIGKILLed while Stage-2 Full trains (after its second epoch).
  const pid_t pid = start_build({"models", "build", "--recipe", recipe, "--out", b, "--jobs", "2", "--progress-every", "0"},
                                dir + "/b1.log");
  ASSERT_GT(pid, 0);
  bool killed = false;
  for (int i = 0; i < 600000 && !killed; ++i) {
    if (fs::exists(b + "/train/full/epoch_02.ckpt")) {
      ::kill(pid, SIGKILL);
      killed = true;
      break;
    }
    int st = 0;
    if (::waitpid(pid, &st, WNOHANG) == pid) break;  // finished before the kill: see below
    std::this_thread::sleep_for(std::chrono::microseconds(500));
  }
  int st = 0;
  if (killed) ::waitpid(pid, &st, 0);
  ASSERT_TRUE(killed) << "the build ended before Stage-2 Full's second epoch: " << slurp(dir + "/b1.log");
  ASSERT_TRUE(WIFSIGNALED(st));
  ASSERT_EQ(step_status(b, "train.full"), "running") << "the kill did not land inside train.full";
  EXPECT_EQ(step_status(b, "ship"), "(none)");
  // The trainings died with the build (PR_SET_PDEATHSIG): no process of B's is left.
  bool left = true;
  for (int i = 0; i < 200 && left; ++i) {
    left = processes_naming(b) > 0;
    if (left) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_FALSE(left) << "a step's process outlived the killed build";

  // Without --resume the folder is refused; with it the build finishes.
  auto again = run_cli("models build --recipe " + recipe + " --out " + b);
  EXPECT_EQ(again.code, 2);
  EXPECT_NE(again.err.find("already holds a build"), std::string::npos) << again.err;
  auto rb = cvla::testing::run_cmd(std::string(CVLA_BINARY) + " models build --recipe " + recipe + " --out " + b +
                                   " --resume --jobs 2 --progress-every 0");
  ASSERT_EQ(rb.rc, 0) << rb.out;
  EXPECT_NE(rb.out.find("train.stage1: skipped"), std::string::npos) << rb.out;
  EXPECT_NE(rb.out.find("train.full: continuing"), std::string::npos) << rb.out;
  json mb = json::parse(slurp(b + "/steps/train.full.json"));
  ASSERT_EQ(mb["runs"].size(), 2u);  // the killed run and the resumed one
  const auto& resumed = mb["runs"][1]["argv"];
  EXPECT_EQ(resumed.back(), "--resume");

  // The same weights as the uninterrupted build, for every shipped checkpoint.
  for (const auto& f : kShipped) {
    EXPECT_EQ(show(a + "/models/" + f)["weights_digest"], show(b + "/models/" + f)["weights_digest"]) << f;
  }
  // A further --resume has nothing to do.
  auto rc = cvla::testing::run_cmd(std::string(CVLA_BINARY) + " models build --recipe " + recipe + " --out " + b +
                                   " --resume --progress-every 0");
  ASSERT_EQ(rc.rc, 0) << rc.out;
  EXPECT_EQ(rc.out.find(": start"), std::string::npos) << rc.out;
  EXPECT_EQ(rc.out.find(": continuing"), std::string::npos) << rc.out;
  // A changed recipe is refused in a folder built from another.
  std::ofstream(recipe, std::ios::app) << "# changed\n";
  auto changed = run_cli("models build --recipe " + recipe + " --out " + b + " --resume");
  EXPECT_EQ(changed.code, 2);
  EXPECT_NE(changed.err.find("a changed recipe needs a new --out"), std::string::npos) << changed.err;

  // A checkpoint trained with the decisions-only refinement: departures name it.
  auto t = run_cli("train stage2 --data " + a + "/data/criticdrive_full.h5 --init " + a +
                   "/models/stage1.ckpt --mix full --refine-reads decisions --out " + dir +
                   "/dec --epochs 13 --epoch-samples 8 --batch 8 --val-max 8 --log-every 0");
  ASSERT_EQ(t.code, 0) << t.err;
  json dd = show(dir + "/dec/last.ckpt");
  ASSERT_EQ(dd["departures"].size(), 1u) << dd["departures"].dump();
  EXPECT_EQ(dd["departures"][0].get<std::string>().rfind("refine_reads=decisions (paper: all", 0), 0u) << dd["departures"];
  EXPECT_TRUE(dd["recipe"].is_null());  // trained by hand: no recipe
  EXPECT_EQ(dd["stage1"]["recipe_digest"], digest);
  fs::remove_all(dir);
}
