// The msgpack-numpy codec, the metadata and action messages, URLs and the image resize, against
// hand-made msgpack bytes (written from the msgpack spec, not by the code under test).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "engine/remote/msgpack_numpy.h"
#include "engine/remote/observation.h"
#include "engine/remote/policy_client.h"
#include "engine/remote/ws_client.h"

namespace cvla::remote {
namespace {

using Bytes = std::string;

// msgpack pieces by hand.
Bytes fixstr(const std::string& s) { return Bytes(1, static_cast<char>(0xa0 | s.size())) + s; }
Bytes bin8(const Bytes& b) { return Bytes{static_cast<char>(0xc4), static_cast<char>(b.size())} + b; }
Bytes fixmap(int n) { return Bytes(1, static_cast<char>(0x80 | n)); }
Bytes fixarray(int n) { return Bytes(1, static_cast<char>(0x90 | n)); }
Bytes fixint(int v) { return Bytes(1, static_cast<char>(v)); }
const Bytes kTrue = "\xc3";

// An ndarray map with str or bin keys.
Bytes nd(const std::string& dtype, std::vector<int> shape, const Bytes& data, bool bin_keys) {
  auto key = [&](const std::string& k) { return bin_keys ? bin8(k) : fixstr(k); };
  Bytes b = fixmap(4) + key("__ndarray__") + kTrue + key("data") + bin8(data) + key("dtype") + fixstr(dtype) +
            key("shape") + fixarray(static_cast<int>(shape.size()));
  for (int d : shape) b += fixint(d);
  return b;
}

template <typename T>
Bytes raw(std::initializer_list<T> v) {
  Bytes b(v.size() * sizeof(T), '\0');
  std::memcpy(b.data(), std::data(v), b.size());
  return b;
}

msgpack::object_handle unpack(const Bytes& b) { return msgpack::unpack(b.data(), b.size()); }

TEST(Codec, WriterEmitsOpenpiNdarrayMapsWithBinKeys) {
  Writer w;
  const uint8_t px[2] = {1, 2};
  w.ndarray("|u1", {2}, px, 2);
  EXPECT_EQ(Bytes(w.bytes()), nd("|u1", {2}, raw<uint8_t>({1, 2}), true));
  w.clear();
  const float f[2] = {1.5f, -2.0f};
  w.ndarray("<f4", {1, 2}, f, sizeof f);
  EXPECT_EQ(Bytes(w.bytes()), nd("<f4", {1, 2}, raw<float>({1.5f, -2.0f}), true));
  w.clear();
  const double d[2] = {3.25, 1e9};
  w.ndarray("<f8", {2}, d, sizeof d);
  EXPECT_EQ(Bytes(w.bytes()), nd("<f8", {2}, raw<double>({3.25, 1e9}), true));
}

TEST(Codec, WriterPlainValues) {
  Writer w;
  w.map(3);
  w.str("step");
  w.i64(0);
  w.str("speed");
  w.f64(2.5);
  w.str("route");
  w.map(1);
  w.str("index");
  w.i64(-1);
  Bytes want = fixmap(3) + fixstr("step") + fixint(0) + fixstr("speed") +
               Bytes("\xcb\x40\x04\x00\x00\x00\x00\x00\x00", 9) + fixstr("route") + fixmap(1) + fixstr("index") + "\xff";
  EXPECT_EQ(Bytes(w.bytes()), want);
}

TEST(Codec, ReadsEveryNumericDtypeWithStrOrBinKeys) {
  struct Case {
    const char* dtype;
    Bytes data;
    std::vector<double> want;
  };
  std::vector<Case> cases = {
      {"|u1", raw<uint8_t>({0, 255}), {0, 255}},
      {"|i1", raw<int8_t>({-128, 7}), {-128, 7}},
      {"|b1", raw<uint8_t>({1, 0}), {1, 0}},
      {"<u2", raw<uint16_t>({65535, 1}), {65535, 1}},
      {"<i2", raw<int16_t>({-2, 300}), {-2, 300}},
      {"<u4", raw<uint32_t>({4000000000u, 2}), {4000000000.0, 2}},
      {"<i4", raw<int32_t>({-70000, 3}), {-70000, 3}},
      {"<u8", raw<uint64_t>({1ull << 40, 4}), {std::ldexp(1.0, 40), 4}},
      {"<i8", raw<int64_t>({-(1ll << 40), 5}), {-std::ldexp(1.0, 40), 5}},
      {"<f2", raw<uint16_t>({0x3c00, 0xc100}), {1.0, -2.5}},
      {"<f4", raw<float>({0.5f, -1.25f}), {0.5, -1.25}},
      {"<f8", raw<double>({1e-300, 12345.678}), {1e-300, 12345.678}},
      {"=f8", raw<double>({1, 2}), {1, 2}},
      {">f4", Bytes("\x3f\x80\x00\x00\xc0\x00\x00\x00", 8), {1.0, -2.0}},
      {">i2", Bytes("\xff\xfe\x01\x00", 4), {-2, 256}},
  };
  for (const auto& c : cases)
    for (bool bin_keys : {false, true}) {
      auto h = unpack(nd(c.dtype, {2}, c.data, bin_keys));
      auto t = as_tensor(h.get(), "x");
      ASSERT_TRUE(t) << c.dtype << ": " << t.message();
      EXPECT_EQ(t->shape, std::vector<int64_t>{2}) << c.dtype;
      EXPECT_EQ(t->values, c.want) << c.dtype << (bin_keys ? " bin keys" : " str keys");
    }
}

TEST(Codec, ReadsNestedListsNpgenericAndPlainNumbers) {
  auto h = unpack(fixarray(2) + fixarray(2) + fixint(1) + fixint(2) + fixarray(2) + "\xcb" +
                  Bytes("\x40\x08\x00\x00\x00\x00\x00\x00", 8) + fixint(4));  // [[1, 2], [3.0, 4]]
  auto t = as_tensor(h.get(), "x");
  ASSERT_TRUE(t) << t.message();
  EXPECT_EQ(t->shape, (std::vector<int64_t>{2, 2}));
  EXPECT_EQ(t->values, (std::vector<double>{1, 2, 3, 4}));
  for (bool bin_keys : {false, true}) {
    auto key = [&](const std::string& k) { return bin_keys ? bin8(k) : fixstr(k); };
    auto g = unpack(fixmap(3) + key("__npgeneric__") + kTrue + key("data") + "\xca" + Bytes("\x3f\xc0\x00\x00", 4) +
                    key("dtype") + fixstr("<f4"));
    auto v = as_number(g.get(), "x");
    ASSERT_TRUE(v) << v.message();
    EXPECT_EQ(*v, 1.5);
  }
  auto i = unpack(fixint(-3 & 0xff));
  EXPECT_EQ(*as_int(i.get(), "x"), -3);
  auto f = unpack(Bytes("\xcb\x40\x24\x00\x00\x00\x00\x00\x00", 9));
  EXPECT_EQ(*as_int(f.get(), "x"), 10);
}

TEST(Codec, RefusesMalformedArraysNamingTheField) {
  auto msg = [](const Bytes& b) {
    auto h = unpack(b);
    auto t = as_tensor(h.get(), "action.route");
    return t ? std::string("ok") : t.message();
  };
  EXPECT_EQ(msg(nd("<f4", {3}, raw<float>({1, 2}), true)),
            "action.route: ndarray data is 8 bytes, shape and dtype '<f4' need 12");
  EXPECT_EQ(msg(nd("<c8", {1}, Bytes(8, '\0'), true)), "action.route: dtype '<c8' is not a bool, integer or float dtype");
  EXPECT_EQ(msg(nd("f4", {1}, Bytes(4, '\0'), true)), "action.route: dtype 'f4' has no item size");
  EXPECT_EQ(msg(fixstr("hi")), "action.route: expected an array, got str");
  EXPECT_EQ(msg(fixarray(2) + fixarray(1) + fixint(1) + fixint(2)), "action.route: ragged nested array (a number at depth 1)");
  auto bad = Message::parse(Bytes("\xc1"), "action");
  EXPECT_FALSE(bad);
  EXPECT_EQ(bad.message().rfind("action: not msgpack", 0), 0u) << bad.message();
  auto trailing = Message::parse(fixint(1) + fixint(2), "action");
  EXPECT_EQ(trailing.message(), "action: 1 bytes after the first msgpack object");
}

Bytes control(const Bytes& steer_value, bool bin_keys) {
  auto key = [&](const std::string& k) { return bin_keys ? bin8(k) : fixstr(k); };
  return fixmap(3) + key("steer") + steer_value + key("throttle") + "\xcb" + Bytes("\x3f\xe0\x00\x00\x00\x00\x00\x00", 8) +
         key("brake") + fixint(0);
}

TEST(Action, ControlWithStrOrBinKeys) {
  for (bool bin_keys : {false, true}) {
    auto h = unpack(control("\xca" + Bytes("\xbe\x80\x00\x00", 4), bin_keys));  // float32 -0.25
    auto a = decode_action(h.get(), ActionKind::Any);
    ASSERT_TRUE(a) << a.message();
    ASSERT_TRUE(a->control);
    EXPECT_EQ(a->control->steer, -0.25);
    EXPECT_EQ(a->control->throttle, 0.5);
    EXPECT_EQ(a->control->brake, 0.0);
    EXPECT_FALSE(a->plan);
  }
}

TEST(Action, PlanFromFloat32Arrays) {
  std::vector<float> r(40), s(20);
  for (int i = 0; i < 20; ++i) r[2 * i] = i + 1.0f;
  for (int i = 0; i < 10; ++i) s[2 * i] = 0.5f * (i + 1);
  Bytes rb(reinterpret_cast<char*>(r.data()), 160), sb(reinterpret_cast<char*>(s.data()), 80);
  auto h = unpack(fixmap(3) + fixstr("route") + nd("<f4", {20, 2}, rb, true) + fixstr("speed") +
                  nd("<f4", {10, 2}, sb, false) + fixstr("critique") + fixstr("clear road"));
  auto a = decode_action(h.get(), ActionKind::Plan);
  ASSERT_TRUE(a) << a.message();
  ASSERT_TRUE(a->plan);
  EXPECT_EQ(a->plan->route[19].x(), 20.0);
  EXPECT_EQ(a->plan->speed[9].x(), 5.0);
  EXPECT_EQ(a->critique, "clear road");
}

TEST(Action, RefusalsAreOneLineNamingTheKey) {
  auto why = [](const Bytes& b, ActionKind k = ActionKind::Any) {
    auto h = unpack(b);
    auto a = decode_action(h.get(), k);
    return a ? std::string("ok") : a.message();
  };
  EXPECT_EQ(why(fixmap(1) + fixstr("gas") + fixint(1)),
            "action: unknown key 'gas' (expected steer, throttle, brake or route, speed; optional plan, critique)");
  EXPECT_EQ(why(control("\xcb" + Bytes("\x7f\xf8\x00\x00\x00\x00\x00\x00", 8), false)), "action.steer: not finite (nan)");
  EXPECT_EQ(why(control(fixint(2), false)), "action.steer: 2 outside [-1, 1]");
  EXPECT_EQ(why(fixmap(2) + fixstr("steer") + fixint(0) + fixstr("throttle") + fixint(0)), "action: missing key 'brake'");
  EXPECT_EQ(why(fixmap(0)), "action: missing key 'steer' (or 'route'): no control and no plan in the action");
  EXPECT_EQ(why(fixarray(0)), "action: expected a msgpack map, got array");
  EXPECT_EQ(why(control(fixint(0), true), ActionKind::Plan),
            "action: steer/throttle/brake, but the server's metadata announced action \"plan\"");
  EXPECT_EQ(why(fixmap(2) + fixstr("route") + nd("<f4", {10, 2}, Bytes(80, '\0'), true) + fixstr("speed") +
                nd("<f4", {10, 2}, Bytes(80, '\0'), true)),
            "action.route: expected shape [20, 2], got [10, 2]");
}

TEST(Metadata, DefaultsAndValidation) {
  auto parse = [](const Bytes& b) {
    auto h = unpack(b);
    return parse_metadata(h.get());
  };
  auto d = parse(fixmap(0));
  ASSERT_TRUE(d);
  EXPECT_EQ(d->height, 64);
  EXPECT_EQ(d->width, 128);
  EXPECT_EQ(d->hz, 10);
  EXPECT_EQ(d->cameras, std::vector<std::string>{"front"});
  auto full = parse(fixmap(6) + bin8("name") + fixstr("m") + fixstr("version") + "\xcb" +
                    Bytes("\x3f\xf8\x00\x00\x00\x00\x00\x00", 8) + fixstr("action") + fixstr("plan") + fixstr("image") +
                    fixarray(2) + "\xcc\x80" + Bytes("\xcd\x01\x00", 3) + fixstr("cameras") + fixarray(0) + fixstr("hz") + fixint(20));
  ASSERT_TRUE(full) << full.message();
  EXPECT_EQ(full->name, "m");
  EXPECT_EQ(full->version, "1.5");
  EXPECT_EQ(full->action, ActionKind::Plan);
  EXPECT_EQ(full->height, 128);
  EXPECT_EQ(full->width, 256);
  EXPECT_TRUE(full->cameras.empty());
  EXPECT_EQ(full->hz, 20);
  EXPECT_NE(full->digest, d->digest);
  EXPECT_EQ(parse(fixarray(1) + fixint(1)).message(), "metadata: expected a msgpack map, got array");
  EXPECT_EQ(parse(fixmap(1) + fixstr("hz") + fixint(15)).message(), "metadata.hz: expected 10 or 20, got 15");
  EXPECT_EQ(parse(fixmap(1) + fixstr("image") + fixarray(1) + fixint(64)).message(),
            "metadata.image: expected [H, W], got 1 numbers");
  EXPECT_EQ(parse(fixmap(1) + fixstr("cameras") + fixarray(1) + fixstr("left")).message(),
            "metadata.cameras[0]: unknown camera \"left\" (known: front, rear)");
  EXPECT_EQ(parse(fixmap(1) + fixstr("action") + fixstr("drive")).message(),
            "metadata.action: expected \"control\" or \"plan\", got \"drive\"");
}

TEST(Url, ParsesWsUrlsAndRefusesOthers) {
  auto u = parse_ws_url("ws://127.0.0.1:8000", "agent.url");
  ASSERT_TRUE(u);
  EXPECT_EQ(u->host, "127.0.0.1");
  EXPECT_EQ(u->port, "8000");
  EXPECT_EQ(u->target, "/");
  auto p = parse_ws_url("ws://[::1]:9/policy?x=1", "agent.url");
  ASSERT_TRUE(p) << p.message();
  EXPECT_EQ(p->host, "::1");
  EXPECT_EQ(p->target, "/policy?x=1");
  EXPECT_EQ(parse_ws_url("ws://host", "agent.url")->port, "80");
  EXPECT_EQ(parse_ws_url("http://x:1", "agent.url").message(),
            "agent.url 'http://x:1': not a ws:// URL (expected ws://host:port[/path])");
  EXPECT_EQ(parse_ws_url("ws://x:99999", "agent.url").message(),
            "agent.url 'ws://x:99999': the port is outside 1..65535 (expected ws://host:port[/path])");
  EXPECT_FALSE(parse_ws_url("ws://:80", "agent.url"));
  EXPECT_FALSE(parse_ws_url("ws://x:", "agent.url"));
  EXPECT_FALSE(parse_ws_url("wss://x:1", "agent.url"));
}

TEST(Image, HalfSizeAveragesBlocksAndSwapsToRgb) {
  Image im;
  im.width = 4, im.height = 2;
  im.data.resize(4 * 2 * 3);
  for (int y = 0; y < 2; ++y)
    for (int x = 0; x < 4; ++x) {
      uint8_t* p = &im.data[(y * 4 + x) * 3];
      p[0] = 10;                                  // B
      p[1] = static_cast<uint8_t>(40 * x);        // G
      p[2] = static_cast<uint8_t>(100 + 50 * y);  // R
    }
  std::vector<uint8_t> out;
  resize_bgr_to_rgb(im, 2, 1, &out);
  ASSERT_EQ(out.size(), 6u);
  EXPECT_EQ(out[0], 125);  // R: mean of 100 and 150
  EXPECT_EQ(out[1], 20);   // G: mean of 0 and 40
  EXPECT_EQ(out[2], 10);   // B
  EXPECT_EQ(out[4], 100);  // G: mean of 80 and 120
  resize_bgr_to_rgb(im, 4, 2, &out);
  EXPECT_EQ(out[0], 100);
  EXPECT_EQ(out[2], 10);
}

TEST(ErrorLine, FirstLineOrTheTracebacksException) {
  EXPECT_EQ(error_line("boom\nmore"), "boom");
  EXPECT_EQ(error_line("Traceback (most recent call last):\n  File \"x\", line 1\nRuntimeError: bad\n"), "RuntimeError: bad");
  EXPECT_EQ(error_line(""), "(empty text frame)");
}

TEST(WsClient, NothingListeningFailsAtOnce) {
  WsClient c;
  auto u = parse_ws_url("ws://127.0.0.1:1", "agent.url");
  Status st = c.connect(*u, deadline_in(5));
  EXPECT_FALSE(st);
  EXPECT_NE(st.message().find("Connection refused"), std::string::npos) << st.message();
  EXPECT_FALSE(c.receive(deadline_in(1)));
}

}  // namespace
}  // namespace cvla::remote
