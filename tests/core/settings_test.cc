// The declared settings reader (core/settings.h): every type on each side of its boundary, the
// canonical text, suggestions, and the struct binding.
#include "core/settings.h"

#include <gtest/gtest.h>

namespace cvla {
namespace {

SettingsSchema demo() {
  SettingsSchema s("agent 'demo'", "agent.");
  s.number("speed", 8.0, 0.0, 40.0, "m/s")
      .integer("steps", 1, 0, 16, "refinement steps")
      .flag("kv_cache", true, "reuse keys")
      .choice("decode", std::string("constrained"), {"constrained", "free"}, "decoding")
      .text("model", std::nullopt, "path");
  return s;
}

TEST(Settings, DefaultsFillWhatIsNotGiven) {
  auto r = demo().read({});
  ASSERT_TRUE(r) << r.message();
  EXPECT_DOUBLE_EQ(r->number("speed"), 8.0);
  EXPECT_EQ(r->integer("steps"), 1);
  EXPECT_TRUE(r->flag("kv_cache"));
  EXPECT_EQ(r->text("decode"), "constrained");
  EXPECT_FALSE(r->has("model"));  // no default: unset
  EXPECT_FALSE(r->given("speed"));
  EXPECT_TRUE(r->given_canonical().empty());
  auto all = r->all_canonical();
  EXPECT_EQ(all.at("agent.speed"), "8");
  EXPECT_EQ(all.count("agent.model"), 0u);
}

TEST(Settings, NumbersWrittenDifferentlyAreOneCanonicalText) {
  for (const char* text : {"6", "6.0", "6e0", "6.000"}) {
    auto r = demo().read({{"speed", text}});
    ASSERT_TRUE(r) << text;
    EXPECT_EQ(r->given_canonical().at("agent.speed"), "6") << text;
  }
  auto f = demo().read({{"speed", "0.25"}});
  EXPECT_EQ(f->given_canonical().at("agent.speed"), "0.25");
  EXPECT_EQ(demo().read({{"speed", "-0"}})->given_canonical().at("agent.speed"), "0");
  // An integer may be written as a whole number (TOML 3.0); not as 3.5.
  EXPECT_EQ(demo().read({{"steps", "3.0"}})->integer("steps"), 3);
  EXPECT_FALSE(demo().read({{"steps", "3.5"}}));
  EXPECT_EQ(demo().read({{"kv_cache", "1"}})->given_canonical().at("agent.kv_cache"), "true");
  EXPECT_EQ(demo().read({{"kv_cache", "0"}})->given_canonical().at("agent.kv_cache"), "false");
}

TEST(Settings, RangesAreInclusiveOnBothSides) {
  EXPECT_TRUE(demo().read({{"speed", "0"}}));
  EXPECT_TRUE(demo().read({{"speed", "40"}}));
  auto lo = demo().read({{"speed", "-0.001"}});
  ASSERT_FALSE(lo);
  EXPECT_EQ(lo.message(), "agent.speed: -0.001 is outside [0, 40]");
  EXPECT_FALSE(demo().read({{"speed", "40.0001"}}));
  EXPECT_TRUE(demo().read({{"steps", "0"}}));
  EXPECT_TRUE(demo().read({{"steps", "16"}}));
  auto hi = demo().read({{"steps", "17"}});
  ASSERT_FALSE(hi);
  EXPECT_EQ(hi.message(), "agent.steps: 17 is outside [0, 16]");
  EXPECT_FALSE(demo().read({{"steps", "-1"}}));
  EXPECT_FALSE(demo().read({{"steps", "99999999999999999999"}}));
}

TEST(Settings, WrongTypesNameTheType) {
  auto s = demo().read({{"steps", "two"}});
  ASSERT_FALSE(s);
  EXPECT_EQ(s.message(), "agent.steps: 'two' is not an integer");
  EXPECT_EQ(demo().read({{"speed", "fast"}}).message(), "agent.speed: 'fast' is not a number");
  EXPECT_EQ(demo().read({{"speed", "nan"}}).message(), "agent.speed: 'nan' is not a number");
  EXPECT_EQ(demo().read({{"speed", ""}}).message(), "agent.speed: '' is not a number");
  EXPECT_EQ(demo().read({{"kv_cache", "yes"}}).message(), "agent.kv_cache: 'yes' is not a flag (true or false)");
  EXPECT_EQ(demo().read({{"decode", "fast"}}).message(), "agent.decode: 'fast' is not one of constrained, free");
  EXPECT_EQ(demo().read({{"model", ""}}).message(), "agent.model: must not be empty");
}

TEST(Settings, UnknownKeysSuggestTheClosestKnownOne) {
  std::string bad;
  auto r = demo().read({{"speedd", "3"}}, &bad);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.message(), "agent.speedd: unknown setting of agent 'demo'; did you mean agent.speed?");
  EXPECT_EQ(bad, "agent.speedd");
  EXPECT_EQ(demo().read({{"stepz", "1"}}).message(),
            "agent.stepz: unknown setting of agent 'demo'; did you mean agent.steps?");
  // Nothing close: no suggestion, a pointer to the list.
  auto far = demo().read({{"weather", "1"}});
  EXPECT_EQ(far.message(), "agent.weather: unknown setting of agent 'demo' (criticvla agents show lists them)");
}

TEST(Settings, FullKeysNeedTheSchemasPrefix) {
  EXPECT_TRUE(demo().read_full({{"agent.speed", "3"}}));
  std::string bad;
  auto r = demo().read_full({{"sim.speed", "3"}}, &bad);
  ASSERT_FALSE(r);
  EXPECT_EQ(bad, "sim.speed");
}

TEST(Settings, DeclaringANameTwiceOrABadDefaultIsAProgrammingError) {
  SettingsSchema s("x", "agent.");
  s.number("a", 1.0, 0, 2, "");
  EXPECT_THROW(s.number("a", 1.0, 0, 2, ""), std::logic_error);
  EXPECT_THROW(s.number("b", 3.0, 0, 2, ""), std::logic_error);
  EXPECT_THROW(s.choice("c", std::string("z"), {"x", "y"}, ""), std::logic_error);
  auto r = s.read({});
  EXPECT_THROW(r->text("a"), std::logic_error);  // a number, not text
  EXPECT_THROW(r->number("nope"), std::logic_error);
}

TEST(Settings, ToJsonListsEveryDeclaration) {
  auto j = demo().to_json();
  ASSERT_EQ(j.size(), 5u);
  EXPECT_EQ(j[0]["key"], "agent.speed");
  EXPECT_EQ(j[0]["type"], "number");
  EXPECT_EQ(j[0]["default"], "8");
  EXPECT_EQ(j[0]["max"], 40.0);
  EXPECT_EQ(j[3]["choices"], nlohmann::json({"constrained", "free"}));
  EXPECT_TRUE(j[4]["default"].is_null());
}

enum class Merge { Refined, Input };
struct Demo {
  double speed = 8.0;
  int steps = 1;
  uint64_t seed = 0;
  bool creep = true;
  Merge merge = Merge::Refined;
  std::string model;              // "" = unset
  std::optional<double> cap;      // no default
  struct Inner { double sigma = 0.5; } inner;
};

const SettingsDecl<Demo>& demo_decl() {
  static const SettingsDecl<Demo> d = [] {
    SettingsDecl<Demo> d("agent 'demo'", "agent.");
    d.number("speed", &Demo::speed, 0, 40, "m/s")
        .integer("steps", &Demo::steps, 0, 16, "k")
        .integer("seed", &Demo::seed, 0, 1000000, "seed")
        .choice("creep", &Demo::creep, std::vector<std::pair<std::string, bool>>{{"on", true}, {"off", false}}, "")
        .choice("merge", &Demo::merge,
                std::vector<std::pair<std::string, Merge>>{{"refined", Merge::Refined}, {"input", Merge::Input}}, "")
        .text("model", &Demo::model, "path")
        .number("cap", &Demo::cap, 0, 100, "cap")
        .number("sigma", [](Demo& x) -> double& { return x.inner.sigma; }, 0, 5, "nested");
    return d;
  }();
  return d;
}

TEST(SettingsDecl, TheStructsInitialisersAreTheDefaults) {
  const auto& s = demo_decl().schema();
  EXPECT_EQ(*s.find("speed")->default_value, "8");
  EXPECT_EQ(*s.find("creep")->default_value, "on");
  EXPECT_EQ(*s.find("merge")->default_value, "refined");
  EXPECT_EQ(*s.find("sigma")->default_value, "0.5");
  EXPECT_FALSE(s.find("model")->default_value);
  EXPECT_FALSE(s.find("cap")->default_value);
  auto d = demo_decl().read({});
  ASSERT_TRUE(d);
  EXPECT_EQ(d->speed, 8.0);
  EXPECT_FALSE(d->cap);
  EXPECT_TRUE(d->model.empty());
}

TEST(SettingsDecl, GivenValuesReachTheirFields) {
  auto d = demo_decl().read({{"speed", "3.5"}, {"steps", "2"}, {"seed", "77"}, {"creep", "off"}, {"merge", "input"},
                             {"model", "m.ckpt"}, {"cap", "12"}, {"sigma", "1.25"}});
  ASSERT_TRUE(d) << d.message();
  EXPECT_EQ(d->speed, 3.5);
  EXPECT_EQ(d->steps, 2);
  EXPECT_EQ(d->seed, 77u);
  EXPECT_FALSE(d->creep);
  EXPECT_EQ(d->merge, Merge::Input);
  EXPECT_EQ(d->model, "m.ckpt");
  ASSERT_TRUE(d->cap);
  EXPECT_EQ(*d->cap, 12.0);
  EXPECT_EQ(d->inner.sigma, 1.25);
  EXPECT_EQ(demo_decl().read({{"merge", "flagged"}}).message(), "agent.merge: 'flagged' is not one of refined, input");
}

TEST(Settings, EditDistance) {
  EXPECT_EQ(edit_distance("speed", "speed"), 0u);
  EXPECT_EQ(edit_distance("speedd", "speed"), 1u);
  EXPECT_EQ(edit_distance("stepz", "steps"), 1u);
  EXPECT_EQ(edit_distance("", "abc"), 3u);
}

}  // namespace
}  // namespace cvla
