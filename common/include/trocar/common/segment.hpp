#pragma once

#include <optional>

#include "trocar/common/types.hpp"

namespace trocar {

/// A line segment from `a` to `b` (a point when a == b). Frame: whatever frame both points share.
struct Segment {
  Vec3 a = Vec3::Zero();
  Vec3 b = Vec3::Zero();

  /// The point a + s (b - a), s in [0, 1].
  [[nodiscard]] Vec3 At(double s) const { return a + s * (b - a); }
  [[nodiscard]] double Length() const { return (b - a).norm(); }
};

/// A capsule: all points within `radius_m` of its axis segment (a cylinder with hemispherical
/// ends). Laparoscopic instruments and their wrists are capsules (paper §III, ref. [15]).
struct Capsule {
  Segment axis;
  double radius_m = 0.0;
};

/// The closest points of two segments P and Q: `p = P.At(s)` and `q = Q.At(t)`.
struct SegmentClosestPoints {
  double s = 0.0;         ///< Parameter on the first segment, in [0, 1].
  double t = 0.0;         ///< Parameter on the second segment, in [0, 1].
  Vec3 p = Vec3::Zero();  ///< Closest point on the first segment.
  Vec3 q = Vec3::Zero();  ///< Closest point on the second segment.

  /// The minimum distance ‖q − p‖ (computed on demand: callers comparing distances can use
  /// (q − p).squaredNorm() and skip the square root).
  [[nodiscard]] double distance_m() const { return (q - p).norm(); }
};

/// The closest points between segments P and Q (Lumelsky 1985, paper ref. [16]).
///
/// Exact for every configuration, including parallel, collinear (overlapping or not), crossing and
/// zero-length segments: for nearly parallel segments (angle below a milliradian) the interior
/// stationary point of ‖P(s) − Q(t)‖² is solved with cross products instead of the normal
/// equations (no `ae − b²` cancellation); when they are parallel to within 1e-12 rad, Lumelsky's
/// rule for parallel segments (fix s = 0, clamp t, re-optimise s) is exact. When the minimum is not unique (overlapping parallel segments) one minimiser is
/// returned. Non-finite input gives non-finite output. Deterministic, allocation-free, thread-safe.
[[nodiscard]] SegmentClosestPoints ClosestPoints(const Segment& P, const Segment& Q) noexcept;

/// The closest point of segment S to point x: S.At(*s_out) with *s_out in [0, 1].
[[nodiscard]] Vec3 ClosestPointOnSegment(const Segment& S, const Vec3& x,
                                         double* s_out = nullptr) noexcept;

/// The minimum distance between two capsules A and B, and what the planners need of it.
struct CapsuleDistance {
  /// Signed surface distance: ‖q_axis − p_axis‖ − (r_A + r_B); negative when they overlap.
  double distance_m = 0.0;
  /// The minimum distance vector, `direction * distance_m`: from A's surface to B's surface when
  /// separated (its length is the gap), reversed when they overlap (its length is the depth).
  /// Feeds the DTR repulsion (§II-A) and the collision-risk vectors CR_ijk (§II-B).
  Vec3 vector = Vec3::Zero();
  /// Unit vector from A's closest axis point towards B's (the normal of eq. (18)). When the axes
  /// intersect it is the normalised cross product of the axes, or, for parallel or degenerate
  /// axes, any unit vector perpendicular to A's axis (world x when A is a point).
  Vec3 direction = Vec3::UnitX();
  SegmentClosestPoints axes;  ///< The closest axis points (p on A, q on B) and their parameters.
  Vec3 surface_a = Vec3::Zero();  ///< p_axis + r_A · direction.
  Vec3 surface_b = Vec3::Zero();  ///< q_axis − r_B · direction.
};

/// Capsule–capsule minimum distance (exact; see ClosestPoints).
[[nodiscard]] CapsuleDistance Distance(const Capsule& A, const Capsule& B) noexcept;

/// The closest point of triangle (a, b, c) to x (Ericson, Real-Time Collision Detection §5.1.5:
/// Voronoi regions of the vertices, edges and face).
[[nodiscard]] Vec3 ClosestPointOnTriangle(const Vec3& x, const Vec3& a, const Vec3& b, const Vec3& c) noexcept;

/// The first this much of a shaft from its trocar lies in the cannula through the abdominal wall:
/// the wall around the trocar is not an obstacle of that instrument.
inline constexpr double kCannulaM = 0.015;

/// The part of capsule `c` farther than `clip` [m] from `rcm` along its axis (nullopt: none of it).
[[nodiscard]] std::optional<Capsule> ClipFromRcm(const Capsule& c, const Vec3& rcm, double clip) noexcept;

/// The minimum distance between segment S and triangle (a, b, c), exact: 0 where S crosses the
/// triangle, otherwise the least of the distances from S's end points to the triangle and from
/// the triangle's edges to S (the minimum of two convex sets lies on such a pair of features).
[[nodiscard]] double SegmentTriangleDistance(const Segment& S, const Vec3& a, const Vec3& b, const Vec3& c) noexcept;

/// A unit vector perpendicular to `v` (any, but deterministic); world x if v is zero.
[[nodiscard]] Vec3 AnyPerpendicular(const Vec3& v) noexcept;

}  // namespace trocar
