// Campaign spec parsing and expansion: sweeps (cartesian product, file order), named variants,
// settings flattening, the shipped specs, and one-line errors naming the file and the key.
#include <gtest/gtest.h>

#include "coordinator/launchers.h"
#include "coordinator/spec.h"
#include "engine/agents.h"
#include "scenarios/suite.h"

namespace cvla {
namespace {

Catalog real_catalog() {
  Catalog c;
  for (const auto& s : list_suites()) c.suites[s.name] = s.size;
  c.agents = agent_names();
  return c;
}

Result<CampaignSpec> parse(const std::string& text) { return parse_campaign(text, "t.toml", real_catalog()); }

const char* kBase = "name = \"t\"\nsuite = \"smoke\"\nseeds = [0, 1]\nagent = \"cruise\"\n";

TEST(Spec, MinimalHasOneDefaultVariantOverTheWholeSuite) {
  auto s = parse(kBase);
  ASSERT_TRUE(s) << s.message();
  EXPECT_EQ(s->name, "t");
  ASSERT_EQ(s->variants.size(), 1u);
  EXPECT_EQ(s->variants[0].name, "default");
  EXPECT_EQ(s->variants[0].agent, "cruise");
  EXPECT_EQ(static_cast<int>(s->routes.size()), smoke_suite_size());
  EXPECT_EQ(s->seeds, (std::vector<uint64_t>{0, 1}));
  EXPECT_EQ(s->retries, 3);
  EXPECT_EQ(expand_runs(*s).size(), 2u);
}

TEST(Spec, SweepIsTheCartesianProductInFileOrder) {
  auto s = parse(std::string(kBase) +
                 "routes = [3, 1]\n[settings]\nsim.camera = \"off\"\n[sweep]\nspeed = [6, 8]\n\"sim.max_ticks\" = [100, 200, 300]\n");
  ASSERT_TRUE(s) << s.message();
  ASSERT_EQ(s->variants.size(), 6u);
  EXPECT_EQ(s->variants[0].name, "speed=6,sim.max_ticks=100");
  EXPECT_EQ(s->variants[1].name, "speed=6,sim.max_ticks=200");
  EXPECT_EQ(s->variants[3].name, "speed=8,sim.max_ticks=100");
  EXPECT_EQ(s->variants[5].name, "speed=8,sim.max_ticks=300");
  for (const auto& v : s->variants) {
    EXPECT_EQ(v.settings.at("sim.camera"), "off");  // [settings] applies to every variant
    EXPECT_TRUE(v.settings.count("agent.speed"));  // a bare axis name is agent.<axis>
    EXPECT_TRUE(v.settings.count("sim.max_ticks"));
  }
  EXPECT_EQ(s->variants[4].settings.at("agent.speed"), "8");
  EXPECT_EQ(s->variants[4].settings.at("sim.max_ticks"), "200");
  EXPECT_EQ(s->routes, (std::vector<int>{3, 1}));
  auto runs = expand_runs(*s);
  ASSERT_EQ(runs.size(), 12u);  // 6 variants x 2 seeds, variant-major
  EXPECT_EQ(runs[0].variant, 0);
  EXPECT_EQ(runs[1].variant, 0);
  EXPECT_EQ(runs[1].seed, 1u);
  EXPECT_EQ(runs[2].variant, 1);
  EXPECT_EQ(planned_jobs(*s), 24);
  // Distinct configurations hash differently; the same one hashes the same.
  EXPECT_NE(s->variants[0].config_hash(), s->variants[1].config_hash());
  EXPECT_EQ(s->variants[0].config_hash(), parse(std::string(kBase) + "routes = [3, 1]\n[settings]\nsim.camera = \"off\"\n"
                                                "[sweep]\nspeed = [6, 8]\n\"sim.max_ticks\" = [100, 200, 300]\n")
                                              ->variants[0]
                                              .config_hash());
}

TEST(Spec, FloatAndBoolValuesAndAPaperStyleSweep) {
  auto s = parse(std::string(kBase) + "[sweep]\nrefinement_steps = [0, 1, 2, 3]\nsigma = [0, 0.5, 1.5]\n");
  ASSERT_TRUE(s) << s.message();
  ASSERT_EQ(s->variants.size(), 12u);
  EXPECT_EQ(s->variants[1].name, "refinement_steps=0,sigma=0.5");
  EXPECT_EQ(s->variants[1].settings.at("agent.sigma"), "0.5");
  EXPECT_EQ(s->variants[11].settings.at("agent.refinement_steps"), "3");
}

TEST(Spec, NamedVariantsWithOverridesAndNestedSettings) {
  auto s = parse(std::string(kBase) +
                 "checkpoint = \"/m/ep9.pt\"\n[settings.agent]\nspeed = 8\n"
                 "[[variant]]\nname = \"base\"\n"
                 "[[variant]]\nname = \"slow\"\nsettings = { agent.speed = 4, \"sim.camera\" = \"off\" }\n"
                 "[[variant]]\nname = \"ep5\"\ncheckpoint = \"/m/ep5.pt\"\n");
  ASSERT_TRUE(s) << s.message();
  ASSERT_EQ(s->variants.size(), 3u);
  EXPECT_EQ(s->variants[0].name, "base");
  EXPECT_EQ(s->variants[0].settings.at("agent.speed"), "8");
  EXPECT_EQ(s->variants[0].settings.at("agent.checkpoint"), "/m/ep9.pt");
  EXPECT_EQ(s->variants[1].settings.at("agent.speed"), "4");
  EXPECT_EQ(s->variants[1].settings.at("sim.camera"), "off");
  EXPECT_EQ(s->variants[2].settings.at("agent.checkpoint"), "/m/ep5.pt");
}

TEST(Spec, SeedsAsACount) {
  auto s = parse("name = \"t\"\nsuite = \"smoke\"\nseeds = 3\nagent = \"cruise\"\n");
  ASSERT_TRUE(s) << s.message();
  EXPECT_EQ(s->seeds, (std::vector<uint64_t>{0, 1, 2}));
}

TEST(Spec, ShippedSpecsParse) {
  auto smoke = load_campaign(std::string(CVLA_SOURCE_DIR) + "/campaigns/smoke.toml", real_catalog());
  ASSERT_TRUE(smoke) << smoke.message();
  EXPECT_EQ(smoke->name, "smoke");
  ASSERT_EQ(smoke->variants.size(), 2u);
  EXPECT_EQ(smoke->variants[0].name, "speed=6");
  EXPECT_EQ(smoke->variants[1].settings.at("agent.speed"), "8");
  EXPECT_EQ(smoke->seeds, (std::vector<uint64_t>{0, 1, 2}));
  EXPECT_EQ(planned_jobs(*smoke), 2 * 3 * smoke_suite_size());
  auto quick = load_campaign(std::string(CVLA_SOURCE_DIR) + "/campaigns/smoke_quick.toml", real_catalog());
  ASSERT_TRUE(quick) << quick.message();
  EXPECT_EQ(quick->seeds.size(), 1u);
  EXPECT_EQ(quick->variants.size(), 1u);
  EXPECT_GE(quick->routes.size(), 3u);
  EXPECT_LE(quick->routes.size(), 8u);
}

// Each bad spec: one line, naming the file, the line where known, and the key.
struct Bad {
  std::string text, needle;
};

TEST(Spec, BadSpecsGiveOneLineNamingFileAndKey) {
  std::string b = kBase;
  std::vector<Bad> cases = {
      {b + "sedes = [1]\n", "t.toml:5: sedes: unknown key"},
      {b + "[sweep]\nspeed = []\n", "t.toml:6: sweep.speed: empty list"},
      {b + "[sweep]\n", "sweep: empty sweep"},
      {b + "[sweep]\nspeed = 6\n", "sweep.speed: expected a list"},
      {b + "[sweep]\nspeed = [6, 6]\n", "sweep.speed: duplicate value 6"},
      {b + "[sweep]\n\"foo.bar\" = [1]\n", "sweep.foo.bar: an axis is"},
      {b + "[settings]\nspeed = 8\n", "settings.speed: a setting key must start with agent. or sim."},
      {b + "[settings]\nagent.speed = [1]\n", "settings.agent.speed: expected a string, number or boolean"},
      {b + "retries = 0\n", "t.toml:5: retries: 0 is outside [1, 100]"},
      {b + "kind = \"annotate\"\n", "t.toml:5: kind: expected \"route\" or \"noop\", got 'annotate'"},
      {b + "retries = \"3\"\n", "retries: expected an integer"},
      {b + "job_timeout_s = -1\n", "job_timeout_s: -1 is outside"},
      {b + "routes = [0, 99]\n", "routes: 99 is outside [0, 25]"},
      {b + "routes = []\n", "routes: empty list"},
      {b + "tags = [\"a\", \"a\"]\n", "tags: duplicate tag 'a'"},
      {b + "[sweep]\nspeed = [6]\n[[variant]]\nname = \"x\"\n", "variant: [sweep] and [[variant]] are exclusive"},
      {b + "[[variant]]\nname = \"x\"\n[[variant]]\nname = \"x\"\n", "variant[1].name: duplicate variant 'x'"},
      {b + "[[variant]]\nnmae = \"x\"\n", "variant[0].nmae: unknown key"},
      {b + "[[variant]]\nname = \"x\"\nagent = \"nobody\"\n", "variant[0].agent: unknown agent 'nobody'"},
      {"name = \"t\"\nsuite = \"nope\"\nseeds = [0]\nagent = \"cruise\"\n", "t.toml:2: suite: unknown suite 'nope'"},
      {"name = \"t\"\nsuite = \"smoke\"\nseeds = []\nagent = \"cruise\"\n", "t.toml:3: seeds: empty list"},
      {"name = \"t\"\nsuite = \"smoke\"\nseeds = [0, 0]\nagent = \"cruise\"\n", "seeds: duplicate seed 0"},
      {"name = \"t\"\nsuite = \"smoke\"\nseeds = [-1]\nagent = \"cruise\"\n", "seeds: -1 is outside"},
      {"name = \"t\"\nsuite = \"smoke\"\nseeds = [0]\n", "t.toml: agent: missing (required)"},
      {"name = \"t\"\nsuite = \"smoke\"\nseeds = [0]\nagent = \"robot\"\n", "agent: unknown agent 'robot'"},
      {"name = \"a b\"\nsuite = \"smoke\"\nseeds = [0]\nagent = \"cruise\"\n", "name: use letters"},
      {"name = \"t\"\nsuite = \"smoke\nseeds = [0]\n", "t.toml:2: TOML:"},
  };
  for (const auto& c : cases) {
    auto s = parse(c.text);
    ASSERT_FALSE(s) << "accepted:\n" << c.text;
    EXPECT_NE(s.message().find(c.needle), std::string::npos) << "got: " << s.message() << "\nwanted: " << c.needle;
    EXPECT_EQ(s.message().find('\n'), std::string::npos) << s.message();
  }
}

// The catalogue's pin sees every expanded variant; what it adds is part of the config and its hash.
TEST(Spec, ThePinAddsToEveryVariantAndTheConfigHash) {
  const std::string text = std::string(kBase) + "[sweep]\nspeed = [6, 8]\n";
  auto plain = parse(text);
  ASSERT_TRUE(plain) << plain.message();
  Catalog c = real_catalog();
  std::string digest = "d1";
  c.pin = [&](const std::string& agent, std::map<std::string, std::string>* st) {
    EXPECT_EQ(agent, "cruise");
    (*st)["agent.model_digest"] = digest + "/" + st->at("agent.speed");
    return Status::ok();
  };
  auto a = parse_campaign(text, "t.toml", c);
  ASSERT_TRUE(a) << a.message();
  ASSERT_EQ(a->variants.size(), 2u);
  EXPECT_EQ(a->variants[0].settings.at("agent.model_digest"), "d1/6");
  EXPECT_EQ(a->variants[1].settings.at("agent.model_digest"), "d1/8");
  EXPECT_EQ(a->variants[0].config()["settings"]["agent.model_digest"], "d1/6");
  EXPECT_NE(a->variants[0].config_hash(), plain->variants[0].config_hash());
  digest = "d2";  // other weights behind the same path: another hash
  auto b = parse_campaign(text, "t.toml", c);
  ASSERT_TRUE(b) << b.message();
  EXPECT_NE(b->variants[0].config_hash(), a->variants[0].config_hash());
  EXPECT_EQ(config_difference(a->variants[0].config(), b->variants[0].config()),
            "agent.model_digest: d1/6 then, d2/6 now");
  c.pin = [](const std::string&, std::map<std::string, std::string>*) { return Status::error("agent.model m: gone"); };
  auto bad = parse_campaign(text, "t.toml", c);
  ASSERT_FALSE(bad);
  EXPECT_EQ(bad.message(), "t.toml: variant 'speed=6': agent.model m: gone");
}

TEST(Spec, ConfigDifferenceNamesTheFirstDifferingField) {
  nlohmann::json a = {{"agent", "stage1"}, {"settings", {{"agent.model", "m"}, {"agent.steps", "1"}}}};
  EXPECT_EQ(config_difference(a, a), "");
  nlohmann::json b = a;
  b["agent"] = "criticvla";
  EXPECT_EQ(config_difference(a, b), "agent: stage1 then, criticvla now");
  nlohmann::json c = a;
  c["settings"]["agent.steps"] = "2";
  c["settings"]["sim.camera"] = "off";
  EXPECT_EQ(config_difference(a, c), "agent.steps: 1 then, 2 now");  // key order
  c["settings"]["agent.steps"] = "1";
  EXPECT_EQ(config_difference(a, c), "sim.camera: (unset) then, off now");
  EXPECT_EQ(config_difference(c, a), "sim.camera: off then, (unset) now");
  EXPECT_EQ(config_difference(nlohmann::json::object(), a), "agent: (unset) then, stage1 now");
}

TEST(Spec, MissingFileIsAnError) {
  auto s = load_campaign("/nonexistent/x.toml", real_catalog());
  ASSERT_FALSE(s);
  EXPECT_NE(s.message().find("/nonexistent/x.toml"), std::string::npos);
}

TEST(Launchers, SlurmAndK8sTextStartWorkers) {
  auto s = parse(std::string(kBase) + "[sweep]\nspeed = [6, 8]\n");
  ASSERT_TRUE(s);
  LauncherOptions o;
  o.connect = "tcp://head.example:5555";
  o.workers = 8;
  o.curve_secret = "/keys/worker.secret";
  o.curve_server = "/keys/coordinator.pub";
  std::string sl = slurm_script(*s, o);
  EXPECT_EQ(sl.rfind("#!/bin/bash\n", 0), 0u);
  EXPECT_NE(sl.find("#SBATCH --array=0-7\n"), std::string::npos);
  EXPECT_NE(sl.find("#SBATCH --job-name=cvla-t\n"), std::string::npos);
  EXPECT_NE(sl.find("worker=(criticvla worker --connect tcp://head.example:5555 --idle-exit 900 "
                    "--curve-secret /keys/worker.secret --curve-server /keys/coordinator.pub)\n"),
            std::string::npos)
      << sl;
  EXPECT_NE(sl.find("#SBATCH --cpus-per-task=1\n"), std::string::npos);
  EXPECT_NE(sl.find("#SBATCH --time=" + slurm_time_limit(*s, 8) + "\n"), std::string::npos);
  o.curve_k8s_secret = "cvla-keys";
  std::string k = k8s_manifest(*s, o);
  EXPECT_NE(k.find("kind: Deployment\n"), std::string::npos);
  EXPECT_NE(k.find("  replicas: 8\n"), std::string::npos);
  EXPECT_NE(k.find("\"--connect\", \"tcp://head.example:5555\""), std::string::npos);
  EXPECT_NE(k.find("secretName: cvla-keys"), std::string::npos);
  o.workers = 0;  // default: min(jobs, 32)
  EXPECT_NE(slurm_script(*s, o).find("--array=0-31\n"), std::string::npos);
  o.exe = "/opt/it's here/criticvla";  // quoted for bash
  EXPECT_NE(slurm_script(*s, o).find("worker=('/opt/it'\\''s here/criticvla' worker"), std::string::npos);
}

TEST(Launchers, SlurmTimeLimitIsTheEvenShareOfJobsAtTheirTimeLimitPlusTenMinutes) {
  auto s = parse(std::string(kBase) + "job_timeout_s = 300\n[sweep]\nspeed = [6, 8]\n");
  ASSERT_TRUE(s);
  int jobs = planned_jobs(*s);
  ASSERT_EQ(jobs, 2 * 2 * 26);
  EXPECT_EQ(slurm_time_limit(*s, 1), "08:50:00");   // 104 jobs x 5 min + 10 min, on one worker
  EXPECT_EQ(slurm_time_limit(*s, 32), "00:30:00");  // 4 jobs each (ceil 104 / 32)
  EXPECT_EQ(slurm_time_limit(*s, jobs), "00:15:00");      // one job each
  EXPECT_EQ(slurm_time_limit(*s, jobs * 10), "00:15:00");  // more workers than jobs
  s->job_timeout_s = 86400;
  EXPECT_EQ(slurm_time_limit(*s, jobs), "1-00:10:00");
}

}  // namespace
}  // namespace cvla
