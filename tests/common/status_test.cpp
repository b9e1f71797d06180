#include "trocar/common/status.hpp"

#include <gtest/gtest.h>

#include "trocar/common/assert.hpp"

namespace trocar {
namespace {

TEST(Status, NamesAreStable) {
  EXPECT_EQ(ToString(Status::kOk), "ok");
  EXPECT_EQ(ToString(Status::kInvalidInput), "invalid_input");
  EXPECT_EQ(ToString(Status::kNoSolution), "no_solution");
  EXPECT_EQ(ToString(Status::kEmergency), "emergency");
  EXPECT_EQ(ToString(Status::kTimeout), "timeout");
  EXPECT_EQ(ToString(Status::kStale), "stale");
}

TEST(ThrowUnless, MessageNamesConditionAndValues) {
  const double radius = -0.5;
  try {
    TROCAR_THROW_UNLESS(radius > 0.0, "radius_m=", radius);
    FAIL() << "did not throw";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("radius > 0.0"), std::string::npos) << what;
    EXPECT_NE(what.find("radius_m=-0.5"), std::string::npos) << what;
  }
  EXPECT_NO_THROW(TROCAR_THROW_UNLESS(radius < 0.0));
}

TEST(Demand, AbortsOnBrokenInvariant) {
  EXPECT_DEATH(TROCAR_DEMAND(1 + 1 == 3), "internal invariant violated: 1 \\+ 1 == 3");
}

}  // namespace
}  // namespace trocar
