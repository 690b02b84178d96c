// Campaigns through a real Slurm: each test starts its own one-node cluster (scripts/slurm_local.sh:
// munged, slurmctld, slurmd from Debian's packages, state in a temporary folder, its own ports),
// submits the job array `criticvla campaign slurm` writes with sbatch, and stops the cluster again,
// also when the test fails (and, through --watch, when the test process dies). A test skips only
// when the daemons cannot start here, with the reason. The Kubernetes manifest is validated
// offline with kubectl. No wall-clock speed is asserted; waits are generous upper bounds.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>

#include "tests/cli_run.h"
#include "tests/coordinator/proc_util.h"

namespace cvla {
namespace {

using testing::bound_endpoint;
using testing::Ran;
using testing::run_cmd;
using testing::Proc;
using testing::read_campaign;
using testing::read_text;
using testing::stable;
using testing::temp_dir;
using testing::write_text;
namespace fs = std::filesystem;

const std::string kBin = CVLA_BINARY;
const std::string kSrc = CVLA_SOURCE_DIR;
const std::string kScript = kSrc + "/scripts/slurm_local.sh";

std::string sh_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

// Runs `cmd` under /bin/sh: its exit code and its stdout and stderr together.
Ran sh(const std::string& cmd) { return run_cmd(cmd); }

bool have(const std::string& prog) { return sh("command -v " + prog + " >/dev/null 2>&1 || test -x /usr/sbin/" + prog).rc == 0; }

int count(const std::string& text, const std::string& needle) {
  int n = 0;
  for (size_t p = text.find(needle); p != std::string::npos; p = text.find(needle, p + 1)) ++n;
  return n;
}

// Waits until pred() holds (false after timeout_s).
template <class F>
bool eventually(double timeout_s, F pred) {
  auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
  return pred();
}

// The fixture: one cluster per test, its clients pointed at it through $SLURM_CONF.
class Slurm : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = temp_dir("slurm");
    if (geteuid() != 0) GTEST_SKIP() << "Slurm daemons cannot start here: slurmd must run as root and this test runs as uid " << geteuid();
    for (const char* p : {"munged", "slurmctld", "slurmd", "sbatch", "squeue", "scancel", "sinfo"})
      if (!have(p)) GTEST_SKIP() << "Slurm daemons cannot start here: " << p << " is not installed (scripts/install_deps.sh installs slurm-wlm and munge)";
    cluster_ = dir_ + "/cluster";
    auto r = sh(sh_quote(kScript) + " start " + sh_quote(cluster_) + " --watch " + std::to_string(getpid()));
    if (r.rc != 0) GTEST_SKIP() << "Slurm daemons cannot start here: " << r.out;
    started_ = true;
    setenv("SLURM_CONF", (cluster_ + "/slurm.conf").c_str(), 1);
  }
  void TearDown() override {
    if (started_) {
      auto r = sh(sh_quote(kScript) + " stop " + sh_quote(cluster_));
      EXPECT_EQ(r.rc, 0) << r.out;
      EXPECT_FALSE(fs::exists(cluster_)) << cluster_;
    }
    if (!HasFailure()) fs::remove_all(dir_);
  }

  // `criticvla campaign slurm SPEC --connect EP ARGS... > DIR/NAME.sbatch`; its path.
  std::string write_sbatch(const std::string& spec, const std::string& ep, const std::string& args,
                           const std::string& name = "w") {
    std::string file = dir_ + "/" + name + ".sbatch";
    auto r = sh("cd " + sh_quote(dir_) + " && " + sh_quote(kBin) + " campaign slurm " + sh_quote(spec) + " --connect " +
                sh_quote(ep) + " " + args + " > " + sh_quote(file));
    EXPECT_EQ(r.rc, 0) << read_text(file);
    return file;
  }
  // `sbatch FILE` from the test's folder; the array's job id ("" on failure).
  std::string submit(const std::string& file) {
    auto r = sh("cd " + sh_quote(dir_) + " && sbatch " + sh_quote(file));
    std::smatch m;
    EXPECT_EQ(r.rc, 0) << r.out;
    if (!std::regex_search(r.out, m, std::regex("Submitted batch job ([0-9]+)"))) {
      ADD_FAILURE() << r.out;
      return "";
    }
    return m[1];
  }
  // The array's tasks squeue still lists (pending or running), one "ID_TASK STATE" per line.
  // (A job slurmctld has forgotten, MinJobAge after its end, is an error on stderr: not queued.)
  std::string queued(const std::string& job) { return sh("(squeue -h -r -j " + job + " -o '%i %T' 2>/dev/null)").out; }
  // Each task's final state from slurmctld ("COMPLETED", "CANCELLED", ...), by task id.
  std::map<std::string, std::string> task_states(const std::string& job) {
    std::map<std::string, std::string> out;
    std::string text = sh("(scontrol -o show job " + job + " 2>/dev/null)").out;
    std::regex re("ArrayTaskId=([0-9]+) .*?JobState=([A-Z_]+)");
    for (std::sregex_iterator it(text.begin(), text.end(), re), end; it != end; ++it) out[(*it)[1]] = (*it)[2];
    return out;
  }
  // Waits until the array has left squeue: it ended by itself (hang guard only).
  void expect_array_gone(const std::string& job) {
    EXPECT_TRUE(eventually(120, [&] { return queued(job).empty(); })) << "still queued:\n" << queued(job) << logs(job);
  }
  std::string task_log(const std::string& job, int task, const std::string& name) {
    return read_text(dir_ + "/cvla-" + name + "-worker-" + job + "_" + std::to_string(task) + ".log");
  }
  std::string logs(const std::string& job) {
    std::string all;
    for (const auto& e : fs::directory_iterator(dir_))
      if (e.path().filename().string().find("-worker-" + job + "_") != std::string::npos)
        all += "\n--- " + e.path().filename().string() + "\n" + read_text(e.path().string());
    return all;
  }
  std::vector<std::string> coordinator(const std::string& spec, const std::string& db, std::vector<std::string> extra) {
    std::vector<std::string> a = {kBin, "campaign", "run", spec, "--db", db};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  }

  std::string dir_, cluster_;
  bool started_ = false;
};

// Every planned job of the campaign has exactly one stored result.
void expect_exactly_once(const testing::StoredCampaign& c, int planned) {
  ASSERT_TRUE(c.found);
  EXPECT_TRUE(c.finished);
  EXPECT_EQ(c.planned, planned);
  EXPECT_EQ(c.done, planned);
  EXPECT_EQ(static_cast<int>(c.results.size()), planned);
  for (const auto& [key, recs] : c.results) EXPECT_EQ(recs.size(), 1u) << key;
}

std::string spec_file(const std::string& dir, const std::string& name, const std::string& body) {
  std::string path = dir + "/" + name + ".toml";
  write_text(path, "name = \"" + name + "\"\nsuite = \"smoke\"\nagent = \"cruise\"\n" + body);
  return path;
}

// The README's cluster section, as run here: the coordinator on the head, the generated job array
// submitted with sbatch; the campaign completes, the array ends by itself, and the records equal
// those of the same campaign on local workers.
TEST_F(Slurm, SmokeCampaignOfTwoSeedsOnTwoArrayTasksEqualsLocalWorkersRecordForRecord) {
  std::string spec = spec_file(dir_, "slurm_smoke", "seeds = [0, 1]\nretries = 3\njob_timeout_s = 300\n");
  const int jobs = 2 * 26;
  std::string db = dir_ + "/slurm.db";
  Proc c(coordinator(spec, db, {"--workers", "0", "--bind", "tcp://127.0.0.1:*"}), dir_ + "/coord.txt");
  ASSERT_TRUE(c.wait_for("listening on tcp://127.0.0.1:", 60)) << c.output();
  std::string ep = bound_endpoint(c.output());
  std::string file = write_sbatch(spec, ep, "--workers 2");
  std::string text = read_text(file);
  EXPECT_NE(text.find("#SBATCH --array=0-1\n"), std::string::npos) << text;
  EXPECT_NE(text.find("#SBATCH --chdir=" + fs::canonical(dir_).string() + "\n"), std::string::npos) << text;
  EXPECT_NE(text.find("worker=(" + kBin + " worker --connect " + ep + " "), std::string::npos) << text;
  std::string job = submit(file);
  ASSERT_FALSE(job.empty());
  ASSERT_EQ(c.wait(900), 0) << c.output() << logs(job);
  expect_array_gone(job);
  // Both tasks worked and ended on the coordinator's stop, not cancelled or timed out.
  for (int t : {0, 1}) {
    std::string log = task_log(job, t, "slurm-smoke");
    EXPECT_NE(log.find("stop: campaign finished"), std::string::npos) << log;
    EXPECT_NE(c.output().find("worker slurm-" + job + "-" + std::to_string(t) + "-1 joined"), std::string::npos)
        << c.output();
  }
  auto states = task_states(job);
  EXPECT_EQ(states.size(), 2u);
  for (const auto& [task, state] : states) EXPECT_EQ(state, "COMPLETED") << "task " << task;
  auto on_slurm = read_campaign(db, "slurm_smoke");
  expect_exactly_once(on_slurm, jobs);

  Proc local(coordinator(spec, dir_ + "/local.db", {"--workers", "2"}), dir_ + "/local.txt");
  ASSERT_EQ(local.wait(900), 0) << local.output();
  auto on_local = read_campaign(dir_ + "/local.db", "slurm_smoke");
  expect_exactly_once(on_local, jobs);
  ASSERT_EQ(on_slurm.results.size(), on_local.results.size());
  for (const auto& [key, recs] : on_slurm.results) {
    auto it = on_local.results.find(key);
    ASSERT_NE(it, on_local.results.end()) << key;
    EXPECT_EQ(stable(recs[0]), stable(it->second[0])) << key;
  }
}

// CURVE through the scheduler: the tasks' workers carry their key files; a third task, held back
// by --max-running 2, is still pending when the campaign ends and is cancelled, so the array
// leaves nothing behind.
TEST_F(Slurm, CurveWorkersJoinThroughTheArrayAndAPendingTaskIsCancelledAtTheEnd) {
  std::string keys = dir_ + "/keys", allowed = dir_ + "/allowed";
  Proc k({kBin, "keys", "--out", keys, "--name", "coordinator", "--name", "worker"}, dir_ + "/keys.txt");
  ASSERT_EQ(k.wait(60), 0) << k.output();
  fs::create_directories(allowed);
  fs::copy_file(keys + "/worker.pub", allowed + "/worker.pub");
  std::string spec = spec_file(dir_, "slurm_curve", "routes = [0, 2, 4, 8, 10]\nseeds = [0]\njob_timeout_s = 120\n");
  std::string db = dir_ + "/curve.db";
  Proc c(coordinator(spec, db,
                     {"--workers", "0", "--bind", "tcp://127.0.0.1:*", "--curve-secret", keys + "/coordinator.secret",
                      "--curve-allowed", allowed}),
         dir_ + "/coord.txt");
  ASSERT_TRUE(c.wait_for("listening on tcp://127.0.0.1:", 60)) << c.output();
  std::string ep = bound_endpoint(c.output());
  // Relative key paths: the tasks run in --chdir (this folder), where they resolve.
  std::string file = write_sbatch(spec, ep,
                                  "--workers 3 --max-running 2 --curve-secret keys/worker.secret --curve-server "
                                  "keys/coordinator.pub");
  EXPECT_NE(read_text(file).find("#SBATCH --array=0-2%2\n"), std::string::npos) << read_text(file);
  std::string job = submit(file);
  ASSERT_FALSE(job.empty());
  ASSERT_EQ(c.wait(600), 0) << c.output() << logs(job);
  expect_array_gone(job);
  EXPECT_EQ(c.output().find("refused a worker"), std::string::npos) << c.output();
  EXPECT_NE(c.output().find("worker slurm-" + job + "-0-1 joined"), std::string::npos) << c.output();
  EXPECT_NE(c.output().find("worker slurm-" + job + "-1-1 joined"), std::string::npos) << c.output();
  auto states = task_states(job);
  EXPECT_EQ(states["0"], "COMPLETED");
  EXPECT_EQ(states["1"], "COMPLETED");
  EXPECT_EQ(states["2"], "CANCELLED") << "the held-back task should never have run";
  expect_exactly_once(read_campaign(db, "slurm_curve"), 5);
}

// Slower jobs (sim.sleep_s) so that the faults below land mid-campaign, with jobs held.
std::string fault_spec(const std::string& dir, const std::string& name) {
  return spec_file(dir, name, "seeds = [0]\nretries = 10\njob_timeout_s = 300\nheartbeat_s = 0.5\n[settings]\n\"sim.sleep_s\" = 1\n");
}

// scancel of one array task mid-campaign: its worker dies with the job it held, the coordinator
// re-queues that job, the other task finishes the campaign, every job stored once.
TEST_F(Slurm, ScancelOfOneArrayTaskRequeuesItsJobAndTheCampaignCompletesWithEveryJobOnce) {
  std::string spec = fault_spec(dir_, "slurm_scancel"), db = dir_ + "/scancel.db";
  Proc c(coordinator(spec, db, {"--workers", "0", "--bind", "tcp://127.0.0.1:*"}), dir_ + "/coord.txt");
  ASSERT_TRUE(c.wait_for("listening on tcp://127.0.0.1:", 60)) << c.output();
  std::string job = submit(write_sbatch(spec, bound_endpoint(c.output()), "--workers 2"));
  ASSERT_FALSE(job.empty());
  std::string victim = "slurm-" + job + "-1-1";
  ASSERT_TRUE(c.wait_for("worker " + victim + " joined", 300)) << c.output() << logs(job);
  ASSERT_TRUE(c.wait_for("] default seed", 300, 2)) << c.output();
  ASSERT_TRUE(eventually(60, [&] { return read_text(dir_ + "/cvla-slurm-scancel-worker-" + job + "_1.log").find("job ") != std::string::npos; }))
      << logs(job);
  ASSERT_LT(read_campaign(db, "slurm_scancel").done, 26) << "the campaign finished before the scancel";
  auto r = sh("scancel " + job + "_1");
  ASSERT_EQ(r.rc, 0) << r.out;
  ASSERT_TRUE(c.wait_for("worker " + victim + " lost", 120)) << c.output();
  ASSERT_EQ(c.wait(900), 0) << c.output() << logs(job);
  std::string out = c.output();
  EXPECT_NE(out.find("re-queued", out.find("worker " + victim + " lost")), std::string::npos) << out;
  expect_array_gone(job);
  auto states = task_states(job);
  EXPECT_EQ(states["0"], "COMPLETED");
  EXPECT_EQ(states["1"], "CANCELLED");
  std::string log1 = task_log(job, 1, "slurm-scancel");
  EXPECT_EQ(log1.find("starting a fresh one"), std::string::npos) << "a cancelled task must not restart its worker\n"
                                                                  << log1;
  expect_exactly_once(read_campaign(db, "slurm_scancel"), 26);
}

// The coordinator killed (SIGKILL) while the array runs, then resumed on the same endpoint: the
// tasks' workers (the same processes) reconnect, the campaign completes with every job once, and
// the array ends by itself.
TEST_F(Slurm, CoordinatorKilledAndResumedWhileTheArrayRunsWorkersReconnect) {
  std::string spec = fault_spec(dir_, "slurm_restart"), db = dir_ + "/restart.db";
  Proc c1(coordinator(spec, db, {"--workers", "0", "--bind", "tcp://127.0.0.1:*"}), dir_ + "/c1.txt");
  ASSERT_TRUE(c1.wait_for("listening on tcp://127.0.0.1:", 60)) << c1.output();
  std::string ep = bound_endpoint(c1.output());
  std::string job = submit(write_sbatch(spec, ep, "--workers 2"));
  ASSERT_FALSE(job.empty());
  for (int t : {0, 1})
    ASSERT_TRUE(c1.wait_for("worker slurm-" + job + "-" + std::to_string(t) + "-1 joined", 300)) << c1.output() << logs(job);
  ASSERT_TRUE(c1.wait_for("] default seed", 300, 3)) << c1.output();
  c1.kill(SIGKILL);
  c1.wait(30);
  int before = read_campaign(db, "slurm_restart").done;
  ASSERT_LT(before, 26) << "the campaign finished before the kill";
  EXPECT_EQ(count(queued(job), "RUNNING"), 2) << queued(job);  // the tasks outlive the coordinator
  Proc c2(coordinator(spec, db, {"--workers", "0", "--bind", ep, "--resume"}), dir_ + "/c2.txt");
  ASSERT_EQ(c2.wait(900), 0) << c2.output() << logs(job);
  std::string out = c2.output();
  EXPECT_NE(out.find(std::to_string(before) + " already done"), std::string::npos) << out;
  // The resumed coordinator's results come from each task's first worker (-1), the process that
  // waited through the restart: it reconnected; no task started a fresh one.
  for (int t : {0, 1}) {
    std::string log = task_log(job, t, "slurm-restart");
    EXPECT_NE(out.find("(slurm-" + job + "-" + std::to_string(t) + "-1"), std::string::npos) << out;
    EXPECT_EQ(log.find("starting a fresh one"), std::string::npos) << log;
  }
  expect_array_gone(job);
  auto states = task_states(job);
  EXPECT_EQ(states.size(), 2u);
  for (const auto& [task, state] : states) EXPECT_EQ(state, "COMPLETED") << "task " << task;
  expect_exactly_once(read_campaign(db, "slurm_restart"), 26);
}

std::vector<std::string> slurm_worker_argv(const std::string& sbatch);

// What a node needs to find, by absolute path, wherever the script was written from: the binary
// (relative --exe), the task folder and logs (--chdir, --log-dir), $CRITICVLA_MODEL and $SUMO_HOME.
TEST(SlurmScript, NamesTheBinaryFolderLogsAndModelByAbsolutePath) {
  std::string dir = fs::canonical(temp_dir("slurm-paths")).string();
  fs::create_directories(dir + "/bin");
  fs::create_directories(dir + "/run");
  fs::copy_file(kSrc + "/campaigns/smoke_quick.toml", dir + "/run/quick.toml");
  auto r = sh("cd " + sh_quote(dir + "/run") + " && CRITICVLA_MODEL=../m/x.ckpt SUMO_HOME=/opt/sumo " + sh_quote(kBin) +
              " campaign slurm quick.toml --connect tcp://head:5555 --exe ../bin/criticvla --log-dir ../logs");
  ASSERT_EQ(r.rc, 0) << r.out;
  EXPECT_NE(r.out.find("#SBATCH --chdir=" + dir + "/run\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("#SBATCH --output=" + dir + "/logs/cvla-smoke-quick-worker-%A_%a.log\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("export CRITICVLA_MODEL=" + dir + "/m/x.ckpt\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("export SUMO_HOME=${SUMO_HOME:-/opt/sumo}\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("#SBATCH --cpus-per-task=1\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1\n"), std::string::npos) << r.out;
  // 5 jobs on 5 tasks, 120 s each: one job each, 2 min + 10 min.
  EXPECT_NE(r.out.find("#SBATCH --array=0-4\n#SBATCH --ntasks=1"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("#SBATCH --time=00:12:00\n"), std::string::npos) << r.out;
  std::string script = dir + "/w.sbatch";
  write_text(script, r.out);
  auto argv = slurm_worker_argv(script);
  ASSERT_FALSE(argv.empty()) << r.out;
  EXPECT_EQ(argv[0], dir + "/bin/criticvla");
  // By default, this very binary.
  auto d = sh("cd " + sh_quote(dir) + " && " + sh_quote(kBin) + " campaign slurm run/quick.toml --connect tcp://head:5555 > d.sbatch");
  ASSERT_EQ(d.rc, 0) << d.out;
  argv = slurm_worker_argv(dir + "/d.sbatch");
  ASSERT_FALSE(argv.empty());
  EXPECT_EQ(argv[0], fs::canonical(kBin).string());
  // A folder sbatch cannot take in a directive is refused in one line.
  fs::create_directories(dir + "/with space");
  auto bad = sh("cd " + sh_quote(dir + "/with space") + " && " + sh_quote(kBin) +
                " campaign slurm ../run/quick.toml --connect tcp://head:5555");
  EXPECT_EQ(bad.rc, 2) << bad.out;
  EXPECT_NE(bad.out.find("--chdir " + dir + "/with space: sbatch directives take no spaces or quotes"), std::string::npos)
      << bad.out;
  fs::remove_all(dir);
}

// The worker command in the Slurm script: bash's own reading of its `worker=(...)` array.
std::vector<std::string> slurm_worker_argv(const std::string& sbatch) {
  auto r = sh("bash -c " + sh_quote("eval \"$(grep '^worker=(' " + sh_quote(sbatch) + ")\"; printf '%s\\n' \"${worker[@]}\""));
  std::vector<std::string> out;
  std::istringstream ss(r.out);
  for (std::string line; std::getline(ss, line);) out.push_back(line);
  return out;
}

// Kubernetes, offline: kubectl accepts the manifest (create --dry-run=client, with the discovery
// answer for apps/v1 in a private cache instead of a server), decodes it into a typed Deployment,
// and the container runs the Slurm script's worker command, word for word, plus --name $(POD_NAME).
TEST(Kubernetes, ManifestPassesKubectlDryRunAndRunsTheSlurmScriptsWorkerCommand) {
  ASSERT_TRUE(have("kubectl")) << "kubectl not found; scripts/install_deps.sh installs kubernetes-client";
  std::string dir = temp_dir("k8s");
  std::string spec = spec_file(dir, "k8s_Smoke.1", "seeds = [0, 1]\n");
  std::string ep = "tcp://head.example:5555";
  for (bool curve : {false, true}) {
    std::string k8s = dir + "/w.yaml", slurm = dir + "/w.sbatch";
    std::string common = " --connect " + ep + " --exe /opt/criticvla/bin/criticvla --workers 3";
    auto a = sh(sh_quote(kBin) + " campaign k8s " + sh_quote(spec) + common +
                (curve ? " --curve-secret-name cvla-keys" : "") + " > " + sh_quote(k8s));
    ASSERT_EQ(a.rc, 0) << read_text(k8s);
    auto b = sh(sh_quote(kBin) + " campaign slurm " + sh_quote(spec) + common +
                (curve ? " --curve-secret /keys/worker.secret --curve-server /keys/coordinator.pub" : "") + " > " +
                sh_quote(slurm));
    ASSERT_EQ(b.rc, 0) << read_text(slurm);

    // What a server would answer for discovery, so that kubectl maps the kind without one.
    std::string cache = dir + "/kube-cache", disc = cache + "/discovery/localhost_8080";
    fs::create_directories(disc + "/apps/v1");
    fs::create_directories(disc + "/v1");
    write_text(disc + "/servergroups.json",
               R"({"kind":"APIGroupList","apiVersion":"v1","groups":[)"
               R"({"name":"","versions":[{"groupVersion":"v1","version":"v1"}],"preferredVersion":{"groupVersion":"v1","version":"v1"}},)"
               R"({"name":"apps","versions":[{"groupVersion":"apps/v1","version":"v1"}],"preferredVersion":{"groupVersion":"apps/v1","version":"v1"}}]})");
    write_text(disc + "/apps/v1/serverresources.json",
               R"({"kind":"APIResourceList","apiVersion":"v1","groupVersion":"apps/v1","resources":[)"
               R"({"name":"deployments","singularName":"deployment","namespaced":true,"kind":"Deployment","verbs":["create","get","list"]}]})");
    write_text(disc + "/v1/serverresources.json",
               R"({"kind":"APIResourceList","apiVersion":"v1","groupVersion":"v1","resources":[)"
               R"({"name":"secrets","singularName":"secret","namespaced":true,"kind":"Secret","verbs":["create","get"]}]})");
    std::string kubectl = "env -u KUBECONFIG HOME=" + sh_quote(dir) + " kubectl --server=http://localhost:8080 --cache-dir " +
                          sh_quote(cache) + " ";
    auto dry = sh(kubectl + "create --dry-run=client --validate=false -o yaml -f " + sh_quote(k8s));
    ASSERT_EQ(dry.rc, 0) << dry.out << read_text(k8s);
    EXPECT_NE(dry.out.find("kind: Deployment"), std::string::npos) << dry.out;
    EXPECT_NE(dry.out.find("name: cvla-k8s-smoke-1-workers"), std::string::npos) << dry.out;
    // Typed decoding (a wrong field type fails here), then the container as kubectl read it.
    auto typed = sh(kubectl + "set env --local -o json -f " + sh_quote(k8s) + " CVLA_CHECK=1");
    ASSERT_EQ(typed.rc, 0) << typed.out;
    auto j = nlohmann::json::parse(typed.out.substr(std::min(typed.out.find('{'), typed.out.size())), nullptr, false);
    ASSERT_FALSE(j.is_discarded()) << typed.out;
    EXPECT_EQ(j["spec"]["replicas"], 3);
    const auto& ctr = j["spec"]["template"]["spec"]["containers"][0];
    std::vector<std::string> argv = ctr["command"].get<std::vector<std::string>>();
    for (const auto& x : ctr["args"]) argv.push_back(x.get<std::string>());
    std::vector<std::string> want = slurm_worker_argv(slurm);
    ASSERT_FALSE(want.empty()) << read_text(slurm);
    EXPECT_EQ(want[0], "/opt/criticvla/bin/criticvla");
    want.push_back("--name");
    want.push_back("$(POD_NAME)");
    EXPECT_EQ(argv, want) << read_text(k8s) << read_text(slurm);
    std::map<std::string, std::string> env;
    for (const auto& e : ctr["env"]) env[e["name"].get<std::string>()] = e.value("value", "");
    EXPECT_EQ(env["OPENBLAS_NUM_THREADS"], "1");
    EXPECT_EQ(env["SUMO_HOME"], "/usr/share/sumo");
    if (curve) {
      EXPECT_EQ(j["spec"]["template"]["spec"]["volumes"][0]["secret"]["secretName"], "cvla-keys");
    }
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace cvla
