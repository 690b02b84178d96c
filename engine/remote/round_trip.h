// Round-trip timing of a policy server (criticvla bench remote): one connection, `steps`
// observations of a synthetic frame (a 256 x 128 BGR camera resized to the server's image size,
// four target points), each answered and decoded as the remote agent does. No msgpack or Beast
// in this header.
#pragma once
#include <string>
#include <vector>

#include "core/status.h"

namespace cvla::remote {

struct RoundTrips {
  std::string server;         // "name version"
  int height = 0, width = 0;  // the image size the server asked for (0 x 0: no camera)
  size_t observation_bytes = 0;
  std::vector<double> ms;     // per step: encode + send + server + receive + decode
};

// Loopback helpers for whoever starts a local policy server (the bench, the tests): a port the
// kernel reports free now, and whether something accepts TCP connections on a loopback port.
int free_loopback_port();
bool loopback_listening(int port);

// Connects to `url` (within connect_timeout_s) and times `steps` round trips after `warmup`
// untimed ones. One-line error on any failure.
Result<RoundTrips> time_round_trips(const std::string& url, int warmup, int steps, double connect_timeout_s = 20);

}  // namespace cvla::remote
