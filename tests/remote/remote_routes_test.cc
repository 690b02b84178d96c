// The `remote` agent end to end with real processes: Python policy servers (the package's, the
// examples', an independent one written from docs/remote_policy.md, and fault servers), the
// criticvla binary driving smoke routes and campaigns. Tests skip only when Debian's
// python3-websockets / python3-msgpack / python3-numpy are missing. No timing is asserted; waits
// are generous upper bounds.
#include <arpa/inet.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <netinet/in.h>
#include <sys/socket.h>

#include <nlohmann/json.hpp>

#include "engine/remote/round_trip.h"
#include "tests/cli_run.h"
#include "tests/coordinator/proc_util.h"

namespace cvla {
namespace {

using testing::CliRun;
using testing::Proc;
using testing::read_campaign;
using testing::run_cli;
using testing::stable;
using testing::temp_dir;
using testing::write_text;

const std::string kSrc = CVLA_SOURCE_DIR;
const std::string kPython = CVLA_PYTHON;

// Empty when the Debian Python packages are there; otherwise why the test skips.
std::string python_missing() {
  static const std::string why = [] {
    auto r = testing::run_cmd(kPython + " -c 'import websockets, msgpack, numpy'");
    if (r.rc == 0) return std::string();
    return "Debian's python3-websockets, python3-msgpack or python3-numpy is missing for " + kPython +
           " (scripts/install_deps.sh installs them): " + r.out.substr(0, r.out.find('\n'));
  }();
  return why;
}

#define REQUIRE_PYTHON()                                         \
  do {                                                           \
    if (!python_missing().empty()) GTEST_SKIP() << python_missing(); \
  } while (0)

// True once something accepts TCP connections on the port (or false after timeout_s).
bool wait_listening(int port, Proc& p, double timeout_s) {
  auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    if (remote::loopback_listening(port)) return true;
    if (!p.running()) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

// One HTTP GET on loopback; the whole answer.
std::string http_get(int port, const std::string& path) {
  int s = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(port);
  if (connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) return "";
  std::string req = "GET " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n";
  (void)!write(s, req.data(), req.size());
  std::string out;
  char buf[1024];
  ssize_t n;
  while ((n = read(s, buf, sizeof buf)) > 0) out.append(buf, n);
  close(s);
  return out;
}

struct Server {
  Proc proc;
  int port = 0;
  std::string dir;
  std::string url() const { return "ws://127.0.0.1:" + std::to_string(port); }
};

// Starts `python3 ARGS...` with PYTHONPATH=python and `{port}` in ARGS replaced by a free port.
std::unique_ptr<Server> start_server(const std::string& tag, std::vector<std::string> args) {
  auto s = std::make_unique<Server>();
  s->port = remote::free_loopback_port();
  s->dir = temp_dir("remote-" + tag);
  for (auto& a : args)
    if (a == "{port}") a = std::to_string(s->port);
  args.insert(args.begin(), kPython);
  setenv("PYTHONPATH", (kSrc + "/python").c_str(), 1);
  s->proc = Proc(args, s->dir + "/server.txt");
  if (!wait_listening(s->port, s->proc, 60)) {
    ADD_FAILURE() << tag << ": the server did not listen: " << s->proc.output();
    return nullptr;
  }
  return s;
}

std::unique_ptr<Server> rule_server(const std::string& tag, const std::vector<std::string>& extra = {}) {
  std::vector<std::string> a = {"-m", "criticvla_client", "serve", kSrc + "/examples/remote/rule_policy.py:RulePolicy",
                                "--port", "{port}"};
  for (const auto& e : extra) a.push_back(e);
  return start_server(tag, a);
}

std::unique_ptr<Server> fault_server(const std::string& mode, const std::vector<std::string>& extra = {}) {
  std::vector<std::string> a = {kSrc + "/tests/remote/fault_server.py", "--port", "{port}", "--mode", mode};
  for (const auto& e : extra) a.push_back(e);
  return start_server("fault-" + mode, a);
}

struct Drive {
  CliRun run;
  nlohmann::json rec;
};

Drive drive(const std::string& url, const std::string& extra = "", int route = 0, int seed = 1) {
  Drive d;
  d.run = run_cli("route run --suite smoke --route " + std::to_string(route) + " --seed " + std::to_string(seed) +
                  " --agent remote --set agent.url=" + url + " " + extra + " --json");
  try {
    d.rec = nlohmann::json::parse(d.run.out);
  } catch (const std::exception&) {
    d.rec = nlohmann::json::object();
  }
  return d;
}

std::string error_of(const nlohmann::json& rec) {
  if (!rec.contains("criticvla")) return "";
  return rec["criticvla"]["agent_stats"].value("error", std::string());
}

std::string status_of(const nlohmann::json& rec) { return rec.value("status", std::string("(no record)")); }

TEST(RemoteRoute, ControlActionsDriveASmokeRoute) {
  REQUIRE_PYTHON();
  auto s = rule_server("control");
  ASSERT_TRUE(s);
  EXPECT_NE(http_get(s->port, "/healthz").find("200 OK"), std::string::npos);
  Drive d = drive(s->url());
  ASSERT_EQ(d.run.code, 0) << d.run.err;
  EXPECT_EQ(status_of(d.rec), "Completed") << d.run.out;
  const auto& st = d.rec["criticvla"]["agent_stats"];
  EXPECT_EQ(st["server_name"], "rule_policy");
  EXPECT_EQ(st["server_version"], "1");
  EXPECT_EQ(st["action"], "control");
  // Asked at 10 Hz: one query every other agent step.
  EXPECT_EQ(st["queries"].get<int>(), (st["agent_steps"].get<int>() + 1) / 2);
}

TEST(RemoteRoute, PlanActionsWithImagesDriveASmokeRoute) {
  REQUIRE_PYTHON();
  auto s = rule_server("plan", {"--arg", "action=plan", "--arg", "image=64x128"});
  ASSERT_TRUE(s);
  Drive d = drive(s->url());
  ASSERT_EQ(d.run.code, 0) << d.run.err;
  EXPECT_EQ(status_of(d.rec), "Completed") << d.run.out;
  const auto& st = d.rec["criticvla"]["agent_stats"];
  EXPECT_EQ(st["action"], "plan");
  EXPECT_EQ(st["plans_with_text"], st["queries"]);
  EXPECT_EQ(st["critiques"], st["queries"]);  // the policy reports the image's mean pixel
  EXPECT_GT(st["queries"].get<int>(), 10);
}

TEST(RemoteRoute, SamePolicyAndSeedGiveTheSameRecordTwice) {
  REQUIRE_PYTHON();
  auto s = rule_server("twice", {"--arg", "action=plan"});
  ASSERT_TRUE(s);
  Drive a = drive(s->url(), "", 0, 7), b = drive(s->url(), "", 0, 7);
  ASSERT_EQ(a.run.code, 0) << a.run.err;
  ASSERT_EQ(b.run.code, 0) << b.run.err;
  EXPECT_EQ(status_of(a.rec), "Completed");
  EXPECT_EQ(stable(a.rec).dump(), stable(b.rec).dump());
}

TEST(RemoteRoute, IndependentServerFromTheDocsDrives) {
  REQUIRE_PYTHON();
  auto s = start_server("independent", {kSrc + "/tests/remote/independent_server.py", "{port}"});
  ASSERT_TRUE(s);
  Drive d = drive(s->url());
  ASSERT_EQ(d.run.code, 0) << d.run.err;
  EXPECT_EQ(status_of(d.rec), "Completed") << error_of(d.rec) << "\n" << s->proc.output();
  EXPECT_EQ(d.rec["criticvla"]["agent_stats"]["server_name"], "independent");
  EXPECT_EQ(d.rec["criticvla"]["agent_stats"]["plans_with_text"], d.rec["criticvla"]["agent_stats"]["queries"]);
}

TEST(RemoteRoute, PortedBenchAgentExampleDrives) {
  REQUIRE_PYTHON();
  auto s = start_server("benchagent", {"-m", "criticvla_client.bench_agent",
                                       kSrc + "/examples/remote/bench_agent_example.py:GpsFollower", "--port", "{port}"});
  ASSERT_TRUE(s);
  Drive d = drive(s->url());
  ASSERT_EQ(d.run.code, 0) << d.run.err;
  EXPECT_EQ(status_of(d.rec), "Completed") << error_of(d.rec) << "\n" << s->proc.output();
  EXPECT_EQ(d.rec["criticvla"]["agent_stats"]["server_name"], "GpsFollower");
}

// Every step fault: its status and the reason's text.
TEST(RemoteFaults, StepFaultsEndTheRouteAsAgentCrashed) {
  REQUIRE_PYTHON();
  struct Case {
    std::string mode, extra, reason;
    int answered;  // round trips that got an answer: five good ones, plus the bad answer if any
  };
  const std::vector<Case> cases = {
      {"text", "", "remote: server error: RuntimeError: injected fault at step 5", 5},
      {"badkey", "", "remote: action: unknown key 'gas'", 6},
      {"nan", "", "remote: action.steer: not finite (nan)", 6},
      {"hang", "--set agent.timeout_s=1", "remote: no action within agent.timeout_s = 1 s", 5},
      {"kill", "", "remote: connection to 127.0.0.1:", 5},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.mode);
    auto s = fault_server(c.mode);
    ASSERT_TRUE(s);
    Drive d = drive(s->url(), c.extra);
    EXPECT_EQ(d.run.code, 0) << d.run.err;
    EXPECT_EQ(status_of(d.rec), "Failed - Agent crashed");
    const std::string why = error_of(d.rec);
    EXPECT_EQ(why.rfind(c.reason, 0), 0u) << why;
    EXPECT_EQ(why.find('\n'), std::string::npos) << why;
    EXPECT_EQ(d.rec["criticvla"]["agent_stats"]["queries"], c.answered) << why;
  }
}

TEST(RemoteFaults, SetupFaultsAreOneLineErrors) {
  REQUIRE_PYTHON();
  auto nometa = fault_server("nometa");
  auto metalist = fault_server("metalist");
  ASSERT_TRUE(nometa && metalist);
  struct Case {
    std::string url, extra, reason;
  };
  const int dead = remote::free_loopback_port();
  const std::vector<Case> cases = {
      {"http://127.0.0.1:8000", "", "remote: agent.url 'http://127.0.0.1:8000': not a ws:// URL"},
      {"ws://127.0.0.1:" + std::to_string(dead), "", "remote: cannot connect to ws://127.0.0.1:" + std::to_string(dead) +
                                                         ": Connection refused"},
      {nometa->url(), "--set agent.connect_timeout_s=1",
       "remote: no metadata from " + nometa->url() + " within agent.connect_timeout_s = 1 s"},
      {metalist->url(), "", "remote: metadata: expected a msgpack map, got array"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.url);
    Drive d = drive(c.url, c.extra);
    EXPECT_NE(d.run.code, 0);
    EXPECT_EQ(status_of(d.rec), "Failed - Agent couldn't be set up");
    const std::string why = error_of(d.rec);
    EXPECT_EQ(why.rfind(c.reason, 0), 0u) << why;
    // stderr: one line naming the reason.
    EXPECT_EQ(std::count(d.run.err.begin(), d.run.err.end(), '\n'), 1) << d.run.err;
    EXPECT_NE(d.run.err.find(c.reason), std::string::npos) << d.run.err;
  }
  // A setting the agent does not declare is refused before anything runs: no record at all.
  Drive bogus = drive("ws://127.0.0.1:1", "--set agent.bogus=1");
  EXPECT_EQ(bogus.run.code, 2);
  EXPECT_TRUE(bogus.run.out.empty()) << bogus.run.out;
  EXPECT_NE(bogus.run.err.find("agent.bogus: unknown setting of agent 'remote'"), std::string::npos) << bogus.run.err;
}

std::vector<std::string> campaign_args(const std::string& spec, const std::string& db, int workers) {
  return {CVLA_BINARY, "campaign", "run", spec, "--db", db, "--workers", std::to_string(workers), "--progress", "quiet"};
}

// A smoke campaign of the remote agent against `url`, written to DIR/c.toml (the store DIR/c.db).
std::string remote_spec(const std::string& dir, const std::string& name, const std::string& routes, int retries,
                        const std::string& url) {
  const std::string spec = dir + "/c.toml";
  write_text(spec, "name = \"" + name + "\"\nsuite = \"smoke\"\nroutes = [" + routes +
                       "]\nseeds = [0]\nagent = \"remote\"\nretries = " + std::to_string(retries) +
                       "\n[settings]\n\"agent.url\" = \"" + url + "\"\n");
  return spec;
}

TEST(RemoteCampaign, TwoWorkersShareOneServerAndTheConfigNamesIt) {
  REQUIRE_PYTHON();
  auto s = rule_server("campaign");
  ASSERT_TRUE(s);
  const std::string spec = remote_spec(s->dir, "remote2", "0, 2", 1, s->url()), db = s->dir + "/c.db";
  Proc c(campaign_args(spec, db, 2), s->dir + "/campaign.txt");
  ASSERT_EQ(c.wait(600), 0) << c.output();
  auto stored = read_campaign(db, "remote2");
  ASSERT_TRUE(stored.finished);
  ASSERT_EQ(stored.results.size(), 2u);
  for (const auto& [key, recs] : stored.results) {
    ASSERT_EQ(recs.size(), 1u) << key;
    EXPECT_EQ(recs[0]["status"], "Completed") << key << ": " << error_of(recs[0]);
    EXPECT_EQ(recs[0]["criticvla"]["agent_stats"]["server_name"], "rule_policy");
  }
  // The summary and the report name the served model (pinned at planning).
  EXPECT_NE(c.output().find("default served by rule_policy 1 (" + s->url() + ")"), std::string::npos) << c.output();
  CliRun rep = run_cli("report --db " + db + " --out " + s->dir + "/site");
  ASSERT_EQ(rep.code, 0) << rep.err;
  std::ifstream page(s->dir + "/site/campaign-1.html");
  std::string html((std::istreambuf_iterator<char>(page)), std::istreambuf_iterator<char>());
  EXPECT_NE(html.find("served: rule_policy 1"), std::string::npos);
  // The plan pinned the server's metadata digest: the same campaign resumed against a server
  // with other metadata is refused.
  s.reset();
  auto other = rule_server("campaign-other", {"--arg", "speed=5", "--arg", "action=plan"});
  ASSERT_TRUE(other);
  remote_spec(std::filesystem::path(spec).parent_path().string(), "remote2", "0, 2", 1, other->url());
  auto again = campaign_args(spec, db, 1);
  again.push_back("--resume");
  Proc r(again, other->dir + "/resume.txt");
  EXPECT_NE(r.wait(300), 0) << r.output();
  EXPECT_NE(r.output().find("agent.server_digest"), std::string::npos) << r.output();
}

// A server that fails the first episode: the route ends "Failed - Agent crashed", the coordinator
// counts a failed attempt and runs it again; the second attempt's record is the one stored.
TEST(RemoteCampaign, AServerThatFailsOnceCompletesWithTheRetry) {
  REQUIRE_PYTHON();
  auto s = fault_server("textonce");
  ASSERT_TRUE(s);
  const std::string spec = remote_spec(s->dir, "retry", "0", 2, s->url()), db = s->dir + "/c.db";
  Proc c(campaign_args(spec, db, 1), s->dir + "/campaign.txt");
  ASSERT_EQ(c.wait(600), 0) << c.output();
  EXPECT_NE(c.output().find("Failed - Agent crashed"), std::string::npos) << c.output();
  EXPECT_NE(c.output().find("re-queued (attempt 2 of 2)"), std::string::npos) << c.output();
  auto stored = read_campaign(db, "retry");
  ASSERT_TRUE(stored.finished);
  ASSERT_EQ(stored.results.size(), 1u);
  const auto& recs = stored.results.begin()->second;
  ASSERT_EQ(recs.size(), 1u);  // stored once: the retry's
  EXPECT_EQ(recs[0]["status"], "Completed") << error_of(recs[0]);
  EXPECT_EQ(recs[0]["criticvla"]["attempt"], 2);
}

TEST(RemoteCampaign, PlanningNeedsTheServer) {
  REQUIRE_PYTHON();
  const std::string dir = temp_dir("remote-plan");
  const int dead = remote::free_loopback_port();
  write_text(dir + "/c.toml", "name = \"nosrv\"\nsuite = \"smoke\"\nroutes = [0]\nseeds = [0]\nagent = \"remote\"\n"
                              "[settings]\n\"agent.url\" = \"ws://127.0.0.1:" + std::to_string(dead) + "\"\n");
  CliRun r = run_cli("campaign plan " + dir + "/c.toml");
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.err.find("Connection refused"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}

}  // namespace
}  // namespace cvla
