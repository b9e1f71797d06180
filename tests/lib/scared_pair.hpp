#pragma once

#include <opencv2/core.hpp>

#include <filesystem>

#include "trocar/common/camera.hpp"
#include "trocar/datasets/calibration_io.hpp"
#include "trocar/datasets/frame_io.hpp"

namespace trocar::test {

/// The SCARED da Vinci Xi pair of the shared data (EndoVis 2019, dataset 1 keyframe 1; see
/// ../shared/data/MANIFEST.md) with its calibration, read once.
struct ScaredPair {
  StereoCalibration calib;
  cv::Mat left, right;
};

inline const ScaredPair& Scared() {
  static const ScaredPair p = [] {
    const std::filesystem::path dir = std::filesystem::path(TROCAR_SHARED_DATA) / "scared_ds1_kf1";
    ScaredPair s;
    s.calib = datasets::ReadStereoCalibration(dir / "calib_ds1_kf1_test_calib.json");
    s.left = datasets::ReadColourImage(dir / "Left_Image.png");
    s.right = datasets::ReadColourImage(dir / "Right_Image.png");
    return s;
  }();
  return p;
}

}  // namespace trocar::test
