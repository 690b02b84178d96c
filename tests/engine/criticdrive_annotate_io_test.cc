// The `criticvla annotate` JSON-lines interface as a library: parsing, the output object, and a
// stream with a malformed line (the error names the line and the field; valid lines before it are
// written).
#include <gtest/gtest.h>

#include <functional>
#include <nlohmann/json.hpp>
#include <sstream>

#include "engine/criticdrive/annotate_io.h"
#include "tests/engine/criticdrive_test_util.h"

using namespace cvla;
using namespace cvla::criticdrive;
using json = nlohmann::json;

namespace {

json points(int n, double step, double y = 0.0) {
  json a = json::array();
  for (int i = 1; i <= n; ++i) a.push_back({step * i, y});
  return a;
}

// The contract's example object: a rough plan at 7.4 m/s into a car, the expert at 3.5 m/s.
json example() {
  json future = json::array();
  for (int k = 0; k < 10; ++k) future.push_back({16.0, 0.4, 0.0});
  return {{"rough", {{"route", points(20, 1.0)}, {"speed", points(10, 7.4 * 0.25)}}},
          {"expert", {{"route", points(20, 1.0)}, {"speed", points(10, 3.5 * 0.25)}}},
          {"ego", {{"speed", 5.0}, {"length", 4.9}, {"width", 1.86}, {"wheelbase", 2.9}, {"speed_limit", 13.9}}},
          {"actors", {{{"id", 12}, {"class", "vehicle"}, {"length", 4.5}, {"width", 1.9}, {"future", future}}}},
          {"traffic_light", "green"},
          {"stop_sign", false},
          {"weather", {{"rain", 0}, {"fog", 0}, {"night", false}, {"wetness", 0}}}};
}

std::string run_stream(const std::string& input, Status* st, long* n = nullptr,
                       AnnotateFormat f = AnnotateFormat::Json) {
  std::istringstream in(input);
  std::ostringstream out;
  *st = annotate_stream(in, out, f, n);
  return out.str();
}

std::vector<std::string> lines_of(const std::string& s) {
  std::vector<std::string> v;
  std::istringstream in(s);
  std::string l;
  while (std::getline(in, l)) v.push_back(l);
  return v;
}

}  // namespace

TEST(CriticAnnotateIo, ExampleLineGivesTheContractObject) {
  Status st;
  std::string out = run_stream(example().dump() + "\n", &st);
  ASSERT_TRUE(st.is_ok()) << st.message();
  auto lines = lines_of(out);
  ASSERT_EQ(lines.size(), 1u);
  json o = json::parse(lines[0]);
  EXPECT_EQ(o["risks"]["collision"], true);
  EXPECT_EQ(o["risks"]["speed"], true);
  EXPECT_EQ(o["risks"]["direction"], false);
  EXPECT_EQ(o["risks"]["traffic_light"], false);
  EXPECT_EQ(o["context"]["complex"], false);
  EXPECT_EQ(o["context"]["rule_violation"], false);
  EXPECT_EQ(o["suggestion"]["longitudinal"], "reduce speed from 7.4 m/s to 3.5 m/s");
  EXPECT_EQ(o["suggestion"]["lateral"], "collision risk with vehicle, proceed with caution and yield");
  EXPECT_EQ(o["text"],
            "risk: collision=True speed=True direction=False pedestrian=False stop_sign=False traffic_light=False\n"
            "action: reduce speed from 7.4 m/s to 3.5 m/s; collision risk with vehicle, proceed with caution and yield");
  EXPECT_NEAR(o["q"].get<double>(), 4.0 / 6.0, 1e-12);
  EXPECT_EQ(o["detail"]["collision"]["hit"]["id"], 12);  // the id as given: a number
  EXPECT_EQ(o["detail"]["collision"]["hit"]["class"], "vehicle");
  EXPECT_EQ(o["detail"]["collision"]["ego_poses"].size(), 10u);
  EXPECT_EQ(o["detail"]["longitudinal"]["intent_rough"], "maintaining");
  EXPECT_EQ(o["detail"]["environment"]["lanes_checked"], false);
  // Risk keys in the contract's order (json sorts keys: check the raw line).
  size_t c = lines[0].find("\"collision\""), s = lines[0].find("\"speed\""), d = lines[0].find("\"direction\""),
         p = lines[0].find("\"pedestrian\""), ss = lines[0].find("\"stop_sign\""), t = lines[0].find("\"traffic_light\"");
  EXPECT_TRUE(c < s && s < d && d < p && p < ss && ss < t);
  EXPECT_EQ(lines[0].find("\"risks\""), 1u);
}

TEST(CriticAnnotateIo, TextFormatPrintsTheCritiqueAndTheDetail) {
  Status st;
  std::string out = run_stream(example().dump() + "\n" + example().dump() + "\n", &st, nullptr, AnnotateFormat::Text);
  ASSERT_TRUE(st.is_ok());
  EXPECT_EQ(out.rfind("risk: collision=True speed=True", 0), 0u);
  EXPECT_NE(out.find("\ndetail:\n  lateral:"), std::string::npos);
  EXPECT_NE(out.find("\n\nrisk: collision=True"), std::string::npos);  // records separated by a blank line
}

TEST(CriticAnnotateIo, MalformedLineNamesTheLineAndTheFieldAndKeepsEarlierOutput) {
  json short_route = example();
  short_route["rough"]["route"].erase(19);
  std::string input = example().dump() + "\n\n" + example().dump() + "\n" + short_route.dump() + "\n" +
                      example().dump() + "\n";
  Status st;
  long n = -1;
  std::string out = run_stream(input, &st, &n);
  ASSERT_FALSE(st.is_ok());
  EXPECT_EQ(st.message(), "line 4: field 'rough.route': expected 20 points, got 19");
  EXPECT_EQ(n, 2);
  EXPECT_EQ(lines_of(out).size(), 2u);
  for (const auto& l : lines_of(out)) EXPECT_NO_THROW(json::parse(l));
}

TEST(CriticAnnotateIo, EachKindOfMalformedInput) {
  struct Case {
    std::string line, message;
  };
  auto with = [](const std::function<void(json&)>& f) {
    json j = example();
    f(j);
    return j.dump();
  };
  std::vector<Case> cases = {
      {"{\"rough\": ", "line 1: not valid JSON"},
      {"[1, 2]", "line 1: field '(line)': expected a JSON object, got array"},
      {with([](json& j) { j.erase("expert"); }), "line 1: field 'expert': missing"},
      {with([](json& j) { j["expert"]["speed"].push_back({1, 2}); }), "line 1: field 'expert.speed': expected 10 points, got 11"},
      {with([](json& j) { j["rough"]["speed"][3] = {1}; }), "line 1: field 'rough.speed[3]': expected [x, y]"},
      {with([](json& j) { j["rough"]["route"][5][1] = "a"; }), "line 1: field 'rough.route[5]': expected a number, got string"},
      {with([](json& j) { j["ego"].erase("speed"); }), "line 1: field 'ego.speed': missing"},
      {with([](json& j) { j["ego"]["speed_limit"] = 0; }), "line 1: field 'ego.speed_limit': must be > 0"},
      {with([](json& j) { j["actors"][0]["class"] = "truck"; }),
       "line 1: field 'actors[0].class': unknown class \"truck\" (expected vehicle, pedestrian, bicycle or static)"},
      {with([](json& j) { j["actors"][0]["future"].erase(0); }), "line 1: field 'actors[0].future': expected 10 poses, got 9"},
      {with([](json& j) { j["actors"][0]["future"][2] = {1, 2}; }), "line 1: field 'actors[0].future[2]': expected [x, y, yaw]"},
      {with([](json& j) { j["traffic_light"] = "blue"; }), "line 1: field 'traffic_light': unknown value \"blue\""},
      {with([](json& j) { j["stop_sign"] = 1; }), "line 1: field 'stop_sign': expected true or false, got number"},
      {with([](json& j) { j["weather"]["wetness"] = -1; }), "line 1: field 'weather.wetness': must be >= 0"},
      {with([](json& j) { j["lanes"] = {{{"kind", "road"}, {"width", 3}, {"center", {{0, 0}, {1, 0}}}}}; }),
       "line 1: field 'lanes[0].kind': unknown kind \"road\""},
  };
  for (const auto& c : cases) {
    Status st;
    run_stream(c.line + "\n", &st);
    ASSERT_FALSE(st.is_ok()) << c.line;
    EXPECT_EQ(st.message().rfind(c.message, 0), 0u) << st.message();
  }
  // NaN is not JSON; an overflowing number is not finite: both are errors naming line 1.
  std::string nan_line = example().dump();
  nan_line.replace(nan_line.find("5.0"), 3, "NaN");
  Status st;
  run_stream(nan_line + "\n", &st);
  EXPECT_EQ(st.message().rfind("line 1: ", 0), 0u) << st.message();
  std::string big = example().dump();
  big.replace(big.find("5.0"), 3, "1e999");
  run_stream(big + "\n", &st);
  ASSERT_FALSE(st.is_ok());
  EXPECT_EQ(st.message().rfind("line 1: ", 0), 0u) << st.message();
}

TEST(CriticAnnotateIo, OptionalFieldsAndLanes) {
  json j = example();
  j.erase("actors");
  j.erase("weather");
  j.erase("traffic_light");
  j.erase("stop_sign");
  j["ego"].erase("length");
  j["ego"].erase("width");
  j["ego"].erase("wheelbase");
  auto p = parse_annotate_input(j);
  ASSERT_TRUE(p.is_ok()) << p.message();
  EXPECT_TRUE(p->input.actors.empty());
  EXPECT_EQ(p->input.traffic_light, LightColor::None);
  EXPECT_NEAR(p->input.ego_half_length, 2.45, 1e-12);
  // A lane map in the ego frame: the rough route swings into an opposite lane.
  json k = example();
  k["lanes"] = {{{"kind", "driving"}, {"width", 3.5}, {"center", {{-10, 0}, {50, 0}}}},
                {{"kind", "driving"}, {"width", 3.5}, {"center", {{50, 3.5}, {-10, 3.5}}}}};
  for (int i = 0; i < 20; ++i) k["rough"]["route"][i][1] = i >= 10 ? 3.5 : 0.0;
  Status st;
  std::string out = run_stream(k.dump() + "\n", &st);
  ASSERT_TRUE(st.is_ok()) << st.message();
  json o = json::parse(out);
  EXPECT_EQ(o["context"]["rule_violation"], true);
  EXPECT_EQ(o["detail"]["environment"]["rule_violation"]["zone"], "opposite_lane");
  EXPECT_EQ(o["detail"]["environment"]["rule_violation"]["point"], 11);
  // "now" given: the pedestrian rule reads it.
  json w = example();
  w["actors"][0]["class"] = "pedestrian";
  w["actors"][0]["now"] = {3.0, 4.0, 0.0};
  auto q = parse_annotate_input(w);
  ASSERT_TRUE(q.is_ok());
  Critique c = annotate(q->input);
  EXPECT_TRUE(c.risks[kPedestrian]);
  EXPECT_NEAR(c.env.nearest_pedestrian, 5.0, 1e-12);
}
