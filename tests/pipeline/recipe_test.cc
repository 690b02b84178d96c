// The recipe file (pipeline/recipe.h): the checked-in models/recipe.toml is the paper's method,
// a good recipe parses, and every bad key or value is one line naming the file, the line and the
// key; the plan (pipeline/build.h) has every step with the commands the recipe says.
#include "pipeline/recipe.h"

#include <gtest/gtest.h>

#include <algorithm>

#include "pipeline/build.h"

using namespace cvla;
using namespace cvla::pipeline;

namespace {

const char* kGood = R"(format = "criticvla-recipe 1"
name = "t"
[[collect]]
spec = "campaigns/collect_train.toml"
seeds = [0, 1]
settings = { "sim.max_ticks" = 300 }
[dataset]
epas_per_frame = 10
val_fraction = 0.1
seed = 0
[dev]
name = "dev"
seeds = [0, 1, 2]
[stage1]
epochs = 13
batch = 16
lr = 1e-3
seed = 1
epoch_samples = 0
val_max = 2000
log_every = 500
config = ["d_model=32"]
[stage2.full]
mix = "full"
critic = "language"
refine_reads = "all"
epochs = 13
batch = 16
lr = 1e-3
seed = 1
epoch_samples = 40000
val_max = 2000
log_every = 250
keep_epochs = [0, 5, 9, 13]
ship = "default"
[stage2.implicit]
mix = "base"
critic = "implicit"
epochs = 13
batch = 16
lr = 1e-3
seed = 1
epoch_samples = 20000
val_max = 2000
log_every = 250
ship = "criticvla_implicit"
)";

std::string replace(std::string s, const std::string& from, const std::string& to) {
  const auto at = s.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) s.replace(at, from.size(), to);
  return s;
}

// The recipe `text` is refused with one line that contains `needle`.
void expect_refused(const std::string& text, const std::string& needle) {
  auto r = parse_recipe(text, "r.toml");
  ASSERT_FALSE(r) << "accepted; expected: " << needle;
  EXPECT_EQ(r.message().find('\n'), std::string::npos) << r.message();
  EXPECT_NE(r.message().find(needle), std::string::npos) << r.message();
}

}  // namespace

TEST(Recipe, AGoodRecipeParsesWithEveryChoice) {
  auto r = parse_recipe(kGood, "r.toml");
  ASSERT_TRUE(r) << r.message();
  EXPECT_EQ(r->name, "t");
  ASSERT_EQ(r->collect.size(), 1u);
  EXPECT_EQ(r->collect[0].seeds, (std::vector<uint64_t>{0, 1}));
  EXPECT_EQ(r->collect[0].settings.at("sim.max_ticks"), "300");
  EXPECT_EQ(r->stage1.config, std::vector<std::string>{"d_model=32"});
  EXPECT_EQ(r->stage1.epoch_samples, 0);
  ASSERT_EQ(r->stage2.size(), 2u);
  EXPECT_EQ(r->stage2[0].name, "full");  // file order
  EXPECT_EQ(r->stage2[0].keep_epochs, (std::vector<int>{0, 5, 9, 13}));
  EXPECT_EQ(r->stage2[1].name, "implicit");
  EXPECT_EQ(r->stage2[1].refine_reads, "");
  EXPECT_DOUBLE_EQ(r->stage2[0].lr, 1e-3);
}

TEST(Recipe, BadKeysAndValuesAreOneLineErrorsNamingFileLineAndKey) {
  expect_refused(replace(kGood, "epoch_samples = 40000", "epoch_sample = 40000"),
                 "r.toml:31: stage2.full.epoch_sample: unknown key");
  expect_refused(replace(kGood, "mix = \"full\"", "mix = \"half\""), "r.toml:24: stage2.full.mix: 'half' is not one of full, base");
  expect_refused(replace(kGood, "lr = 1e-3\nseed = 1\nepoch_samples = 0", "lr = 0\nseed = 1\nepoch_samples = 0"),
                 "r.toml:17: stage1.lr: 0 is outside (0, 1]");
  expect_refused(replace(kGood, "val_fraction = 0.1", "val_fraction = \"0.1\""), "r.toml:9: dataset.val_fraction: expected a number");
  expect_refused(replace(kGood, "format = \"criticvla-recipe 1\"", "format = \"criticvla-recipe 2\""),
                 "r.toml:1: format: expected \"criticvla-recipe 1\"");
  expect_refused(replace(kGood, "seeds = [0, 1]", "seeds = [0, 0]"), "r.toml:5: collect.seeds: duplicate seed 0");
  expect_refused(replace(kGood, "\"sim.max_ticks\" = 300", "\"sim.collect.dir\" = \"x\""),
                 "collect.settings.sim.collect.dir: set by the build");
  expect_refused(replace(kGood, "keep_epochs = [0, 5, 9, 13]", "keep_epochs = [0, 14]"),
                 "stage2.full.keep_epochs: 14 is outside [0, 13]");
  expect_refused(replace(kGood, "critic = \"implicit\"", "critic = \"implicit\"\nrefine_reads = \"all\""),
                 "stage2.implicit.refine_reads: an implicit critic reads no critique");
  expect_refused(replace(kGood, "refine_reads = \"all\"\n", ""), "stage2.full.refine_reads: missing");
  expect_refused(replace(kGood, "refine_reads = \"all\"", "refine_reads = \"some\""), "stage2.full.refine_reads: 'some'");
  expect_refused(replace(kGood, "ship = \"criticvla_implicit\"", "ship = \"default\""), "already shipped by another run");
  expect_refused(replace(kGood, "ship = \"default\"", "ship = \"main\""), "stage2: exactly one run must ship as \"default\"");
  expect_refused(replace(kGood, "[dev]\nname = \"dev\"\n", "[dev]\n"), "dev.name: missing (required)");
  expect_refused(replace(kGood, "name = \"t\"", "name = \"t\"\ncolour = 3"), "r.toml:3: colour: unknown key");
  expect_refused(replace(kGood, "config = [\"d_model=32\"]", "config = [\"d_model\"]"),
                 "stage1.config: 'd_model': expected key=value");
  expect_refused("format = ", "r.toml:1: TOML:");
  // And the untouched text is accepted: each refusal above is about its one change.
  EXPECT_TRUE(parse_recipe(kGood, "r.toml"));
}

TEST(Recipe, TheCheckedInRecipeIsThePapersMethod) {
  auto r = load_recipe(std::string(CVLA_SOURCE_DIR) + "/models/recipe.toml");
  ASSERT_TRUE(r) << r.message();
  EXPECT_EQ(r->digest.rfind("fnv1a64:", 0), 0u);
  ASSERT_EQ(r->collect.size(), 1u);
  EXPECT_EQ(r->collect[0].spec, "campaigns/collect_train.toml");
  EXPECT_TRUE(r->collect[0].settings.empty());
  EXPECT_EQ(r->dataset.epas_per_frame, 10);
  EXPECT_EQ(r->stage1.epochs, 13);
  EXPECT_TRUE(r->stage1.config.empty());  // the default architecture
  ASSERT_EQ(r->stage2.size(), 3u);
  const TrainRun &full = r->stage2[0], &base = r->stage2[1], &imp = r->stage2[2];
  EXPECT_EQ(full.ship, "default");
  EXPECT_EQ(full.mix, "full");
  EXPECT_EQ(full.critic, "language");
  EXPECT_EQ(full.refine_reads, "all");  // the paper: the refinement reads the whole critique
  EXPECT_EQ(full.keep_epochs, (std::vector<int>{0, 5, 9, 13}));
  EXPECT_EQ(base.mix, "base");
  EXPECT_EQ(base.refine_reads, "all");
  EXPECT_EQ(full.epoch_samples, 2 * base.epoch_samples);  // the paper's 960,000 : 480,000
  // The implicit critic: the Base row's data and hyperparameters, without language.
  EXPECT_EQ(imp.critic, "implicit");
  EXPECT_EQ(imp.mix, base.mix);
  EXPECT_EQ(imp.epochs, base.epochs);
  EXPECT_EQ(imp.epoch_samples, base.epoch_samples);
  EXPECT_EQ(imp.batch, base.batch);
  EXPECT_EQ(imp.lr, base.lr);
  EXPECT_EQ(imp.seed, base.seed);
  for (const TrainRun& t : r->stage2) EXPECT_EQ(t.epochs, 13) << t.name;
}

TEST(Recipe, ThePlanHasEveryStepInOrderWithTheRecipesCommands) {
  auto r = load_recipe(std::string(CVLA_SOURCE_DIR) + "/models/recipe.toml");
  ASSERT_TRUE(r) << r.message();
  r->collect[0].spec = std::string(CVLA_SOURCE_DIR) + "/" + r->collect[0].spec;
  BuildOptions o;
  o.out = "/tmp/cvla-plan-out";
  o.exe = "/bin/criticvla";
  o.jobs = 2;
  auto steps = plan_build(*r, o, {});
  ASSERT_TRUE(steps) << steps.message();
  std::vector<std::string> ids;
  for (const auto& s : *steps) ids.push_back(s.id);
  EXPECT_EQ(ids, (std::vector<std::string>{"collect.collect_train", "dataset.stage1", "train.stage1", "dataset.stage2",
                                           "dev", "train.full", "train.base", "train.implicit", "ship"}));
  auto argv = [&](const std::string& id) {
    for (const auto& s : *steps)
      if (s.id == id) return s.argv;
    return std::vector<std::string>{};
  };
  auto has = [](const std::vector<std::string>& a, const std::vector<std::string>& run) {
    return std::search(a.begin(), a.end(), run.begin(), run.end()) != a.end();
  };
  EXPECT_TRUE(has(argv("collect.collect_train"), {"campaign", "run", "/tmp/cvla-plan-out/collect/collect_train.toml"}));
  EXPECT_TRUE(has(argv("collect.collect_train"), {"--workers", "2", "--resume"}));
  // The derived spec: the recipe's seeds and the build's own frames folder.
  const std::string spec = (*steps)[0].writes.at(0).second;
  EXPECT_NE(spec.find("seeds = [ 0, 1 ]"), std::string::npos) << spec;
  EXPECT_NE(spec.find("'sim.collect.dir' = '/tmp/cvla-plan-out/frames/collect_train'"), std::string::npos) << spec;
  EXPECT_TRUE(has(argv("dataset.stage1"), {"--mix", "gt+epas", "--epas-per-frame", "10", "--val-fraction", "0.1", "--seed", "0"}));
  EXPECT_TRUE(has(argv("train.stage1"), {"--epochs", "13", "--batch", "16", "--lr", "0.001", "--seed", "1",
                                         "--epoch-samples", "0"}));
  EXPECT_TRUE(has(argv("dataset.stage2"), {"--stage1", "/tmp/cvla-plan-out/train/stage1/last.ckpt"}));
  EXPECT_TRUE(has(argv("train.full"), {"--mix", "full", "--critic", "language", "--refine-reads", "all"}));
  EXPECT_TRUE(has(argv("train.full"), {"--epoch-samples", "40000"}));
  EXPECT_TRUE(has(argv("train.base"), {"--mix", "base", "--critic", "language", "--refine-reads", "all"}));
  EXPECT_TRUE(has(argv("train.implicit"), {"--mix", "base", "--critic", "implicit", "--out"}));
  EXPECT_TRUE(has(argv("train.implicit"), {"--data", "/tmp/cvla-plan-out/data/criticdrive_full.h5", "--init",
                                           "/tmp/cvla-plan-out/train/stage1/last.ckpt"}));
  for (const auto& s : *steps) {
    EXPECT_GT(s.estimate_s, 0) << s.id;
    EXPECT_EQ(std::find(s.argv.begin(), s.argv.end(), "polish"), s.argv.end()) << s.id;  // no polish anywhere
  }
  const Step& ship = steps->back();
  for (const char* f : {"stage1.ckpt", "default.ckpt", "criticvla_base.ckpt", "criticvla_implicit.ckpt",
                        "critic_epochs/epoch_00.ckpt", "critic_epochs/epoch_05.ckpt", "critic_epochs/epoch_09.ckpt",
                        "critic_epochs/epoch_13.ckpt"})
    EXPECT_NE(std::find(ship.outputs.begin(), ship.outputs.end(), std::string("/tmp/cvla-plan-out/models/") + f),
              ship.outputs.end())
        << f;
}
