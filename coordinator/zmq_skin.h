// A thin skin over cppzmq for the campaign sockets, header-only (used by coordinator/ and worker/).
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
#include <zmq.h>

#include <fstream>
#include <optional>
#include <string>
#include <vector>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "core/status.h"

namespace cvla::zmqx {

enum class Io { Ok, WouldBlock, Unreachable, Error };

struct Sent {
  Io code = Io::Ok;
  std::string text;  // zmq's reason when code == Error
};

struct Received {
  Io code = Io::WouldBlock;
  std::vector<std::string> frames;
  std::string text;
};

inline Sent send_frames(zmq::socket_t& s, const std::vector<std::string>& frames) {
  try {
    std::vector<zmq::const_buffer> bufs;
    bufs.reserve(frames.size());
    for (const auto& f : frames) bufs.emplace_back(f.data(), f.size());
    auto r = zmq::send_multipart(s, bufs, zmq::send_flags::dontwait);
    if (!r) return {Io::WouldBlock, ""};
    return {Io::Ok, ""};
  } catch (const zmq::error_t& e) {
    if (e.num() == EHOSTUNREACH) return {Io::Unreachable, e.what()};
    if (e.num() == EAGAIN) return {Io::WouldBlock, ""};
    return {Io::Error, e.what()};
  }
}

inline Received try_recv(zmq::socket_t& s) {
  Received out;
  try {
    std::vector<zmq::message_t> parts;
    auto r = zmq::recv_multipart(s, std::back_inserter(parts), zmq::recv_flags::dontwait);
    if (!r) return out;  // WouldBlock
    out.code = Io::Ok;
    out.frames.reserve(parts.size());
    for (auto& p : parts) out.frames.emplace_back(static_cast<const char*>(p.data()), p.size());
  } catch (const zmq::error_t& e) {
    out.code = e.num() == EAGAIN ? Io::WouldBlock : Io::Error;
    out.text = e.what();
  }
  return out;
}

// Waits until one of the sockets (or the plain file descriptor `fd`, when >= 0: it comes last in
// the answer) is readable or the timeout passes; returns which are readable. An interrupted wait
// (EINTR: a signal) returns all false.
inline std::vector<bool> wait_readable(const std::vector<zmq::socket_t*>& socks, int timeout_ms, int fd = -1) {
  std::vector<zmq::pollitem_t> items;
  for (auto* s : socks) items.push_back({s->handle(), 0, ZMQ_POLLIN, 0});
  if (fd >= 0) items.push_back({nullptr, fd, ZMQ_POLLIN, 0});
  // One flag per socket, then one for `fd` when given (a drained eventfd must be read, or every
  // later poll returns at once and the caller spins).
  std::vector<bool> out(items.size(), false);
  try {
    zmq::poll(items.data(), items.size(), std::chrono::milliseconds(timeout_ms));
  } catch (const zmq::error_t&) {
    return out;
  }
  for (size_t i = 0; i < items.size(); ++i) out[i] = (items[i].revents & ZMQ_POLLIN) != 0;
  return out;
}

inline bool valid_z85_key(const std::string& k) {
  if (k.size() != 40) return false;
  uint8_t bin[32];
  return zmq_z85_decode(bin, k.c_str()) != nullptr;
}

inline Result<std::string> read_key_file(const std::string& path) {
  std::ifstream f(path);
  if (!f) return Status::error(path + ": cannot read the key file");
  std::string line;
  while (std::getline(f, line)) {
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ' || line.back() == '\t')) line.pop_back();
    size_t b = line.find_first_not_of(" \t");
    if (b == std::string::npos || line[b] == '#') continue;
    line = line.substr(b);
    if (!valid_z85_key(line)) return Status::error(path + ": not a Z85 CURVE key (expected 40 Z85 characters)");
    return line;
  }
  return Status::error(path + ": no key in the file");
}

// The Z85 public key of a Z85 secret key.
inline Result<std::string> public_from_secret(const std::string& secret_z85) {
  char pub[41] = {0};
  if (!valid_z85_key(secret_z85) || zmq_curve_public(pub, secret_z85.c_str()) != 0)
    return Status::error("not a CURVE secret key");
  return std::string(pub);
}

}  // namespace cvla::zmqx
