// openpi's msgpack-numpy encoding (docs/remote_policy.md), over msgpack-cxx.
//
// numpy arrays travel as maps {"__ndarray__": true, "data": <bin>, "dtype": "<f4", "shape": [..]},
// numpy scalars as {"__npgeneric__": true, "data": <value>, "dtype": "<f8"}. openpi's packer writes
// those four keys as msgpack bin (Python bytes) and its decoder looks them up as bytes, so Writer
// writes them as bin; the readers accept str or bin keys anywhere (every map, every level).
//
// Writer: builds one message in a reusable buffer. Readers: a Message owns one decoded msgpack
// object; the as_*() functions view parts of it and fail with a one-line error that names the
// field (the `field` argument, e.g. "action.route"), never throw, never assert on outside input.
#pragma once
#include <msgpack.hpp>

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"

namespace cvla::remote {

class Writer {
 public:
  Writer() : pk_(buf_) {}
  Writer(const Writer&) = delete;
  Writer& operator=(const Writer&) = delete;

  void clear() { buf_.clear(); }
  std::string_view bytes() const { return {buf_.data(), buf_.size()}; }

  void map(uint32_t entries) { pk_.pack_map(entries); }
  void array(uint32_t items) { pk_.pack_array(items); }
  void str(std::string_view s);  // also map keys: this project writes str keys
  void f64(double v) { pk_.pack_double(v); }
  void i64(int64_t v) { pk_.pack_int64(v); }
  void u64(uint64_t v) { pk_.pack_uint64(v); }
  void boolean(bool v) { v ? pk_.pack_true() : pk_.pack_false(); }
  void nil() { pk_.pack_nil(); }
  // An ndarray map (bin keys, as openpi): `bytes` raw little-endian elements of `dtype`, C order.
  void ndarray(std::string_view dtype, const std::vector<int64_t>& shape, const void* data, size_t bytes);

 private:
  void bin_key(std::string_view k);
  msgpack::sbuffer buf_;
  msgpack::packer<msgpack::sbuffer> pk_;
};

// One decoded msgpack object (owns its memory).
class Message {
 public:
  // Exactly one msgpack object filling `bytes`; one-line error naming `what` otherwise.
  static Result<Message> parse(std::string_view bytes, std::string_view what);
  const msgpack::object& root() const { return handle_.get(); }

 private:
  msgpack::object_handle handle_;
};

// "map", "array", "str", "bin", "float", "int", "bool", "nil", "ext".
const char* type_name(const msgpack::object& o);
// The value under `key` in a map (a str or a bin key with those bytes), or nullptr (also when `o`
// is not a map).
const msgpack::object* find(const msgpack::object& map, std::string_view key);
// A map key as text: str or bin; error otherwise.
Result<std::string_view> key_text(const msgpack::object& key, std::string_view field);

// Text: str or bin.
Result<std::string> as_text(const msgpack::object& o, std::string_view field);
// A finite or non-finite number: int, float, bool excluded; an npgeneric map of a numeric dtype; a
// 0-d or one-element ndarray. Finiteness is the caller's check.
Result<double> as_number(const msgpack::object& o, std::string_view field);
// An integer (int, a float with an integral value, an npgeneric of an integer dtype).
Result<int64_t> as_int(const msgpack::object& o, std::string_view field);

// A numeric array, widened to double, C order.
struct Tensor {
  std::vector<int64_t> shape;
  std::vector<double> values;
};
// An ndarray map of a numeric dtype (bool, [u]int 8..64, float 16/32/64; byte orders <, >, =, |),
// or nested msgpack arrays of numbers (rectangular). The error names the field and the problem.
Result<Tensor> as_tensor(const msgpack::object& o, std::string_view field);

// A raw ndarray view (for callers that want the bytes, e.g. uint8 images).
struct NdArrayView {
  std::string dtype;
  std::vector<int64_t> shape;
  const char* data = nullptr;
  size_t bytes = 0;
};
// The ndarray map `o` (markers and keys str or bin); checks data size = prod(shape) * itemsize.
Result<NdArrayView> as_ndarray(const msgpack::object& o, std::string_view field);
// True when `o` is a map carrying the "__ndarray__" marker.
bool is_ndarray(const msgpack::object& o);

}  // namespace cvla::remote
