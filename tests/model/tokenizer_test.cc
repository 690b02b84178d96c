// The critique tokenizer and grammar, the model config and the engine settings (no libtorch).
#include <gtest/gtest.h>

#include "engine/model/config.h"
#include "engine/model/tokenizer.h"

namespace cvla::model {
namespace {

const char* kExample =
    "risk: collision=True speed=False direction=False pedestrian=False stop_sign=False traffic_light=False\n"
    "action: reduce speed from 7.4 m/s to 3.5 m/s; collision risk with vehicle, proceed with caution and yield";

std::string make_text(int risk_bits, int longitudinal, double v1, double v2, int lateral, int cls, int side) {
  std::string s = "risk:";
  for (int i = 0; i < 6; ++i) s += std::string(" ") + kRiskNames[i] + "=" + ((risk_bits >> i) & 1 ? "True" : "False");
  auto num = [](double v) {
    char b[16];
    std::snprintf(b, sizeof b, "%.1f", v);
    return std::string(b);
  };
  s += "\naction:";
  if (longitudinal == 0) s += " reduce speed from " + num(v1) + " m/s to " + num(v2) + " m/s";
  if (longitudinal == 1) s += " increase speed from " + num(v1) + " m/s to " + num(v2) + " m/s";
  if (longitudinal == 2) s += " maintain speed at " + num(v1) + " m/s";
  s += ";";
  if (lateral == 0) s += std::string(" collision risk with ") + kCollisionClasses[cls] + ", proceed with caution and yield";
  if (lateral == 1) s += std::string(" adjust direction to the ") + (side ? "right" : "left");
  if (lateral == 2) s += " maintain direction";
  return s;
}

TEST(Tokenizer, SpecialTokensAndVocabulary) {
  const auto& t = Tokenizer::get();
  EXPECT_EQ(t.piece(Tokenizer::kPad), "<pad>");
  EXPECT_EQ(t.piece(Tokenizer::kBos), "<bos>");
  EXPECT_EQ(t.piece(Tokenizer::kEos), "<eos>");
  EXPECT_EQ(t.size(), 43);
  for (const char* p : {"True", "False", " m/s", ".", "0", "9", " stop_sign=", "left", "static"}) EXPECT_GE(t.id(p), 0) << p;
  EXPECT_EQ(t.id("nope"), -1);
  EXPECT_EQ(t.version().rfind("critique-v1:", 0), 0u);
  // Special tokens never come out of text and never go into it.
  EXPECT_EQ(t.decode({Tokenizer::kBos, t.id("True"), Tokenizer::kEos, Tokenizer::kPad}), "True");
  EXPECT_FALSE(t.encode("<bos>"));
}

TEST(Tokenizer, ExampleRoundTripAndTokenCount) {
  const auto& t = Tokenizer::get();
  auto ids = t.encode(kExample);
  ASSERT_TRUE(ids) << ids.message();
  EXPECT_EQ(t.decode(*ids), kExample);
  // risk: + 6 x (name, value) + \n + action: + phrase + 3 digits + m/s + to + 3 digits + m/s + ; +
  // collision phrase + class + proceed phrase
  EXPECT_EQ(ids->size(), 13u + 2 + 1 + 3 + 1 + 1 + 3 + 1 + 1 + 3);
  EXPECT_EQ(t.piece((*ids)[16]), "7");
  EXPECT_EQ(t.piece((*ids)[17]), ".");
  EXPECT_TRUE(well_formed(kExample));
}

TEST(Tokenizer, EveryTemplateVariantRoundTripsAndIsWellFormed) {
  const auto& t = Tokenizer::get();
  int n = 0;
  for (int bits = 0; bits < 64; bits += 7)
    for (int lon = 0; lon < 3; ++lon)
      for (double v : {0.0, 0.4, 3.5, 9.9, 10.0, 13.9, 42.7})
        for (int lat = 0; lat < 3; ++lat)
          for (int c = 0; c < 4; ++c) {
            std::string s = make_text(bits, lon, v, 2.0 + v / 3, lat, c, c % 2);
            auto ids = t.encode(s);
            ASSERT_TRUE(ids) << s;
            EXPECT_EQ(t.decode(*ids), s);
            EXPECT_TRUE(well_formed(s)) << s;
            ++n;
          }
  EXPECT_GT(n, 2000);
}

TEST(Tokenizer, UnknownTextIsAClearError) {
  auto r = Tokenizer::get().encode("risk: collision=Maybe");
  ASSERT_FALSE(r);
  EXPECT_NE(r.message().find("offset 16"), std::string::npos) << r.message();
  EXPECT_NE(r.message().find("Maybe"), std::string::npos) << r.message();
}

TEST(Grammar, RejectsMalformedCritiques) {
  EXPECT_FALSE(well_formed(""));
  EXPECT_FALSE(well_formed("risk: collision=True"));                               // truncated
  std::string s = kExample;
  EXPECT_FALSE(well_formed(s.substr(0, s.find('\n'))));                             // no action line
  EXPECT_TRUE(well_formed(make_text(0, 2, 123.4, 0, 2, 0, 0)));                     // 3 integer digits
  EXPECT_FALSE(well_formed(make_text(0, 2, 1234.5, 0, 2, 0, 0)));                   // 4 integer digits
  std::string two_decimals = make_text(0, 2, 7.4, 0, 2, 0, 0);
  two_decimals.insert(two_decimals.find(" m/s"), "5");
  EXPECT_FALSE(well_formed(two_decimals));                                          // 7.45
  std::string leading = make_text(0, 2, 7.4, 0, 2, 0, 0);
  leading.insert(leading.find("7.4"), "0");
  EXPECT_FALSE(well_formed(leading));                                               // 07.4
  EXPECT_FALSE(well_formed(make_text(0, 2, 7.4, 0, 2, 0, 0) + "; maintain direction"));  // trailing junk
  std::string swapped = make_text(0, 2, 7.4, 0, 2, 0, 0);
  swapped.replace(swapped.find(" speed="), 7, " direction=");
  EXPECT_FALSE(well_formed(swapped));                                               // risks out of order
  std::string no_to = make_text(1, 0, 7.4, 3.5, 2, 0, 0);
  no_to.replace(no_to.find(" to "), 4, " m/s");
  EXPECT_FALSE(well_formed(no_to));
}

TEST(Grammar, ForcedTokensAndDecisions) {
  const auto& t = Tokenizer::get();
  auto ids = t.encode(kExample);
  ASSERT_TRUE(ids);
  CritiqueGrammar g;
  ASSERT_TRUE(g.advance(Tokenizer::kBos));
  int decisions = 0, forced = 0;
  for (int id : *ids) {
    auto n = g.next();
    ASSERT_FALSE(n.done);
    if (n.forced >= 0) {
      EXPECT_EQ(n.forced, id);
      ++forced;
    } else {
      EXPECT_NE(std::find(n.allowed.begin(), n.allowed.end(), id), n.allowed.end());
      ++decisions;
    }
    ASSERT_TRUE(g.advance(id)) << t.piece(id);
  }
  EXPECT_EQ(g.next().forced, Tokenizer::kEos);
  ASSERT_TRUE(g.advance(Tokenizer::kEos));
  EXPECT_TRUE(g.done());
  // 6 risks, the longitudinal phrase, digits 7 . 4 and 3 . 5 (the "." after one digit is a choice,
  // the tenths digit too), the lateral phrase, the class.
  EXPECT_EQ(decisions, 6 + 1 + 3 + 3 + 1 + 1);
  EXPECT_EQ(forced, static_cast<int>(ids->size()) - decisions);
  auto bad = g.advance(t.id("True"));
  EXPECT_FALSE(bad);
}

TEST(Grammar, LeadingZeroForcesThePoint) {
  const auto& t = Tokenizer::get();
  auto ids = t.encode(make_text(0, 2, 0.4, 0, 2, 0, 0));
  ASSERT_TRUE(ids);
  CritiqueGrammar g;
  ASSERT_TRUE(g.advance(Tokenizer::kBos));
  for (int id : *ids) {
    if (t.piece(id) == ".") {
      EXPECT_EQ(g.next().forced, id);
    }
    ASSERT_TRUE(g.advance(id));
  }
}

TEST(ModelConfig, JsonRoundTripSetAndDiff) {
  ModelConfig c;
  ASSERT_TRUE(c.finalize());
  EXPECT_EQ(c.vis_h(), 4);
  EXPECT_EQ(c.vis_w(), 8);
  auto back = ModelConfig::from_json(c.to_json());
  ASSERT_TRUE(back) << back.message();
  EXPECT_EQ(back->diff(c), "");
  EXPECT_EQ(back->to_json(), c.to_json());
  ModelConfig d = c;
  ASSERT_TRUE(d.set("d_model", "96"));
  EXPECT_EQ(d.diff(c), "d_model 96 vs 64");
  ASSERT_TRUE(d.set("conv_channels", "16,32"));
  ASSERT_TRUE(d.set("lora_alpha", "32"));
  EXPECT_EQ(d.d_model, 96);
  EXPECT_EQ(d.conv_channels, (std::vector<int>{16, 32}));
  EXPECT_DOUBLE_EQ(d.lora_alpha, 32.0);
  EXPECT_EQ(d.diff(c), "conv_channels [16,32] vs [24,48]");
  EXPECT_FALSE(d.set("d_modle", "3"));
  EXPECT_FALSE(d.set("d_model", "3x"));
  auto j = c.to_json();
  j["extra"] = 1;
  EXPECT_NE(ModelConfig::from_json(j).message().find("unknown key 'extra'"), std::string::npos);
  j = c.to_json();
  j.erase("n_heads");
  EXPECT_NE(ModelConfig::from_json(j).message().find("missing key 'n_heads'"), std::string::npos);
}

TEST(ModelConfig, RefineReadsIsOptionalInTheJsonAndChecked) {
  ModelConfig c;
  ASSERT_TRUE(c.finalize());
  EXPECT_EQ(c.refine_reads, "all");
  EXPECT_FALSE(c.to_json().contains("refine_reads"));  // the paper's layout: older builds read it
  ModelConfig d = c;
  ASSERT_TRUE(d.set("refine_reads", "decisions"));
  EXPECT_EQ(d.to_json()["refine_reads"], "decisions");
  auto back = ModelConfig::from_json(d.to_json());
  ASSERT_TRUE(back) << back.message();
  EXPECT_EQ(back->refine_reads, "decisions");
  EXPECT_EQ(d.diff(c), "refine_reads decisions vs all");
  EXPECT_EQ(c.diff(d), "refine_reads all vs decisions");
  ASSERT_TRUE(d.set("refine_reads", "numbers"));  // set() takes any string; finalize() checks it
  EXPECT_NE(d.finalize().message().find("refine_reads must be all or decisions, not 'numbers'"), std::string::npos);
}

TEST(ModelConfig, VisionLoraRankIsOptionalInTheJsonAndCountsTheCriticsOwnVisionPass) {
  ModelConfig c;
  ASSERT_TRUE(c.finalize());
  EXPECT_EQ(c.vision_lora_rank, 0);
  EXPECT_FALSE(c.to_json().contains("vision_lora_rank"));  // older builds read the layout
  ModelConfig d = c;
  ASSERT_TRUE(d.set("vision_lora_rank", "4"));
  EXPECT_EQ(d.to_json()["vision_lora_rank"], 4);
  auto back = ModelConfig::from_json(d.to_json());
  ASSERT_TRUE(back) << back.message();
  EXPECT_EQ(back->vision_lora_rank, 4);
  EXPECT_EQ(d.diff(c), "vision_lora_rank 4 vs 0");
  // The critic's own view costs one more vision pass, in both critic figures; Stage-1's is unchanged.
  const auto f0 = estimate_flops(c, 30), f4 = estimate_flops(d, 30);
  EXPECT_EQ(f0.critic_vision, 0.0);
  EXPECT_EQ(f4.critic_vision, f4.vision);
  EXPECT_DOUBLE_EQ(f4.critic - f0.critic, f0.vision);
  EXPECT_DOUBLE_EQ(f4.implicit_critic - f0.implicit_critic, f0.vision);
  EXPECT_EQ(f4.stage1, f0.stage1);
  ASSERT_TRUE(d.set("vision_lora_rank", "-1"));
  EXPECT_NE(d.finalize().message().find("vision_lora_rank must be >= 0"), std::string::npos);
  // speed_history: the same layout rules; its adaptor's one row (4 -> h -> h -> d) in both critic figures.
  ModelConfig h = c;
  ASSERT_TRUE(h.set("speed_history", "2"));
  EXPECT_EQ(h.to_json()["speed_history"], 2);
  auto hb = ModelConfig::from_json(h.to_json());
  ASSERT_TRUE(hb) << hb.message();
  EXPECT_EQ(hb->speed_history, 2);
  EXPECT_EQ(h.diff(c), "speed_history 2 vs 0");
  const auto fh = estimate_flops(h, 30);
  const double sh = c.state_hidden, dm = c.d_model;
  EXPECT_DOUBLE_EQ(fh.critic - f0.critic, 2.0 * (4 * sh + sh * sh + sh * dm));
  EXPECT_DOUBLE_EQ(fh.implicit_critic - f0.implicit_critic, 2.0 * (4 * sh + sh * sh + sh * dm));
  EXPECT_EQ(fh.stage1, f0.stage1);
}

TEST(ModelConfig, FinalizeRejectsBadCombinations) {
  ModelConfig c;
  c.route_queries = 3;
  EXPECT_NE(c.finalize().message().find("route_queries"), std::string::npos);
  c = ModelConfig{};
  c.n_heads = 5;
  EXPECT_FALSE(c.finalize());
  c = ModelConfig{};
  c.conv_strides = {4, 2};
  EXPECT_FALSE(c.finalize());
  c = ModelConfig{};
  c.tokenizer = "critique-v0:0";
  EXPECT_NE(c.finalize().message().find("tokenizer"), std::string::npos);
}

TEST(ModelConfig, FlopsEstimateIsPositiveAndGrowsWithText) {
  ModelConfig c;
  ASSERT_TRUE(c.finalize());
  auto f = estimate_flops(c, 20), g = estimate_flops(c, 40);
  EXPECT_GT(f.vision, 1e6);
  EXPECT_GT(f.stage1, f.vision);
  EXPECT_GT(f.critic, f.implicit_critic);
  EXPECT_GT(g.critic, f.critic);
}

TEST(EngineSettings, FromMap) {
  auto s = EngineSettings::from_map({{"mode", "implicit"}, {"steps", "3"}, {"noise", "0.5"},
                                     {"noise_seed", "9"}, {"decode", "free"}, {"kv_cache", "false"},
                                     {"other", "left alone"}});
  ASSERT_TRUE(s) << s.message();
  EXPECT_EQ(s->mode, CriticMode::Implicit);
  EXPECT_EQ(s->refine_steps, 3);
  EXPECT_DOUBLE_EQ(s->noise_sigma, 0.5);
  EXPECT_EQ(s->noise_seed, 9u);
  EXPECT_FALSE(s->constrained);
  EXPECT_FALSE(s->kv_cache);
  EXPECT_EQ(EngineSettings::from_map({{"mode", "stage1"}})->mode, CriticMode::None);
  // steps=0: Stage-1 alone, whatever the mode says.
  EXPECT_EQ(EngineSettings::from_map({{"steps", "0"}})->mode, CriticMode::None);
  EXPECT_EQ(EngineSettings::from_map({{"mode", "critic"}, {"steps", "0"}})->mode, CriticMode::None);
  EXPECT_EQ(EngineSettings::from_map({{"steps", "1"}})->mode, CriticMode::Language);
  EXPECT_FALSE(EngineSettings::from_map({{"steps", "17"}}));
  auto bad = EngineSettings::from_map({{"steps", "-1"}});
  ASSERT_FALSE(bad);
  EXPECT_NE(bad.message().find("steps=-1"), std::string::npos);
  EXPECT_FALSE(EngineSettings::from_map({{"mode", "judge"}}));
  EXPECT_FALSE(EngineSettings::from_map({{"noise", "-1"}}));
  EXPECT_FALSE(EngineSettings::from_map({{"noise", "abc"}}));
  EXPECT_FALSE(EngineSettings{}.gate_on_risk);
  EXPECT_TRUE(EngineSettings::from_map({{"gate", "risk"}})->gate_on_risk);
  EXPECT_FALSE(EngineSettings::from_map({{"gate", "off"}})->gate_on_risk);
  auto bad_gate = EngineSettings::from_map({{"gate", "sometimes"}});
  ASSERT_FALSE(bad_gate);
  EXPECT_NE(bad_gate.message().find("gate=sometimes"), std::string::npos);
  EXPECT_EQ(EngineSettings{}.speed_merge, SpeedMerge::Refined);
  EXPECT_EQ(EngineSettings::from_map({{"speed_merge", "slower"}})->speed_merge, SpeedMerge::Slower);
  EXPECT_EQ(EngineSettings::from_map({{"speed_merge", "input"}})->speed_merge, SpeedMerge::Input);
  EXPECT_EQ(EngineSettings::from_map({{"speed_merge", "refined"}})->speed_merge, SpeedMerge::Refined);
  auto bad_merge = EngineSettings::from_map({{"speed_merge", "faster"}});
  ASSERT_FALSE(bad_merge);
  EXPECT_NE(bad_merge.message().find("speed_merge=faster: expected refined, slower or input"), std::string::npos);
  EXPECT_EQ(EngineSettings{}.route_merge, RouteMerge::Refined);
  EXPECT_EQ(EngineSettings::from_map({{"route_merge", "flagged"}})->route_merge, RouteMerge::Flagged);
  EXPECT_EQ(EngineSettings::from_map({{"route_merge", "input"}})->route_merge, RouteMerge::Input);
  EXPECT_EQ(EngineSettings::from_map({{"route_merge", "refined"}})->route_merge, RouteMerge::Refined);
  auto bad_route = EngineSettings::from_map({{"route_merge", "sideways"}});
  ASSERT_FALSE(bad_route);
  EXPECT_NE(bad_route.message().find("route_merge=sideways: expected refined, flagged or input"), std::string::npos);
  EXPECT_EQ(EngineSettings{}.polish, PolishMode::Off);  // the paper has none
  EXPECT_EQ(EngineSettings::from_map({{"polish", "off"}})->polish, PolishMode::Off);
  EXPECT_EQ(EngineSettings::from_map({{"polish", "on"}})->polish, PolishMode::On);
  EXPECT_EQ(EngineSettings::from_map({{"polish", "route"}})->polish, PolishMode::Route);
  EXPECT_EQ(EngineSettings::from_map({{"polish", "speed"}})->polish, PolishMode::Speed);
  auto bad_polish = EngineSettings::from_map({{"polish", "maybe"}});
  ASSERT_FALSE(bad_polish);
  EXPECT_EQ(bad_polish.message(), "setting polish=maybe: expected on, off, route or speed");
  // An implicit critic writes no critique to read the direction risk from.
  EngineSettings implicit_flagged;
  implicit_flagged.mode = CriticMode::Implicit;
  implicit_flagged.route_merge = RouteMerge::Flagged;
  Status refused = implicit_flagged.check_for(ModelConfig{});
  ASSERT_FALSE(refused);
  EXPECT_NE(refused.message().find("route_merge=flagged"), std::string::npos);
  implicit_flagged.mode = CriticMode::Language;
  EXPECT_TRUE(implicit_flagged.check_for(ModelConfig{}));
  implicit_flagged.mode = CriticMode::Implicit;  // keeping the input's route needs no critique
  implicit_flagged.route_merge = RouteMerge::Input;
  EXPECT_TRUE(implicit_flagged.check_for(ModelConfig{}));
}

}  // namespace
}  // namespace cvla::model
