#include "protocol/zmq_link.h"

#include <fmt/format.h>
#include <unistd.h>
#include <zmq.h>

#include <atomic>
#include <cstring>

#include "protocol/zmq_skin.h"

namespace cvla::proto {

Result<std::unique_ptr<ZmqLink>> ZmqLink::open(zmq::context_t* ctx, const Options& opt) {
  std::unique_ptr<ZmqLink> l(new ZmqLink);
  if (!ctx) {
    l->own_ctx_ = std::make_unique<zmq::context_t>(1);
    ctx = l->own_ctx_.get();
  }
  l->ctx_ = ctx;
  l->router_ = opt.router;
  l->note_ = opt.note;
  try {
    auto& s = l->sock_;
    s = std::make_unique<zmq::socket_t>(*ctx, opt.router ? zmq::socket_type::router : zmq::socket_type::dealer);
    s->set(zmq::sockopt::linger, 0);
    s->set(zmq::sockopt::maxmsgsize, static_cast<int64_t>(kMaxBodyBytes + 4096));
    if (opt.router) {
      s->set(zmq::sockopt::router_mandatory, 1);
      s->set(zmq::sockopt::router_handover, 1);
      s->set(zmq::sockopt::sndhwm, 10000);
      s->set(zmq::sockopt::rcvhwm, 10000);
      if (!opt.curve_secret.empty()) {
        s->set(zmq::sockopt::curve_server, 1);
        s->set(zmq::sockopt::curve_secretkey, opt.curve_secret);
        s->set(zmq::sockopt::zap_domain, "criticvla");
      }
      return l;
    }
    s->set(zmq::sockopt::routing_id, opt.routing_id);
    s->set(zmq::sockopt::immediate, 1);
    s->set(zmq::sockopt::reconnect_ivl, 100);
    s->set(zmq::sockopt::reconnect_ivl_max, 2000);
    if (!opt.curve_secret.empty()) {
      auto pub = zmqx::public_from_secret(opt.curve_secret);
      if (!pub) return pub.status();
      s->set(zmq::sockopt::curve_serverkey, opt.curve_server_public);
      s->set(zmq::sockopt::curve_publickey, *pub);
      s->set(zmq::sockopt::curve_secretkey, opt.curve_secret);
    }
    // Handshake events, so a refused key is an answer instead of silence.
    static std::atomic<int> counter{0};
    std::string mon_ep = fmt::format("inproc://cvla-link-monitor-{}-{}", getpid(), counter++);
    if (zmq_socket_monitor(s->handle(), mon_ep.c_str(),
                           ZMQ_EVENT_HANDSHAKE_FAILED_AUTH | ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL |
                               ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL | ZMQ_EVENT_HANDSHAKE_SUCCEEDED) != 0)
      throw zmq::error_t();
    l->mon_ = std::make_unique<zmq::socket_t>(*ctx, zmq::socket_type::pair);
    l->mon_->set(zmq::sockopt::linger, 0);
    l->mon_->connect(mon_ep);
  } catch (const zmq::error_t& e) {
    return Status::error(std::string("zmq: ") + e.what());
  }
  return l;
}

Result<std::string> ZmqLink::bind(const std::string& endpoint) {
  try {
    sock_->bind(endpoint);
    return sock_->get(zmq::sockopt::last_endpoint);
  } catch (const zmq::error_t& e) {
    return Status::error(e.what());
  }
}

Status ZmqLink::connect(const std::string& endpoint) {
  try {
    sock_->connect(endpoint);
    endpoint_ = endpoint;
    return Status::ok();
  } catch (const zmq::error_t& e) {
    return Status::error(e.what());
  }
}

Io ZmqLink::send(const std::string& peer, const std::string& body) {
  if (!sock_) return Io::Error;
  if (router_) return zmqx::send_frames(*sock_, {peer, body}).code;
  return zmqx::send_frames(*sock_, {body}).code;
}

std::optional<Packet> ZmqLink::receive() {
  if (!sock_) return std::nullopt;
  for (;;) {
    auto r = zmqx::try_recv(*sock_);
    if (r.code != Io::Ok) return std::nullopt;
    size_t want = router_ ? 2 : 1;
    if (router_ && r.frames.empty()) continue;  // nobody to answer
    Packet p;
    if (router_) p.peer = r.frames[0];
    if (r.frames.size() != want) p.error = "malformed message: expected one body frame";
    else p.body = std::move(r.frames.back());
    return p;
  }
}

bool ZmqLink::wait(int timeout_ms, int fd) {
  if (!sock_) return false;
  std::vector<zmq::socket_t*> socks = {sock_.get()};
  if (mon_) socks.push_back(mon_.get());
  auto readable = zmqx::wait_readable(socks, timeout_ms, fd);
  if (mon_ && readable[1]) read_monitor();
  return fd >= 0 && readable.back();
}

void ZmqLink::read_monitor() {
  for (;;) {
    auto ev = zmqx::try_recv(*mon_);
    if (ev.code != Io::Ok) return;
    if (ev.frames.empty() || ev.frames[0].size() < 6) continue;
    uint16_t id;
    std::memcpy(&id, ev.frames[0].data(), 2);
    if (id == ZMQ_EVENT_HANDSHAKE_SUCCEEDED) {
      handshake_ok_ = true;
    } else if (id == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH) {
      if (broken_)
        broken_ = Status::error(
            fmt::format("the coordinator at {} refused this worker's CURVE key (authentication failed)", endpoint_));
    } else if (id == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL) {
      if (broken_) broken_ = Status::error(fmt::format("handshake with {} failed (CURVE on one side only?)", endpoint_));
    } else if (!handshake_ok_ && note_) {
      note_("handshake failed (wrong server key?); retrying");
    }
  }
}

void ZmqLink::close(int flush_ms) {
  if (!sock_) return;
  sock_->set(zmq::sockopt::linger, flush_ms);
  mon_.reset();
  sock_.reset();
  if (own_ctx_) own_ctx_->close();  // waits for what is queued, up to the linger period
}

}  // namespace cvla::proto
