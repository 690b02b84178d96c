// `criticvla annotate` as scripts call it: JSON lines through stdin or --in/--out, and a
// malformed line (one-line error naming the line and the field, exit 2, earlier lines written).
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include "tests/cli_run.h"

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

using cvla::testing::CliRun;

std::string temp_path(const std::string& name) {
  static int n = 0;
  return (fs::temp_directory_path() /
          ("cvla-annotate-" + std::to_string(getpid()) + "-" + std::to_string(n++) + "-" + name))
      .string();
}

void write_file(const std::string& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
}

std::string read_file(const std::string& path) {
  std::ifstream f(path);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

CliRun run(const std::string& args, const std::string& stdin_text = "") {
  return cvla::testing::run_cli(args, stdin_text);
}

json points(int n, double step) {
  json a = json::array();
  for (int i = 1; i <= n; ++i) a.push_back({step * i, 0.0});
  return a;
}

std::string line(double rough_speed, int route_points = 20) {
  json future = json::array();
  for (int k = 0; k < 10; ++k) future.push_back({16.0, 0.4, 0.0});
  json j = {{"rough", {{"route", points(route_points, 1.0)}, {"speed", points(10, rough_speed * 0.25)}}},
            {"expert", {{"route", points(20, 1.0)}, {"speed", points(10, 3.5 * 0.25)}}},
            {"ego", {{"speed", 5.0}, {"length", 4.9}, {"width", 2.1}, {"wheelbase", 2.9}, {"speed_limit", 13.9}}},
            {"actors", {{{"id", 12}, {"class", "vehicle"}, {"length", 4.5}, {"width", 1.9}, {"future", future}}}},
            {"traffic_light", "none"},
            {"stop_sign", false},
            {"weather", {{"rain", 0}, {"fog", 0}, {"night", false}, {"wetness", 0}}}};
  return j.dump() + "\n";
}

std::vector<std::string> lines_of(const std::string& s) {
  std::vector<std::string> v;
  std::istringstream in(s);
  std::string l;
  while (std::getline(in, l)) v.push_back(l);
  return v;
}

}  // namespace

TEST(AnnotateCli, StdinToStdout) {
  CliRun r = run("annotate", line(7.4) + line(3.5));
  ASSERT_EQ(r.code, 0) << r.err;
  auto ls = lines_of(r.out);
  ASSERT_EQ(ls.size(), 2u);
  json a = json::parse(ls[0]), b = json::parse(ls[1]);
  EXPECT_EQ(a["text"],
            "risk: collision=True speed=True direction=False pedestrian=False stop_sign=False traffic_light=False\n"
            "action: reduce speed from 7.4 m/s to 3.5 m/s; collision risk with vehicle, proceed with caution and yield");
  EXPECT_EQ(b["risks"]["speed"], false);
  EXPECT_TRUE(r.err.empty()) << r.err;
}

TEST(AnnotateCli, MalformedLineNamesLineAndFieldAndKeepsEarlierLines) {
  std::string in = temp_path("lines.jsonl"), out = temp_path("out.jsonl");
  write_file(in, line(7.4) + line(6.0) + line(7.4, 19) + line(3.5));
  CliRun r = run("annotate --in " + in + " --out " + out);
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(r.err, "criticvla: annotate: line 3: field 'rough.route': expected 20 points, got 19\n");
  auto ls = lines_of(read_file(out));
  EXPECT_EQ(ls.size(), 2u);
  for (const auto& l : ls) EXPECT_NO_THROW(json::parse(l));
  // Bad JSON on stdin: the same shape of message.
  CliRun b = run("annotate", line(7.4) + "{not json\n");
  EXPECT_EQ(b.code, 2);
  EXPECT_EQ(lines_of(b.out).size(), 1u);
  EXPECT_EQ(b.err.rfind("criticvla: annotate: line 2: not valid JSON", 0), 0u) << b.err;
  EXPECT_EQ(std::count(b.err.begin(), b.err.end(), '\n'), 1);
  fs::remove(in);
  fs::remove(out);
}

TEST(AnnotateCli, TextFormatAndHelp) {
  CliRun r = run("annotate --format text", line(7.4));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out.rfind("risk: collision=True", 0), 0u);
  EXPECT_NE(r.out.find("detail:"), std::string::npos);
  EXPECT_EQ(run("annotate --help").code, 0);
  EXPECT_NE(run("annotate --format xml").code, 0);
  EXPECT_EQ(run("annotate --in /nonexistent/file").code, 2);
  EXPECT_EQ(run("bench annotate --help").code, 0);
}
