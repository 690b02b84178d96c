// Suite files: the committed b2d220 / core44 / train files load, match the benchmark's layout and
// the generator, train never repeats an evaluation route, and bad input is refused with the file,
// line and reason.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <set>

#include "scenarios/b2d_routes.h"
#include "scenarios/catalog.h"
#include "scenarios/suite.h"
#include "scenarios/suite_file.h"
#include "scenarios/weather.h"

using namespace cvla;

namespace {

const SuiteFile& suite(const std::string& name) {
  auto s = cached_suite(name);
  EXPECT_TRUE(s.is_ok()) << s.message();
  static SuiteFile empty;
  return s.is_ok() ? **s : empty;
}

std::string read(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

const char* kHead = "format = \"criticvla-suite\"\nversion = 1\nsuite = \"t\"\n";

}  // namespace

TEST(SuiteFile, B2d220HasTheOriginalTypeOfEveryIndex) {
  const SuiteFile& s = suite("b2d220");
  ASSERT_EQ(s.routes.size(), 220u);
  std::map<std::string, int> per_type;
  for (int i = 0; i < 220; ++i) {
    EXPECT_EQ(s.routes[i].index, i);
    EXPECT_EQ(s.routes[i].type, b2d220_route(i).type) << i;
    EXPECT_EQ(s.routes[i].weather, b2d220_route(i).weather) << i;
    EXPECT_EQ(s.routes[i].variant, per_type[s.routes[i].type]++) << i;
  }
  EXPECT_EQ(per_type.size(), 44u);
  for (const auto& [t, n] : per_type) EXPECT_EQ(n, 5) << t;
  EXPECT_EQ(b2d220_types().size(), 44u);
  for (const auto& t : b2d220_types()) EXPECT_EQ(b2d220_indices_of(t).size(), 5u) << t;
}

TEST(SuiteFile, WeatherMixIsTheOriginalOne) {
  const SuiteFile& s = suite("b2d220");
  int night = 0, rain = 0, fog = 0;
  for (const auto& r : s.routes) {
    auto w = weather_preset(r.weather);
    ASSERT_TRUE(w.is_ok());
    night += w->night();
    rain += w->precipitation > 0;
    fog += w->fog_density >= 50;
  }
  EXPECT_EQ(night, 53);  // spec section 6
  EXPECT_EQ(rain, 107);
  EXPECT_EQ(fog, 69);
  EXPECT_EQ(weather_presets().size(), 23u);
  // Train draws with the same mix: roughly a quarter at night, about half with rain.
  const SuiteFile& t = suite("train");
  int tn = 0, tr = 0;
  for (const auto& r : t.routes) {
    auto w = weather_preset(r.weather);
    ASSERT_TRUE(w.is_ok());
    tn += w->night();
    tr += w->precipitation > 0;
  }
  double n = static_cast<double>(t.routes.size());
  EXPECT_NEAR(tn / n, 53.0 / 220, 0.06);
  EXPECT_NEAR(tr / n, 107.0 / 220, 0.07);
}

TEST(SuiteFile, Core44IsThePapersSelection) {
  const SuiteFile& c = suite("core44");
  ASSERT_EQ(c.routes.size(), 44u);
  const std::vector<int> paper = {174, 33, 200, 4,   160, 80,  57,  146, 201, 158, 180, 2,   96,  131, 137,
                                  142, 81, 135, 22,  216, 10,  84,  44,  47,  177, 169, 151, 157, 183, 205,
                                  117, 219, 107, 199, 39, 206, 29,  60,  181, 98,  75,  110, 88,  66};
  std::set<int> want(paper.begin(), paper.end()), got;
  std::set<std::string> types;
  const SuiteFile& b = suite("b2d220");
  for (const auto& r : c.routes) {
    got.insert(r.base_index);
    types.insert(r.type);
    ASSERT_GE(r.base_index, 0);
    EXPECT_EQ(r.type, b.routes[r.base_index].type);
    EXPECT_TRUE(same_scenario(r, b.routes[r.base_index]));
  }
  EXPECT_EQ(got, want);
  EXPECT_EQ(types.size(), 44u);  // one route per type
}

TEST(SuiteFile, TrainNeverEqualsAnEvaluationRoute) {
  const SuiteFile& t = suite("train");
  const SuiteFile& b = suite("b2d220");
  std::map<std::string, int> per_type;
  std::set<uint64_t> eval_seeds;
  for (const auto& e : b.routes) eval_seeds.insert(e.seed);
  for (const auto& r : t.routes) {
    ++per_type[r.type];
    EXPECT_FALSE(eval_seeds.count(r.seed)) << r.index;
    if (!find_scenario_type(r.type) || (r.num.empty() && r.str.empty())) continue;  // no builder yet
    for (const auto& e : b.routes) EXPECT_FALSE(same_scenario(r, e)) << "train " << r.index << " = b2d220 " << e.index;
  }
  EXPECT_EQ(per_type.size(), 44u);
  for (const auto& [type, n] : per_type) EXPECT_GE(n, 20) << type;
}

TEST(SuiteFile, CommittedFilesAreTheGeneratorsOutput) {
  for (const std::string name : {"b2d220", "core44", "train"}) {
    auto g = generate_suite(name);
    ASSERT_TRUE(g.is_ok()) << g.message();
    EXPECT_EQ(suite_file_text(*g), read(suite_file_path(name)))
        << name << ": regenerate with `criticvla scenarios generate --suite " << name << " --out "
        << suite_file_path(name) << "`";
    // Deterministic: the same draw twice.
    EXPECT_EQ(suite_file_text(*g), suite_file_text(*generate_suite(name)));
  }
}

TEST(SuiteFile, EveryParameterOfEveryRegisteredTypeIsInRange) {
  for (const std::string name : {"b2d220", "train"}) {
    for (const auto& r : suite(name).routes) {
      const ScenarioType* t = find_scenario_type(r.type);
      if (!t) continue;
      ScenarioParams p;
      p.num = r.num;
      p.str = r.str;
      EXPECT_TRUE(check_params(*t, p).is_ok()) << name << " " << r.index;
    }
  }
}

TEST(SuiteFile, UnknownTypeIsRefusedWithFileLineAndReason) {
  std::string text = std::string(kHead) +
                     "\n[[route]]\nindex = 0\ntype = \"Accident\"\nvariant = 0\nseed = 1\nweather = 0\n"
                     "\n[[route]]\nindex = 1\ntype = \"Acident\"\nvariant = 0\nseed = 2\nweather = 0\n";
  auto r = parse_suite_text(text, "bad.toml");
  ASSERT_FALSE(r.is_ok());
  EXPECT_EQ(r.message(), "bad.toml:14: route 1: unknown scenario type 'Acident'");
}

TEST(SuiteFile, OutOfRangeParameterIsRefusedWithFileLineAndReason) {
  std::string text = std::string(kHead) +
                     "\n[[route]]\nindex = 0\ntype = \"Accident\"\nvariant = 0\nseed = 1\nweather = 0\n"
                     "params = { distance = 99, speed = 55 }\n";
  auto r = parse_suite_text(text, "bad.toml");
  ASSERT_FALSE(r.is_ok());
  EXPECT_NE(r.message().find("bad.toml:11:"), std::string::npos) << r.message();
  EXPECT_NE(r.message().find("'distance' = 99 outside [40, 44]"), std::string::npos) << r.message();

  text = std::string(kHead) +
         "\n[[route]]\nindex = 0\ntype = \"Accident\"\nvariant = 0\nseed = 1\nweather = 0\n"
         "params = { direction = \"left\" }\n";
  r = parse_suite_text(text, "bad.toml");
  ASSERT_FALSE(r.is_ok());
  EXPECT_NE(r.message().find("bad.toml:11:"), std::string::npos) << r.message();
  EXPECT_NE(r.message().find("'direction' = 'left' is not one of its choices"), std::string::npos) << r.message();

  text = std::string(kHead) +
         "\n[[route]]\nindex = 0\ntype = \"Accident\"\nvariant = 0\nseed = 1\nweather = 0\n"
         "params = { colour = 3 }\n";
  r = parse_suite_text(text, "bad.toml");
  ASSERT_FALSE(r.is_ok());
  EXPECT_NE(r.message().find("unknown numeric parameter 'colour'"), std::string::npos) << r.message();
}

TEST(SuiteFile, OtherBadInputIsRefusedWithALine) {
  struct Case {
    std::string text, want;
  };
  const std::string route = "\n[[route]]\nindex = 0\ntype = \"Accident\"\nvariant = 0\nseed = 1\n";
  const std::vector<Case> cases = {
      {std::string(kHead) + route + "weather = 4\n", "bad.toml:10: route 0: unknown weather preset 4"},
      {std::string(kHead) + route, "bad.toml:5: route 0: lacks 'weather'"},
      {std::string(kHead) + route + "weather = 0\ncolour = 1\n", "bad.toml:11: route 0: unknown field 'colour'"},
      {"format = \"criticvla-suite\"\nversion = 2\nsuite = \"t\"\n", "bad.toml:2: suite format version 2 is not supported"},
      {"format = \"other\"\n", "bad.toml:1: not a suite file"},
      {std::string(kHead) + "\n[[route]]\nindex = 3\n", "bad.toml:6: route index 3 out of order (expected 0)"},
      {std::string(kHead) + "x = [1,\n", "bad.toml:4:"},
  };
  for (const auto& c : cases) {
    auto r = parse_suite_text(c.text, "bad.toml");
    ASSERT_FALSE(r.is_ok()) << c.want;
    EXPECT_EQ(r.message().rfind(c.want, 0), 0u) << r.message() << " / want " << c.want;
  }
}

TEST(SuiteFile, ReadFromTheDataFolderWhereverTheBinaryRuns) {
  auto cwd = std::filesystem::current_path();
  std::filesystem::current_path(std::filesystem::temp_directory_path());
  auto s = load_suite_file(suite_file_path("core44"));
  std::filesystem::current_path(cwd);
  ASSERT_TRUE(s.is_ok()) << s.message();
  EXPECT_EQ(s->routes.size(), 44u);
  EXPECT_EQ(std::filesystem::path(suite_data_dir()).filename(), "data");
}

TEST(SuiteFile, SuitesAreListedAndRoutesOfMyFamiliesBuild) {
  std::map<std::string, int> sizes;
  for (const auto& s : list_suites()) sizes[s.name] = s.size;
  EXPECT_EQ(sizes["b2d220"], 220);
  EXPECT_EQ(sizes["core44"], 44);
  EXPECT_GE(sizes["train"], 880);
  auto r = make_route("b2d220", 32, 0);
  ASSERT_TRUE(r.is_ok()) << r.message();
  EXPECT_EQ(r->meta.scenario_type, "Accident");
  EXPECT_EQ(r->meta.scenario_name, "Accident_0");
  EXPECT_EQ(r->meta.weather_id, "6");
  EXPECT_EQ(r->setup.weather.preset, 6);
  EXPECT_TRUE(static_cast<bool>(r->make_hooks));
  auto bad = make_route("b2d220", 220, 0);
  EXPECT_FALSE(bad.is_ok());
  EXPECT_NE(bad.message().find("0..219"), std::string::npos);
}
