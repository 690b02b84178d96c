// Campaign integration tests with real processes: `criticvla campaign run` (the coordinator)
// and its `criticvla worker` processes, through the real SQLite store. No wall-clock speed is
// asserted; waits are generous upper bounds.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <optional>
#include <random>
#include <set>
#include <sstream>

#include "protocol/protocol.h"
#include "protocol/zmq_skin.h"
#include "results/store.h"
#include "worker/job_exec.h"
#include "worker/worker_client.h"
#include "tests/coordinator/proc_util.h"
#include "tests/protocol/faulty_link.h"

namespace cvla {
namespace {

using testing::bound_endpoint;
using testing::children_of;
using testing::Proc;
using testing::read_campaign;
using testing::stable;
using testing::temp_dir;
using testing::write_text;

const std::string kBin = CVLA_BINARY;
const std::string kSrc = CVLA_SOURCE_DIR;

std::vector<std::string> run_args(const std::string& spec, const std::string& db, std::vector<std::string> extra) {
  std::vector<std::string> a = {kBin, "campaign", "run", spec, "--db", db};
  a.insert(a.end(), extra.begin(), extra.end());
  return a;
}

// Every planned job of the campaign has exactly one stored result.
void expect_exactly_once(const testing::StoredCampaign& c, int planned) {
  ASSERT_TRUE(c.found);
  EXPECT_EQ(c.planned, planned);
  EXPECT_EQ(c.done, planned);
  EXPECT_EQ(static_cast<int>(c.results.size()), planned);
  for (const auto& [key, recs] : c.results) EXPECT_EQ(recs.size(), 1u) << key;
}

// The same jobs give the same records apart from wall-clock fields and the attempt number.
void expect_same_records(const testing::StoredCampaign& a, const testing::StoredCampaign& b) {
  ASSERT_EQ(a.results.size(), b.results.size());
  for (const auto& [key, recs] : a.results) {
    auto it = b.results.find(key);
    ASSERT_NE(it, b.results.end()) << key;
    ASSERT_FALSE(recs.empty());
    ASSERT_FALSE(it->second.empty());
    EXPECT_EQ(stable(recs[0]), stable(it->second[0])) << key;
  }
}

// Smoke routes x seeds; retries high so that deliberate kills never exhaust them.
std::string determinism_spec(const std::string& dir, const std::string& name, const std::string& routes_line,
                             const std::string& seeds) {
  std::string path = dir + "/" + name + ".toml";
  write_text(path, "name = \"" + name + "\"\nsuite = \"smoke\"\n" + routes_line + "seeds = " + seeds +
                       "\nagent = \"cruise\"\nretries = 10\njob_timeout_s = 300\nheartbeat_s = 0.5\n");
  return path;
}

TEST(Campaign, QuickCampaignOnTwoWorkersStoresEveryJobOnceAndPrintsTheSummary) {
  std::string dir = temp_dir("quick");
  std::string db = dir + "/quick.db";
  Proc c(run_args(kSrc + "/campaigns/smoke_quick.toml", db, {"--workers", "2"}), dir + "/out.txt");
  ASSERT_EQ(c.wait(300), 0) << c.output();
  std::string out = c.output();
  EXPECT_NE(out.find("campaign smoke_quick: 1 variant x 1 seed = 1 runs, 5 jobs (0 already done)"), std::string::npos) << out;
  EXPECT_NE(out.find("[5/5]"), std::string::npos) << out;
  EXPECT_NE(out.find("DS mean ± std"), std::string::npos) << out;
  EXPECT_NE(out.find("SR mean ± std"), std::string::npos) << out;
  EXPECT_NE(out.find("  default "), std::string::npos) << out;
  EXPECT_NE(out.find("results: " + db), std::string::npos) << out;
  auto s = read_campaign(db, "smoke_quick");
  expect_exactly_once(s, 5);
  EXPECT_TRUE(s.finished);
  for (const auto& [k, recs] : s.results) EXPECT_EQ(recs[0]["criticvla"]["agent"], "cruise");
  {  // every stored route has its keyframe log for the report's drill-down
    auto st = Store::open(db, Store::Mode::ReadOnly);
    ASSERT_TRUE(st) << st.message();
    auto c = (*st)->find_campaign("smoke_quick");
    ASSERT_TRUE(c && c->has_value());
    auto runs = (*st)->runs((*c)->id);
    ASSERT_TRUE(runs && runs->size() == 1u);
    for (int route : {0, 2, 4, 8, 10}) {
      auto f = (*st)->frames((*runs)[0].id, route);
      ASSERT_TRUE(f && f->has_value()) << route;
      EXPECT_EQ((*f)->frames["version"], 1) << route;
      EXPECT_FALSE((*f)->frames["keyframes"].empty()) << route;
    }
  }

  // The same campaign again without --resume is refused; with --resume there is nothing to do.
  Proc again(run_args(kSrc + "/campaigns/smoke_quick.toml", db, {"--workers", "1"}), dir + "/again.txt");
  EXPECT_EQ(again.wait(60), 2) << again.output();
  EXPECT_NE(again.output().find("already in"), std::string::npos) << again.output();
  Proc resume(run_args(kSrc + "/campaigns/smoke_quick.toml", db, {"--workers", "1", "--resume"}), dir + "/resume.txt");
  EXPECT_EQ(resume.wait(60), 0) << resume.output();
  EXPECT_NE(resume.output().find("5 jobs (5 already done)"), std::string::npos) << resume.output();
  expect_exactly_once(read_campaign(db, "smoke_quick"), 5);
}

TEST(Campaign, BadSpecIsRefusedWithOneLineNamingFileAndKey) {
  std::string dir = temp_dir("badspec");
  std::string spec = dir + "/bad.toml";
  write_text(spec, "name = \"bad\"\nsuite = \"smoke\"\nseeds = [0]\nagent = \"cruise\"\n[sweep]\nspeed = []\n");
  Proc c(run_args(spec, dir + "/x.db", {"--workers", "1"}), dir + "/out.txt");
  EXPECT_EQ(c.wait(30), 2);
  EXPECT_EQ(c.output(), "criticvla: " + spec + ":6: sweep.speed: empty list (a sweep axis needs at least one value)\n");
}

// `extra`: more `campaign run` options (--prefetch: workers holding several jobs when one crashes).
void crashing_worker_campaign(const std::string& tag, std::vector<std::string> extra) {
  std::string dir = temp_dir(tag);
  std::string spec = dir + "/crash.toml", db = dir + "/crash.db";
  // Variant "crashy": route 2 aborts the worker on every attempt. Variant "flaky": route 4 aborts
  // on its first attempt only, then succeeds. Everything else runs normally.
  write_text(spec,
             "name = \"crash\"\nsuite = \"smoke\"\nroutes = [0, 2, 4]\nseeds = [0]\nagent = \"cruise\"\nretries = 3\n"
             "[[variant]]\nname = \"crashy\"\nsettings = { \"sim.crash_worker\" = 1, \"sim.crash_worker_route\" = 2 }\n"
             "[[variant]]\nname = \"flaky\"\n"
             "settings = { \"sim.crash_worker\" = 1, \"sim.crash_worker_route\" = 4, \"sim.crash_worker_attempts\" = 1 }\n");
  extra.insert(extra.begin(), {"--workers", "2"});
  Proc c(run_args(spec, db, extra), dir + "/out.txt");
  ASSERT_EQ(c.wait(300), 0) << c.output();
  std::string out = c.output();
  EXPECT_NE(out.find("re-queued (attempt 2 of 3)"), std::string::npos) << out;
  EXPECT_NE(out.find("failed 3 times"), std::string::npos) << out;
  auto s = read_campaign(db, "crash");
  expect_exactly_once(s, 6);
  const auto& crashed = s.results["crashy|0|2"][0];
  EXPECT_EQ(crashed["status"], "Failed - Simulation crashed");
  EXPECT_EQ(crashed["scores"]["score_route"], 0.0);
  EXPECT_EQ(crashed["scores"]["score_composed"], 0.0);
  EXPECT_EQ(crashed["num_infractions"], 0);
  ASSERT_EQ(crashed["infractions"].size(), 12u);
  for (const auto& [k, v] : crashed["infractions"].items()) EXPECT_TRUE(v.empty()) << k;
  EXPECT_EQ(crashed["criticvla"]["attempt"], 3);
  // The flaky route recovered on its second attempt with a real record.
  const auto& flaky = s.results["flaky|0|4"][0];
  EXPECT_NE(flaky["status"], "Failed - Simulation crashed");
  EXPECT_EQ(flaky["criticvla"]["attempt"], 2);
  for (const char* k : {"crashy|0|0", "crashy|0|4", "flaky|0|0", "flaky|0|2"})
    EXPECT_NE(s.results[k][0]["status"], "Failed - Simulation crashed") << k;
  // The aborts happened in worker processes (their log), not in the coordinator.
  EXPECT_NE(testing::read_text(db + ".workers.log").find("fault hook sim.crash_worker"), std::string::npos);
}

TEST(Campaign, CrashingWorkerIsReplacedAndItsJobStoredAsSimulationCrashedAfterRetries) {
  crashing_worker_campaign("crash", {});
}

// Each worker holds three jobs, so a crash loses queued jobs too: they are re-queued without an
// attempt counted, and the crashing job, run alone from then on, is charged exactly: the same
// stored outcome as one job at a time (retries, "Failed - Simulation crashed", attempt numbers).
TEST(Campaign, CrashingWorkerHoldingQueuedJobsGivesTheSameOutcome) {
  crashing_worker_campaign("crashpf", {"--prefetch", "3"});
}

TEST(Campaign, WorkersKilledAtRandomMomentsChangeNothing) {
  std::string dir = temp_dir("wkill");
  std::string spec_a = determinism_spec(dir, "det", "routes = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]\n", "[0]");
  // Undisturbed reference.
  Proc ref(run_args(spec_a, dir + "/ref.db", {"--workers", "2"}), dir + "/ref.txt");
  ASSERT_EQ(ref.wait(300), 0) << ref.output();
  // The same campaign, killing a worker (SIGKILL) at three moments while it runs.
  Proc c(run_args(spec_a, dir + "/kill.db", {"--workers", "2"}), dir + "/kill.txt");
  std::mt19937 rng(7);
  int kills = 0;
  for (int k = 1; k <= 3; ++k) {
    if (!c.wait_for("] default seed", 120, 2 * k)) break;  // after the 2nd, 4th, 6th result
    std::this_thread::sleep_for(std::chrono::milliseconds(rng() % 150));
    auto kids = children_of(c.pid());
    if (kids.empty()) continue;
    ::kill(kids[rng() % kids.size()], SIGKILL);
    ++kills;
  }
  ASSERT_EQ(c.wait(300), 0) << c.output();
  EXPECT_GE(kills, 1) << c.output();
  EXPECT_NE(c.output().find("lost: process"), std::string::npos) << c.output();
  auto a = read_campaign(dir + "/ref.db", "det"), b = read_campaign(dir + "/kill.db", "det");
  expect_exactly_once(a, 12);
  expect_exactly_once(b, 12);
  expect_same_records(a, b);
}

// Workers that hold several jobs (--prefetch 4: one running, up to three queued) killed with
// SIGKILL: every job they held is re-queued, none is lost, none is stored twice, and the records
// are those of an undisturbed run.
TEST(Campaign, WorkersKilledHoldingQueuedJobsLoseNoneAndDuplicateNone) {
  std::string dir = temp_dir("qkill");
  std::string spec = determinism_spec(dir, "det", "routes = [0, 1, 2, 3, 4, 5, 6, 7]\n", "[0]");
  Proc ref(run_args(spec, dir + "/ref.db", {"--workers", "2"}), dir + "/ref.txt");
  ASSERT_EQ(ref.wait(300), 0) << ref.output();
  Proc c(run_args(spec, dir + "/kill.db", {"--workers", "2", "--prefetch", "4"}), dir + "/kill.txt");
  std::mt19937 rng(11);
  int kills = 0;
  // At the 1st result the worker that sent it still holds three or four of the eight jobs: kill
  // every worker then, and one at random after the 3rd result.
  for (int after : {1, 3}) {
    if (!c.wait_for("] default seed", 120, after)) break;
    auto kids = children_of(c.pid());
    if (kids.empty()) continue;
    if (after == 1)
      for (pid_t k : kids) ::kill(k, SIGKILL);
    else
      ::kill(kids[rng() % kids.size()], SIGKILL);
    ++kills;
  }
  ASSERT_EQ(c.wait(300), 0) << c.output();
  EXPECT_GE(kills, 1) << c.output();
  std::string out = c.output();
  EXPECT_NE(out.find("lost: process"), std::string::npos) << out;
  EXPECT_NE(out.find("queued behind the running one): all re-queued"), std::string::npos) << out;
  auto a = read_campaign(dir + "/ref.db", "det"), b = read_campaign(dir + "/kill.db", "det");
  expect_exactly_once(a, 8);
  expect_exactly_once(b, 8);
  expect_same_records(a, b);
}

// One worker holds all six jobs of 0.8 s each (sim.sleep_s) under a 2 s limit: the last waits
// about 4 s in the worker's queue, yet nothing times out, because a job's limit starts when it
// starts running.
TEST(Campaign, QueuedJobsTimeLimitStartsWhenItStartsRunning) {
  std::string dir = temp_dir("qtime");
  std::string spec = dir + "/q.toml", db = dir + "/q.db";
  write_text(spec, "name = \"q\"\nsuite = \"smoke\"\nroutes = [0, 1, 2, 3, 4, 5]\nseeds = [0]\nagent = \"cruise\"\n"
                   "kind = \"noop\"\nretries = 1\njob_timeout_s = 2\nheartbeat_s = 0.25\n"
                   "[settings]\n\"sim.sleep_s\" = 0.8\n");
  Proc c(run_args(spec, db, {"--workers", "1", "--prefetch", "6"}), dir + "/out.txt");
  ASSERT_EQ(c.wait(300), 0) << c.output();
  std::string out = c.output();
  EXPECT_NE(out.find("worker local-0 joined"), std::string::npos) << out;
  EXPECT_NE(out.find(", 32 slots)"), std::string::npos) << out;
  EXPECT_NE(out.find("; 0 retries;"), std::string::npos) << out;
  EXPECT_EQ(out.find("timed out"), std::string::npos) << out;
  EXPECT_EQ(out.find("limit"), std::string::npos) << out;
  // The worker held the jobs at once: later ones started with others queued behind them.
  std::string log = testing::read_text(db + ".workers.log");
  EXPECT_NE(log.find("queued behind it"), std::string::npos) << log;
  EXPECT_EQ(log.find("past its"), std::string::npos) << log;
  auto s = read_campaign(db, "q");
  expect_exactly_once(s, 6);
  for (const auto& [k, recs] : s.results) EXPECT_EQ(recs[0]["status"], "Perfect") << k;
}

TEST(Campaign, CoordinatorKilledMidCampaignResumesWithEachJobOnce) {
  std::string dir = temp_dir("ckill");
  // The whole smoke suite for two seeds (52 jobs); the killed run has one worker, so the kill
  // lands mid-campaign whatever the machine's speed.
  std::string spec = determinism_spec(dir, "det", "", "[0, 1]");
  const int jobs = 52;
  Proc ref(run_args(spec, dir + "/ref.db", {"--workers", "2"}), dir + "/ref.txt");
  ASSERT_EQ(ref.wait(300), 0) << ref.output();

  std::string db = dir + "/kill.db";
  Proc c(run_args(spec, db, {"--workers", "1"}), dir + "/kill.txt");
  ASSERT_TRUE(c.wait_for("] default seed", 120, 3)) << c.output();
  c.kill(SIGKILL);
  c.wait(30);
  auto mid = read_campaign(db, "det");
  ASSERT_TRUE(mid.found);
  EXPECT_FALSE(mid.finished);
  EXPECT_GE(mid.done, 3);
  for (const auto& [key, recs] : mid.results) EXPECT_EQ(recs.size(), 1u) << key;
  ASSERT_LT(mid.done, jobs) << "the campaign finished before the kill; nothing to resume";

  Proc r(run_args(spec, db, {"--workers", "2", "--resume"}), dir + "/resume.txt");
  ASSERT_EQ(r.wait(300), 0) << r.output();
  EXPECT_NE(r.output().find(std::to_string(mid.done) + " already done"), std::string::npos) << r.output();
  auto fin = read_campaign(db, "det");
  expect_exactly_once(fin, jobs);
  EXPECT_TRUE(fin.finished);
  expect_same_records(read_campaign(dir + "/ref.db", "det"), fin);
}

TEST(Campaign, SecondCoordinatorOnTheSameDatabaseIsRefused) {
  std::string dir = temp_dir("second");
  std::string db = dir + "/s.db";
  // The first waits for remote workers that never come.
  Proc first(run_args(kSrc + "/campaigns/smoke_quick.toml", db, {"--workers", "0", "--bind", "tcp://127.0.0.1:*"}),
             dir + "/first.txt");
  ASSERT_TRUE(first.wait_for("listening on", 60)) << first.output();
  Proc second(run_args(kSrc + "/campaigns/smoke_quick.toml", db, {"--workers", "1", "--resume"}), dir + "/second.txt");
  EXPECT_EQ(second.wait(60), 1) << second.output();
  EXPECT_EQ(second.output(), "criticvla: --db " + db + ": another coordinator is using this database (lock " + db +
                                 ".lock is held)\n");
  EXPECT_TRUE(first.running());
  // Ctrl-C stops the first cleanly: nothing stored, exit 130, and the database is free again.
  first.kill(SIGINT);
  EXPECT_EQ(first.wait(60), 130) << first.output();
  EXPECT_NE(first.output().find("interrupted: 0 of 5 jobs stored"), std::string::npos) << first.output();
  Proc third(run_args(kSrc + "/campaigns/smoke_quick.toml", db, {"--workers", "1", "--resume"}), dir + "/third.txt");
  EXPECT_EQ(third.wait(300), 0) << third.output();
  expect_exactly_once(read_campaign(db, "smoke_quick"), 5);
}

TEST(Campaign, ProgressBarRedrawsOneLineWithCountsAndRunningScores) {
  std::string dir = temp_dir("bar");
  std::string db = dir + "/bar.db";
  Proc c(run_args(kSrc + "/campaigns/smoke_quick.toml", db, {"--workers", "1", "--progress", "bar"}), dir + "/out.txt");
  ASSERT_EQ(c.wait(300), 0) << c.output();
  std::string out = c.output();
  EXPECT_NE(out.find("\r\033[K[------------------------] 0/5 done · 0 failed"), std::string::npos) << out;
  EXPECT_NE(out.find("\r\033[K[########################] 5/5 done · 0 failed · "), std::string::npos) << out;
  EXPECT_NE(out.find(" · SR "), std::string::npos) << out;
  EXPECT_EQ(out.find("[1/5]"), std::string::npos) << "no line per job in bar mode";
  EXPECT_NE(out.find("worker local-0 joined"), std::string::npos) << "event lines still print";
  expect_exactly_once(read_campaign(db, "smoke_quick"), 5);
  Proc bad(run_args(kSrc + "/campaigns/smoke_quick.toml", dir + "/b.db", {"--progress", "fancy"}), dir + "/bad.txt");
  EXPECT_EQ(bad.wait(60), 2) << bad.output();
  EXPECT_NE(bad.output().find("--progress"), std::string::npos) << bad.output();
}

TEST(Campaign, NoopJobsGoThroughTheSameMachinery) {
  std::string dir = temp_dir("noop");
  std::string spec = dir + "/noop.toml", db = dir + "/noop.db";
  write_text(spec, "name = \"noop\"\nsuite = \"smoke\"\nseeds = 20\nagent = \"cruise\"\nkind = \"noop\"\n");
  Proc c(run_args(spec, db, {"--workers", "2", "--sync", "normal"}), dir + "/out.txt");
  ASSERT_EQ(c.wait(300), 0) << c.output();
  auto s = read_campaign(db, "noop");
  expect_exactly_once(s, 26 * 20);
  for (const auto& [k, recs] : s.results) EXPECT_EQ(recs[0]["status"], "Perfect") << k;
  Proc bad(run_args(spec, dir + "/b.db", {"--sync", "sometimes"}), dir + "/bad.txt");
  EXPECT_EQ(bad.wait(60), 2) << bad.output();
  EXPECT_NE(bad.output().find("--sync"), std::string::npos) << bad.output();
}

// The worker runs in this process over a faulty Link that sends every result twice.
TEST(Campaign, DuplicateResultFromAWorkerIsStoredOnce) {
  std::string dir = temp_dir("dup");
  std::string spec = dir + "/dup.toml", db = dir + "/dup.db";
  write_text(spec, "name = \"dup\"\nsuite = \"smoke\"\nroutes = [0, 2]\nseeds = [0]\nagent = \"cruise\"\n");
  Proc c(run_args(spec, db, {"--workers", "0", "--bind", "tcp://127.0.0.1:*"}), dir + "/out.txt");
  ASSERT_TRUE(c.wait_for("listening on tcp://127.0.0.1:", 60)) << c.output();
  WorkerOptions wo;
  wo.connect = bound_endpoint(c.output());
  wo.name = "doubling";
  wo.slots = 1;  // the stop finds it idle, so it returns instead of ending the process
  std::ostringstream log;
  wo.log = &log;
  auto link = connect_worker(wo);
  ASSERT_TRUE(link) << link.message();
  testing::FaultyLink faulty(**link);
  faulty.duplicate(proto::Type::Result);
  std::string error;
  EXPECT_EQ(serve_worker(faulty, wo, [](const proto::Job& j) { return execute_job(j); }, &error), 0) << error << log.str();
  EXPECT_EQ(faulty.duplicated(), 2) << log.str();
  ASSERT_EQ(c.wait(300), 0) << c.output();
  EXPECT_NE(c.output().find("duplicate result for job"), std::string::npos) << c.output();
  expect_exactly_once(read_campaign(db, "dup"), 2);
}

TEST(Campaign, JobPastItsTimeLimitIsRetriedThenStoredAsCrashed) {
  std::string dir = temp_dir("hang");
  std::string spec = dir + "/hang.toml", db = dir + "/hang.db";
  write_text(spec, "name = \"hang\"\nsuite = \"smoke\"\nroutes = [0, 2]\nseeds = [0]\nagent = \"cruise\"\n"
                   "retries = 2\njob_timeout_s = 10\nheartbeat_s = 0.5\n"
                   "[[variant]]\nname = \"ok\"\n[[variant]]\nname = \"hangs\"\nsettings = { \"sim.hang_worker\" = 1 }\n");
  Proc c(run_args(spec, db, {"--workers", "2"}), dir + "/out.txt");
  ASSERT_EQ(c.wait(300), 0) << c.output();
  auto s = read_campaign(db, "hang");
  expect_exactly_once(s, 4);
  EXPECT_EQ(s.results["hangs|0|0"][0]["status"], "Failed - Simulation crashed");
  EXPECT_EQ(s.results["hangs|0|2"][0]["status"], "Failed - Simulation crashed");
  EXPECT_NE(s.results["ok|0|0"][0]["status"], "Failed - Simulation crashed");
  EXPECT_NE(c.output().find("limit"), std::string::npos) << c.output();
}

TEST(Campaign, RemoteStyleWorkerOverTcpLoopback) {
  std::string dir = temp_dir("tcp");
  std::string db = dir + "/tcp.db";
  Proc c(run_args(kSrc + "/campaigns/smoke_quick.toml", db, {"--workers", "0", "--bind", "tcp://127.0.0.1:*"}),
         dir + "/coord.txt");
  ASSERT_TRUE(c.wait_for("listening on tcp://127.0.0.1:", 60)) << c.output();
  std::string ep = bound_endpoint(c.output());
  ASSERT_FALSE(ep.empty());
  Proc w({kBin, "worker", "--connect", ep, "--name", "remote-1"}, dir + "/worker.txt");
  ASSERT_EQ(c.wait(300), 0) << c.output();
  EXPECT_EQ(w.wait(30), 0) << w.output();  // the coordinator's stop message ends it
  EXPECT_NE(c.output().find("worker remote-1 joined"), std::string::npos) << c.output();
  EXPECT_NE(w.output().find("stop: campaign finished"), std::string::npos) << w.output();
  expect_exactly_once(read_campaign(db, "smoke_quick"), 5);
}

TEST(Campaign, RemoteWorkerCarriesOnAcrossACoordinatorRestart) {
  std::string dir = temp_dir("rrestart");
  std::string spec = determinism_spec(dir, "det", "", "[0]"), db = dir + "/r.db";
  Proc c1(run_args(spec, db, {"--workers", "0", "--bind", "tcp://127.0.0.1:*"}), dir + "/c1.txt");
  ASSERT_TRUE(c1.wait_for("listening on tcp://127.0.0.1:", 60)) << c1.output();
  std::string ep = bound_endpoint(c1.output());
  Proc w({kBin, "worker", "--connect", ep, "--name", "remote-1"}, dir + "/worker.txt");
  ASSERT_TRUE(c1.wait_for("] default seed", 120, 3)) << c1.output();
  c1.kill(SIGKILL);
  c1.wait(30);
  int before = read_campaign(db, "det").done;
  ASSERT_LT(before, 26);
  EXPECT_TRUE(w.running());  // the worker outlives the coordinator
  // The resumed coordinator listens on the same endpoint; the worker reconnects and carries on.
  Proc c2(run_args(spec, db, {"--workers", "0", "--bind", ep, "--resume"}), dir + "/c2.txt");
  ASSERT_EQ(c2.wait(300), 0) << c2.output() << w.output();
  EXPECT_EQ(w.wait(30), 0) << w.output();
  EXPECT_NE(c2.output().find(std::to_string(before) + " already done"), std::string::npos) << c2.output();
  auto fin = read_campaign(db, "det");
  expect_exactly_once(fin, 26);
  EXPECT_TRUE(fin.finished);
}

TEST(Campaign, CurveAdmitsAnAllowedWorkerAndRefusesAnUnknownKey) {
  std::string dir = temp_dir("curve");
  std::string keys = dir + "/keys", allowed = dir + "/allowed", db = dir + "/curve.db";
  Proc k({kBin, "keys", "--out", keys, "--name", "coordinator", "--name", "worker", "--name", "intruder"},
         dir + "/keys.txt");
  ASSERT_EQ(k.wait(30), 0) << k.output();
  struct stat st {};
  ASSERT_EQ(stat((keys + "/worker.secret").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  ASSERT_EQ(stat((keys + "/worker.pub").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0644u);
  std::filesystem::create_directories(allowed);
  std::filesystem::copy_file(keys + "/worker.pub", allowed + "/worker.pub");
  // A second `keys` run does not overwrite existing keys.
  Proc k2({kBin, "keys", "--out", keys, "--name", "worker"}, dir + "/keys2.txt");
  EXPECT_EQ(k2.wait(30), 2);

  Proc c(run_args(kSrc + "/campaigns/smoke_quick.toml", db,
                  {"--workers", "0", "--bind", "tcp://127.0.0.1:*", "--curve-secret", keys + "/coordinator.secret",
                   "--curve-allowed", allowed}),
         dir + "/coord.txt");
  ASSERT_TRUE(c.wait_for("listening on tcp://127.0.0.1:", 60)) << c.output();
  std::string ep = bound_endpoint(c.output());
  // The intruder's key is not in the allowed folder: the handshake is refused, it exits 3.
  Proc bad({kBin, "worker", "--connect", ep, "--name", "intruder", "--curve-secret", keys + "/intruder.secret",
            "--curve-server", keys + "/coordinator.pub"},
           dir + "/intruder.txt");
  EXPECT_EQ(bad.wait(60), 3) << bad.output();
  EXPECT_NE(bad.output().find("refused this worker's CURVE key"), std::string::npos) << bad.output();
  EXPECT_EQ(bad.output().find(": job "), std::string::npos) << bad.output();  // it never got a job
  ASSERT_TRUE(c.wait_for("refused a worker", 30)) << c.output();
  EXPECT_EQ(read_campaign(db, "smoke_quick").done, 0);
  // The allowed worker gets every job.
  Proc good({kBin, "worker", "--connect", ep, "--name", "allowed", "--curve-secret", keys + "/worker.secret",
             "--curve-server", keys + "/coordinator.pub"},
            dir + "/allowed.txt");
  ASSERT_EQ(c.wait(300), 0) << c.output();
  EXPECT_EQ(good.wait(30), 0) << good.output();
  EXPECT_NE(good.output().find(": job "), std::string::npos) << good.output();
  EXPECT_EQ(c.output().find("worker intruder joined"), std::string::npos) << c.output();
  expect_exactly_once(read_campaign(db, "smoke_quick"), 5);
}

// Helpers for tests that speak the protocol themselves.
// The next message other than a heartbeat, or nothing within timeout_s.
std::optional<proto::Message> recv_msg(zmq::socket_t& s, double timeout_s) {
  auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    if (!zmqx::wait_readable({&s}, 50)[0]) continue;
    auto r = zmqx::try_recv(s);
    if (r.code != zmqx::Io::Ok || r.frames.size() != 1) continue;
    auto m = proto::decode(r.frames[0]);
    if (m && m->type != proto::Type::Heartbeat) return *m;
  }
  return std::nullopt;
}

void send_msg(zmq::socket_t& s, const proto::Message& m) {
  while (zmqx::send_frames(s, {proto::encode(m)}).code == zmqx::Io::WouldBlock)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
}

// `slots` 0: a ready as a worker from before prefetch sends it (no slots field).
proto::Message ready(const std::string& name, int slots = 0, std::vector<std::string> kinds = {"route"}) {
  proto::Message r = proto::make(proto::Type::Ready);
  r.worker = name;
  r.host = "test";
  r.pid = 1;
  r.kinds = std::move(kinds);
  r.slots = slots;
  return r;
}

// The test speaks the protocol itself: malformed bodies and another protocol version are refused
// without harm, and a result sent twice is acknowledged twice and stored once.
TEST(Campaign, ProtocolLevelWorkerMalformedVersionAndDuplicateResults) {
  std::string dir = temp_dir("proto");
  std::string spec = dir + "/p.toml", db = dir + "/p.db";
  write_text(spec, "name = \"p\"\nsuite = \"smoke\"\nroutes = [0, 2]\nseeds = [0]\nagent = \"cruise\"\ndead_after_beats = 60\n");
  Proc c(run_args(spec, db, {"--workers", "0", "--bind", "tcp://127.0.0.1:*"}), dir + "/coord.txt");
  ASSERT_TRUE(c.wait_for("listening on tcp://127.0.0.1:", 60)) << c.output();
  std::string ep = bound_endpoint(c.output());

  zmq::context_t ctx(1);
  auto dealer = [&](const std::string& id) {
    auto s = std::make_unique<zmq::socket_t>(ctx, zmq::socket_type::dealer);
    s->set(zmq::sockopt::routing_id, id);
    s->set(zmq::sockopt::linger, 0);
    s->connect(ep);
    return s;
  };

  // Garbage: an error comes back, the coordinator keeps going.
  auto junk = dealer("junk");
  zmqx::send_frames(*junk, {"this is not json"});
  auto e1 = recv_msg(*junk, 30);
  ASSERT_TRUE(e1) << c.output();
  EXPECT_EQ(e1->type, proto::Type::Error);
  EXPECT_EQ(e1->error_class, "protocol");
  EXPECT_FALSE(e1->fatal);
  // Another protocol version: a fatal error, and never a job.
  auto old = dealer("old");
  auto body = nlohmann::json::parse(proto::encode(ready("old")));
  body["version"] = 99;
  zmqx::send_frames(*old, {body.dump()});
  auto e2 = recv_msg(*old, 30);
  ASSERT_TRUE(e2) << c.output();
  EXPECT_EQ(e2->type, proto::Type::Error);
  EXPECT_TRUE(e2->fatal);
  EXPECT_NE(e2->text.find("protocol version 99 not supported"), std::string::npos) << e2->text;

  // A proper worker: take each job, run it with `criticvla route run --json`, send it twice.
  auto w = dealer("tester");
  send_msg(*w, ready("tester"));
  int acks = 0;
  std::optional<proto::Message> next;  // the next job may come before the duplicate's ack
  for (int n = 0; n < 2; ++n) {
    auto job = next ? next : recv_msg(*w, 60);
    next.reset();
    ASSERT_TRUE(job) << c.output();
    ASSERT_EQ(job->type, proto::Type::Job);
    std::string rec_path = dir + "/rec.json";
    std::vector<std::string> args = {kBin, "route", "run", "--suite", job->job.suite, "--route",
                                     std::to_string(job->job.route), "--seed", std::to_string(job->job.seed),
                                     "--agent", job->job.agent, "--out", rec_path};
    for (const auto& [k, v] : job->job.settings) args.insert(args.end(), {"--set", k + "=" + v});
    Proc route(args, dir + "/route.txt");
    ASSERT_EQ(route.wait(120), 0) << route.output();
    proto::Message res = proto::make(proto::Type::Result);
    res.job_id = job->job.id;
    res.record = nlohmann::json::parse(testing::read_text(rec_path));
    send_msg(*w, res);
    send_msg(*w, res);  // the same result again
    for (int a = 0; a < 2; ++a) {
      auto ack = recv_msg(*w, 30);
      ASSERT_TRUE(ack) << c.output();
      if (ack->type == proto::Type::Stop) break;
      if (ack->type == proto::Type::Job && !next) {  // one job at a time: only after this one's result
        next = ack;
        --a;
        continue;
      }
      EXPECT_EQ(ack->type, proto::Type::Ack);
      EXPECT_EQ(ack->job_id, job->job.id);
      ++acks;
    }
  }
  EXPECT_GE(acks, 3);  // the last duplicate may race the stop message
  ASSERT_EQ(c.wait(60), 0) << c.output();
  EXPECT_NE(c.output().find("duplicate result for job"), std::string::npos) << c.output();
  EXPECT_NE(c.output().find("refused a message from junk"), std::string::npos) << c.output();
  EXPECT_NE(c.output().find("refused a message from old: protocol version 99"), std::string::npos) << c.output();
  EXPECT_EQ(e2->job_id, "");
  auto s = read_campaign(db, "p");
  expect_exactly_once(s, 2);
}

// Credits, spoken by the test: with --prefetch 4, a worker that announces no slots (protocol
// version 1 before prefetch) is sent one job at a time; one that announces 3 slots is sent three
// before it answers any, and never a fourth while it holds three. Every job is stored once.
TEST(Campaign, ProtocolLevelWorkerGetsAsManyJobsAsItsSlots) {
  std::string dir = temp_dir("credits");
  std::string spec = dir + "/c.toml", db = dir + "/c.db";
  write_text(spec, "name = \"c\"\nsuite = \"smoke\"\nroutes = [0, 1, 2, 3, 4, 5, 6, 7]\nseeds = [0]\n"
                   "agent = \"cruise\"\nkind = \"noop\"\ndead_after_beats = 60\n");
  Proc c(run_args(spec, db, {"--workers", "0", "--bind", "tcp://127.0.0.1:*", "--prefetch", "4"}), dir + "/coord.txt");
  ASSERT_TRUE(c.wait_for("listening on tcp://127.0.0.1:", 60)) << c.output();
  std::string ep = bound_endpoint(c.output());
  zmq::context_t ctx(1);
  auto dealer = [&](const std::string& id) {
    auto s = std::make_unique<zmq::socket_t>(ctx, zmq::socket_type::dealer);
    s->set(zmq::sockopt::routing_id, id);
    s->set(zmq::sockopt::linger, 0);
    s->connect(ep);
    return s;
  };
  auto answer = [&](zmq::socket_t& s, const proto::Message& job) {
    auto o = cvla::execute_job(job.job);  // a noop job: its record, no simulation
    ASSERT_TRUE(o.ok) << o.text;
    proto::Message res = proto::make(proto::Type::Result);
    res.job_id = job.job.id;
    res.record = o.record;
    send_msg(s, res);
  };

  auto old = dealer("old");
  send_msg(*old, ready("old", 0, {"noop"}));
  auto first = recv_msg(*old, 60);
  ASSERT_TRUE(first) << c.output();
  ASSERT_EQ(first->type, proto::Type::Job);
  EXPECT_FALSE(recv_msg(*old, 1.0)) << "a worker without slots holds one job";

  auto pf = dealer("prefetching");
  send_msg(*pf, ready("prefetching", 3, {"noop"}));
  std::vector<proto::Message> held;
  for (int n = 0; n < 3; ++n) {
    auto m = recv_msg(*pf, 60);
    ASSERT_TRUE(m) << c.output();
    ASSERT_EQ(m->type, proto::Type::Job);
    held.push_back(*m);
  }
  EXPECT_FALSE(recv_msg(*pf, 1.0)) << "never more than its 3 slots";
  EXPECT_NE(held[0].job.id, held[1].job.id);
  EXPECT_NE(held[1].job.id, held[2].job.id);

  // Answer everything until the campaign ends: each answer frees a slot for the next job.
  answer(*old, *first);
  for (const auto& m : held) answer(*pf, m);
  std::set<std::string> acked;
  int stops = 0;
  for (int round = 0; round < 200 && stops < 2; ++round) {
    for (zmq::socket_t* s : {old.get(), pf.get()}) {
      auto m = recv_msg(*s, 0.1);
      if (!m) continue;
      if (m->type == proto::Type::Job) answer(*s, *m);
      else if (m->type == proto::Type::Ack) acked.insert(m->job_id);
      else if (m->type == proto::Type::Stop) ++stops;
    }
  }
  ASSERT_EQ(c.wait(60), 0) << c.output();
  EXPECT_EQ(acked.size(), 8u);
  EXPECT_NE(c.output().find("worker prefetching joined (host test, pid 1, 3 slots)"), std::string::npos) << c.output();
  expect_exactly_once(read_campaign(db, "c"), 8);
}

// A peer is a worker only after its `ready`: every other message type from a peer that never
// sent one is answered with a protocol error, and it is never sent a job: not before any worker
// came, not after one left with jobs still queued, not while another runs the campaign to its end.
TEST(Campaign, PeerThatNeverSaidReadyGetsErrorsAndNeverAJob) {
  std::string dir = temp_dir("fresh");
  std::string spec = dir + "/f.toml", db = dir + "/f.db";
  write_text(spec, "name = \"f\"\nsuite = \"smoke\"\nroutes = [0, 1, 2, 3, 4, 5, 6, 7]\nseeds = [0]\n"
                   "agent = \"cruise\"\nkind = \"noop\"\n");
  Proc c(run_args(spec, db, {"--workers", "0", "--bind", "tcp://127.0.0.1:*"}), dir + "/coord.txt");
  ASSERT_TRUE(c.wait_for("listening on tcp://127.0.0.1:", 60)) << c.output();
  std::string ep = bound_endpoint(c.output());
  zmq::context_t ctx(1);
  zmq::socket_t stray(ctx, zmq::socket_type::dealer);
  stray.set(zmq::sockopt::routing_id, "stray");
  stray.set(zmq::sockopt::linger, 0);
  stray.connect(ep);
  int jobs = 0, errors = 0;
  // Every answer the stray peer gets: it must be a non-fatal protocol error, never a job.
  auto drain = [&](double timeout_s) {
    for (auto m = recv_msg(stray, timeout_s); m; m = recv_msg(stray, 0.05)) {
      if (m->type == proto::Type::Job) ++jobs;
      if (m->type != proto::Type::Error) continue;
      ++errors;
      EXPECT_EQ(m->error_class, "protocol");
      EXPECT_FALSE(m->fatal);
    }
  };
  auto say_all = [&] {
    for (proto::Type t : proto::kAllTypes) {
      if (t == proto::Type::Ready) continue;
      proto::Message m = proto::make(t);
      m.job_id = "1:0";
      if (t == proto::Type::Result) m.record = nlohmann::json::object();
      if (t == proto::Type::Error) m.error_class = "crash";
      send_msg(stray, m);
      int before = errors;
      drain(30);
      EXPECT_GT(errors, before) << proto::to_string(t) << " was not answered\n" << c.output();
    }
  };
  say_all();
  Proc half({kBin, "worker", "--connect", ep, "--name", "half", "--max-jobs", "4"}, dir + "/half.txt");
  EXPECT_EQ(half.wait(120), 0) << half.output();
  ASSERT_TRUE(c.wait_for("worker half left", 60)) << c.output();
  say_all();  // four jobs still queued, no worker
  Proc w({kBin, "worker", "--connect", ep, "--name", "real"}, dir + "/worker.txt");
  ASSERT_EQ(c.wait(300), 0) << c.output();
  drain(0.5);
  EXPECT_EQ(jobs, 0);
  EXPECT_NE(c.output().find("refused a message from stray: 'heartbeat' from a peer that has not sent 'ready'"),
            std::string::npos)
      << c.output();
  EXPECT_EQ(w.wait(30), 0) << w.output();
  expect_exactly_once(read_campaign(db, "f"), 8);
}

}  // namespace
}  // namespace cvla
