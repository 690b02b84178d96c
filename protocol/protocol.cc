#include "protocol/protocol.h"

#include <unistd.h>

namespace cvla::proto {

const char* to_string(Type t) {
  switch (t) {
    case Type::Ready: return "ready";
    case Type::Job: return "job";
    case Type::Heartbeat: return "heartbeat";
    case Type::Result: return "result";
    case Type::Ack: return "ack";
    case Type::Error: return "error";
    case Type::Stop: return "stop";
  }
  return "?";
}

std::optional<Type> type_from_string(std::string_view s) {
  for (Type t : kAllTypes)
    if (s == to_string(t)) return t;
  return std::nullopt;
}

std::string host_name() {
  char buf[256] = {0};
  if (gethostname(buf, sizeof buf - 1) != 0) return "unknown";
  return buf;
}

Message make(Type t) {
  Message m;
  m.type = t;
  return m;
}

Message make_error(const std::string& job_id, const std::string& cls, const std::string& text, bool fatal) {
  Message m = make(Type::Error);
  m.job_id = job_id;
  m.error_class = cls;
  m.text = text;
  m.fatal = fatal;
  return m;
}

namespace {

nlohmann::json job_to_json(const Job& j) {
  return {{"id", j.id},       {"kind", j.kind},         {"suite", j.suite},
          {"route", j.route}, {"seed", j.seed},         {"agent", j.agent},
          {"settings", j.settings}, {"attempt", j.attempt}, {"timeout_s", j.timeout_s}};
}

}  // namespace

std::string encode(const Message& m) {
  nlohmann::json o;
  o["version"] = m.version;
  o["type"] = to_string(m.type);
  switch (m.type) {
    case Type::Ready:
      o["worker"] = m.worker;
      o["host"] = m.host;
      o["pid"] = m.pid;
      o["kinds"] = m.kinds;
      o["job_id"] = m.job_id;
      if (m.slots > 0) o["slots"] = m.slots;
      if (!m.queued.empty()) o["queued"] = m.queued;
      break;
    case Type::Job:
      o["job"] = job_to_json(m.job);
      o["heartbeat_s"] = m.heartbeat_s;
      o["dead_beats"] = m.dead_beats;
      break;
    case Type::Heartbeat:
      o["job_id"] = m.job_id;
      o["heartbeat_s"] = m.heartbeat_s;
      o["dead_beats"] = m.dead_beats;
      break;
    case Type::Result:
      o["job_id"] = m.job_id;
      o["record"] = m.record;
      if (!m.frames.is_null()) o["frames"] = m.frames;
      break;
    case Type::Ack:
      o["job_id"] = m.job_id;
      break;
    case Type::Error:
      o["job_id"] = m.job_id;
      o["class"] = m.error_class;
      o["text"] = m.text;
      o["fatal"] = m.fatal;
      break;
    case Type::Stop:
      o["text"] = m.text;
      break;
  }
  return o.dump();
}

namespace {

// Typed field readers: each returns an error naming the field when it is missing or mistyped.
struct Reader {
  const nlohmann::json& o;
  std::string where;  // prefix for nested objects, e.g. "job."
  Status st;

  const nlohmann::json* get(const char* key, bool required) {
    if (!st) return nullptr;
    auto it = o.find(key);
    if (it == o.end()) {
      if (required) st = Status::error("missing field '" + where + key + "'");
      return nullptr;
    }
    return &*it;
  }
  void fail(const char* key, const char* what) {
    if (st) st = Status::error("field '" + where + key + "': expected " + what);
  }
  void str(const char* key, std::string* out, bool required = true) {
    if (auto* v = get(key, required)) {
      if (v->is_string()) *out = v->get<std::string>();
      else fail(key, "a string");
    }
  }
  void boolean(const char* key, bool* out, bool required = true) {
    if (auto* v = get(key, required)) {
      if (v->is_boolean()) *out = v->get<bool>();
      else fail(key, "true or false");
    }
  }
  // Signed integers in [lo, hi].
  void integer(const char* key, int64_t* out, int64_t lo, int64_t hi, bool required = true) {
    if (auto* v = get(key, required)) {
      if (v->is_number_integer() && !v->is_number_unsigned() && v->get<int64_t>() >= lo && v->get<int64_t>() <= hi)
        *out = v->get<int64_t>();
      else if (v->is_number_unsigned() && v->get<uint64_t>() <= static_cast<uint64_t>(INT64_MAX) &&
               static_cast<int64_t>(v->get<uint64_t>()) >= lo && static_cast<int64_t>(v->get<uint64_t>()) <= hi)
        *out = static_cast<int64_t>(v->get<uint64_t>());
      else
        fail(key, "an integer in range");
    }
  }
  void integer(const char* key, int* out, int lo, int hi, bool required = true) {
    int64_t x = *out;
    integer(key, &x, lo, hi, required);
    *out = static_cast<int>(x);
  }
  // Any non-negative 64-bit integer.
  void uinteger(const char* key, uint64_t* out, bool required = true) {
    if (auto* v = get(key, required)) {
      if (v->is_number_unsigned()) *out = v->get<uint64_t>();
      else if (v->is_number_integer() && v->get<int64_t>() >= 0) *out = static_cast<uint64_t>(v->get<int64_t>());
      else fail(key, "a non-negative integer");
    }
  }
  void number(const char* key, double* out, double lo, double hi, bool required = true) {
    if (auto* v = get(key, required)) {
      if (v->is_number() && v->get<double>() >= lo && v->get<double>() <= hi) *out = v->get<double>();
      else fail(key, "a number in range");
    }
  }
};

}  // namespace

Result<Message> decode(std::string_view body) {
  if (body.size() > kMaxBodyBytes) return Status::error("malformed message: body larger than 16 MiB");
  nlohmann::json o = nlohmann::json::parse(body.begin(), body.end(), nullptr, /*allow_exceptions=*/false);
  if (o.is_discarded()) return Status::error("malformed message: not JSON");
  if (!o.is_object()) return Status::error("malformed message: not a JSON object");
  auto v = o.find("version");
  if (v == o.end()) return Status::error("malformed message: missing field 'version'");
  if (!v->is_number_integer()) return Status::error("malformed message: field 'version': expected an integer");
  if (v->get<int64_t>() != kProtocolVersion)
    return Status::error("protocol version " + std::to_string(v->get<int64_t>()) + " not supported (this side speaks " +
                         std::to_string(kProtocolVersion) + ")");
  Message m;
  Reader r{o, "", Status::ok()};
  std::string type;
  r.str("type", &type);
  if (!r.st) return Status::error("malformed message: " + r.st.message());
  auto t = type_from_string(type);
  if (!t) return Status::error("malformed message: unknown type '" + type.substr(0, 40) + "'");
  m.type = *t;
  switch (m.type) {
    case Type::Ready: {
      r.str("worker", &m.worker);
      r.str("host", &m.host);
      r.integer("pid", &m.pid, 0, INT64_MAX);
      r.str("job_id", &m.job_id, false);
      if (auto* k = r.get("kinds", true)) {
        if (!k->is_array()) r.fail("kinds", "an array of strings");
        else
          for (const auto& e : *k) {
            if (!e.is_string()) { r.fail("kinds", "an array of strings"); break; }
            m.kinds.push_back(e.get<std::string>());
          }
      }
      r.integer("slots", &m.slots, 1, kMaxSlots, false);
      if (auto* q = r.get("queued", false)) {
        if (!q->is_array() || q->size() > static_cast<size_t>(kMaxSlots)) r.fail("queued", "an array of job ids");
        else
          for (const auto& e : *q) {
            if (!e.is_string()) { r.fail("queued", "an array of job ids"); break; }
            m.queued.push_back(e.get<std::string>());
          }
      }
      break;
    }
    case Type::Job: {
      auto* j = r.get("job", true);
      if (j && !j->is_object()) r.fail("job", "an object");
      if (j && r.st) {
        Reader jr{*j, "job.", Status::ok()};
        jr.str("id", &m.job.id);
        jr.str("kind", &m.job.kind);
        jr.str("suite", &m.job.suite);
        jr.integer("route", &m.job.route, 0, INT32_MAX);
        jr.uinteger("seed", &m.job.seed);
        jr.str("agent", &m.job.agent);
        jr.integer("attempt", &m.job.attempt, 1, 1000000);
        jr.number("timeout_s", &m.job.timeout_s, 0, 1e9);
        if (auto* s = jr.get("settings", true)) {
          if (!s->is_object()) jr.fail("settings", "an object of strings");
          else
            for (auto it = s->begin(); it != s->end(); ++it) {
              if (!it.value().is_string()) { jr.fail("settings", "an object of strings"); break; }
              m.job.settings[it.key()] = it.value().get<std::string>();
            }
        }
        r.st = jr.st;
      }
      r.number("heartbeat_s", &m.heartbeat_s, 0, 3600, false);
      r.integer("dead_beats", &m.dead_beats, 0, 1000000, false);
      break;
    }
    case Type::Heartbeat:
      r.str("job_id", &m.job_id, false);
      r.number("heartbeat_s", &m.heartbeat_s, 0, 3600, false);
      r.integer("dead_beats", &m.dead_beats, 0, 1000000, false);
      break;
    case Type::Result: {
      r.str("job_id", &m.job_id);
      if (auto* rec = r.get("record", true)) {
        if (!rec->is_object()) r.fail("record", "an object");
        else m.record = *rec;
      }
      if (auto* fr = r.get("frames", false)) {
        if (!fr->is_object()) r.fail("frames", "an object");
        else m.frames = *fr;
      }
      break;
    }
    case Type::Ack:
      r.str("job_id", &m.job_id);
      break;
    case Type::Error:
      r.str("job_id", &m.job_id, false);
      r.str("class", &m.error_class);
      r.str("text", &m.text);
      r.boolean("fatal", &m.fatal, false);
      break;
    case Type::Stop:
      r.str("text", &m.text, false);
      break;
  }
  if (!r.st) return Status::error("malformed " + type + " message: " + r.st.message());
  return m;
}

}  // namespace cvla::proto
