#pragma once
// The nodes' private parameters that are vectors and poses (C++17: the nodes include ROS).

#include <ros/node_handle.h>

#include <exception>
#include <iostream>
#include <string>
#include <vector>

#include "trocar/common/status.hpp"
#include "trocar/common/types.hpp"

namespace trocar::roslink {

/// A node's main body, its errors as trocar's commands give them: bad input (ConfigError) exit 2,
/// anything else (I/O: a bag, an output folder; ROS) exit 1, each as "who: what" on stderr.
template <typename Body>
int RunNode(const char* who, Body&& body) {
  try {
    return body();
  } catch (const ConfigError& e) {
    std::cerr << who << ": " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << who << ": " << e.what() << "\n";
    return 1;
  }
}

/// `~key` as [x, y, z] (m), or `fallback` when it is not set. Throws ConfigError naming the key.
inline Vec3 VecParam(const ros::NodeHandle& pn, const std::string& key, const Vec3& fallback) {
  std::vector<double> v;
  if (!pn.getParam(key, v)) return fallback;
  if (v.size() != 3) throw ConfigError("~" + key + ": expected [x, y, z], got " + std::to_string(v.size()) + " numbers");
  return {v[0], v[1], v[2]};
}

/// `~key` as [x, y, z, qx, qy, qz, qw] (m; the quaternion is normalised), or `fallback`.
inline Pose3 PoseParam(const ros::NodeHandle& pn, const std::string& key, const Pose3& fallback) {
  std::vector<double> v;
  if (!pn.getParam(key, v)) return fallback;
  if (v.size() != 7) throw ConfigError("~" + key + ": expected [x, y, z, qx, qy, qz, qw], got " + std::to_string(v.size()) + " numbers");
  const Eigen::Quaterniond q(v[6], v[3], v[4], v[5]);
  if (!(q.norm() > 0.0)) throw ConfigError("~" + key + ": the quaternion is zero");
  Pose3 T = Pose3::Identity();
  T.linear() = q.normalized().toRotationMatrix();
  T.translation() = Vec3(v[0], v[1], v[2]);
  return T;
}

}  // namespace trocar::roslink
