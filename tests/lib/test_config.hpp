#pragma once

#include <cstdint>
#include <cstdlib>
#include <string>

/// Seeds and case counts of the property tests. Every random test is seeded; both can be set from
/// the environment to reproduce or widen a run (ruckig-style):
///   TROCAR_TEST_SEED=123 TROCAR_PROPERTY_CASES=1000000 ctest -R Segment
namespace trocar::test {

inline std::uint64_t EnvOr(const char* name, std::uint64_t fallback) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return fallback;
  return std::stoull(v);
}

/// The seed of every property test (default 20261213).
inline std::uint64_t Seed() { return EnvOr("TROCAR_TEST_SEED", 20261213ULL); }

/// Random cases per property family (default 100,000, the foundation issue's floor).
inline std::size_t PropertyCases() {
  return static_cast<std::size_t>(EnvOr("TROCAR_PROPERTY_CASES", 100000ULL));
}

}  // namespace trocar::test
