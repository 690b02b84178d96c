// Content hashes: file_digest chains its 64 KiB chunks into the digest of the whole file.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "core/hash.h"

namespace cvla {
namespace {

std::string write_temp(const std::string& name, const std::string& bytes) {
  auto p = std::filesystem::temp_directory_path() / (name + "-" + std::to_string(getpid()));
  std::ofstream(p, std::ios::binary) << bytes;
  return p.string();
}

TEST(FileDigest, IsTheFnvOfTheWholeContentAcrossChunks) {
  std::string bytes;
  for (int i = 0; i < 200000; ++i) bytes += static_cast<char>((i * 7919) % 251);  // > 3 chunks
  const std::string p = write_temp("digest-big", bytes);
  auto d = file_digest(p);
  ASSERT_TRUE(d) << d.message();
  EXPECT_EQ(*d, "fnv1a64:" + hex64(fnv1a64(bytes)));
  bytes[150000] ^= 1;  // one bit in the third chunk
  std::ofstream(p, std::ios::binary | std::ios::trunc) << bytes;
  auto e = file_digest(p);
  ASSERT_TRUE(e) << e.message();
  EXPECT_NE(*e, *d);
  EXPECT_EQ(*e, "fnv1a64:" + hex64(fnv1a64(bytes)));
  std::filesystem::remove(p);
}

// (fnv1a64's offset basis is 1469598103934665603, not the published FNV basis 14695981039346656037:
// every seed and config hash stands on it, so it stays.)
TEST(FileDigest, EmptyFileIsTheOffsetBasis) {
  const std::string p = write_temp("digest-empty", "");
  auto d = file_digest(p);
  ASSERT_TRUE(d) << d.message();
  EXPECT_EQ(*d, "fnv1a64:14650fb0739d0383");
  std::filesystem::remove(p);
}

TEST(FileDigest, MissingFileOrFolderIsAnErrorNamingThePath) {
  auto m = file_digest("/nonexistent/x.ckpt");
  ASSERT_FALSE(m);
  EXPECT_EQ(m.message(), "/nonexistent/x.ckpt: no such file");
  auto d = file_digest(std::filesystem::temp_directory_path().string());
  ASSERT_FALSE(d);
  EXPECT_NE(d.message().find("no such file"), std::string::npos) << d.message();
}

}  // namespace
}  // namespace cvla
