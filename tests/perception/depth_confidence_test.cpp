// The depth confidence against analytic cases: an exact disparity, a disparity with known
// Gaussian noise, saturated pixels in either view, unknown pixels.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "test_config.hpp"
#include "trocar/perception/depth_confidence.hpp"
#include "trocar/perception/stereo_depth.hpp"

namespace trocar::perception {
namespace {

struct Pair {
  cv::Mat left, right, disparity;
};

Pair Textured(std::mt19937& rng, float d, float noise_px) {
  Pair p;
  p.left.create(120, 160, CV_8UC3);
  cv::theRNG().state = rng();
  cv::randu(p.left, cv::Scalar::all(20), cv::Scalar::all(230));
  p.right = p.left.clone();
  p.disparity.create(p.left.size(), CV_32F);
  std::normal_distribution<float> n(0.0f, noise_px);
  for (int v = 0; v < p.disparity.rows; ++v)
    for (int u = 0; u < p.disparity.cols; ++u) p.disparity.at<float>(v, u) = d + (noise_px > 0 ? n(rng) : 0.0f);
  return p;
}

TEST(DepthConfidence, AnExactDisparityIsFullyConfidentAwayFromTheBorder) {
  std::mt19937 rng(test::Seed());
  Pair p = Textured(rng, 20.0f, 0.0f);
  const cv::Mat c = DepthConfidence(p.left, p.right, &p.disparity, DepthConfidenceParams{});
  EXPECT_FLOAT_EQ(c.at<float>(60, 80), 1.0f);
  // At a corner the 5 × 5 window holds 9 known pixels of 25: the known fraction.
  EXPECT_NEAR(c.at<float>(0, 0), 9.0f / 25.0f, 1e-6);
}

// Disparity noise σ at d: the confidence is 1 / (1 + (s / (e½ · d))²) with s the window's sample
// standard deviation (population form), whose expectation for 25 Gaussian samples is about
// σ·√(24/25)·(1 − 1/(4·24)); over many pixels the mean confidence matches that within 5 %.
TEST(DepthConfidence, FollowsThePredictedRelativeErrorOfNoisyDisparity) {
  std::mt19937 rng(test::Seed() + 1);
  for (const float sigma : {0.05f, 0.2f, 0.5f}) {
    SCOPED_TRACE(::testing::Message() << "sigma " << sigma);
    Pair p = Textured(rng, 20.0f, sigma);
    const cv::Mat c = DepthConfidence(p.left, p.right, &p.disparity, DepthConfidenceParams{});
    const double s = sigma * std::sqrt(24.0 / 25.0) * (1.0 - 1.0 / 96.0);
    const double q = s / (0.01 * 20.0), expect = 1.0 / (1.0 + q * q);
    const double mean = cv::mean(c(cv::Rect(10, 10, 140, 100)))[0];
    EXPECT_NEAR(mean, expect, 0.05 * expect + 0.01);
  }
}

TEST(DepthConfidence, SaturatedPixelsInEitherViewHaveNoConfidence) {
  std::mt19937 rng(test::Seed() + 2);
  Pair p = Textured(rng, 20.0f, 0.0f);
  p.left(cv::Rect(40, 40, 10, 10)).setTo(cv::Scalar(255, 255, 255));   // a highlight in the left view
  p.right(cv::Rect(100, 80, 10, 10)).setTo(cv::Scalar(40, 252, 40));  // one channel saturated in the right
  p.disparity.at<float>(5, 5) = std::numeric_limits<float>::quiet_NaN();
  DepthConfidenceParams exclude;
  exclude.exclude_saturated = true;
  const cv::Mat c = DepthConfidence(p.left, p.right, &p.disparity, exclude);
  // Left highlight with its 1-px rim.
  EXPECT_TRUE(std::isnan(p.disparity.at<float>(45, 45)));
  EXPECT_TRUE(std::isnan(p.disparity.at<float>(39, 39)));
  EXPECT_FALSE(std::isnan(p.disparity.at<float>(37, 37)));
  // The right one is seen by the left pixels 20 px to its right.
  EXPECT_TRUE(std::isnan(p.disparity.at<float>(85, 125)));
  EXPECT_FALSE(std::isnan(p.disparity.at<float>(85, 105)));
  EXPECT_EQ(c.at<float>(45, 45), 0.0f);
  EXPECT_EQ(c.at<float>(85, 125), 0.0f);
  EXPECT_EQ(c.at<float>(5, 5), 0.0f);
  const DepthConfidenceParams keep;  // the default: their depth stays, with confidence 0
  Pair q = Textured(rng, 20.0f, 0.0f);
  q.left(cv::Rect(40, 40, 10, 10)).setTo(cv::Scalar(255, 255, 255));
  const cv::Mat c2 = DepthConfidence(q.left, q.right, &q.disparity, keep);
  EXPECT_FALSE(std::isnan(q.disparity.at<float>(45, 45)));
  EXPECT_EQ(c2.at<float>(45, 45), 0.0f);
}

}  // namespace
}  // namespace trocar::perception
