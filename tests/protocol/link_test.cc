// The Link over real ZeroMQ sockets on loopback: packets name their peer at the coordinator's
// end, a message that is not one frame arrives as an error its sender can be answered with, an
// unknown peer is unreachable, and wait() flags the file descriptor. The faulty Link doubles and
// drops what it is told to and nothing else.
#include <gtest/gtest.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include <chrono>

#include "protocol/zmq_link.h"
#include "protocol/zmq_skin.h"
#include "tests/protocol/faulty_link.h"

namespace cvla::proto {
namespace {

// The next packet within a generous bound.
std::optional<Packet> next(Link& l) {
  for (int i = 0; i < 500; ++i) {
    if (auto p = l.receive()) return p;
    l.wait(20, -1);
  }
  return std::nullopt;
}

struct Pair {
  zmq::context_t ctx{1};
  std::unique_ptr<ZmqLink> coord, worker;
  std::string endpoint;

  Pair() {
    ZmqLink::Options ro;
    ro.router = true;
    auto r = ZmqLink::open(&ctx, ro);
    EXPECT_TRUE(r) << r.message();
    coord = std::move(*r);
    auto ep = coord->bind("tcp://127.0.0.1:*");
    EXPECT_TRUE(ep) << ep.message();
    endpoint = *ep;
    ZmqLink::Options wo;
    wo.routing_id = "w-1";
    auto w = ZmqLink::open(nullptr, wo);
    EXPECT_TRUE(w) << w.message();
    worker = std::move(*w);
    EXPECT_TRUE(worker->connect(endpoint));
  }
};

// DEALER with `immediate` queues nothing before the connection is up: send until it goes.
void send_until_ok(Link& l, const std::string& peer, const Message& m) {
  for (int i = 0; i < 500 && send(l, peer, m) != Io::Ok; ++i) l.wait(10, -1);
}

TEST(Link, PacketsNameTheirPeerAndAnswersReachIt) {
  Pair p;
  EXPECT_NE(p.endpoint.find("tcp://127.0.0.1:"), std::string::npos);
  send_until_ok(*p.worker, "", make(Type::Heartbeat));
  auto in = next(*p.coord);
  ASSERT_TRUE(in);
  EXPECT_EQ(in->peer, "w-1");
  EXPECT_TRUE(in->error.empty());
  auto m = decode(in->body);
  ASSERT_TRUE(m) << m.message();
  EXPECT_EQ(m->type, Type::Heartbeat);

  Message ack = make(Type::Ack);
  ack.job_id = "1:2";
  EXPECT_EQ(send(*p.coord, "w-1", ack), Io::Ok);
  auto back = next(*p.worker);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->peer, "");
  EXPECT_EQ(decode(back->body)->job_id, "1:2");
  EXPECT_EQ(send(*p.coord, "nobody", ack), Io::Unreachable);
  EXPECT_TRUE(p.worker->broken());  // no CURVE: nothing to refuse
}

TEST(Link, SeveralFramesArriveAsAnErrorNamingTheSender) {
  Pair p;
  zmq::socket_t raw(p.ctx, zmq::socket_type::dealer);
  raw.set(zmq::sockopt::routing_id, "raw");
  raw.set(zmq::sockopt::linger, 0);
  raw.connect(p.endpoint);
  ASSERT_EQ(zmqx::send_frames(raw, {"a", "b"}).code, Io::Ok);
  auto in = next(*p.coord);
  ASSERT_TRUE(in);
  EXPECT_EQ(in->peer, "raw");
  EXPECT_EQ(in->error, "malformed message: expected one body frame");
  EXPECT_TRUE(in->body.empty());
}

TEST(Link, WaitFlagsTheFileDescriptor) {
  Pair p;
  int fd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  ASSERT_GE(fd, 0);
  EXPECT_FALSE(p.worker->wait(0, fd));
  uint64_t one = 1;
  ASSERT_EQ(write(fd, &one, sizeof one), static_cast<ssize_t>(sizeof one));
  EXPECT_TRUE(p.worker->wait(1000, fd));
  close(fd);
}

TEST(FaultyLink, DoublesAndDropsOnlyWhatItIsTold) {
  Pair p;
  testing::FaultyLink faulty(*p.worker);
  faulty.duplicate(Type::Result);
  faulty.drop(Type::Heartbeat, 1);
  Message res = make(Type::Result);
  res.job_id = "1:0";
  res.record = nlohmann::json::object();
  EXPECT_EQ(send(faulty, "", make(Type::Heartbeat)), Io::Ok);  // lost
  send_until_ok(faulty, "", res);
  send_until_ok(faulty, "", make(Type::Stop));
  std::vector<Type> got;
  while (got.size() < 3) {
    auto in = next(*p.coord);
    ASSERT_TRUE(in);
    got.push_back(decode(in->body)->type);
  }
  EXPECT_EQ(got, (std::vector<Type>{Type::Result, Type::Result, Type::Stop}));
  EXPECT_EQ(faulty.duplicated(), 1);
  EXPECT_EQ(faulty.dropped(), 1);
}

}  // namespace
}  // namespace cvla::proto
