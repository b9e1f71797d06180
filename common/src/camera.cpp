#include "trocar/common/camera.hpp"

#include <cmath>

namespace trocar {
namespace {

CameraIntrinsics ScaleIntrinsics(const CameraIntrinsics& in, double scale) {
  CameraIntrinsics out = in;
  out.K(0, 0) *= scale;
  out.K(1, 1) *= scale;
  out.K(0, 1) *= scale;
  out.K(0, 2) = (in.K(0, 2) + 0.5) * scale - 0.5;
  out.K(1, 2) = (in.K(1, 2) + 0.5) * scale - 0.5;
  return out;
}

}  // namespace

StereoCalibration StereoCalibration::Scaled(double scale) const {
  StereoCalibration out = *this;
  out.width = static_cast<int>(std::lround(width * scale));
  out.height = static_cast<int>(std::lround(height * scale));
  out.left = ScaleIntrinsics(left, scale);
  out.right = ScaleIntrinsics(right, scale);
  return out;
}

}  // namespace trocar
