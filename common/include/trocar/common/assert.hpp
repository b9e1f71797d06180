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

/// The value of a Params field as text for a ConfigError ("0.25", "[0 0 1]", "nan").
template <typename T>
std::string ValueText(const T& value) {
  std::ostringstream os;
  if constexpr (requires { value.transpose(); }) {
    os << "[" << value.transpose() << "]";
  } else {
    os << value;
  }
  return os.str();
}

[[noreturn]] void AbortWithMessage(const char* condition, const char* file, int line) noexcept;

}  // namespace trocar::internal

/// Checks a precondition of a call that is not a Params field (those use TROCAR_PARAM_UNLESS):
/// throws trocar::Error naming the condition and the values given after it, e.g.
/// `TROCAR_THROW_UNLESS(t1 > t0, "t0_s=", t0, " t1_s=", t1)`.
/// Not for the control path (which reports a Status instead).
#define TROCAR_THROW_UNLESS(cond, ...)                                                          \
  do {                                                                                          \
    if (!(cond)) {                                                                              \
      throw ::trocar::Error(                                                                    \
          ::trocar::internal::FormatMessage(#cond, __FILE__, __LINE__ __VA_OPT__(, ) __VA_ARGS__)); \
    }                                                                                           \
  } while (false)

/// Validates one field of a library's Params: throws trocar::ConfigError naming the field, its value
/// and the requirement, e.g. `TROCAR_PARAM_UNLESS(p.rho > 0, "DsParams.reactivity_rho", p.rho, "must be > 0")`
/// → "DsParams.reactivity_rho = -1: must be > 0". Every library's Params validation uses this.
#define TROCAR_PARAM_UNLESS(cond, field, value, requirement)                                   \
  do {                                                                                          \
    if (!(cond)) {                                                                              \
      throw ::trocar::ConfigError((field), ::trocar::internal::ValueText(value), (requirement)); \
    }                                                                                           \
  } while (false)

/// An internal invariant checked in every build type; aborts with a message (a broken invariant
/// is a bug, not an input error).
#define TROCAR_DEMAND(cond)                                                   \
  do {                                                                        \
    if (!(cond)) ::trocar::internal::AbortWithMessage(#cond, __FILE__, __LINE__); \
  } while (false)

/// Validates one field of a library's Params: throws trocar::ConfigError naming the field, its value
/// and the requirement, e.g. `TROCAR_PARAM_UNLESS(p.rho > 0, "DsParams.reactivity_rho", p.rho, "must be > 0")`
/// → "DsParams.reactivity_rho = -1: must be > 0". Every library's Params validation uses this.
#define TROCAR_PARAM_UNLESS(cond, field, value, requirement)                                   \
  do {                                                                                          \
    if (!(cond)) {                                                                              \
      throw ::trocar::ConfigError((field), ::trocar::internal::ValueText(value), (requirement)); \
    }                                                                                           \
  } while (false)

/// An internal invariant checked in debug builds only.
#ifdef NDEBUG
#define TROCAR_ASSERT(cond) ((void)0)
#else
#define TROCAR_ASSERT(cond) TROCAR_DEMAND(cond)
#endif
