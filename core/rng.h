// The one seeded random stream: SplitMix64 with its own uniform / integer / normal maps, so draws
// are identical on every platform and standard library (std::*_distribution are not specified bit
// for bit). Used by the scenarios, the sensors' noise, the CriticDrive perturbations and the
// collector. (scenarios' jx::Draws is another generator on purpose: the committed suite files were
// generated with its hash chain.)
#pragma once
#include <cmath>
#include <cstdint>
#include <string_view>

#include "core/hash.h"

namespace cvla {

class Rng {
 public:
  explicit Rng(uint64_t seed = 0) : state_(seed) {}
  // A stream derived from `seed` for a named purpose (see derive_seed).
  Rng(uint64_t seed, std::string_view purpose) : state_(derive_seed(seed, purpose)) {}
  uint64_t next() {
    state_ += 0x9E3779B97F4A7C15ULL;
    uint64_t z = state_;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  }
  // [0, 1)
  double uniform() { return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // An integer in [lo, hi], both included; an empty or one-value range takes no draw.
  int64_t integer(int64_t lo, int64_t hi) {
    if (hi <= lo) return lo;
    return lo + static_cast<int64_t>(next() % static_cast<uint64_t>(hi - lo + 1));
  }
  // The same map, but always one draw (hi >= lo): the CriticDrive perturbation stream's.
  int uniform_int(int lo, int hi) {
    const uint64_t span = static_cast<uint64_t>(hi - lo) + 1;
    return lo + static_cast<int>(next() % span);
  }
  // [0, n) for n >= 1 (one draw; n < 1 reads as 1).
  int below(int n) { return static_cast<int>(next() % static_cast<uint64_t>(n < 1 ? 1 : n)); }
  bool chance(double p) { return uniform() < p; }
  // Normal draw (Box-Muller, one value per call).
  double normal(double mean, double sd) {
    double u1 = uniform(), u2 = uniform();
    if (u1 < 1e-300) u1 = 1e-300;
    return mean + sd * std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }

 private:
  uint64_t state_;
};

}  // namespace cvla
