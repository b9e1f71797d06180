#include "trocar/common/status.hpp"

#include <cstdio>
#include <cstdlib>

#include "trocar/common/assert.hpp"

namespace trocar {

std::string_view ToString(Status status) noexcept {
  switch (status) {
    case Status::kOk:
      return "ok";
    case Status::kInvalidInput:
      return "invalid_input";
    case Status::kNoSolution:
      return "no_solution";
    case Status::kEmergency:
      return "emergency";
    case Status::kTimeout:
      return "timeout";
    case Status::kStale:
      return "stale";
  }
  return "unknown";
}

namespace internal {

void AbortWithMessage(const char* condition, const char* file, int line) noexcept {
  std::fprintf(stderr, "trocar: internal invariant violated: %s [%s:%d]\n", condition, file, line);
  std::abort();
}

}  // namespace internal
}  // namespace trocar
