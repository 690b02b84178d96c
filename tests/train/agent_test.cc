// The learned agents and the train / eval commands through the real binary: `stage1` on a smoke
// route with a freshly initialised small checkpoint, setup errors, `train` and `eval open-loop` on
// synthetic samples. (The test binary does not build `criticvla`; build it first.)
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "core/hash.h"
#include "engine/agents.h"
#include "engine/model/model_agent.h"
#include "tests/cli_run.h"

namespace fs = std::filesystem;

namespace {

using cvla::testing::CliRun;
using cvla::testing::run_cli;

const char* kSmall =
    "--config image_height=32 --config image_width=64 --config conv_channels=8,16 --config d_model=32 "
    "--config n_heads=2 --config d_ff=64 --config state_hidden=32 --config head_hidden=32 --config lora_rank=4 "
    "--config lora_alpha=8 --config enc_hidden1=32 --config enc_hidden2=64 --config adaptor_hidden=32";

std::string tmp(const std::string& name) {
  return (fs::temp_directory_path() / ("cvla-train-" + name + "-" + std::to_string(getpid()))).string();
}

int lines(const std::string& s) { return static_cast<int>(std::count(s.begin(), s.end(), '\n')); }

}  // namespace

TEST(ModelAgents, RegisteredByTheHook) {
  cvla::model::register_model_agents();
  cvla::model::register_model_agents();  // idempotent
  auto names = cvla::agent_names();
  int stage1 = 0, critic = 0;
  for (const auto& n : names) stage1 += n == "stage1", critic += n == "criticvla";
  EXPECT_EQ(stage1, 1);
  EXPECT_EQ(critic, 1);
  auto a = cvla::make_agent("stage1");
  ASSERT_TRUE(a) << a.message();
  EXPECT_EQ((*a)->name(), "stage1");
  EXPECT_FALSE(cvla::register_agent("cruise", [] { return std::unique_ptr<cvla::Agent>(); }));
}

TEST(ModelAgents, Stage1DrivesASmokeRouteWithAFreshCheckpoint) {
  const std::string ck = tmp("init") + ".ckpt";
  CliRun init = run_cli(std::string("train init --out ") + ck + " " + kSmall);
  ASSERT_EQ(init.code, 0) << init.err;
  CliRun r = run_cli("route run --suite smoke --route 0 --agent stage1 --seed 1 --set agent.model=" + ck +
                     " --set sim.max_ticks=300 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["criticvla"]["agent"], "stage1");
  EXPECT_FALSE(j["criticvla"]["agent_stats"].contains("error")) << j["criticvla"]["agent_stats"].dump();
  EXPECT_GT(j["criticvla"]["agent_stats"]["agent_steps"].get<int>(), 100);
  auto digest = cvla::file_digest(ck);
  ASSERT_TRUE(digest) << digest.message();
  EXPECT_EQ(j["criticvla"]["agent_stats"]["model_digest"], *digest);  // which weights drove
  // The same checkpoint, critic mode: an "init" checkpoint is accepted (untrained critic, smoke only).
  CliRun c = run_cli("route run --suite smoke --route 0 --agent criticvla --seed 1 --set agent.model=" + ck +
                     " --set agent.plan_every=4 --set sim.max_ticks=60 --json");
  ASSERT_EQ(c.code, 0) << c.err;
  auto cj = nlohmann::json::parse(c.out);
  const auto& st = cj["criticvla"]["agent_stats"];
  EXPECT_EQ(st["engine_calls"].get<int>(), (st["agent_steps"].get<int>() + 3) / 4) << st.dump();
  EXPECT_GT(st["critiques"].get<int>(), 0) << st.dump();
  EXPECT_LE(st["critiques"].get<int>(), st["engine_calls"].get<int>()) << "one refinement step: a critique per call";
  EXPECT_LE(st["well_formed_critiques"].get<int>(), st["critiques"].get<int>());
  EXPECT_EQ(st["risks_flagged"].size(), 6u) << st.dump();
  EXPECT_FALSE(j["criticvla"]["agent_stats"].contains("critiques")) << "stage1 writes no critique";
  fs::remove(ck);
}

// A campaign names its model's weights, not only their path: the checkpoint's content digest is
// in each variant's config (and hash), a worker refuses a file that changed since planning, and
// --resume refuses a store whose runs were planned with other weights.
TEST(ModelAgents, CampaignsPinTheCheckpointByItsContent) {
  const std::string ck = tmp("pin") + ".ckpt", keep = tmp("pin-keep") + ".ckpt";
  ASSERT_EQ(run_cli(std::string("train init --seed 1 --out ") + ck + " " + kSmall).code, 0);
  fs::copy_file(ck, keep, fs::copy_options::overwrite_existing);
  auto digest = cvla::file_digest(ck);
  ASSERT_TRUE(digest) << digest.message();

  std::map<std::string, std::string> st = {{"agent.model", ck}};
  ASSERT_TRUE(cvla::model::pin_model("stage1", &st));
  EXPECT_EQ(st.at(cvla::model::kModelDigestKey), *digest);
  ASSERT_TRUE(cvla::model::pin_model("stage1", &st)) << "a matching digest already there is fine";
  std::map<std::string, std::string> cruise = {{"agent.speed", "6"}};
  ASSERT_TRUE(cvla::model::pin_model("cruise", &cruise));
  EXPECT_EQ(cruise.size(), 1u) << "only model agents are pinned";
  std::map<std::string, std::string> wrong = {{"agent.model", ck}, {"agent.model_digest", "fnv1a64:0000000000000000"}};
  auto w = cvla::model::pin_model("criticvla", &wrong);
  ASSERT_FALSE(w);
  EXPECT_NE(w.message().find("agent.model_digest=fnv1a64:0000000000000000 but checkpoint " + ck + " is " + *digest),
            std::string::npos) << w.message();
  std::map<std::string, std::string> gone = {{"agent.model", "/nonexistent.ckpt"}};
  EXPECT_EQ(cvla::model::pin_model("stage1", &gone).message(), "agent.model /nonexistent.ckpt: no such checkpoint file");

  CliRun r = run_cli("route run --suite smoke --route 0 --agent stage1 --set agent.model=" + ck +
                     " --set agent.model_digest=fnv1a64:0000000000000000 --set sim.max_ticks=20");
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("stage1: agent.model_digest: checkpoint " + ck + " is " + *digest +
                       ", not fnv1a64:0000000000000000"), std::string::npos) << r.err;

  const std::string spec = tmp("pin") + ".toml", db = tmp("pin") + ".db";
  fs::remove(db);
  std::ofstream(spec) << "name = \"pin\"\nsuite = \"smoke\"\nroutes = [0]\nseeds = [0]\nagent = \"stage1\"\n"
                         "retries = 1\n[settings]\n\"agent.model\" = \"" << ck << "\"\n\"sim.max_ticks\" = 40\n";
  CliRun plan = run_cli("campaign plan " + spec);
  ASSERT_EQ(plan.code, 0) << plan.err;
  EXPECT_NE(plan.out.find("agent.model_digest=" + *digest), std::string::npos) << plan.out;
  CliRun first = run_cli("campaign run " + spec + " --db " + db + " --workers 1 --progress quiet");
  ASSERT_EQ(first.code, 0) << first.out << first.err;

  ASSERT_EQ(run_cli(std::string("train init --seed 2 --out ") + ck + " " + kSmall).code, 0);  // new weights, same path
  auto other = cvla::file_digest(ck);
  ASSERT_TRUE(other) << other.message();
  ASSERT_NE(*other, *digest);
  CliRun again = run_cli("campaign run " + spec + " --db " + db + " --workers 1 --progress quiet --resume");
  EXPECT_EQ(again.code, 2) << again.out << again.err;
  EXPECT_NE(again.err.find("agent.model_digest: " + *digest + " then, " + *other + " now"), std::string::npos)
      << again.err;

  fs::copy_file(keep, ck, fs::copy_options::overwrite_existing);  // the planned weights back: resumes
  CliRun back = run_cli("campaign run " + spec + " --db " + db + " --workers 1 --progress quiet --resume");
  EXPECT_EQ(back.code, 0) << back.out << back.err;
  for (const auto& f : {ck, keep, spec, db}) fs::remove(f);
}

TEST(ModelAgents, SetupErrorsAreOneLine) {
  CliRun r = run_cli("route run --suite smoke --route 0 --agent stage1 --set agent.model=/nonexistent.ckpt");
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("stage1: agent.model /nonexistent.ckpt: no such checkpoint file"), std::string::npos) << r.err;
  CliRun m = run_cli("route run --suite smoke --route 0 --agent stage1 --set agent.model=x --set agent.mode=critic");
  EXPECT_EQ(m.code, 2);
  EXPECT_NE(m.err.find("agent.mode: 'critic' is not one of stage1"), std::string::npos) << m.err;
  CliRun u = run_cli("route run --suite smoke --route 0 --agent criticvla --set agent.bogus=1");
  EXPECT_EQ(u.code, 2);
  EXPECT_NE(u.err.find("agent.bogus: unknown setting of agent 'criticvla'"), std::string::npos) << u.err;
}

TEST(TrainCli, Stage1TrainsResumesAndEvalPrintsAllSections) {
  const std::string dir = tmp("cli");
  fs::remove_all(dir);
  CliRun t = run_cli("train stage1 --data synthetic:36 --out " + dir + " --epochs 2 --batch 8 --stop-after-epoch 1 " +
                     kSmall);
  ASSERT_EQ(t.code, 0) << t.err;
  EXPECT_NE(t.err.find("samples/s"), std::string::npos) << t.err;  // progress lines (not a TTY)
  EXPECT_NE(t.err.find("ETA"), std::string::npos) << t.err;
  CliRun r = run_cli("train stage1 --data synthetic:36 --out " + dir + " --epochs 2 --batch 8 --resume " + kSmall);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::exists(dir + "/epoch_02.ckpt"));
  CliRun s2 = run_cli("train stage2 --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir +
                      "/s2 --epochs 1 --batch 8 --mix base");
  ASSERT_EQ(s2.code, 0) << s2.err;
  // A fresh Stage-2 run also keeps its untrained critic (epoch 0 of the critic-epochs ablation),
  // and agent.checkpoint_epoch picks a run's epoch from its folder.
  EXPECT_TRUE(fs::exists(dir + "/s2/epoch_00.ckpt"));
  EXPECT_TRUE(fs::exists(dir + "/s2/epoch_01.ckpt"));
  for (int epoch : {0, 1}) {
    CliRun d = run_cli("route run --suite smoke --route 0 --agent criticvla --seed 1 --set agent.model=" + dir +
                       "/s2 --set agent.checkpoint_epoch=" + std::to_string(epoch) +
                       " --set agent.gate=risk --set agent.plan_every=4 --set sim.max_ticks=40 --json");
    EXPECT_EQ(d.code, 0) << epoch << ": " << d.err;
  }
  CliRun no_epoch = run_cli("route run --suite smoke --route 0 --agent criticvla --set agent.model=" + dir +
                            "/s2 --set agent.checkpoint_epoch=7");
  EXPECT_EQ(no_epoch.code, 2);
  EXPECT_NE(no_epoch.err.find("epoch_07.ckpt: no such checkpoint file"), std::string::npos) << no_epoch.err;
  CliRun not_dir = run_cli("route run --suite smoke --route 0 --agent criticvla --set agent.model=" + dir +
                           "/last.ckpt --set agent.checkpoint_epoch=1");
  EXPECT_EQ(not_dir.code, 2);
  EXPECT_NE(not_dir.err.find("is not a folder"), std::string::npos) << not_dir.err;
  // --refine-reads decisions: recorded in the critic's config (the checkpoint header), which the
  // agent then drives with; a bad value or the implicit critic: exit 2, one line.
  CliRun sd = run_cli("train stage2 --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir +
                      "/s2d --epochs 1 --batch 8 --mix base --refine-reads decisions");
  ASSERT_EQ(sd.code, 0) << sd.err;
  {
    std::ifstream f(dir + "/s2d/last.ckpt");
    std::string magic, header;
    std::getline(f, magic);
    std::getline(f, header);
    EXPECT_EQ(nlohmann::json::parse(header)["config"].value("refine_reads", std::string()), "decisions");
  }
  CliRun dd = run_cli("route run --suite smoke --route 0 --agent criticvla --seed 1 --set agent.model=" + dir +
                      "/s2d/last.ckpt --set agent.plan_every=4 --set sim.max_ticks=40 --json");
  EXPECT_EQ(dd.code, 0) << dd.err;
  // agent.expect_beams / eval --expect-beams: the expected refinement, for a model whose
  // refinement reads the decisions; with one that reads all, or a bad K: exit 2, one line.
  EXPECT_EQ(run_cli("route run --suite smoke --route 0 --agent criticvla --seed 1 --set agent.model=" + dir +
                    "/s2d/last.ckpt --set agent.expect_beams=4 --set agent.plan_every=4 --set sim.max_ticks=40 --json")
                .code,
            0);
  CliRun eb = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2d/last.ckpt --expect-beams 4 --json");
  ASSERT_EQ(eb.code, 0) << eb.err;
  EXPECT_EQ(nlohmann::json::parse(eb.out)["expect_beams"], 4);
  CliRun eb_all = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2/last.ckpt --expect-beams 4");
  EXPECT_EQ(eb_all.code, 2);
  EXPECT_NE(eb_all.err.find("expected refinement needs one that reads the decisions only"), std::string::npos)
      << eb_all.err;
  EXPECT_EQ(std::count(eb_all.err.begin(), eb_all.err.end(), '\n'), 1) << eb_all.err;
  CliRun db_all = run_cli("route run --suite smoke --route 0 --agent criticvla --set agent.model=" + dir +
                          "/s2/last.ckpt --set agent.expect_beams=4");
  EXPECT_EQ(db_all.code, 2);
  EXPECT_NE(db_all.err.find("refine_reads = all"), std::string::npos) << db_all.err;
  EXPECT_EQ(run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2d/last.ckpt --expect-beams 300").code, 2);
  // --smooth-l1-beta: recorded in the manifest's training options (absent at the default 1).
  CliRun sb = run_cli("train stage2 --data synthetic:36 --init " + dir + "/s2d/last.ckpt --out " + dir +
                      "/s2b --epochs 1 --batch 8 --mix base --smooth-l1-beta 0.1");
  ASSERT_EQ(sb.code, 0) << sb.err;
  for (const char* run : {"/s2b", "/s2d"}) {
    std::ifstream f(dir + run + "/last.ckpt");
    std::string magic, header;
    std::getline(f, magic);
    std::getline(f, header);
    auto opts = nlohmann::json::parse(header)["manifest"]["train_options"];
    if (std::string(run) == "/s2b") {
      EXPECT_DOUBLE_EQ(opts.value("smooth_l1_beta", 0.0), 0.1) << opts.dump();
    } else {
      EXPECT_FALSE(opts.contains("smooth_l1_beta")) << opts.dump();
    }
  }
  // --speed-history 2: a critic that reads the ego's past speeds; the agent fills them from the
  // frames it has seen, eval from the samples'.
  CliRun sh = run_cli("train stage2 --data synthetic:36 --init " + dir + "/s2d/last.ckpt --out " + dir +
                      "/s2h --epochs 1 --batch 8 --mix base --speed-history 2");
  ASSERT_EQ(sh.code, 0) << sh.err;
  CliRun dh = run_cli("route run --suite smoke --route 0 --agent criticvla --seed 1 --set agent.model=" + dir +
                      "/s2h/last.ckpt --set agent.plan_every=4 --set sim.max_ticks=40 --json");
  EXPECT_EQ(dh.code, 0) << dh.err;
  CliRun dhk = run_cli("route run --suite smoke --route 0 --agent criticvla --seed 1 --set agent.model=" + dir +
                       "/s2h/last.ckpt --set agent.plan_every=4 --set sim.max_ticks=40 --set agent.standing_history=known");
  EXPECT_EQ(dhk.code, 0) << dhk.err;
  CliRun dhb = run_cli("route run --suite smoke --route 0 --agent criticvla --seed 1 --set agent.model=" + dir +
                       "/s2h/last.ckpt --set sim.max_ticks=40 --set agent.standing_history=sometimes");
  EXPECT_EQ(dhb.code, 2);
  EXPECT_NE(dhb.err.find("agent.standing_history: 'sometimes' is not one of dataset, known"), std::string::npos)
      << dhb.err;
  CliRun eh = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2h/last.ckpt --json");
  EXPECT_EQ(eh.code, 0) << eh.err;
  CliRun bad_hist = run_cli("train stage2 --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir +
                            "/s2x --speed-history 3");
  EXPECT_EQ(bad_hist.code, 2);
  EXPECT_EQ(bad_hist.err, "criticvla: --speed-history: expected 0 or 2, got 3\n");
  // --train-only: only the motion adaptor of a speed-history critic grown from the trained one.
  CliRun to = run_cli("train stage2 --data synthetic:36 --init " + dir + "/s2d/last.ckpt --out " + dir +
                      "/s2o --epochs 1 --batch 8 --mix base --speed-history 2 --train-only motion_adaptor");
  ASSERT_EQ(to.code, 0) << to.err;
  CliRun bad_only = run_cli("train stage2 --data synthetic:36 --init " + dir + "/s2d/last.ckpt --out " + dir +
                            "/s2x --speed-history 2 --train-only motion_adaptor,moton");
  EXPECT_EQ(bad_only.code, 1);
  EXPECT_EQ(bad_only.err.rfind("criticvla: --train-only 'moton': no critic parameter's name starts with it", 0), 0u)
      << bad_only.err;
  EXPECT_EQ(std::count(bad_only.err.begin(), bad_only.err.end(), '\n'), 1) << bad_only.err;
  // train polish: the Stage-2 checkpoint gets a polish adaptor fitted on its own critic steps; it
  // drives, evaluates (and agent.polish=off switches it off); bad input is refused in one line and
  // nothing is written over.
  CliRun po = run_cli("train polish --data synthetic:36 --init " + dir + "/s2d/last.ckpt --out " + dir +
                      "/pol --fit-samples 24 --val-samples 12 --epochs 2 --batch 8");
  ASSERT_EQ(po.code, 0) << po.err;
  EXPECT_NE(po.out.find("polish epoch 2/2"), std::string::npos) << po.out;
  {
    std::ifstream f(dir + "/pol/last.ckpt");
    std::string magic, header;
    std::getline(f, magic);
    std::getline(f, header);
    auto h = nlohmann::json::parse(header);
    EXPECT_EQ(h["config"]["polish_targets"], 4) << header.substr(0, 400);
    EXPECT_EQ(h["manifest"]["polish"]["fit_samples"], 24);
    EXPECT_EQ(h["manifest"]["polish"]["options"]["loss"], "mse");  // the default
    EXPECT_TRUE(h["metrics"].contains("polish_val"));
  }
  EXPECT_TRUE(fs::exists(dir + "/pol/polish_log.json"));
  for (const char* polish : {"on", "off"}) {
    CliRun dp = run_cli("route run --suite smoke --route 0 --agent criticvla --seed 1 --set agent.model=" + dir +
                        "/pol/last.ckpt --set agent.plan_every=4 --set sim.max_ticks=40 --set agent.polish=" + polish);
    EXPECT_EQ(dp.code, 0) << polish << ": " << dp.err;
  }
  CliRun ep = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/pol/last.ckpt --json --polish on");
  EXPECT_EQ(ep.code, 0) << ep.err;
  CliRun epr = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/pol/last.ckpt --json --polish route");
  EXPECT_EQ(epr.code, 0) << epr.err;
  auto jr = nlohmann::json::parse(ep.out), jrr = nlohmann::json::parse(epr.out);
  EXPECT_EQ(jr["waypoint_l2"]["all"]["refined"]["route_l2"], jrr["waypoint_l2"]["all"]["refined"]["route_l2"]);
  EXPECT_NE(jr["waypoint_l2"]["all"]["refined"]["speed_l2"], jrr["waypoint_l2"]["all"]["refined"]["speed_l2"]);
  CliRun epb = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/pol/last.ckpt --polish half");
  EXPECT_EQ(epb.code, 2);
  EXPECT_EQ(epb.err, "criticvla: --polish half: expected on, off, route or speed\n");
  CliRun again = run_cli("train polish --data synthetic:36 --init " + dir + "/s2d/last.ckpt --out " + dir + "/pol");
  EXPECT_EQ(again.code, 2);
  EXPECT_EQ(again.err, "criticvla: --out " + dir + "/pol: already holds a checkpoint (last.ckpt); choose another folder\n");
  CliRun twice = run_cli("train polish --data synthetic:36 --init " + dir + "/pol/last.ckpt --out " + dir + "/pol2");
  EXPECT_EQ(twice.code, 2);
  EXPECT_EQ(twice.err, "criticvla: --init " + dir + "/pol/last.ckpt: already has a polish adaptor (polish_targets 4)\n");
  CliRun s1p = run_cli("train polish --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir + "/pol3");
  EXPECT_EQ(s1p.code, 2);
  EXPECT_NE(s1p.err.find("a polish adaptor needs a Stage-2 checkpoint, this one is stage stage1"), std::string::npos)
      << s1p.err;
  EXPECT_EQ(run_cli("train polish --data synthetic:36 --init " + dir + "/s2d/last.ckpt --out " + dir +
                    "/pol3 --targets 5").code,
            2);
  CliRun bad_loss = run_cli("train polish --data synthetic:36 --init " + dir + "/s2d/last.ckpt --out " + dir +
                            "/pol3 --loss l1");
  EXPECT_EQ(bad_loss.code, 2);
  EXPECT_NE(bad_loss.err.find("--loss: l1 not in {mse,l2}"), std::string::npos) << bad_loss.err;
  EXPECT_FALSE(fs::exists(dir + "/pol3/last.ckpt"));
  CliRun bad_polish = run_cli("route run --suite smoke --route 0 --agent criticvla --set agent.model=" + dir +
                              "/pol/last.ckpt --set sim.max_ticks=20 --set agent.polish=maybe");
  EXPECT_EQ(bad_polish.code, 2);
  EXPECT_NE(bad_polish.err.find("agent.polish: 'maybe' is not one of on, off, route, speed"), std::string::npos) << bad_polish.err;
  CliRun bad_beta = run_cli("train stage2 --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir +
                            "/s2x --smooth-l1-beta 0");
  EXPECT_EQ(bad_beta.code, 2);
  EXPECT_NE(bad_beta.err.find("--smooth-l1-beta"), std::string::npos) << bad_beta.err;
  CliRun bad_reads = run_cli("train stage2 --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir +
                             "/s2x --refine-reads numbers");
  EXPECT_EQ(bad_reads.code, 2);
  EXPECT_EQ(bad_reads.err, "criticvla: --refine-reads: expected all or decisions, got 'numbers'\n");
  CliRun bad_rank = run_cli("train stage2 --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir +
                            "/s2x --vision-lora-rank 65");
  EXPECT_EQ(bad_rank.code, 2);
  EXPECT_NE(bad_rank.err.find("--vision-lora-rank"), std::string::npos) << bad_rank.err;
  EXPECT_EQ(std::count(bad_rank.err.begin(), bad_rank.err.end(), '\n'), 1) << bad_rank.err;
  CliRun implicit_reads = run_cli("train stage2 --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir +
                                  "/s2x --critic implicit --refine-reads decisions");
  EXPECT_EQ(implicit_reads.code, 2);
  EXPECT_EQ(implicit_reads.err, "criticvla: --refine-reads needs stage2 with the language critic\n");
  // The implicit critic: trained without language, run only implicitly (and the language critic
  // only with language).
  CliRun im = run_cli("train stage2 --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir +
                      "/s2i --epochs 1 --batch 8 --mix base --critic implicit");
  ASSERT_EQ(im.code, 0) << im.err;
  const std::string drive = "route run --suite smoke --route 0 --agent criticvla --seed 1 --set sim.max_ticks=20 ";
  EXPECT_EQ(run_cli(drive + "--set agent.model=" + dir + "/s2i/last.ckpt --set agent.mode=implicit").code, 0);
  CliRun wrong = run_cli(drive + "--set agent.model=" + dir + "/s2i/last.ckpt");
  EXPECT_EQ(wrong.code, 2);
  EXPECT_NE(wrong.err.find("has an implicit critic; run it with agent.mode=implicit"), std::string::npos) << wrong.err;
  CliRun wrong2 = run_cli(drive + "--set agent.model=" + dir + "/s2/last.ckpt --set agent.mode=implicit");
  EXPECT_EQ(wrong2.code, 2);
  EXPECT_NE(wrong2.err.find("has a language critic; run it with agent.mode=critic"), std::string::npos) << wrong2.err;
  CliRun bad_critic = run_cli("train stage2 --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir +
                              "/s2x --critic loud");
  EXPECT_EQ(bad_critic.code, 2);
  EXPECT_EQ(bad_critic.err, "criticvla: --critic: expected language or implicit, got 'loud'\n");
  CliRun e = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2/last.ckpt");
  ASSERT_EQ(e.code, 0) << e.err;
  for (const char* s : {"waypoint L2", "gt ", "mgs ", "epas ", "precision", "well-formed critiques"})
    EXPECT_NE(e.out.find(s), std::string::npos) << s << "\n" << e.out;
  // An implicit checkpoint is evaluated implicitly: refinement numbers, no critique section; the
  // risk gate, which reads a critique, is refused for it.
  CliRun ei = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2i/last.ckpt");
  ASSERT_EQ(ei.code, 0) << ei.err;
  EXPECT_NE(ei.out.find("refined route"), std::string::npos) << ei.out;
  EXPECT_NE(ei.out.find("critique: n/a (an implicit critic"), std::string::npos) << ei.out;
  EXPECT_EQ(ei.out.find("precision"), std::string::npos) << ei.out;
  CliRun eig = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2i/last.ckpt --gate risk");
  EXPECT_EQ(eig.code, 2);
  EXPECT_NE(eig.err.find("has an implicit critic, which writes no critique"), std::string::npos) << eig.err;
  // --speed-merge slower changes no route error; a bad value: exit 2, one line.
  CliRun es = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2/last.ckpt --json --speed-merge slower");
  CliRun er = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2/last.ckpt --json");
  ASSERT_EQ(es.code, 0) << es.err;
  ASSERT_EQ(er.code, 0) << er.err;
  {
    auto js = nlohmann::json::parse(es.out)["waypoint_l2"]["all"], jr = nlohmann::json::parse(er.out)["waypoint_l2"]["all"];
    EXPECT_EQ(js["stage1"], jr["stage1"]);
    EXPECT_EQ(js["refined"]["route_l2"], jr["refined"]["route_l2"]);  // the refined route either way
  }
  // --dump writes one line per sample whose plans give back the report's means.
  CliRun ed = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2/last.ckpt --json --dump " + dir +
                      "/dump.jsonl");
  ASSERT_EQ(ed.code, 0) << ed.err;
  {
    auto rep = nlohmann::json::parse(ed.out);
    EXPECT_EQ(rep["waypoint_l2"], nlohmann::json::parse(er.out)["waypoint_l2"]);
    std::ifstream in(dir + "/dump.jsonl");
    std::string line;
    int64_t n = 0;
    double refined = 0, stage1 = 0;
    auto l2 = [](const nlohmann::json& a, const nlohmann::json& b) {
      double s = 0;
      for (size_t p = 0; p < a.size(); ++p) s += std::hypot(a[p][0].get<double>() - b[p][0].get<double>(),
                                                            a[p][1].get<double>() - b[p][1].get<double>());
      return s / static_cast<double>(a.size());
    };
    while (std::getline(in, line)) {
      auto j = nlohmann::json::parse(line);
      for (const char* k : {"index", "route_key", "kind", "expert", "stage1", "input", "refined", "oracle", "critique",
                            "annotator_critique"})
        EXPECT_TRUE(j.contains(k)) << k << ": " << line;
      refined += l2(j["refined"]["route"], j["expert"]["route"]);
      stage1 += l2(j["stage1"]["speed"], j["expert"]["speed"]);
      ++n;
    }
    EXPECT_EQ(n, rep["samples"].get<int64_t>());
    EXPECT_NEAR(refined / n, rep["waypoint_l2"]["all"]["refined"]["route_l2"].get<double>(), 1e-5);
    EXPECT_NEAR(stage1 / n, rep["waypoint_l2"]["all"]["stage1"]["speed_l2"].get<double>(), 1e-5);
    EXPECT_FALSE(std::filesystem::exists(dir + "/dump.jsonl.tmp"));
  }
  CliRun edbad = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2/last.ckpt --dump " + dir +
                         "/no/such/dir/d.jsonl");
  EXPECT_EQ(edbad.code, 2);
  EXPECT_EQ(edbad.err, "criticvla: --dump " + dir + "/no/such/dir/d.jsonl: cannot write " + dir +
                           "/no/such/dir/d.jsonl.tmp\n");
  // --route-merge flagged: every sample whose critique flags no direction risk keeps its input route;
  // the speed points are the plain refinement's.
  CliRun erm = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2/last.ckpt --route-merge flagged --dump " +
                       dir + "/dump_rm.jsonl");
  ASSERT_EQ(erm.code, 0) << erm.err;
  {
    std::ifstream plain_in(dir + "/dump.jsonl"), merged_in(dir + "/dump_rm.jsonl");
    std::string pl, ml;
    int kept = 0, moved = 0;
    while (std::getline(merged_in, ml)) {
      ASSERT_TRUE(std::getline(plain_in, pl));
      auto p = nlohmann::json::parse(pl), m = nlohmann::json::parse(ml);
      ASSERT_EQ(p["critique"], m["critique"]);
      EXPECT_EQ(p["refined"]["speed"], m["refined"]["speed"]);
      const bool flagged = m["critique"].get<std::string>().find("direction=True") != std::string::npos;
      const auto& want = flagged ? p["refined"]["route"] : m["input"]["route"];
      for (size_t i = 0; i < want.size(); ++i)
        for (size_t c = 0; c < 2; ++c)
          EXPECT_NEAR(m["refined"]["route"][i][c].get<double>(), want[i][c].get<double>(), 1e-5) << ml;
      (flagged ? moved : kept) += 1;
    }
    EXPECT_GT(kept, 0);
  }
  CliRun erb = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2/last.ckpt --route-merge sideways");
  EXPECT_EQ(erb.code, 2);
  EXPECT_EQ(erb.err, "criticvla: --route-merge sideways: expected refined, flagged or input\n");
  CliRun drm = run_cli(drive + "--set agent.model=" + dir + "/s2/last.ckpt --set agent.route_merge=sideways");
  EXPECT_EQ(drm.code, 2);
  EXPECT_NE(drm.err.find("agent.route_merge: 'sideways' is not one of refined, flagged, input"), std::string::npos) << drm.err;
  CliRun esb = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/s2/last.ckpt --speed-merge fastest");
  EXPECT_EQ(esb.code, 2);
  EXPECT_EQ(esb.err, "criticvla: --speed-merge fastest: expected refined, slower or input\n");
  CliRun dsm = run_cli(drive + "--set agent.model=" + dir + "/s2/last.ckpt --set agent.speed_merge=fastest");
  EXPECT_EQ(dsm.code, 2);
  EXPECT_NE(dsm.err.find("agent.speed_merge: 'fastest' is not one of refined, slower, input"), std::string::npos) << dsm.err;
  EXPECT_EQ(run_cli(drive + "--set agent.model=" + dir + "/s2/last.ckpt --set agent.speed_merge=slower").code, 0);
  CliRun ej = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/last.ckpt --json");
  ASSERT_EQ(ej.code, 0) << ej.err;
  auto j = nlohmann::json::parse(ej.out);
  EXPECT_EQ(j["stage"], "stage1");
  EXPECT_TRUE(j["waypoint_l2"]["mgs"].contains("stage1"));
  // --route-keys keeps the samples of the matching routes only; a bad pattern or no match: exit 2.
  CliRun ek = run_cli("eval open-loop --split all --data synthetic:36 --model " + dir + "/last.ckpt --json");
  CliRun ekf = run_cli("eval open-loop --split all --data synthetic:36 --model " + dir +
                       "/last.ckpt --json --route-keys '/[01]$'");
  ASSERT_EQ(ek.code, 0) << ek.err;
  ASSERT_EQ(ekf.code, 0) << ekf.err;
  auto jk = nlohmann::json::parse(ek.out), jkf = nlohmann::json::parse(ekf.out);
  EXPECT_GT(jkf["samples"].get<int64_t>(), 0);
  EXPECT_LT(jkf["samples"].get<int64_t>(), jk["samples"].get<int64_t>());
  EXPECT_LT(jkf["routes"].get<int64_t>(), jk["routes"].get<int64_t>());
  CliRun kbad = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/last.ckpt --route-keys '('");
  EXPECT_EQ(kbad.code, 2);
  EXPECT_EQ(kbad.err.rfind("criticvla: --route-keys '(': not a regular expression", 0), 0u) << kbad.err;
  EXPECT_EQ(std::count(kbad.err.begin(), kbad.err.end(), '\n'), 1) << kbad.err;
  CliRun knone = run_cli("eval open-loop --data synthetic:36 --model " + dir + "/last.ckpt --route-keys nomatch");
  EXPECT_EQ(knone.code, 2);
  EXPECT_EQ(knone.err, "criticvla: --route-keys 'nomatch': no val sample's route key matches\n");
  // Bad flags: exit 2 and one line.
  CliRun bad = run_cli("train stage2 --data synthetic:36 --init " + dir + "/last.ckpt --out " + dir + "/s3 --mix half");
  EXPECT_EQ(bad.code, 2);
  EXPECT_EQ(bad.err, "criticvla: --mix: expected base or full, got 'half'\n");
  CliRun nodata = run_cli("train stage1 --data /nonexistent.h5 --out " + dir + "/x");
  EXPECT_EQ(nodata.code, 2);
  EXPECT_EQ(nodata.err, "criticvla: --data /nonexistent.h5: no such file\n");
  for (const char* f : {"2/2", "0/1", "-1/3", "1/2x", "half"}) {
    CliRun fold = run_cli("train stage1 --data synthetic:36 --out " + dir + "/f --fold " + f);
    EXPECT_EQ(fold.code, 2) << f;
    EXPECT_EQ(fold.err, std::string("criticvla: --fold ") + f + ": expected K/N with N >= 2 and 0 <= K < N\n");
  }
  CliRun synth_fold = run_cli("train stage1 --data synthetic:36 --out " + dir + "/f --fold 0/2");
  EXPECT_EQ(synth_fold.code, 2);
  EXPECT_EQ(synth_fold.err, "criticvla: --fold: needs a dataset file as --data (synthetic:36 is not one)\n");
  fs::remove_all(dir);
}
