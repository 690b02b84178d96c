// A blocking WebSocket (RFC 6455) client over Boost.Beast in which every call has a deadline.
//
// Contract:
//  - connect(), send_binary() and receive() return by their deadline, whatever the peer does (a
//    peer that accepts and never answers, stops reading, or sends half a frame). They never throw.
//  - After any failure or timeout the connection is closed; every later call fails at once with
//    the first failure's message. close() is polite (a close frame, bounded wait) and idempotent.
//  - Frames: binary out, unmasked by the server / masked by us (Beast), no compression, no size
//    limit on incoming messages. A text message comes back as WsMessage::text = true.
//  - Not thread-safe; one connection per object.
// Beast stays in the .cc: this header costs nothing to include.
#pragma once
#include <chrono>
#include <memory>
#include <string>
#include <string_view>

#include "core/status.h"

namespace cvla::remote {

using Clock = std::chrono::steady_clock;
using Deadline = Clock::time_point;
// now + seconds (seconds <= 0: now).
Deadline deadline_in(double seconds);

struct WsUrl {
  std::string host;    // name or address, without brackets
  std::string port;    // "80" when the URL has none
  std::string target;  // "/" when the URL has none
  std::string text;    // the URL as given
};
// ws://host[:port][/path]; `field` names the setting in the error (e.g. "agent.url").
Result<WsUrl> parse_ws_url(std::string_view url, std::string_view field);

struct WsMessage {
  bool text = false;
  std::string data;
};

class WsClient {
 public:
  WsClient();
  ~WsClient();
  WsClient(const WsClient&) = delete;
  WsClient& operator=(const WsClient&) = delete;

  // Resolve, TCP connect (TCP_NODELAY), WebSocket handshake. Error e.g. "cannot connect to
  // 127.0.0.1:8000: Connection refused" or "... timed out after 2 s".
  Status connect(const WsUrl& url, Deadline deadline);
  Status send_binary(std::string_view data, Deadline deadline);
  // The next whole message. A close from the peer: "the server closed the connection (code: reason)".
  Result<WsMessage> receive(Deadline deadline);
  void close();
  bool is_open() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cvla::remote
