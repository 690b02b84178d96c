// The Link over ZeroMQ: one ROUTER at the coordinator (peers are routing ids), one DEALER per
// worker. Every message is one frame (at the ROUTER: [routing id, body]).
//
// Contract:
// - open() sets the socket up (options, CURVE keys) without binding or connecting; bind() and
//   connect() follow. Errors are one line with zmq's reason.
// - ROUTER: unknown peers are Unreachable (ROUTER_MANDATORY), a reconnecting peer with a known
//   id takes its place (ROUTER_HANDOVER); with a CURVE secret it is a CURVE server in ZAP domain
//   "criticvla" (the owner runs the ZAP handler in the same context, coordinator/curve.h).
// - DEALER: queues only on a live connection (stale beats are dropped) and reconnects by itself.
//   With CURVE keys it watches the handshake: a refused key or a CURVE mismatch makes the link
//   broken(); a failure before any handshake succeeded is told to `note` (a wrong server key:
//   it keeps retrying).
// - ctx nullptr: the link has a context of its own, and close() waits up to flush_ms for it.
#pragma once
#include <functional>
#include <memory>
#include <string>
#include <zmq.hpp>

#include "protocol/link.h"

namespace cvla::proto {

class ZmqLink final : public Link {
 public:
  struct Options {
    bool router = false;      // the coordinator's end; else a worker's DEALER
    std::string routing_id;   // DEALER: this worker's id
    // CURVE (Z85): ROUTER: the server's secret key; DEALER: its own secret key and the server's
    // public key. Empty: no CURVE.
    std::string curve_secret, curve_server_public;
    std::function<void(const std::string&)> note;  // DEALER: handshake trouble worth a line
  };

  static Result<std::unique_ptr<ZmqLink>> open(zmq::context_t* ctx, const Options& opt);
  ~ZmqLink() override { close(0); }
  ZmqLink(const ZmqLink&) = delete;
  ZmqLink& operator=(const ZmqLink&) = delete;

  // The endpoint as bound (a "*" port resolved).
  Result<std::string> bind(const std::string& endpoint);
  Status connect(const std::string& endpoint);

  Io send(const std::string& peer, const std::string& body) override;
  std::optional<Packet> receive() override;
  bool wait(int timeout_ms, int fd) override;
  Status broken() const override { return broken_; }
  void close(int flush_ms) override;

 private:
  ZmqLink() = default;
  void read_monitor();

  std::unique_ptr<zmq::context_t> own_ctx_;
  zmq::context_t* ctx_ = nullptr;
  bool router_ = false;
  std::unique_ptr<zmq::socket_t> sock_, mon_;
  std::string endpoint_;
  bool handshake_ok_ = false;
  Status broken_;
  std::function<void(const std::string&)> note_;
};

}  // namespace cvla::proto
