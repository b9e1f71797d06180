#pragma once

#include <fcl/narrowphase/collision.h>
#include <fcl/narrowphase/distance.h>
#include <fcl/geometry/shape/capsule.h>

#include "trocar/common/segment.hpp"

/// FCL (Debian libfcl-dev 0.7) as an independent oracle: trocar capsules as fcl::Capsule shapes,
/// which are centred on their origin with the axis along z.
namespace trocar::test {

struct FclCapsule {
  fcl::Capsuled shape{0.0, 0.0};
  fcl::Transform3d pose = fcl::Transform3d::Identity();
};

inline FclCapsule ToFcl(const Capsule& c) {
  const Vec3 d = c.axis.b - c.axis.a;
  const double length = d.norm();
  fcl::Transform3d pose = fcl::Transform3d::Identity();
  pose.translation() = 0.5 * (c.axis.a + c.axis.b);
  if (length > 0.0) {
    pose.linear() = Eigen::Quaterniond::FromTwoVectors(Vec3::UnitZ(), d / length).toRotationMatrix();
  }
  return {fcl::Capsuled(c.radius_m, length), pose};
}

/// fcl::distance between two capsules (its closed-form capsule–capsule path).
inline double FclCapsuleDistance(const FclCapsule& a, const FclCapsule& b) {
  fcl::DistanceRequestd request;
  request.enable_nearest_points = true;
  fcl::DistanceResultd result;
  return fcl::distance(&a.shape, a.pose, &b.shape, b.pose, request, result);
}

inline bool FclCapsulesCollide(const FclCapsule& a, const FclCapsule& b) {
  fcl::CollisionRequestd request;
  fcl::CollisionResultd result;
  return fcl::collide(&a.shape, a.pose, &b.shape, b.pose, request, result) > 0;
}

}  // namespace trocar::test
