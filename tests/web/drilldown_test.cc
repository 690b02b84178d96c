// The route drill-down (keyframes, speed profile) and the ablation tables, on hand-made inputs.
#include <gtest/gtest.h>

#include "web/ablation.h"
#include "web/drilldown.h"

namespace cvla::web {
namespace {

nlohmann::json plan(double dy) {
  nlohmann::json route = nlohmann::json::array(), speed = nlohmann::json::array();
  for (int i = 1; i <= 20; ++i) route.push_back({double(i), dy});
  for (int i = 1; i <= 10; ++i) speed.push_back({0.5 * i, 0.0});
  return {{"route", route}, {"speed", speed}};
}

nlohmann::json keyframe(double t, bool event) {
  nlohmann::json k = {{"t", t},
                      {"ego", {10.0 * t, 0.0, 0.0, 2.45, 0.93}},
                      {"v", 5.0},
                      {"plan", plan(0.0)},
                      {"rough", plan(1.0)},
                      {"critique", "collision: yes <script>alert(1)</script>"},
                      {"actors", {{"car<b>", "vehicle", 10.0 * t + 8, 0.0, 0.0, 2.2, 0.9},
                                  {"p1", "pedestrian", 10.0 * t + 5, 3.0, 1.5, 0.3, 0.3}}},
                      {"light", "red"}};
  if (event) k["event"] = "collision with car<b>";
  return k;
}

nlohmann::json log_of(int n, std::vector<int> events) {
  nlohmann::json kfs = nlohmann::json::array();
  for (int i = 0; i < n; ++i)
    kfs.push_back(keyframe(i, std::find(events.begin(), events.end(), i) != events.end()));
  return {{"version", 1}, {"every_s", 1.0}, {"route", {{0.0, 0.0}, {50.0, 0.0}, {100.0, 0.0}}},
          {"speed", {{0.0, 0.0}, {0.25, 1.0}, {0.5, 2.0}}}, {"keyframes", kfs}};
}

size_t count(const std::string& s, const std::string& what) {
  size_t n = 0;
  for (size_t p = s.find(what); p != std::string::npos; p = s.find(what, p + 1)) ++n;
  return n;
}

TEST(Drilldown, DrawsPlansActorsCritiqueAndSpeedProfile) {
  std::string h = keyframe_section(log_of(3, {1}));
  EXPECT_EQ(count(h, "<svg class=\"bev\""), 3u);
  EXPECT_EQ(count(h, "class=\"plan\""), 3u);
  EXPECT_EQ(count(h, "class=\"rough\""), 3u);
  EXPECT_EQ(count(h, "class=\"actor\""), 6u);
  EXPECT_EQ(count(h, "class=\"ego\""), 3u);
  EXPECT_EQ(count(h, "class=\"light\""), 3u);
  EXPECT_NE(h.find("id=\"speed-profile\""), std::string::npos);
  EXPECT_NE(h.find("collision with car&lt;b&gt;"), std::string::npos);
  EXPECT_EQ(h.find("<script"), std::string::npos);
  EXPECT_EQ(h.find("<b>"), std::string::npos);
  EXPECT_NE(h.find("&lt;script&gt;alert(1)&lt;/script&gt;"), std::string::npos);
}

TEST(Drilldown, AtMostTwelvePanelsAndEveryEventKept) {
  std::string h = keyframe_section(log_of(100, {37, 38, 91}));
  EXPECT_EQ(count(h, "<svg class=\"bev\""), size_t(kMaxPanels));
  EXPECT_EQ(count(h, "<span class=\"bad\">collision with"), 3u);
  EXPECT_NE(h.find("12 of 100 keyframes"), std::string::npos);
  EXPECT_NE(h.find("t = 0.0 s"), std::string::npos) << "the first keyframe";
  EXPECT_NE(h.find("t = 99.0 s"), std::string::npos) << "the last keyframe";
}

TEST(Drilldown, MalformedOrMissingLogsGiveANoteNotACrash) {
  for (const auto& j : {nlohmann::json(), nlohmann::json::array({1, 2}), nlohmann::json({{"version", 2}}),
                        nlohmann::json({{"version", 1}, {"keyframes", "x"}}),
                        nlohmann::json({{"version", 1},
                                        {"keyframes", nlohmann::json::array({nlohmann::json({{"ego", {1, 2}}}), 5, "z"})}})}) {
    std::string h = keyframe_section(j);
    EXPECT_NE(h.find("No keyframes recorded"), std::string::npos) << j.dump();
  }
  // Malformed actors and plans inside a usable keyframe are skipped.
  nlohmann::json l = log_of(1, {});
  l["keyframes"][0]["actors"] = {{"a", "vehicle", "x", 0, 0, 1, 1}, 7, {"b"}};
  l["keyframes"][0]["plan"] = "nope";
  std::string h = keyframe_section(l);
  EXPECT_EQ(count(h, "class=\"actor\""), 0u);
  EXPECT_EQ(count(h, "class=\"plan\""), 0u);
  EXPECT_EQ(count(h, "class=\"rough\""), 1u);
}

RunInfo run(const std::string& variant, nlohmann::json settings, int64_t id) {
  RunInfo r;
  r.id = id;
  r.variant = variant;
  r.variant_config = {{"agent", "criticvla"}, {"settings", settings}};
  return r;
}

VariantSummary summary(const std::string& variant, double ds, double sr) {
  VariantSummary v;
  v.variant = variant;
  v.runs = {1, 2};
  SeedStat a;
  a.n = 2;
  a.mean = ds;
  a.std = 1.0;
  SeedStat b = a;
  b.mean = sr;
  b.std = 0.1;
  v.figures = {{"driving_score", a}, {"success_rate", b}};
  return v;
}

TEST(Ablation, AxesAreTheSettingsThatDiffer) {
  std::vector<RunInfo> runs = {run("steps=1", {{"agent.steps", "1"}, {"agent.mode", "critic"}}, 1),
                               run("steps=2", {{"agent.steps", "2"}, {"agent.mode", "critic"}}, 2)};
  EXPECT_EQ(sweep_axes(runs), std::vector<std::string>{"agent.steps"});
  runs.push_back(run("stage1", {{"agent.mode", "stage1"}}, 3));
  EXPECT_EQ(sweep_axes(runs), (std::vector<std::string>{"agent.mode", "agent.steps"}));
  EXPECT_TRUE(sweep_axes({runs[0]}).empty());
  // A content pin changes with the checkpoint setting that chose the file: not an axis itself.
  std::vector<RunInfo> epochs = {run("e5", {{"agent.checkpoint_epoch", "5"}, {"agent.model_digest", "fnv1a64:a"}}, 4),
                                 run("e9", {{"agent.checkpoint_epoch", "9"}, {"agent.model_digest", "fnv1a64:b"}}, 5)};
  EXPECT_EQ(sweep_axes(epochs), std::vector<std::string>{"agent.checkpoint_epoch"});
  EXPECT_EQ(ablation_tables({runs[0]}, {summary("steps=1", 80, 0.5)}, nullptr), "");
}

TEST(Ablation, TableOrderedNumericallyWithPaperRows) {
  std::vector<RunInfo> runs = {run("s10", {{"agent.steps", "10"}}, 1), run("s2", {{"agent.steps", "2"}}, 2),
                               run("s0", {{"agent.steps", "0"}}, 3)};
  std::vector<VariantSummary> vs = {summary("s10", 70, 0.4), summary("s2", 80, 0.6), summary("s0", 60, 0.2)};
  nlohmann::json paper = {{"table4_refinement_steps_core44",
                           {{"columns", {"steps", "DS", "SR"}}, {"rows", {{0, 82.58, 61.36}, {1, 88.24, 72.73}}}}}};
  std::string h = ablation_tables(runs, vs, &paper);
  EXPECT_NE(h.find("data-axis=\"agent.steps\""), std::string::npos);
  size_t p0 = h.find("<td>s0</td>"), p2 = h.find("<td>s2</td>"), p10 = h.find("<td>s10</td>");
  ASSERT_NE(p0, std::string::npos);
  EXPECT_LT(p0, p2);
  EXPECT_LT(p2, p10) << "numeric order: 0, 2, 10";
  EXPECT_NE(h.find("80.00 ± 1.00"), std::string::npos);
  EXPECT_NE(h.find("60.00 ± 10.00"), std::string::npos) << "SR in %";
  EXPECT_NE(h.find("88.24"), std::string::npos);
  EXPECT_EQ(count(h, "CARLA (paper)"), 2u);
  // An axis the paper does not ablate gets no reference rows.
  std::vector<RunInfo> other = {run("a", {{"agent.speed", "6"}}, 1), run("b", {{"agent.speed", "8"}}, 2)};
  EXPECT_EQ(ablation_tables(other, {summary("a", 1, 0), summary("b", 2, 0)}, &paper).find("CARLA (paper)"),
            std::string::npos);
}

TEST(Ablation, HostileValuesAreEscaped) {
  std::vector<RunInfo> runs = {run("<script>x</script>", {{"agent.k", "<b>"}}, 1), run("ok", {{"agent.k", "1"}}, 2)};
  std::string h = ablation_tables(runs, {summary("<script>x</script>", 1, 0), summary("ok", 2, 0)}, nullptr);
  EXPECT_EQ(h.find("<script"), std::string::npos);
  EXPECT_EQ(h.find("<b>"), std::string::npos);
  EXPECT_NE(h.find("&lt;script&gt;"), std::string::npos);
}

}  // namespace
}  // namespace cvla::web
