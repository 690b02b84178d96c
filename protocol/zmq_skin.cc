#include "protocol/zmq_skin.h"

#include <zmq.h>

#include <fstream>
#include <zmq_addon.hpp>

namespace cvla::zmqx {

Sent send_frames(zmq::socket_t& s, const std::vector<std::string>& frames) {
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

Received try_recv(zmq::socket_t& s) {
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

std::vector<bool> wait_readable(const std::vector<zmq::socket_t*>& socks, int timeout_ms, int fd) {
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

bool valid_z85_key(const std::string& k) {
  if (k.size() != 40) return false;
  uint8_t bin[32];
  return zmq_z85_decode(bin, k.c_str()) != nullptr;
}

Result<std::string> read_key_file(const std::string& path) {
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

Result<std::string> public_from_secret(const std::string& secret_z85) {
  char pub[41] = {0};
  if (!valid_z85_key(secret_z85) || zmq_curve_public(pub, secret_z85.c_str()) != 0)
    return Status::error("not a CURVE secret key");
  return std::string(pub);
}

}  // namespace cvla::zmqx
