#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

/// Vocabulary types shared by every module. All lengths are metres, angles radians, times seconds.
namespace trocar {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
/// A rigid transform `T_A_B`: the pose of frame B in frame A, so `p_A = T_A_B * p_B`.
using Pose3 = Eigen::Isometry3d;

}  // namespace trocar
