// A thin skin over cppzmq for the campaign sockets (used by protocol/zmq_link and the
// coordinator's ZAP handler).
//
// Contract:
// - Sends and receives never block and never throw for the ordinary cases: "would block"
//   (EAGAIN: high-water mark, no peer yet, nothing to read) and "unreachable" (EHOSTUNREACH from a
//   ROUTER_MANDATORY socket) are values of Io, as cppzmq's own send_result_t/recv_result_t make
//   EAGAIN an empty optional. Anything else is Io::Error with the zmq message; context
//   termination is Io::Error too.
// - Key files hold one Z85 CURVE key (40 characters) on the first line that is neither empty nor
//   a '#' comment; read_key_file() checks that it decodes.
#pragma once
#include <string>
#include <vector>
#include <zmq.hpp>

#include "core/status.h"
#include "protocol/link.h"

namespace cvla::zmqx {

using proto::Io;

struct Sent {
  Io code = Io::Ok;
  std::string text;  // zmq's reason when code == Error
};

struct Received {
  Io code = Io::WouldBlock;
  std::vector<std::string> frames;
  std::string text;
};

Sent send_frames(zmq::socket_t& s, const std::vector<std::string>& frames);
Received try_recv(zmq::socket_t& s);

// Waits until one of the sockets (or the plain file descriptor `fd`, when >= 0: it comes last in
// the answer) is readable or the timeout passes; returns which are readable. An interrupted wait
// (EINTR: a signal) returns all false.
std::vector<bool> wait_readable(const std::vector<zmq::socket_t*>& socks, int timeout_ms, int fd = -1);

bool valid_z85_key(const std::string& k);
Result<std::string> read_key_file(const std::string& path);
// The Z85 public key of a Z85 secret key.
Result<std::string> public_from_secret(const std::string& secret_z85);

}  // namespace cvla::zmqx
