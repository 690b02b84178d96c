// The wire protocol: every message type round-trips, another protocol version and malformed
// bodies are refused with one line, and the decoder survives random and mutated input (a
// deterministic fuzz of the decoder).
#include <gtest/gtest.h>

#include <sys/eventfd.h>
#include <unistd.h>

#include <random>

#include "protocol/protocol.h"
#include "protocol/zmq_skin.h"

namespace cvla::proto {
namespace {

Message sample(Type t) {
  Message m = make(t);
  switch (t) {
    case Type::Ready:
      m.worker = "local-1";
      m.host = "h";
      m.pid = 4242;
      m.kinds = {"route"};
      m.job_id = "7:3";
      m.slots = 8;
      m.queued = {"7:4", "7:5"};
      break;
    case Type::Job:
      m.job.id = "7:3";
      m.job.kind = "route";
      m.job.suite = "smoke";
      m.job.route = 3;
      m.job.seed = 18446744073709551615ull;  // the full seed range survives JSON
      m.job.agent = "cruise";
      m.job.settings = {{"agent.speed", "6"}, {"sim.camera", "off"}};
      m.job.attempt = 2;
      m.job.timeout_s = 90.5;
      m.heartbeat_s = 0.25;
      m.dead_beats = 5;
      break;
    case Type::Heartbeat:
      m.job_id = "7:3";
      m.heartbeat_s = 1;
      m.dead_beats = 4;
      break;
    case Type::Result:
      m.job_id = "7:3";
      m.record = {{"status", "Completed"}, {"scores", {{"score_composed", 100.0}}}};
      break;
    case Type::Ack:
      m.job_id = "7:3";
      break;
    case Type::Error:
      m.job_id = "7:3";
      m.error_class = "unknown_kind";
      m.text = "unknown job kind 'annotate'";
      m.fatal = true;
      break;
    case Type::Stop:
      m.text = "campaign finished";
      break;
  }
  return m;
}

TEST(Protocol, EveryTypeRoundTrips) {
  for (Type t : {Type::Ready, Type::Job, Type::Heartbeat, Type::Result, Type::Ack, Type::Error, Type::Stop}) {
    Message m = sample(t);
    std::string body = encode(m);
    auto d = decode(body);
    ASSERT_TRUE(d) << to_string(t) << ": " << d.message();
    EXPECT_EQ(d->type, t);
    EXPECT_EQ(d->version, kProtocolVersion);
    EXPECT_EQ(d->worker, m.worker);
    EXPECT_EQ(d->host, m.host);
    EXPECT_EQ(d->pid, m.pid);
    EXPECT_EQ(d->kinds, m.kinds);
    EXPECT_EQ(d->slots, m.slots);
    EXPECT_EQ(d->queued, m.queued);
    if (t == Type::Job) {
      EXPECT_TRUE(d->job == m.job);
    }
    EXPECT_EQ(d->heartbeat_s, m.heartbeat_s);
    EXPECT_EQ(d->dead_beats, m.dead_beats);
    EXPECT_EQ(d->job_id, m.job_id);
    EXPECT_EQ(d->record, m.record);
    EXPECT_EQ(d->error_class, m.error_class);
    EXPECT_EQ(d->text, m.text);
    EXPECT_EQ(d->fatal, m.fatal);
    EXPECT_EQ(encode(*d), body);  // stable encoding
    auto j = nlohmann::json::parse(body);
    EXPECT_EQ(j["version"], kProtocolVersion);
    EXPECT_EQ(j["type"], to_string(t));
  }
}

TEST(Protocol, AnotherVersionIsRefused) {
  auto j = nlohmann::json::parse(encode(sample(Type::Ready)));
  j["version"] = kProtocolVersion + 1;
  auto d = decode(j.dump());
  ASSERT_FALSE(d);
  EXPECT_EQ(d.message().rfind("protocol version 2 not supported", 0), 0u) << d.message();
  j["version"] = 0;
  EXPECT_FALSE(decode(j.dump()));
  j["version"] = "1";
  EXPECT_FALSE(decode(j.dump()));
  j.erase("version");
  auto e = decode(j.dump());
  ASSERT_FALSE(e);
  EXPECT_NE(e.message().find("missing field 'version'"), std::string::npos);
}

TEST(Protocol, MalformedBodiesGiveOneLineNamingTheField) {
  struct Case {
    std::string body, needle;
  };
  std::vector<Case> cases = {
      {"", "not JSON"},
      {"{", "not JSON"},
      {"[1,2]", "not a JSON object"},
      {R"({"version":1})", "missing field 'type'"},
      {R"({"version":1,"type":"hello"})", "unknown type 'hello'"},
      {R"({"version":1,"type":7})", "field 'type': expected a string"},
      {R"({"version":1,"type":"ready","worker":"w","host":"h","pid":-3,"kinds":["route"]})", "field 'pid'"},
      {R"({"version":1,"type":"ready","worker":"w","host":"h","pid":3,"kinds":"route"})", "field 'kinds'"},
      {R"({"version":1,"type":"ready","worker":"w","host":"h","pid":3,"kinds":["route"],"slots":0})", "field 'slots'"},
      {R"({"version":1,"type":"ready","worker":"w","host":"h","pid":3,"kinds":["route"],"slots":2.5})", "field 'slots'"},
      {R"({"version":1,"type":"ready","worker":"w","host":"h","pid":3,"kinds":["route"],"queued":[1]})", "field 'queued'"},
      {R"({"version":1,"type":"job"})", "missing field 'job'"},
      {R"({"version":1,"type":"job","job":[]})", "field 'job': expected an object"},
      {R"({"version":1,"type":"job","job":{"id":"1:2","kind":"route","suite":"smoke","route":2,"seed":-1,"agent":"cruise","settings":{},"attempt":1,"timeout_s":1}})",
       "field 'job.seed'"},
      {R"({"version":1,"type":"job","job":{"id":"1:2","kind":"route","suite":"smoke","route":2,"seed":1,"agent":"cruise","settings":{"a":1},"attempt":1,"timeout_s":1}})",
       "field 'job.settings'"},
      {R"({"version":1,"type":"job","job":{"id":"1:2","kind":"route","suite":"smoke","route":2,"seed":1,"agent":"cruise","settings":{},"attempt":0,"timeout_s":1}})",
       "field 'job.attempt'"},
      {R"({"version":1,"type":"result","job_id":"1:2","record":"x"})", "field 'record': expected an object"},
      {R"({"version":1,"type":"ack"})", "malformed ack message: missing field 'job_id'"},
      {R"({"version":1,"type":"error","job_id":"","class":"crash","text":"t","fatal":"yes"})", "field 'fatal'"},
  };
  for (const auto& c : cases) {
    auto d = decode(c.body);
    ASSERT_FALSE(d) << c.body;
    EXPECT_NE(d.message().find(c.needle), std::string::npos) << c.body << " -> " << d.message();
    EXPECT_EQ(d.message().find('\n'), std::string::npos);
  }
  // Extra fields are ignored (additions within a version stay compatible).
  auto j = nlohmann::json::parse(encode(sample(Type::Ack)));
  j["future_field"] = {1, 2, 3};
  EXPECT_TRUE(decode(j.dump()));
}

// A version-1 worker from before prefetch announces no slots: it decodes as 0 (one job at a
// time), and a ready without slots encodes without the field, as such a worker sends it.
TEST(Protocol, ReadyWithoutSlotsIsAWorkerOfOneJobAtATime) {
  auto d = decode(R"({"version":1,"type":"ready","worker":"w","host":"h","pid":3,"kinds":["route"],"job_id":""})");
  ASSERT_TRUE(d) << d.message();
  EXPECT_EQ(d->slots, 0);
  EXPECT_TRUE(d->queued.empty());
  auto j = nlohmann::json::parse(encode(*d));
  EXPECT_FALSE(j.contains("slots"));
  EXPECT_FALSE(j.contains("queued"));
}

TEST(Protocol, DecoderSurvivesRandomAndMutatedInput) {
  std::mt19937 rng(12345);
  std::vector<std::string> seeds;
  for (Type t : {Type::Ready, Type::Job, Type::Heartbeat, Type::Result, Type::Ack, Type::Error, Type::Stop})
    seeds.push_back(encode(sample(t)));
  int accepted = 0;
  for (int i = 0; i < 30000; ++i) {
    std::string s;
    if (i % 4 == 0) {  // random bytes
      s.resize(rng() % 200);
      for (auto& c : s) c = static_cast<char>(rng());
    } else {  // a valid message with a few bytes changed, cut, or duplicated
      s = seeds[rng() % seeds.size()];
      int edits = 1 + rng() % 4;
      for (int e = 0; e < edits && !s.empty(); ++e) {
        size_t p = rng() % s.size();
        switch (rng() % 4) {
          case 0: s[p] = static_cast<char>(rng()); break;
          case 1: s.erase(p, 1 + rng() % 8); break;
          case 2: s.insert(p, s.substr(p, 1 + rng() % 16)); break;
          case 3: s[p] = "{}[]\":,0-e"[rng() % 10]; break;
        }
      }
    }
    auto d = decode(s);  // must not throw or crash
    if (d) {
      ++accepted;
      EXPECT_TRUE(decode(encode(*d)));  // whatever is accepted re-encodes to something valid
    }
  }
  EXPECT_GT(accepted, 0);
  // Deep nesting and a huge body are refused without trouble.
  EXPECT_FALSE(decode(std::string(100000, '[') + std::string(100000, ']')));
  EXPECT_FALSE(decode(std::string(kMaxBodyBytes + 1, ' ')));
}

// The worker waits on its socket and on an eventfd its job thread signals. The answer has a flag
// for the fd too (it once had only the sockets', so the fd was never drained and the worker's
// loop spun at full speed beside every running job, halving a 2-worker campaign's throughput).
TEST(ZmqSkin, WaitReadableFlagsTheFileDescriptorLast) {
  zmq::context_t ctx;
  zmq::socket_t a(ctx, zmq::socket_type::pair), b(ctx, zmq::socket_type::pair);
  a.bind("inproc://wait-readable");
  b.connect("inproc://wait-readable");
  int fd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  ASSERT_GE(fd, 0);
  auto quiet = zmqx::wait_readable({&a}, 0, fd);
  ASSERT_EQ(quiet.size(), 2u);
  EXPECT_FALSE(quiet[0]);
  EXPECT_FALSE(quiet[1]);
  uint64_t one = 1;
  ASSERT_EQ(write(fd, &one, sizeof one), static_cast<ssize_t>(sizeof one));
  auto woken = zmqx::wait_readable({&a}, 1000, fd);
  ASSERT_EQ(woken.size(), 2u);
  EXPECT_FALSE(woken[0]);
  EXPECT_TRUE(woken[1]);
  uint64_t n = 0;
  ASSERT_EQ(read(fd, &n, sizeof n), static_cast<ssize_t>(sizeof n));
  EXPECT_FALSE(zmqx::wait_readable({&a}, 0, fd)[1]);  // drained: quiet again
  ASSERT_EQ(zmqx::send_frames(b, {"x"}).code, zmqx::Io::Ok);
  auto msg = zmqx::wait_readable({&a}, 1000, fd);
  EXPECT_TRUE(msg[0]);
  EXPECT_FALSE(msg[1]);
  EXPECT_EQ(zmqx::wait_readable({&a}, 0).size(), 1u);  // no fd: one flag per socket
  close(fd);
}

TEST(Protocol, JobIds) {
  int64_t run = 0;
  int route = 0;
  EXPECT_EQ(job_id(12, 5), "12:5");
  EXPECT_TRUE(parse_job_id("12:5", &run, &route));
  EXPECT_EQ(run, 12);
  EXPECT_EQ(route, 5);
  for (const char* bad : {"", ":", "1:", ":2", "a:1", "1:b", "1:2:3", "-1:2", "1:-2", "1 :2", "99999999999999999999999:1"})
    EXPECT_FALSE(parse_job_id(bad, &run, &route)) << bad;
}

}  // namespace
}  // namespace cvla::proto
