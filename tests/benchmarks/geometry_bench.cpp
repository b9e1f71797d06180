// Segment–segment closest points and capsule distance: trocar against FCL 0.7 in the same run.
// Each iteration processes one pair out of a fixed, seeded pool of 4096 pairs mixing all the
// degenerate families, so branches are not perfectly predicted.
#include <benchmark/benchmark.h>

#include <fcl/narrowphase/detail/primitive_shape_algorithm/capsule_capsule.h>

#include <vector>

#include "fcl_oracle.hpp"
#include "segment_families.hpp"
#include "trocar/common/segment.hpp"

namespace {

using trocar::Capsule;

struct Pool {
  std::vector<Capsule> a, b;
  std::vector<trocar::test::FclCapsule> fa, fb;
};

const Pool& GetPool() {
  static const Pool pool = [] {
    Pool p;
    trocar::test::SegmentPairGenerator gen(42);
    for (int i = 0; i < 4096; ++i) {
      // Two thirds general pairs, one third spread over the degenerate families.
      const auto family = (i % 3 != 0) ? trocar::test::SegmentFamily::kGeneral
                                       : trocar::test::kAllSegmentFamilies[(i / 3) % 6];
      const auto [P, Q] = gen.Next(family);
      p.a.push_back({P, gen.Uniform(0.0005, 0.005)});
      p.b.push_back({Q, gen.Uniform(0.0005, 0.005)});
      p.fa.push_back(trocar::test::ToFcl(p.a.back()));
      p.fb.push_back(trocar::test::ToFcl(p.b.back()));
    }
    return p;
  }();
  return pool;
}

void BM_Trocar_SegmentClosestPoints(benchmark::State& state) {
  const Pool& p = GetPool();
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(trocar::ClosestPoints(p.a[i].axis, p.b[i].axis));
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_Trocar_SegmentClosestPoints);

void BM_Trocar_CapsuleDistance(benchmark::State& state) {
  const Pool& p = GetPool();
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(trocar::Distance(p.a[i], p.b[i]));
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_Trocar_CapsuleDistance);

// FCL's segment routine (Ericson's normal-equation form), the core of its capsule distance.
void BM_Fcl_SegmentClosestPoints(benchmark::State& state) {
  const Pool& p = GetPool();
  std::size_t i = 0;
  for (auto _ : state) {
    double s, t;
    fcl::Vector3d c1, c2;
    benchmark::DoNotOptimize(fcl::detail::closestPtSegmentSegment(
        p.a[i].axis.a, p.a[i].axis.b, p.b[i].axis.a, p.b[i].axis.b, &s, &t, &c1, &c2));
    benchmark::DoNotOptimize(c1);
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_Fcl_SegmentClosestPoints);

// FCL's closed-form capsule–capsule distance, called directly (poses prepared outside the loop).
void BM_Fcl_CapsuleCapsuleDistance(benchmark::State& state) {
  const Pool& p = GetPool();
  std::size_t i = 0;
  for (auto _ : state) {
    double d;
    fcl::Vector3d c1, c2;
    benchmark::DoNotOptimize(fcl::detail::capsuleCapsuleDistance(
        p.fa[i].shape, p.fa[i].pose, p.fb[i].shape, p.fb[i].pose, &d, &c1, &c2));
    benchmark::DoNotOptimize(d);
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_Fcl_CapsuleCapsuleDistance);

// The public fcl::distance entry point a user would call, with nearest points.
void BM_Fcl_Distance(benchmark::State& state) {
  const Pool& p = GetPool();
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(trocar::test::FclCapsuleDistance(p.fa[i], p.fb[i]));
    i = (i + 1) & 4095;
  }
}
BENCHMARK(BM_Fcl_Distance);

}  // namespace

BENCHMARK_MAIN();
