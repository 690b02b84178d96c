// Stable 64-bit content hashes (FNV-1a) and seed derivation (SplitMix64).
// Both are fixed algorithms: values are the same on every machine and build.
#pragma once
#include <cstdint>
#include <string>
#include <string_view>

#include "core/status.h"

namespace cvla {

inline uint64_t fnv1a64(std::string_view s, uint64_t h = 1469598103934665603ULL) {
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ULL;
  }
  return h;
}

inline uint64_t splitmix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

// A child seed for a named purpose ("sumo", "background", "agent") so streams never share state.
inline uint64_t derive_seed(uint64_t seed, std::string_view purpose) {
  return splitmix64(seed ^ fnv1a64(purpose));
}

std::string hex64(uint64_t v);

// A file's content digest, "fnv1a64:" + hex64(fnv1a64(its bytes)). Not cryptographic: it tells
// two versions of one file apart (a campaign pins the checkpoint each variant was planned with).
// Error (one line, naming the path) when it cannot be read.
Result<std::string> file_digest(const std::string& path);

}  // namespace cvla
