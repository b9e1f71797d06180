// Stereo calibration from OpenCV's own chessboard pairs (shared data, opencv_stereo_calib): the
// reprojection error OpenCV's sample reaches, a plausible baseline, and the errors that name what
// is missing.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <filesystem>
#include <string>

#include "trocar/common/status.hpp"
#include "trocar/perception/stereo_calibration.hpp"

namespace trocar::perception {
namespace {

std::vector<std::pair<cv::Mat, cv::Mat>> Boards(int n) {
  std::vector<std::pair<cv::Mat, cv::Mat>> pairs;
  const std::filesystem::path dir = std::filesystem::path(TROCAR_SHARED_DATA) / "opencv_stereo_calib";
  for (int i = 1; i <= 14 && static_cast<int>(pairs.size()) < n; ++i) {
    char l[32], r[32];
    std::snprintf(l, sizeof l, "left%02d.jpg", i);
    std::snprintf(r, sizeof r, "right%02d.jpg", i);
    if (i == 10) continue;  // OpenCV's list leaves pair 10 out
    const cv::Mat a = cv::imread((dir / l).string()), b = cv::imread((dir / r).string());
    if (!a.empty() && !b.empty()) pairs.emplace_back(a, b);
  }
  return pairs;
}

TEST(StereoCalibration, OpenCvChessboardsCalibrateBelowHalfAPixel) {
  const auto pairs = Boards(13);
  if (pairs.size() < 13) GTEST_SKIP() << "opencv_stereo_calib not found under " << TROCAR_SHARED_DATA;
  const StereoCalibrationResult r = CalibrateStereo(pairs, {9, 6, 0.025});
  EXPECT_LT(r.rms_px, 0.5);
  EXPECT_GE(r.used.size(), 10u);
  EXPECT_EQ(r.used.size() + r.skipped.size(), pairs.size());
  // The sample's rig: cameras a few centimetres apart, the right one along −x of the left.
  EXPECT_GT(r.calibration.baseline_m(), 0.01);
  EXPECT_LT(r.calibration.baseline_m(), 0.2);
  EXPECT_NEAR(r.calibration.R_right_left.determinant(), 1.0, 1e-9);
  EXPECT_EQ(r.calibration.width, pairs[0].first.cols);
}

TEST(StereoCalibration, TooFewBoardsAndBadSpecsAreNamed) {
  const auto pairs = Boards(2);
  if (pairs.size() < 2) GTEST_SKIP() << "opencv_stereo_calib not found";
  try {
    (void)CalibrateStereo(pairs, {9, 6, 0.025});
    ADD_FAILURE() << "two pairs accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("found in 2 pairs; at least 3"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)CalibrateStereo(pairs, {1, 6, 0.025}), ConfigError);
  EXPECT_THROW((void)CalibrateStereo(pairs, {9, 6, -1.0}), ConfigError);
  EXPECT_THROW((void)CalibrateStereo(pairs, {9, 6, NAN}), ConfigError);
}

}  // namespace
}  // namespace trocar::perception
