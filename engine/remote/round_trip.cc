#include "engine/remote/round_trip.h"

#include <fmt/format.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <random>

#include "engine/remote/observation.h"
#include "engine/remote/policy_client.h"

namespace cvla::remote {

namespace {
sockaddr_in loopback(int port) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<uint16_t>(port));
  return a;
}
}  // namespace

int free_loopback_port() {
  int s = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a = loopback(0);
  socklen_t n = sizeof a;
  int port = 0;
  if (bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 && getsockname(s, reinterpret_cast<sockaddr*>(&a), &n) == 0)
    port = ntohs(a.sin_port);
  close(s);
  return port;
}

bool loopback_listening(int port) {
  int s = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a = loopback(port);
  bool ok = connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  close(s);
  return ok;
}

Result<RoundTrips> time_round_trips(const std::string& url, int warmup, int steps, double connect_timeout_s) {
  auto c = PolicyClient::connect(url, deadline_in(connect_timeout_s));
  if (!c) return c.status();
  const ServerInfo& info = (*c)->server();
  RoundTrips out;
  out.server = info.name + " " + info.version;
  if (!info.cameras.empty()) out.height = info.height, out.width = info.width;
  SensorFrame f;
  f.front.width = 256, f.front.height = 128;
  f.front.data.resize(256 * 128 * 3);
  std::mt19937 rng(1);
  for (auto& b : f.front.data) b = static_cast<uint8_t>(rng());
  f.rear = f.front;
  f.speed = 5;
  f.target_points = {Vec2(5, 0), Vec2(15, 0.5), Vec2(30, 1), Vec2(50, 2)};
  EpisodeInfo ep;
  ep.suite = "bench";
  Writer w;
  std::vector<uint8_t> scratch;
  for (int i = 0; i < warmup + steps; ++i) {
    const auto t0 = Clock::now();
    f.step = i;
    f.time = 0.1 * i;
    if (Status st = encode_observation(f, i, info, ep, &w, &scratch); !st) return st;
    if (i == 0) out.observation_bytes = w.bytes().size();
    auto m = (*c)->infer(w.bytes(), deadline_in(30), "30 s");
    if (!m) return m.status();
    auto a = decode_action(m->root(), info.action);
    if (!a) return a.status();
    if (i >= warmup) out.ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
  }
  (*c)->close();
  return out;
}

}  // namespace cvla::remote
