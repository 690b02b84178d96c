#include "engine/remote/policy_client.h"

#include <fmt/format.h>

#include <cmath>

#include "core/hash.h"

namespace cvla::remote {

const char* to_string(ActionKind k) {
  switch (k) {
    case ActionKind::Control: return "control";
    case ActionKind::Plan: return "plan";
    default: return "any";
  }
}

Result<ServerInfo> parse_metadata(const msgpack::object& root) {
  if (root.type != msgpack::type::MAP)
    return Status::error(fmt::format("metadata: expected a msgpack map, got {}", type_name(root)));
  ServerInfo s;
  for (uint32_t i = 0; i < root.via.map.size; ++i)
    if (auto k = key_text(root.via.map.ptr[i].key, "metadata"); !k) return k.status();
  if (const auto* v = find(root, "name")) {
    auto t = as_text(*v, "metadata.name");
    if (!t) return t.status();
    s.name = *t;
  }
  if (const auto* v = find(root, "version")) {
    if (v->type == msgpack::type::STR || v->type == msgpack::type::BIN) {
      s.version = *as_text(*v, "metadata.version");
    } else if (auto n = as_number(*v, "metadata.version"); n && std::isfinite(*n)) {
      s.version = fmt::format("{:g}", *n);
    } else {
      return Status::error(fmt::format("metadata.version: expected a string or a number, got {}", type_name(*v)));
    }
  }
  if (const auto* v = find(root, "action"); v && v->type != msgpack::type::NIL) {
    auto t = as_text(*v, "metadata.action");
    if (!t) return t.status();
    if (*t == "control") s.action = ActionKind::Control;
    else if (*t == "plan") s.action = ActionKind::Plan;
    else return Status::error(fmt::format("metadata.action: expected \"control\" or \"plan\", got \"{}\"", *t));
  }
  if (const auto* v = find(root, "image"); v && v->type != msgpack::type::NIL) {
    auto t = as_tensor(*v, "metadata.image");
    if (!t) return t.status();
    if (t->values.size() != 2)
      return Status::error(fmt::format("metadata.image: expected [H, W], got {} numbers", t->values.size()));
    for (double d : t->values)
      if (!(d >= 8 && d <= 2048) || std::floor(d) != d)
        return Status::error(fmt::format("metadata.image: {} is not a size in 8..2048 pixels", d));
    s.height = static_cast<int>(t->values[0]);
    s.width = static_cast<int>(t->values[1]);
  }
  if (const auto* v = find(root, "cameras"); v && v->type != msgpack::type::NIL) {
    if (v->type != msgpack::type::ARRAY)
      return Status::error(fmt::format("metadata.cameras: expected a list of camera names, got {}", type_name(*v)));
    s.cameras.clear();
    for (uint32_t i = 0; i < v->via.array.size; ++i) {
      auto t = as_text(v->via.array.ptr[i], fmt::format("metadata.cameras[{}]", i));
      if (!t) return t.status();
      if (*t != "front" && *t != "rear")
        return Status::error(fmt::format("metadata.cameras[{}]: unknown camera \"{}\" (known: front, rear)", i, *t));
      for (const auto& c : s.cameras)
        if (c == *t) return Status::error(fmt::format("metadata.cameras: \"{}\" twice", *t));
      s.cameras.push_back(*t);
    }
  }
  if (const auto* v = find(root, "hz"); v && v->type != msgpack::type::NIL) {
    auto n = as_int(*v, "metadata.hz");
    if (!n) return n.status();
    if (*n != 10 && *n != 20) return Status::error(fmt::format("metadata.hz: expected 10 or 20, got {}", *n));
    s.hz = static_cast<int>(*n);
  }
  std::string canon = fmt::format("name={}\nversion={}\naction={}\nimage={}x{}\ncameras=", s.name, s.version,
                                  to_string(s.action), s.height, s.width);
  for (const auto& c : s.cameras) canon += c + ",";
  canon += fmt::format("\nhz={}\n", s.hz);
  s.digest = "fnv1a64:" + hex64(fnv1a64(canon));
  return s;
}

std::string error_line(const std::string& text) {
  std::vector<std::string> lines;
  size_t p = 0;
  while (p <= text.size()) {
    size_t e = text.find('\n', p);
    if (e == std::string::npos) e = text.size();
    std::string l = text.substr(p, e - p);
    while (!l.empty() && (l.back() == '\r' || l.back() == ' ' || l.back() == '\t')) l.pop_back();
    if (!l.empty()) lines.push_back(l);
    p = e + 1;
  }
  if (lines.empty()) return "(empty text frame)";
  std::string line = lines.front();
  if (line.rfind("Traceback (most recent call last)", 0) == 0) line = lines.back();
  size_t start = line.find_first_not_of(" \t");
  line = line.substr(start == std::string::npos ? 0 : start);
  if (line.size() > 300) line = line.substr(0, 300) + "...";
  for (char& c : line)
    if (static_cast<unsigned char>(c) < 0x20) c = ' ';
  return line;
}

Result<std::unique_ptr<PolicyClient>> PolicyClient::connect(const std::string& url, Deadline deadline) {
  auto u = parse_ws_url(url, "agent.url");
  if (!u) return u.status();
  std::unique_ptr<PolicyClient> c(new PolicyClient());
  c->url_ = *u;
  const Deadline start = Clock::now();
  if (Status st = c->ws_.connect(*u, deadline); !st) return st;
  auto first = c->ws_.receive(deadline);
  if (!first) {
    if (Clock::now() >= deadline)
      return Status::error(fmt::format("no metadata from {} within agent.connect_timeout_s = {:g} s (the server "
                                       "must send its metadata map first)",
                                       url, std::round(std::chrono::duration<double>(deadline - start).count() * 1000) / 1000));
    return Status::error(fmt::format("no metadata from {}: {}", url, first.message()));
  }
  if (first->text)
    return Status::error(fmt::format("metadata: the server sent a text frame, not a msgpack map: {}", error_line(first->data)));
  auto m = Message::parse(first->data, "metadata");
  if (!m) return m.status();
  auto info = parse_metadata(m->root());
  if (!info) return info.status();
  c->info_ = std::move(*info);
  return c;
}

Result<Message> PolicyClient::infer(std::string_view observation, Deadline deadline, const std::string& timeout_what) {
  if (Status st = ws_.send_binary(observation, deadline); !st) {
    if (Clock::now() >= deadline) return Status::error(fmt::format("no action within {}: {}", timeout_what, st.message()));
    return st;
  }
  auto r = ws_.receive(deadline);
  if (!r) {
    if (Clock::now() >= deadline) return Status::error(fmt::format("no action within {}", timeout_what));
    return r.status();
  }
  if (r->text) {
    ws_.close();
    return Status::error("server error: " + error_line(r->data));
  }
  auto m = Message::parse(r->data, "action");
  if (!m) ws_.close();
  return m;
}

}  // namespace cvla::remote
