#include "engine/remote/msgpack_numpy.h"

#include <fmt/format.h>

#include <cmath>
#include <cstring>

namespace cvla::remote {

namespace {

std::string_view raw(const msgpack::object& o) {
  if (o.type == msgpack::type::STR) return {o.via.str.ptr, o.via.str.size};
  if (o.type == msgpack::type::BIN) return {o.via.bin.ptr, o.via.bin.size};
  return {};
}

bool truthy_marker(const msgpack::object* v) {
  return v && v->type == msgpack::type::BOOLEAN && v->via.boolean;
}

// numpy dtype.str: byte order (< > = |), kind (b i u f), item size in bytes.
struct DType {
  bool swap = false;
  char kind = 0;
  int size = 0;
};

Result<DType> parse_dtype(std::string_view s, std::string_view field) {
  auto bad = [&](const char* why) {
    return Status::error(fmt::format("{}: dtype '{}' {}", field, s, why));
  };
  if (s.size() < 3) return bad("is not a numpy dtype string such as '<f4'");
  DType d;
  const char order = s[0];
  if (order != '<' && order != '>' && order != '=' && order != '|') return bad("has no byte order (< > = |)");
  d.kind = s[1];
  std::string_view n = s.substr(2);
  if (n == "1") d.size = 1;
  else if (n == "2") d.size = 2;
  else if (n == "4") d.size = 4;
  else if (n == "8") d.size = 8;
  else return bad("has an item size other than 1, 2, 4, 8");
  const bool ok = (d.kind == 'b' && d.size == 1) || ((d.kind == 'i' || d.kind == 'u')) ||
                  (d.kind == 'f' && d.size >= 2);
  if (!ok) return bad("is not a bool, integer or float dtype");
  d.swap = order == '>' && d.size > 1;  // this side is little-endian (x86-64, aarch64)
  return d;
}

double half_to_double(uint16_t h) {
  const int sign = h >> 15, exp = (h >> 10) & 0x1f, mant = h & 0x3ff;
  double v;
  if (exp == 0) v = std::ldexp(mant, -24);
  else if (exp == 31) v = mant ? std::nan("") : INFINITY;
  else v = std::ldexp(mant + 1024, exp - 25);
  return sign ? -v : v;
}

double element(const char* p, const DType& d) {
  unsigned char b[8];
  std::memcpy(b, p, d.size);
  if (d.swap)
    for (int i = 0; i < d.size / 2; ++i) std::swap(b[i], b[d.size - 1 - i]);
  auto get = [&](auto v) {
    std::memcpy(&v, b, sizeof v);
    return static_cast<double>(v);
  };
  switch (d.kind) {
    case 'b': return b[0] ? 1.0 : 0.0;
    case 'u':
      if (d.size == 1) return get(uint8_t{});
      if (d.size == 2) return get(uint16_t{});
      if (d.size == 4) return get(uint32_t{});
      return get(uint64_t{});
    case 'i':
      if (d.size == 1) return get(int8_t{});
      if (d.size == 2) return get(int16_t{});
      if (d.size == 4) return get(int32_t{});
      return get(int64_t{});
    default: {  // 'f'
      if (d.size == 2) {
        uint16_t h;
        std::memcpy(&h, b, 2);
        return half_to_double(h);
      }
      if (d.size == 4) return get(float{});
      return get(double{});
    }
  }
}

Result<double> plain_number(const msgpack::object& o, std::string_view field) {
  switch (o.type) {
    case msgpack::type::POSITIVE_INTEGER: return static_cast<double>(o.via.u64);
    case msgpack::type::NEGATIVE_INTEGER: return static_cast<double>(o.via.i64);
    case msgpack::type::FLOAT32:
    case msgpack::type::FLOAT64: return o.via.f64;
    default: return Status::error(fmt::format("{}: expected a number, got {}", field, type_name(o)));
  }
}

// Rectangular nested arrays of plain numbers -> tensor.
Status nested(const msgpack::object& o, std::string_view field, size_t depth, Tensor* t) {
  if (o.type != msgpack::type::ARRAY) {
    if (depth != t->shape.size())
      return Status::error(fmt::format("{}: ragged nested array (a number at depth {})", field, depth));
    auto v = plain_number(o, field);
    if (!v) return v.status();
    t->values.push_back(*v);
    return Status::ok();
  }
  const int64_t n = o.via.array.size;
  if (depth == t->shape.size()) {
    if (!t->values.empty()) return Status::error(fmt::format("{}: ragged nested array", field));
    t->shape.push_back(n);
  } else if (depth > t->shape.size() || t->shape[depth] != n) {
    return Status::error(fmt::format("{}: ragged nested array (rows of different lengths)", field));
  }
  for (int64_t i = 0; i < n; ++i)
    if (Status s = nested(o.via.array.ptr[i], field, depth + 1, t); !s) return s;
  return Status::ok();
}

}  // namespace

void Writer::str(std::string_view s) {
  pk_.pack_str(static_cast<uint32_t>(s.size()));
  pk_.pack_str_body(s.data(), static_cast<uint32_t>(s.size()));
}

void Writer::bin_key(std::string_view k) {
  pk_.pack_bin(static_cast<uint32_t>(k.size()));
  pk_.pack_bin_body(k.data(), static_cast<uint32_t>(k.size()));
}

void Writer::ndarray(std::string_view dtype, const std::vector<int64_t>& shape, const void* data, size_t bytes) {
  pk_.pack_map(4);
  bin_key("__ndarray__");
  pk_.pack_true();
  bin_key("data");
  pk_.pack_bin(static_cast<uint32_t>(bytes));
  pk_.pack_bin_body(static_cast<const char*>(data), static_cast<uint32_t>(bytes));
  bin_key("dtype");
  str(dtype);
  bin_key("shape");
  pk_.pack_array(static_cast<uint32_t>(shape.size()));
  for (int64_t d : shape) pk_.pack_int64(d);
}

Result<Message> Message::parse(std::string_view bytes, std::string_view what) {
  Message m;
  size_t off = 0;
  try {
    m.handle_ = msgpack::unpack(bytes.data(), bytes.size(), off);
  } catch (const std::exception& e) {
    return Status::error(fmt::format("{}: not msgpack ({})", what, e.what()));
  }
  if (off != bytes.size())
    return Status::error(fmt::format("{}: {} bytes after the first msgpack object", what, bytes.size() - off));
  return m;
}

const char* type_name(const msgpack::object& o) {
  switch (o.type) {
    case msgpack::type::NIL: return "nil";
    case msgpack::type::BOOLEAN: return "bool";
    case msgpack::type::POSITIVE_INTEGER:
    case msgpack::type::NEGATIVE_INTEGER: return "int";
    case msgpack::type::FLOAT32:
    case msgpack::type::FLOAT64: return "float";
    case msgpack::type::STR: return "str";
    case msgpack::type::BIN: return "bin";
    case msgpack::type::ARRAY: return "array";
    case msgpack::type::MAP: return "map";
    default: return "ext";
  }
}

const msgpack::object* find(const msgpack::object& map, std::string_view key) {
  if (map.type != msgpack::type::MAP) return nullptr;
  for (uint32_t i = 0; i < map.via.map.size; ++i) {
    const auto& kv = map.via.map.ptr[i];
    if ((kv.key.type == msgpack::type::STR || kv.key.type == msgpack::type::BIN) && raw(kv.key) == key)
      return &kv.val;
  }
  return nullptr;
}

Result<std::string_view> key_text(const msgpack::object& key, std::string_view field) {
  if (key.type != msgpack::type::STR && key.type != msgpack::type::BIN)
    return Status::error(fmt::format("{}: a key is {}, expected str or bin", field, type_name(key)));
  return raw(key);
}

Result<std::string> as_text(const msgpack::object& o, std::string_view field) {
  if (o.type != msgpack::type::STR && o.type != msgpack::type::BIN)
    return Status::error(fmt::format("{}: expected a string, got {}", field, type_name(o)));
  return std::string(raw(o));
}

bool is_ndarray(const msgpack::object& o) { return truthy_marker(find(o, "__ndarray__")); }

Result<NdArrayView> as_ndarray(const msgpack::object& o, std::string_view field) {
  if (!is_ndarray(o)) return Status::error(fmt::format("{}: expected an ndarray map, got {}", field, type_name(o)));
  const msgpack::object* data = find(o, "data");
  const msgpack::object* dtype = find(o, "dtype");
  const msgpack::object* shape = find(o, "shape");
  if (!data || !dtype || !shape)
    return Status::error(fmt::format("{}: ndarray map without '{}'", field, !data ? "data" : !dtype ? "dtype" : "shape"));
  if (data->type != msgpack::type::BIN && data->type != msgpack::type::STR)
    return Status::error(fmt::format("{}: ndarray data is {}, expected bin", field, type_name(*data)));
  auto dt = as_text(*dtype, fmt::format("{}.dtype", field));
  if (!dt) return dt.status();
  if (shape->type != msgpack::type::ARRAY)
    return Status::error(fmt::format("{}: ndarray shape is {}, expected an array", field, type_name(*shape)));
  NdArrayView v;
  v.dtype = *dt;
  uint64_t count = 1;
  for (uint32_t i = 0; i < shape->via.array.size; ++i) {
    const auto& d = shape->via.array.ptr[i];
    if (d.type != msgpack::type::POSITIVE_INTEGER || d.via.u64 > (1ull << 40))
      return Status::error(fmt::format("{}: ndarray shape[{}] is not a size", field, i));
    v.shape.push_back(static_cast<int64_t>(d.via.u64));
    count *= d.via.u64;
    if (count > (1ull << 40)) return Status::error(fmt::format("{}: ndarray shape too large", field));
  }
  std::string_view bytes = raw(*data);
  v.data = bytes.data();
  v.bytes = bytes.size();
  // Item size from the dtype's digits ('|u1', '<f4', '<U8' has no fixed size we read).
  size_t item = 0;
  if (v.dtype.size() >= 3) item = std::strtoul(v.dtype.c_str() + 2, nullptr, 10);
  if (item == 0) return Status::error(fmt::format("{}: dtype '{}' has no item size", field, v.dtype));
  if (count * item != v.bytes)
    return Status::error(fmt::format("{}: ndarray data is {} bytes, shape and dtype '{}' need {}", field, v.bytes,
                                     v.dtype, count * item));
  return v;
}

Result<Tensor> as_tensor(const msgpack::object& o, std::string_view field) {
  Tensor t;
  if (o.type == msgpack::type::ARRAY) {
    if (Status s = nested(o, field, 0, &t); !s) return s;
    return t;
  }
  auto v = as_ndarray(o, field);
  if (!v) {
    if (o.type == msgpack::type::MAP) return v.status();
    return Status::error(fmt::format("{}: expected an array, got {}", field, type_name(o)));
  }
  auto d = parse_dtype(v->dtype, field);
  if (!d) return d.status();
  t.shape = v->shape;
  const size_t n = v->bytes / d->size;
  t.values.resize(n);
  for (size_t i = 0; i < n; ++i) t.values[i] = element(v->data + i * d->size, *d);
  return t;
}

Result<double> as_number(const msgpack::object& o, std::string_view field) {
  if (o.type != msgpack::type::MAP) return plain_number(o, field);
  if (truthy_marker(find(o, "__npgeneric__"))) {
    const msgpack::object* data = find(o, "data");
    const msgpack::object* dtype = find(o, "dtype");
    if (!data || !dtype)
      return Status::error(fmt::format("{}: npgeneric map without '{}'", field, !data ? "data" : "dtype"));
    auto dt = as_text(*dtype, fmt::format("{}.dtype", field));
    if (!dt) return dt.status();
    if (auto d = parse_dtype(*dt, field); !d) return d.status();
    if (data->type == msgpack::type::BOOLEAN) return data->via.boolean ? 1.0 : 0.0;
    return plain_number(*data, field);
  }
  if (is_ndarray(o)) {
    auto t = as_tensor(o, field);
    if (!t) return t.status();
    if (t->values.size() != 1)
      return Status::error(fmt::format("{}: expected a number, got an array of {} elements", field, t->values.size()));
    return t->values[0];
  }
  return Status::error(fmt::format("{}: expected a number, got a map", field));
}

Result<int64_t> as_int(const msgpack::object& o, std::string_view field) {
  if (o.type == msgpack::type::POSITIVE_INTEGER) {
    if (o.via.u64 > static_cast<uint64_t>(INT64_MAX)) return Status::error(fmt::format("{}: integer too large", field));
    return static_cast<int64_t>(o.via.u64);
  }
  if (o.type == msgpack::type::NEGATIVE_INTEGER) return o.via.i64;
  auto v = as_number(o, field);
  if (!v) return v.status();
  if (!std::isfinite(*v) || std::floor(*v) != *v || std::fabs(*v) > 9.0e15)
    return Status::error(fmt::format("{}: expected an integer, got {}", field, *v));
  return static_cast<int64_t>(*v);
}

}  // namespace cvla::remote
