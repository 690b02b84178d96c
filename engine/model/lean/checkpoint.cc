#include "engine/model/lean/checkpoint.h"

#include <cstring>
#include <fstream>
#include <iterator>
#include <memory>

namespace cvla::model::lean {

int64_t HostTensor::numel() const {
  int64_t n = 1;
  for (int64_t s : shape) n *= s;
  return n;
}

std::string shape_string(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

namespace {

// ---- zip (stored entries only) -------------------------------------------------------------

uint32_t u16(const unsigned char* p) { return p[0] | (p[1] << 8); }
uint32_t u32(const unsigned char* p) { return p[0] | (p[1] << 8) | (p[2] << 16) | (static_cast<uint32_t>(p[3]) << 24); }

struct Entry {
  const char* data;
  size_t size;
};

Result<std::map<std::string, Entry>> zip_entries(const char* base, size_t n) {
  const auto* b = reinterpret_cast<const unsigned char*>(base);
  if (n < 22) return Status::error("payload: too short for a zip archive");
  size_t eocd = n - 22;
  // The end record sits at the very end unless a comment follows it (at most 64 KiB).
  while (true) {
    if (u32(b + eocd) == 0x06054b50) break;
    if (eocd == 0 || n - eocd > 22 + 65535) return Status::error("payload: no zip end-of-directory record");
    --eocd;
  }
  const uint32_t count = u16(b + eocd + 10), dir_size = u32(b + eocd + 12), dir_off = u32(b + eocd + 16);
  if (dir_off == 0xffffffffu || count == 0xffffu) return Status::error("payload: zip64 archives are not supported");
  if (static_cast<size_t>(dir_off) + dir_size > n) return Status::error("payload: zip directory out of range");
  std::map<std::string, Entry> out;
  size_t p = dir_off;
  for (uint32_t i = 0; i < count; ++i) {
    if (p + 46 > n || u32(b + p) != 0x02014b50) return Status::error("payload: bad zip directory entry");
    const uint32_t method = u16(b + p + 10), csize = u32(b + p + 20), usize = u32(b + p + 24);
    const uint32_t nlen = u16(b + p + 28), elen = u16(b + p + 30), clen = u16(b + p + 32), loff = u32(b + p + 42);
    if (p + 46 + nlen > n) return Status::error("payload: bad zip directory entry");
    std::string name(base + p + 46, nlen);
    if (method != 0 || csize != usize) return Status::error("payload: zip entry '" + name + "' is compressed");
    if (static_cast<size_t>(loff) + 30 > n || u32(b + loff) != 0x04034b50)
      return Status::error("payload: zip entry '" + name + "' has no local header");
    const size_t data = static_cast<size_t>(loff) + 30 + u16(b + loff + 26) + u16(b + loff + 28);
    if (data + usize > n) return Status::error("payload: zip entry '" + name + "' is truncated");
    out[name] = {base + data, usize};
    p += 46 + nlen + elen + clen;
  }
  return out;
}

// ---- pickle (the subset torch::pickle_save writes for a Dict[str, Tensor]) -------------------

struct Value;
using V = std::shared_ptr<Value>;
struct Value {
  enum Kind { None, Bool, Int, Float, Str, Tuple, List, Dict, Global, Storage, Tensor, Mark } kind = None;
  int64_t i = 0;
  double f = 0;
  std::string s, s2;          // Str; Global module, name; Storage dtype, key
  std::vector<V> items;       // Tuple / List; Dict as key, value, key, value...
  std::vector<int64_t> size, stride;  // Tensor
  V storage;                  // Tensor
  int64_t offset = 0;         // Tensor
};
V make(Value::Kind k) {
  auto v = std::make_shared<Value>();
  v->kind = k;
  return v;
}

Result<V> unpickle(const char* data, size_t n) {
  std::vector<V> stack;
  std::vector<size_t> marks;
  std::map<int64_t, V> memo;
  size_t p = 0;
  auto need = [&](size_t k) { return p + k <= n; };
  auto bad = [](const std::string& m) { return Status::error("payload: data.pkl: " + m); };
  auto pop = [&]() -> V {
    if (stack.empty()) return nullptr;
    V v = stack.back();
    stack.pop_back();
    return v;
  };
  auto pop_mark = [&](std::vector<V>* items) -> bool {
    if (marks.empty()) return false;
    size_t m = marks.back();
    marks.pop_back();
    items->assign(stack.begin() + static_cast<long>(m), stack.end());
    stack.resize(m);
    return true;
  };
  auto read_line = [&](std::string* out) {
    size_t e = p;
    while (e < n && data[e] != '\n') ++e;
    if (e >= n) return false;
    out->assign(data + p, e - p);
    p = e + 1;
    return true;
  };
  while (p < n) {
    const auto op = static_cast<unsigned char>(data[p++]);
    switch (op) {
      case 0x80: if (!need(1)) return bad("truncated"); ++p; break;            // PROTO
      case 0x95: if (!need(8)) return bad("truncated"); p += 8; break;         // FRAME
      case 'c': {                                                               // GLOBAL
        V g = make(Value::Global);
        if (!read_line(&g->s) || !read_line(&g->s2)) return bad("truncated GLOBAL");
        stack.push_back(g);
        break;
      }
      case 0x93: {                                                              // STACK_GLOBAL
        V name = pop(), mod = pop();
        if (!name || !mod || name->kind != Value::Str || mod->kind != Value::Str) return bad("bad STACK_GLOBAL");
        V g = make(Value::Global);
        g->s = mod->s, g->s2 = name->s;
        stack.push_back(g);
        break;
      }
      case 'q': case 'r': case 0x94: {                                          // BINPUT, LONG_BINPUT, MEMOIZE
        int64_t k = static_cast<int64_t>(memo.size());
        if (op == 'q') { if (!need(1)) return bad("truncated"); k = static_cast<unsigned char>(data[p++]); }
        if (op == 'r') { if (!need(4)) return bad("truncated"); k = u32(reinterpret_cast<const unsigned char*>(data + p)); p += 4; }
        if (stack.empty()) return bad("memo of an empty stack");
        memo[k] = stack.back();
        break;
      }
      case 'h': case 'j': {                                                     // BINGET, LONG_BINGET
        int64_t k;
        if (op == 'h') { if (!need(1)) return bad("truncated"); k = static_cast<unsigned char>(data[p++]); }
        else { if (!need(4)) return bad("truncated"); k = u32(reinterpret_cast<const unsigned char*>(data + p)); p += 4; }
        auto it = memo.find(k);
        if (it == memo.end()) return bad("memo " + std::to_string(k) + " unset");
        stack.push_back(it->second);
        break;
      }
      case '}': stack.push_back(make(Value::Dict)); break;
      case ')': stack.push_back(make(Value::Tuple)); break;
      case ']': stack.push_back(make(Value::List)); break;
      case 'N': stack.push_back(make(Value::None)); break;
      case 0x88: case 0x89: { V b = make(Value::Bool); b->i = op == 0x88; stack.push_back(b); break; }
      case '(': marks.push_back(stack.size()); break;
      case 'X': case 0x8c: {                                                    // BINUNICODE, SHORT_BINUNICODE
        size_t len;
        if (op == 'X') { if (!need(4)) return bad("truncated"); len = u32(reinterpret_cast<const unsigned char*>(data + p)); p += 4; }
        else { if (!need(1)) return bad("truncated"); len = static_cast<unsigned char>(data[p++]); }
        if (!need(len)) return bad("truncated string");
        V s = make(Value::Str);
        s->s.assign(data + p, len);
        p += len;
        stack.push_back(s);
        break;
      }
      case 'K': case 'M': case 'J': {                                           // BININT1, BININT2, BININT
        V v = make(Value::Int);
        const auto* u = reinterpret_cast<const unsigned char*>(data + p);
        if (op == 'K') { if (!need(1)) return bad("truncated"); v->i = u[0]; p += 1; }
        if (op == 'M') { if (!need(2)) return bad("truncated"); v->i = u16(u); p += 2; }
        if (op == 'J') { if (!need(4)) return bad("truncated"); v->i = static_cast<int32_t>(u32(u)); p += 4; }
        stack.push_back(v);
        break;
      }
      case 0x8a: {                                                              // LONG1
        if (!need(1)) return bad("truncated");
        const size_t len = static_cast<unsigned char>(data[p++]);
        if (len > 8 || !need(len)) return bad("bad LONG1");
        uint64_t x = 0;
        for (size_t k = 0; k < len; ++k) x |= static_cast<uint64_t>(static_cast<unsigned char>(data[p + k])) << (8 * k);
        if (len > 0 && len < 8 && (data[p + len - 1] & 0x80)) x |= ~uint64_t{0} << (8 * len);
        p += len;
        V v = make(Value::Int);
        v->i = static_cast<int64_t>(x);
        stack.push_back(v);
        break;
      }
      case 'G': {                                                               // BINFLOAT (big-endian)
        if (!need(8)) return bad("truncated");
        uint64_t x = 0;
        for (int k = 0; k < 8; ++k) x = (x << 8) | static_cast<unsigned char>(data[p + k]);
        p += 8;
        V v = make(Value::Float);
        std::memcpy(&v->f, &x, 8);
        stack.push_back(v);
        break;
      }
      case 't': case 'l': {                                                     // TUPLE, LIST
        V t = make(op == 't' ? Value::Tuple : Value::List);
        if (!pop_mark(&t->items)) return bad("TUPLE without MARK");
        stack.push_back(t);
        break;
      }
      case 0x85: case 0x86: case 0x87: {                                        // TUPLE1..3
        const size_t k = op - 0x84u;
        if (stack.size() < k) return bad("stack underflow");
        V t = make(Value::Tuple);
        t->items.assign(stack.end() - static_cast<long>(k), stack.end());
        stack.resize(stack.size() - k);
        stack.push_back(t);
        break;
      }
      case 'u': case 's': case 'e': case 'a': {                                 // SETITEMS, SETITEM, APPENDS, APPEND
        std::vector<V> items;
        if (op == 'u' || op == 'e') {
          if (!pop_mark(&items)) return bad("SETITEMS without MARK");
        } else {
          const size_t k = op == 's' ? 2 : 1;
          if (stack.size() < k) return bad("stack underflow");
          items.assign(stack.end() - static_cast<long>(k), stack.end());
          stack.resize(stack.size() - k);
        }
        if (stack.empty()) return bad("stack underflow");
        V target = stack.back();
        const bool dict = op == 'u' || op == 's';
        if (target->kind != (dict ? Value::Dict : Value::List) || (dict && items.size() % 2)) return bad("bad SETITEMS");
        target->items.insert(target->items.end(), items.begin(), items.end());
        break;
      }
      case 'Q': {                                                               // BINPERSID
        V pid = pop();
        if (!pid || pid->kind != Value::Tuple || pid->items.size() < 5 || pid->items[0]->kind != Value::Str ||
            pid->items[0]->s != "storage" || pid->items[1]->kind != Value::Global || pid->items[2]->kind != Value::Str ||
            pid->items[4]->kind != Value::Int)
          return bad("a persistent id that is not a tensor storage");
        V st = make(Value::Storage);
        st->s = pid->items[1]->s2, st->s2 = pid->items[2]->s, st->i = pid->items[4]->i;
        stack.push_back(st);
        break;
      }
      case 'R': {                                                               // REDUCE
        V args = pop(), fn = pop();
        if (!args || !fn || fn->kind != Value::Global || args->kind != Value::Tuple) return bad("bad REDUCE");
        const std::string what = fn->s + "." + fn->s2;
        if (what == "collections.OrderedDict") {
          stack.push_back(make(Value::Dict));
        } else if (what == "torch.jit._pickle.restore_type_tag") {
          if (args->items.empty()) return bad("bad restore_type_tag");
          stack.push_back(args->items[0]);
        } else if (what == "torch._utils._rebuild_tensor_v2") {
          const auto& a = args->items;
          if (a.size() < 4 || a[0]->kind != Value::Storage || a[1]->kind != Value::Int || a[2]->kind != Value::Tuple ||
              a[3]->kind != Value::Tuple)
            return bad("bad _rebuild_tensor_v2 arguments");
          V t = make(Value::Tensor);
          t->storage = a[0], t->offset = a[1]->i;
          for (const auto& x : a[2]->items) { if (x->kind != Value::Int) return bad("bad tensor size"); t->size.push_back(x->i); }
          for (const auto& x : a[3]->items) { if (x->kind != Value::Int) return bad("bad tensor stride"); t->stride.push_back(x->i); }
          if (t->size.size() != t->stride.size()) return bad("tensor size and stride differ in rank");
          stack.push_back(t);
        } else {
          return bad("unsupported call " + what);
        }
        break;
      }
      case '.': {                                                               // STOP
        if (stack.size() != 1) return bad("stack does not end with one value");
        return stack.back();
      }
      default: {
        char b[8];
        std::snprintf(b, sizeof b, "0x%02x", op);
        return bad(std::string("unsupported opcode ") + b + " at byte " + std::to_string(p - 1));
      }
    }
  }
  return bad("no STOP");
}

}  // namespace

Result<TensorMap> read_tensor_payload(const char* data, size_t size) {
  auto entries = zip_entries(data, size);
  if (!entries) return entries.status();
  std::string prefix;
  const Entry* pkl = nullptr;
  for (const auto& [name, e] : *entries) {
    const std::string tail = "data.pkl";
    if (name.size() >= tail.size() && name.compare(name.size() - tail.size(), tail.size(), tail) == 0 &&
        (name.size() == tail.size() || name[name.size() - tail.size() - 1] == '/')) {
      prefix = name.substr(0, name.size() - tail.size());
      pkl = &e;
    }
  }
  if (!pkl) return Status::error("payload: the zip archive has no data.pkl");
  auto root = unpickle(pkl->data, pkl->size);
  if (!root) return root.status();
  if ((*root)->kind != Value::Dict) return Status::error("payload: not a tensor dictionary");
  TensorMap out;
  const auto& items = (*root)->items;
  for (size_t i = 0; i + 1 < items.size(); i += 2) {
    if (items[i]->kind != Value::Str) return Status::error("payload: a dictionary key is not a string");
    const std::string& name = items[i]->s;
    const Value& t = *items[i + 1];
    if (t.kind != Value::Tensor) return Status::error("payload: '" + name + "' is not a tensor");
    if (t.storage->s != "FloatStorage")
      return Status::error("tensor '" + name + "' is " + t.storage->s + ", the lean path reads float32 (FloatStorage) only");
    auto e = entries->find(prefix + "data/" + t.storage->s2);
    if (e == entries->end()) return Status::error("tensor '" + name + "': no storage entry data/" + t.storage->s2);
    const int64_t storage_numel = static_cast<int64_t>(e->second.size / sizeof(float));
    HostTensor h;
    h.shape = t.size;
    const int64_t numel = h.numel();
    // The last element the strides reach must lie in the storage.
    int64_t last = t.offset;
    for (size_t d = 0; d < t.size.size(); ++d) {
      if (t.size[d] < 0 || t.stride[d] < 0) return Status::error("tensor '" + name + "': negative size or stride");
      if (t.size[d] > 0) last += (t.size[d] - 1) * t.stride[d];
    }
    if (t.offset < 0 || (numel > 0 && last >= storage_numel))
      return Status::error("tensor '" + name + "': reaches past its storage (" + std::to_string(storage_numel) + " floats)");
    h.data.resize(static_cast<size_t>(numel));
    const char* src = e->second.data;
    std::vector<int64_t> idx(t.size.size(), 0);
    for (int64_t k = 0; k < numel; ++k) {
      int64_t off = t.offset;
      for (size_t d = 0; d < idx.size(); ++d) off += idx[d] * t.stride[d];
      std::memcpy(&h.data[static_cast<size_t>(k)], src + off * 4, 4);  // little-endian host (x86, arm64)
      for (size_t d = idx.size(); d-- > 0;) {
        if (++idx[d] < t.size[d]) break;
        idx[d] = 0;
      }
    }
    out[name] = std::move(h);
  }
  return out;
}

Result<CheckpointParts> read_checkpoint_parts(const std::string& path) {
  auto bad = [&](const std::string& m) { return Status::error("checkpoint " + path + ": " + m); };
  std::ifstream f(path, std::ios::binary);
  if (!f) return bad("cannot open");
  std::string magic, header_line;
  std::getline(f, magic);
  if (magic != "criticvla-checkpoint 1") return bad("not a criticvla checkpoint (expected 'criticvla-checkpoint 1' on line 1)");
  std::getline(f, header_line);
  CheckpointParts out;
  try {
    out.header = nlohmann::json::parse(header_line);
  } catch (const std::exception&) {
    return bad("header (line 2) is not valid JSON");
  }
  const auto& h = out.header;
  if (!h.is_object() || !h.contains("config") || !h.contains("payload_bytes") || !h["payload_bytes"].is_number_unsigned())
    return bad("header lacks config or payload_bytes");
  out.payload.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
  if (out.payload.size() != h["payload_bytes"].get<size_t>())
    return bad("payload is " + std::to_string(out.payload.size()) + " bytes, header says " + h["payload_bytes"].dump() +
               " (truncated?)");
  return out;
}

Result<CheckpointFile> read_checkpoint(const std::string& path) {
  auto bad = [&](const std::string& m) { return Status::error("checkpoint " + path + ": " + m); };
  auto parts = read_checkpoint_parts(path);
  if (!parts) return parts.status();
  const nlohmann::json& header = parts->header;
  auto cfg = ModelConfig::from_json(header["config"]);
  if (!cfg) return bad(cfg.message());
  if (Status st = cfg->finalize(); !st) return bad(st.message());
  auto tensors = read_tensor_payload(parts->payload.data(), parts->payload.size());
  if (!tensors) return bad(tensors.message());
  CheckpointFile out;
  out.config = *cfg;
  out.stage = header.value("stage", "");
  out.manifest = header.value("manifest", nlohmann::json::object());
  out.tensors = std::move(*tensors);
  return out;
}

}  // namespace cvla::model::lean
