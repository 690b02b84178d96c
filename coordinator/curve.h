// CurveZMQ for remote workers: key pairs on disk and the ZAP handler that admits only known
// worker keys.
//
// Contract:
// - write_keypair(dir, name) makes a fresh pair with zmq_curve_keypair and writes
//   DIR/NAME.pub (mode 0644) and DIR/NAME.secret (mode 0600), one Z85 key each after a comment
//   line; it never overwrites an existing file unless `force`.
// - load_allowed_keys(dir) reads every DIR/*.pub; an unreadable or malformed file is an error
//   naming it; an empty folder is an error (no worker could ever connect).
// - ZapHandler answers ZAP requests (RFC 27, inproc://zeromq.zap.01) on its own thread in the
//   given context: mechanism CURVE with a public key in the allowed set -> 200, anything else ->
//   400. It must be started before the CURVE server socket binds and stopped before the context
//   is closed. Refusals are queued for the owner to print (drain_refusals), so only the owner's
//   thread writes to the terminal.
#pragma once
#include <atomic>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "core/status.h"

namespace cvla {

struct KeyPair {
  std::string public_z85, secret_z85;
};

Result<KeyPair> make_keypair();
// Writes the pair; returns the public key.
Result<KeyPair> write_keypair(const std::string& dir, const std::string& name, bool force);
Result<std::set<std::string>> load_allowed_keys(const std::string& dir);

class ZapHandler {
 public:
  ZapHandler() = default;
  ~ZapHandler() { stop(); }
  ZapHandler(const ZapHandler&) = delete;
  ZapHandler& operator=(const ZapHandler&) = delete;

  // Binds inproc://zeromq.zap.01 in `ctx` (synchronously, so a later bind of the server socket
  // finds it) and starts the thread.
  Status start(zmq::context_t& ctx, std::set<std::string> allowed);
  void stop();
  // Human-readable lines about refused peers since the last call.
  std::vector<std::string> drain_refusals();
  int accepted() const { return accepted_.load(); }
  int refused() const { return refused_.load(); }

 private:
  void loop();
  std::unique_ptr<zmq::socket_t> sock_;
  std::set<std::string> allowed_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<int> accepted_{0}, refused_{0};
  std::mutex mu_;
  std::vector<std::string> refusals_;
};

}  // namespace cvla
