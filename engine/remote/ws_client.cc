#include "engine/remote/ws_client.h"

#include <fmt/format.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <cmath>

namespace cvla::remote {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

Deadline deadline_in(double seconds) {
  if (!(seconds > 0)) return Clock::now();
  // Cap at a day so the arithmetic cannot overflow.
  seconds = std::min(seconds, 86400.0);
  return Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

Result<WsUrl> parse_ws_url(std::string_view url, std::string_view field) {
  auto bad = [&](const char* why) {
    return Status::error(fmt::format("{} '{}': {} (expected ws://host:port[/path])", field, url, why));
  };
  constexpr std::string_view scheme = "ws://";
  if (url.substr(0, 5) == "wss:/") return bad("wss (TLS) is not supported");
  if (url.substr(0, scheme.size()) != scheme) return bad("not a ws:// URL");
  std::string_view rest = url.substr(scheme.size());
  WsUrl u;
  u.text = std::string(url);
  size_t slash = rest.find('/');
  std::string_view authority = rest.substr(0, slash);
  u.target = slash == std::string_view::npos ? "/" : std::string(rest.substr(slash));
  if (authority.find('@') != std::string_view::npos) return bad("user info is not supported");
  std::string_view host = authority, port;
  if (!authority.empty() && authority[0] == '[') {
    size_t close = authority.find(']');
    if (close == std::string_view::npos) return bad("unclosed [ in the host");
    host = authority.substr(1, close - 1);
    std::string_view after = authority.substr(close + 1);
    if (!after.empty()) {
      if (after[0] != ':') return bad("junk after the host");
      port = after.substr(1);
    }
  } else if (size_t colon = authority.rfind(':'); colon != std::string_view::npos) {
    host = authority.substr(0, colon);
    port = authority.substr(colon + 1);
    if (host.find(':') != std::string_view::npos) return bad("an IPv6 host needs [brackets]");
  }
  if (host.empty()) return bad("no host");
  for (char c : host)
    if (std::isspace(static_cast<unsigned char>(c))) return bad("a space in the host");
  if (slash == std::string_view::npos && authority.size() != rest.size()) return bad("malformed");
  if (!port.empty() || authority.find(':') != std::string_view::npos) {
    if (port.empty() || port.size() > 5 || port.find_first_not_of("0123456789") != std::string_view::npos)
      return bad("the port is not a number");
    int p = std::stoi(std::string(port));
    if (p < 1 || p > 65535) return bad("the port is outside 1..65535");
    u.port = std::string(port);
  } else {
    u.port = "80";
  }
  u.host = std::string(host);
  return u;
}

struct WsClient::Impl {
  asio::io_context ioc;
  std::unique_ptr<websocket::stream<tcp::socket>> ws;
  beast::flat_buffer buf;
  std::string failure;  // sticky: the first failure
  std::string where;    // host:port, for messages
  bool open = false;

  // Runs the loop until `done` or the deadline. On timeout, closes the socket (cancelling the
  // operation) and lets its handler run.
  bool run_until(const bool& done, Deadline d) {
    ioc.restart();
    while (!done && Clock::now() < d && !ioc.stopped()) ioc.run_one_until(d);
    if (done) return true;
    beast::error_code ec;
    if (ws) ws->next_layer().close(ec);
    ioc.restart();
    ioc.run_for(std::chrono::seconds(1));
    return false;
  }

  Status fail(std::string why) {
    if (failure.empty()) failure = std::move(why);
    open = false;
    beast::error_code ec;
    if (ws) ws->next_layer().close(ec);
    return Status::error(failure);
  }

  static std::string seconds_left(Deadline start, Deadline d) {
    return fmt::format("{:g} s", std::round(std::chrono::duration<double>(d - start).count() * 1000) / 1000);
  }
};

WsClient::WsClient() : impl_(std::make_unique<Impl>()) {}
WsClient::~WsClient() { close(); }

bool WsClient::is_open() const { return impl_->open; }

Status WsClient::connect(const WsUrl& url, Deadline deadline) {
  Impl& m = *impl_;
  if (m.ws) return Status::error("connect: already connected once");
  const Deadline start = Clock::now();
  m.where = url.host + ":" + url.port;
  m.ws = std::make_unique<websocket::stream<tcp::socket>>(m.ioc);
  auto timed_out = [&](const char* what) {
    return m.fail(fmt::format("cannot connect to {}: {} timed out after {}", url.text, what,
                              Impl::seconds_left(start, deadline)));
  };

  tcp::resolver resolver(m.ioc);
  bool done = false;
  beast::error_code ec;
  tcp::resolver::results_type results;
  resolver.async_resolve(url.host, url.port, [&](beast::error_code e, tcp::resolver::results_type r) {
    ec = e, results = std::move(r), done = true;
  });
  if (!m.run_until(done, deadline)) {
    resolver.cancel();
    m.ioc.restart();
    m.ioc.run_for(std::chrono::seconds(1));
    return timed_out("name resolution");
  }
  if (ec) return m.fail(fmt::format("cannot resolve host '{}' of {}: {}", url.host, url.text, ec.message()));

  done = false;
  asio::async_connect(m.ws->next_layer(), results, [&](beast::error_code e, const tcp::endpoint&) {
    ec = e, done = true;
  });
  if (!m.run_until(done, deadline)) return timed_out("TCP connect");
  if (ec) return m.fail(fmt::format("cannot connect to {}: {}", url.text, ec.message()));
  m.ws->next_layer().set_option(tcp::no_delay(true), ec);

  m.ws->set_option(websocket::stream_base::decorator(
      [](websocket::request_type& req) { req.set(beast::http::field::user_agent, "criticvla-remote"); }));
  m.ws->read_message_max(0);  // no limit
  m.ws->auto_fragment(false);
  m.ws->binary(true);
  std::string host_header = url.host.find(':') != std::string::npos ? "[" + url.host + "]" : url.host;
  if (url.port != "80") host_header += ":" + url.port;
  done = false;
  m.ws->async_handshake(host_header, url.target, [&](beast::error_code e) { ec = e, done = true; });
  if (!m.run_until(done, deadline)) return timed_out("the WebSocket handshake");
  if (ec) return m.fail(fmt::format("WebSocket handshake with {} failed: {}", url.text, ec.message()));
  m.open = true;
  return Status::ok();
}

Status WsClient::send_binary(std::string_view data, Deadline deadline) {
  Impl& m = *impl_;
  if (!m.open) return Status::error(m.failure.empty() ? "send: not connected" : m.failure);
  const Deadline start = Clock::now();
  bool done = false;
  beast::error_code ec;
  m.ws->async_write(asio::buffer(data.data(), data.size()), [&](beast::error_code e, size_t) { ec = e, done = true; });
  if (!m.run_until(done, deadline))
    return m.fail(fmt::format("sending to {} timed out after {}", m.where, Impl::seconds_left(start, deadline)));
  if (ec) return m.fail(fmt::format("connection to {} lost while sending: {}", m.where, ec.message()));
  return Status::ok();
}

Result<WsMessage> WsClient::receive(Deadline deadline) {
  Impl& m = *impl_;
  if (!m.open) return Status::error(m.failure.empty() ? "receive: not connected" : m.failure);
  const Deadline start = Clock::now();
  bool done = false;
  beast::error_code ec;
  m.buf.clear();
  m.ws->async_read(m.buf, [&](beast::error_code e, size_t) { ec = e, done = true; });
  if (!m.run_until(done, deadline))
    return m.fail(fmt::format("nothing from {} within {}", m.where, Impl::seconds_left(start, deadline)));
  if (ec == websocket::error::closed) {
    const auto& r = m.ws->reason();
    std::string why = r.reason.empty() ? "" : std::string(": ") + std::string(r.reason.data(), r.reason.size());
    return m.fail(fmt::format("the server {} closed the connection (code {}{})", m.where, r.code, why));
  }
  if (ec) return m.fail(fmt::format("connection to {} lost: {}", m.where, ec.message()));
  WsMessage msg;
  msg.text = m.ws->got_text();
  msg.data = beast::buffers_to_string(m.buf.data());
  m.buf.consume(m.buf.size());
  return msg;
}

void WsClient::close() {
  Impl& m = *impl_;
  if (!m.ws) return;
  if (m.open) {
    m.open = false;
    bool done = false;
    m.ws->async_close(websocket::close_code::normal, [&](beast::error_code) { done = true; });
    m.run_until(done, deadline_in(0.2));
  }
  beast::error_code ec;
  m.ws->next_layer().close(ec);
  if (m.failure.empty()) m.failure = "the connection is closed";
}

}  // namespace cvla::remote
