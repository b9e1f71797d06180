#pragma once

#include <sstream>
#include <string>

#include "trocar/common/status.hpp"

namespace trocar::internal {

/// Builds "what: a=1 b=2" style messages for TROCAR_THROW_UNLESS.
template <typename... Args>
std::string FormatMessage(const char* condition, const char* file, int line, const Args&... args) {
  std::ostringstream os;
  os << "check failed: " << condition;
  if constexpr (sizeof...(args) > 0) {
    os << " (";
    ((os << args), ...);
    os << ")";
  }
  os << " [" << file << ":" << line << "]";
  return os.str();
}

[[noreturn]] void AbortWithMessage(const char* condition, const char* file, int line) noexcept;

}  // namespace trocar::internal

/// Validates user input or configuration: throws trocar::Error naming the condition and the
/// values given after it, e.g. `TROCAR_THROW_UNLESS(r > 0, "radius_m=", r)`.
/// Not for the control path (which reports a Status instead).
#define TROCAR_THROW_UNLESS(cond, ...)                                                          \
  do {                                                                                          \
    if (!(cond)) {                                                                              \
      throw ::trocar::Error(                                                                    \
          ::trocar::internal::FormatMessage(#cond, __FILE__, __LINE__ __VA_OPT__(, ) __VA_ARGS__)); \
    }                                                                                           \
  } while (false)

/// An internal invariant checked in every build type; aborts with a message (a broken invariant
/// is a bug, not an input error).
#define TROCAR_DEMAND(cond)                                                   \
  do {                                                                        \
    if (!(cond)) ::trocar::internal::AbortWithMessage(#cond, __FILE__, __LINE__); \
  } while (false)

/// An internal invariant checked in debug builds only.
#ifdef NDEBUG
#define TROCAR_ASSERT(cond) ((void)0)
#else
#define TROCAR_ASSERT(cond) TROCAR_DEMAND(cond)
#endif
