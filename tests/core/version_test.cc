// The version string baked into records: refreshed at every build, so it names the tree the test
// binary was built from (a configure-time string went stale as commits moved on).
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <string>

#include "core/version.h"

namespace {
std::string run(const std::string& cmd) {
  std::string out;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return out;
  std::array<char, 256> buf{};
  while (fgets(buf.data(), static_cast<int>(buf.size()), p)) out += buf.data();
  if (pclose(p) != 0) return "";
  while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
  return out;
}
}  // namespace

TEST(Version, GitVersionIsTheSourceTreesDescribeAtBuildTime) {
  const std::string describe =
      run(std::string("git -C '") + CVLA_SOURCE_DIR + "' describe --always --dirty --abbrev=12 2>/dev/null");
  if (describe.empty()) GTEST_SKIP() << "the source tree is not a git checkout";
  // (The tree may have been edited since the build; the commit part must match in any case.)
  const std::string built = cvla::git_version();
  const auto commit = [](const std::string& v) { return v.substr(0, v.find("-dirty")); };
  EXPECT_EQ(commit(built), commit(describe)) << "built " << built << ", tree " << describe;
}
