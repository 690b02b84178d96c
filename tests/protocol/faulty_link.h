// A Link that misbehaves on purpose, for tests of what the other end does when the wire does:
// it passes everything through another Link except that each message it is told to double is
// sent twice, and the first N messages of a type it is told to drop are never sent.
// Only the sending direction has faults; receive(), wait(), broken() and close() pass through.
#pragma once
#include <map>

#include "protocol/link.h"

namespace cvla::testing {

class FaultyLink final : public proto::Link {
 public:
  explicit FaultyLink(proto::Link& inner) : inner_(inner) {}

  // Every `t` sent from now on goes out twice.
  void duplicate(proto::Type t) { duplicate_[t] = true; }
  // The next `n` messages of type `t` are lost (send() says Ok).
  void drop(proto::Type t, int n) { drop_[t] = n; }
  int duplicated() const { return duplicated_; }
  int dropped() const { return dropped_; }

  proto::Io send(const std::string& peer, const std::string& body) override {
    auto m = proto::decode(body);
    if (m && drop_[m->type] > 0) {
      --drop_[m->type];
      ++dropped_;
      return proto::Io::Ok;
    }
    proto::Io r = inner_.send(peer, body);
    if (r == proto::Io::Ok && m && duplicate_[m->type] && inner_.send(peer, body) == proto::Io::Ok) ++duplicated_;
    return r;
  }
  std::optional<proto::Packet> receive() override { return inner_.receive(); }
  bool wait(int timeout_ms, int fd) override { return inner_.wait(timeout_ms, fd); }
  Status broken() const override { return inner_.broken(); }
  void close(int flush_ms) override { inner_.close(flush_ms); }

 private:
  proto::Link& inner_;
  std::map<proto::Type, bool> duplicate_;
  std::map<proto::Type, int> drop_;
  int duplicated_ = 0, dropped_ = 0;
};

}  // namespace cvla::testing
