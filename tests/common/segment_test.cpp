#include "trocar/common/segment.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "segment_families.hpp"
#include "segment_oracle.hpp"
#include "fcl_oracle.hpp"
#include "test_config.hpp"

namespace trocar {
namespace {

// Distances are metres at laparoscopic scale (coordinates within 0.1 m). Double rounding there is
// ~1e-17 m; the parallel cut-off (sin < 1e-12) bounds our error by 1e-13 m, and the brute-force
// oracle's by 1e-15 · |d1|. 1e-12 m (a picometre) covers all three.
constexpr double kEps = 1e-12;
// FCL 0.7's closed-form capsule distance solves the normal equations (a e − b²), which lose
// ~eps / sin²(angle) of relative precision for nearly parallel axes (seen here: 1.5e-9 m off at
// sin = 1.2e-8, where our result matches the brute-force oracle to 1e-12 m). FCL is held to 1e-9 m
// (a nanometre) while sin(angle) ≥ 1e-6, and to 1e-6 m (a micron, still far below any clinical
// margin) for pairs more parallel than that; the brute-force property covers those exactly.
constexpr double kFclTol = 1e-9;
constexpr double kFclTolNearlyParallel = 1e-6;

// Case: perpendicular skew segments, the closest points are interior and known.
TEST(SegmentClosestPoints, PerpendicularSkew) {
  const Segment P{{-1, 0, 0}, {1, 0, 0}};
  const Segment Q{{0.25, -1, 2}, {0.25, 1, 2}};
  const auto r = ClosestPoints(P, Q);
  EXPECT_NEAR(r.distance_m(), 2.0, kEps);
  EXPECT_NEAR(r.s, 0.625, kEps);
  EXPECT_NEAR(r.t, 0.5, kEps);
  EXPECT_TRUE(r.p.isApprox(Vec3(0.25, 0, 0), kEps));
  EXPECT_TRUE(r.q.isApprox(Vec3(0.25, 0, 2), kEps));
}

// Case: closest points at one endpoint of each segment.
TEST(SegmentClosestPoints, EndpointToEndpoint) {
  const auto r = ClosestPoints({{0, 0, 0}, {1, 0, 0}}, {{2, 1, 0}, {3, 5, 0}});
  EXPECT_NEAR(r.distance_m(), std::sqrt(2.0), kEps);
  EXPECT_EQ(r.s, 1.0);
  EXPECT_EQ(r.t, 0.0);
}

// Case: parallel overlapping segments: the distance is the line offset, the points lie in the overlap.
TEST(SegmentClosestPoints, ParallelOverlap) {
  const auto r = ClosestPoints({{0, 0, 0}, {2, 0, 0}}, {{1, 0.5, 0}, {3, 0.5, 0}});
  EXPECT_NEAR(r.distance_m(), 0.5, kEps);
  EXPECT_GE(r.p.x(), 1.0 - kEps);
  EXPECT_LE(r.p.x(), 2.0 + kEps);
  EXPECT_NEAR((r.q - r.p).norm(), 0.5, kEps);
}

// Case: collinear disjoint segments: the gap between the facing endpoints.
TEST(SegmentClosestPoints, CollinearDisjoint) {
  const auto r = ClosestPoints({{0, 0, 0}, {1, 1, 1}}, {{3, 3, 3}, {2, 2, 2}});
  EXPECT_NEAR(r.distance_m(), std::sqrt(3.0), kEps);
  EXPECT_EQ(r.s, 1.0);
  EXPECT_EQ(r.t, 1.0);
}

// Case: antiparallel segments facing each other end to end.
TEST(SegmentClosestPoints, AntiparallelDisjoint) {
  const auto r = ClosestPoints({{0, 0, 0}, {1, 0, 0}}, {{5, 1, 0}, {3, 1, 0}});
  EXPECT_NEAR(r.distance_m(), std::sqrt(5.0), kEps);
}

// Case: crossing segments, distance zero at the crossing.
TEST(SegmentClosestPoints, Crossing) {
  const auto r = ClosestPoints({{-1, 0, 0}, {1, 0, 0}}, {{0.3, -1, 0}, {0.3, 2, 0}});
  EXPECT_NEAR(r.distance_m(), 0.0, kEps);
  EXPECT_TRUE(r.p.isApprox(Vec3(0.3, 0, 0), kEps));
}

// Case: zero-length segments (points).
TEST(SegmentClosestPoints, ZeroLength) {
  const Vec3 x(0.5, 2, 0);
  auto r = ClosestPoints({x, x}, {{0, 0, 0}, {1, 0, 0}});
  EXPECT_NEAR(r.distance_m(), 2.0, kEps);
  EXPECT_NEAR(r.t, 0.5, kEps);
  r = ClosestPoints({{0, 0, 0}, {1, 0, 0}}, {x, x});
  EXPECT_NEAR(r.distance_m(), 2.0, kEps);
  EXPECT_NEAR(r.s, 0.5, kEps);
  r = ClosestPoints({x, x}, {Vec3(0.5, 0, 0), Vec3(0.5, 0, 0)});
  EXPECT_NEAR(r.distance_m(), 2.0, kEps);
  r = ClosestPoints({x, x}, {x, x});
  EXPECT_EQ(r.distance_m(), 0.0);
}

// Case: capsule distance subtracts both radii; the vector points from A's surface to B's.
TEST(CapsuleDistance, SeparatedAndOverlapping) {
  const Capsule A{{{0, 0, 0}, {0, 0, 1}}, 0.1};
  const Capsule B{{{1, -1, 0.5}, {1, 1, 0.5}}, 0.2};
  auto r = Distance(A, B);
  EXPECT_NEAR(r.distance_m, 0.7, kEps);
  EXPECT_TRUE(r.direction.isApprox(Vec3::UnitX(), kEps));
  EXPECT_TRUE(r.vector.isApprox(Vec3(0.7, 0, 0), kEps));
  EXPECT_TRUE(r.surface_a.isApprox(Vec3(0.1, 0, 0.5), kEps));
  EXPECT_TRUE(r.surface_b.isApprox(Vec3(0.8, 0, 0.5), kEps));
  const Capsule C{{{0.25, -1, 0.5}, {0.25, 1, 0.5}}, 0.2};
  r = Distance(A, C);
  EXPECT_NEAR(r.distance_m, -0.05, kEps);
  EXPECT_TRUE(r.vector.isApprox(Vec3(-0.05, 0, 0), kEps));
}

// Case: intersecting axes: the direction is still a unit vector, perpendicular to both axes.
TEST(CapsuleDistance, IntersectingAxesHaveDefinedDirection) {
  const Capsule A{{{-1, 0, 0}, {1, 0, 0}}, 0.1};
  const Capsule B{{{0, -1, 0}, {0, 1, 0}}, 0.1};
  auto r = Distance(A, B);
  EXPECT_NEAR(r.distance_m, -0.2, kEps);
  EXPECT_NEAR(r.direction.norm(), 1.0, kEps);
  EXPECT_NEAR(std::abs(r.direction.z()), 1.0, kEps);
  // Collinear overlapping axes: any unit vector perpendicular to A.
  r = Distance(A, {{{0.5, 0, 0}, {2, 0, 0}}, 0.1});
  EXPECT_NEAR(r.direction.norm(), 1.0, kEps);
  EXPECT_NEAR(r.direction.dot(Vec3::UnitX()), 0.0, kEps);
  // Two coincident points.
  r = Distance({{Vec3::Zero(), Vec3::Zero()}, 0.1}, {{Vec3::Zero(), Vec3::Zero()}, 0.1});
  EXPECT_TRUE(r.direction.allFinite());
  EXPECT_NEAR(r.direction.norm(), 1.0, kEps);
}

double SinAngle(const Segment& P, const Segment& Q) {
  const Vec3 d1 = P.b - P.a, d2 = Q.b - Q.a;
  if (d1.norm() == 0.0 || d2.norm() == 0.0) return 1.0;  // a point: no parallelism to lose
  return d1.cross(d2).norm() / (d1.norm() * d2.norm());
}

class SegmentProperty : public ::testing::TestWithParam<test::SegmentFamily> {};

// Property: against the brute-force oracle, over PropertyCases() random pairs of each family.
TEST_P(SegmentProperty, MatchesBruteForce) {
  const auto family = GetParam();
  test::SegmentPairGenerator gen(test::Seed() + static_cast<std::uint64_t>(family));
  const std::size_t n = test::PropertyCases();
  std::size_t failures = 0;
  double worst = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const auto [P, Q] = gen.Next(family);
    const auto r = ClosestPoints(P, Q);
    const auto bf = test::BruteForceSegmentDistance(P, Q);
    const double err = std::abs(r.distance_m() - bf.distance_m);
    worst = std::max(worst, err);
    const bool ok = r.s >= 0.0 && r.s <= 1.0 && r.t >= 0.0 && r.t <= 1.0 &&
                    (r.p - P.At(r.s)).norm() <= kEps && (r.q - Q.At(r.t)).norm() <= kEps &&
                    err <= kEps &&
                    (family != test::SegmentFamily::kCrossing || r.distance_m() <= kEps);
    if (!ok && ++failures <= 5) {
      ADD_FAILURE() << Name(family) << " case " << i << ": P=[" << P.a.transpose() << " | "
                    << P.b.transpose() << "] Q=[" << Q.a.transpose() << " | " << Q.b.transpose()
                    << "] ours=" << r.distance_m() << " (s=" << r.s << ", t=" << r.t
                    << ") brute force=" << bf.distance_m;
    }
  }
  EXPECT_EQ(failures, 0u) << "of " << n << " cases";
  RecordProperty("worst_abs_error_m", std::to_string(worst));
}

// Property: against FCL's capsule distance (separated pairs) and collision (overlapping pairs).
TEST_P(SegmentProperty, MatchesFcl) {
  const auto family = GetParam();
  test::SegmentPairGenerator gen(test::Seed() + 1000 + static_cast<std::uint64_t>(family));
  const std::size_t n = test::PropertyCases();
  std::size_t failures = 0, separated = 0, overlapping = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const auto [P, Q] = gen.Next(family);
    const Capsule A{P, gen.Uniform(0.0005, 0.005)};
    const Capsule B{Q, gen.Uniform(0.0005, 0.005)};
    const auto ours = Distance(A, B);
    const auto fa = test::ToFcl(A), fb = test::ToFcl(B);
    bool ok = true;
    double theirs = NAN;
    if (ours.distance_m > 1e-6) {
      ++separated;
      theirs = test::FclCapsuleDistance(fa, fb);
      const double tol = SinAngle(P, Q) >= 1e-6 ? kFclTol : kFclTolNearlyParallel;
      ok = std::abs(theirs - ours.distance_m) <= tol;
    } else if (ours.distance_m < -1e-6) {
      ++overlapping;
      ok = test::FclCapsulesCollide(fa, fb);
    }
    ok = ok && std::abs(ours.direction.norm() - 1.0) <= kEps &&
         (ours.vector - ours.direction * ours.distance_m).norm() <= kEps &&
         std::abs((ours.surface_b - ours.surface_a).dot(ours.direction) - ours.distance_m) <= kEps;
    if (!ok && ++failures <= 5) {
      ADD_FAILURE() << Name(family) << " case " << i << ": ours=" << ours.distance_m
                    << " fcl=" << theirs << " sin(angle)=" << SinAngle(P, Q);
    }
  }
  EXPECT_EQ(failures, 0u) << "of " << n << " cases";
  // Each family must exercise the comparison it is for.
  if (family == test::SegmentFamily::kCrossing) {
    EXPECT_EQ(overlapping, n);
  } else if (family != test::SegmentFamily::kCollinear) {
    EXPECT_GT(separated, n / 2);
  }
}

INSTANTIATE_TEST_SUITE_P(Families, SegmentProperty, ::testing::ValuesIn(test::kAllSegmentFamilies),
                         [](const auto& param_info) { return std::string(test::Name(param_info.param)); });

}  // namespace
}  // namespace trocar

namespace trocar {
namespace {

// Segment–triangle distance against dense sampling: the sampled minimum (segment points × the
// triangle's barycentric grid) is never below the exact one, and above it by at most the
// sampling's reach (half the diagonal of a grid cell plus half a segment step).
TEST(SegmentTriangleDistance, AgreesWithDenseSamplingOverRandomCases) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const auto rnd = [&] { return Vec3(u(rng), u(rng), u(rng)); };
  int crossing = 0;
  for (int k = 0; k < 300; ++k) {
    const Vec3 a = rnd(), b = rnd(), c = rnd();
    Segment s{rnd() * 1.5, rnd() * 1.5};
    if (k % 5 == 0) {  // force crossings: a segment through an interior point of the triangle
      const Vec3 p = (a + b + c) / 3.0, n = (b - a).cross(c - a).normalized();
      s = {p + 0.3 * n + 0.2 * rnd(), p - 0.3 * n + 0.2 * rnd()};
    }
    const double exact = SegmentTriangleDistance(s, a, b, c);
    constexpr int N = 120;
    double sampled = INFINITY;
    for (int i = 0; i <= N; ++i) {
      const Vec3 x = s.At(static_cast<double>(i) / N);
      const Vec3 q = ClosestPointOnTriangle(x, a, b, c);
      sampled = std::min(sampled, (q - x).norm());
      // The closest point is on the triangle and no grid point of it is nearer.
      for (int gi = 0; gi <= 12 && i % 30 == 0; ++gi) {
        for (int gj = 0; gi + gj <= 12; ++gj) {
          const Vec3 g = a + (b - a) * (gi / 12.0) + (c - a) * (gj / 12.0);
          ASSERT_LE((q - x).norm(), (g - x).norm() + 1e-12);
        }
      }
    }
    ASSERT_LE(exact, sampled + 1e-12) << k;
    ASSERT_GE(exact, sampled - 0.5 * s.Length() / N - 1e-12) << k;
    crossing += exact == 0.0;
  }
  EXPECT_GE(crossing, 50);  // the forced crossings are found (exactly 0)
}

}  // namespace
}  // namespace trocar
