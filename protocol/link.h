// One end of the coordinator <-> worker wire, as the coordinator and the worker see it: messages
// (encoded bodies, protocol.h) to and from named peers. ZeroMQ is its one implementation
// (zmq_link.h); tests wrap a Link in a faulty one (tests/protocol/faulty_link.h).
//
// Contract:
// - send() and receive() never block and never throw. A message is sent whole or not at all;
//   WouldBlock (a full queue, no peer yet) and Unreachable (the peer is gone) are ordinary
//   answers, the caller decides whether to try again.
// - At the coordinator's end every packet names its peer (the worker's routing id) and send()
//   needs one; at a worker's end there is one peer, named "".
// - A packet that is not one message (e.g. several frames) arrives with `error` set and no body,
//   so the receiver can answer its sender.
// - wait() returns when a packet may be waiting, when `fd` (>= 0) is readable, or after
//   timeout_ms (earlier on a signal); its answer says whether `fd` is readable.
// - broken() is ok while the link may still carry messages; otherwise it says in one line why it
//   never will (the coordinator refused this worker's CURVE key).
#pragma once
#include <optional>
#include <string>

#include "core/status.h"
#include "protocol/protocol.h"

namespace cvla::proto {

enum class Io { Ok, WouldBlock, Unreachable, Error };

struct Packet {
  std::string peer;   // who sent it; "" at a worker's end
  std::string body;   // one encoded message (decode() it)
  std::string error;  // set when what arrived is not one message; body is then empty
};

class Link {
 public:
  virtual ~Link() = default;
  virtual Io send(const std::string& peer, const std::string& body) = 0;
  virtual std::optional<Packet> receive() = 0;
  virtual bool wait(int timeout_ms, int fd) = 0;
  virtual Status broken() const { return Status::ok(); }
  // Closes the link; what is queued has up to flush_ms to go out. Nothing works after it.
  virtual void close(int flush_ms) = 0;
};

inline Io send(Link& link, const std::string& peer, const Message& m) { return link.send(peer, encode(m)); }

}  // namespace cvla::proto
