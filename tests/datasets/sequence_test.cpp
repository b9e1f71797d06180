#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include "trocar/common/status.hpp"
#include "trocar/datasets/calibration_io.hpp"
#include "trocar/datasets/sequence.hpp"

namespace trocar::datasets {
namespace {

namespace fs = std::filesystem;
const fs::path kScared = fs::path(TROCAR_SHARED_DATA) / "scared_ds1_kf1";

fs::path FreshDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("trocar_seq_" + std::to_string(::getpid())) / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

StereoCalibration SmallCalibration(int w, int h) {
  StereoCalibration c;
  c.width = w;
  c.height = h;
  c.left.K << 100, 0, w / 2.0 - 0.5, 0, 100, h / 2.0 - 0.5, 0, 0, 1;
  c.right.K = c.left.K;
  c.left.distortion.assign(5, 0.0);
  c.right.distortion.assign(5, 0.0);
  c.t_right_left_m = Vec3(-0.0041, 0, 0);
  return c;
}

cv::Mat RandomImage(std::mt19937& rng, int w, int h) {
  cv::Mat m(h, w, CV_8UC3);
  cv::theRNG().state = rng();
  cv::randu(m, cv::Scalar::all(0), cv::Scalar::all(255));
  return m;
}

TEST(Sequence, RecordingRoundTripsImagesGroundTruthAndPoses) {
  std::mt19937 rng(20261213u);
  const fs::path dir = FreshDir("rec");
  const StereoCalibration calib = SmallCalibration(64, 48);
  std::vector<StereoFrame> written;
  {
    RecordingWriter w(dir, calib);
    for (long i = 0; i < 3; ++i) {
      StereoFrame f;
      f.index = i;
      f.stamp_s = 0.05 * i;
      f.left = RandomImage(rng, 64, 48);
      f.right = RandomImage(rng, 64, 48);
      f.depth_m = cv::Mat(48, 64, CV_32F, cv::Scalar(0.1 + 0.01 * i));
      f.depth_m.at<float>(3, 4) = NAN;
      f.labels = cv::Mat(48, 64, CV_16UC1, cv::Scalar(65));
      f.labels.at<std::uint16_t>(10, 10) = 1;
      f.instruments.push_back({1, Vec3(0.01, 0.02, -0.03), Vec3(0, 0, 0.08 + i), Vec3(0, 0, 0.07), 0.0025, 0.3});
      w.Append(f);
      written.push_back(f);
    }
  }
  auto seq = OpenSequence(dir);
  EXPECT_EQ(seq->size(), 3);
  EXPECT_LT((seq->calibration().t_right_left_m - calib.t_right_left_m).norm(), 1e-12);
  StereoFrame f;
  std::string problem;
  for (const StereoFrame& w : written) {
    ASSERT_EQ(seq->Next(&f, &problem), ReadResult::kFrame) << problem;
    EXPECT_EQ(f.index, w.index);
    EXPECT_DOUBLE_EQ(f.stamp_s, w.stamp_s);
    EXPECT_EQ(cv::norm(f.left, w.left, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(f.right, w.right, cv::NORM_INF), 0.0);
    EXPECT_TRUE(std::isnan(f.depth_m.at<float>(3, 4)));
    EXPECT_EQ(f.depth_m.at<float>(0, 0), w.depth_m.at<float>(0, 0));
    EXPECT_EQ(cv::norm(f.labels, w.labels, cv::NORM_INF), 0.0);
    ASSERT_EQ(f.instruments.size(), 1u);
    EXPECT_EQ(f.instruments[0].tip_C, w.instruments[0].tip_C);
    EXPECT_EQ(f.instruments[0].radius_m, w.instruments[0].radius_m);
  }
  EXPECT_EQ(seq->Next(&f, &problem), ReadResult::kEnd);
}

TEST(Sequence, ATruncatedFrameInTheMiddleIsReportedAndSkipped) {
  std::mt19937 rng(7u);
  const fs::path dir = FreshDir("pairs");
  fs::create_directories(dir / "left");
  fs::create_directories(dir / "right");
  WriteStereoCalibration(dir / "calibration.yaml", SmallCalibration(64, 48));
  for (int i = 0; i < 5; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "%03d.png", i);
    cv::imwrite((dir / "left" / name).string(), RandomImage(rng, 64, 48));
    cv::imwrite((dir / "right" / name).string(), RandomImage(rng, 64, 48));
  }
  fs::resize_file(dir / "left" / "002.png", 100);  // truncated
  auto seq = OpenSequence(dir);
  EXPECT_EQ(seq->size(), 5);
  std::vector<long> read;
  std::vector<std::string> problems;
  StereoFrame f;
  std::string problem;
  for (ReadResult r; (r = seq->Next(&f, &problem)) != ReadResult::kEnd;) {
    if (r == ReadResult::kFrame) read.push_back(f.index);
    else problems.push_back(problem);
  }
  EXPECT_EQ(read, (std::vector<long>{0, 1, 3, 4}));
  ASSERT_EQ(problems.size(), 1u);
  EXPECT_NE(problems[0].find("002.png"), std::string::npos) << problems[0];
}

TEST(Sequence, StackedAndSideBySideVideos) {
  std::mt19937 rng(3u);
  const fs::path dir = FreshDir("video");
  WriteStereoCalibration(dir / "endoscope_calibration.yaml", SmallCalibration(64, 48));
  for (const auto layout : {StereoLayout::kStacked, StereoLayout::kSideBySide}) {
    const fs::path path = dir / (layout == StereoLayout::kStacked ? "stacked.avi" : "sbs.avi");
    const cv::Size size = layout == StereoLayout::kStacked ? cv::Size(64, 96) : cv::Size(128, 48);
    cv::VideoWriter vw(path.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0, size);
    ASSERT_TRUE(vw.isOpened());
    for (int i = 0; i < 4; ++i) {
      // Left dark, right bright: the reader must split them the right way round.
      cv::Mat frame(size, CV_8UC3, cv::Scalar::all(40));
      const cv::Rect right = layout == StereoLayout::kStacked ? cv::Rect(0, 48, 64, 48) : cv::Rect(64, 0, 64, 48);
      frame(right).setTo(cv::Scalar::all(220));
      vw.write(frame);
    }
    vw.release();
    OpenOptions o;
    o.layout = layout;
    auto seq = OpenSequence(path, o);
    StereoFrame f;
    std::string problem;
    int n = 0;
    while (seq->Next(&f, &problem) == ReadResult::kFrame) {
      EXPECT_EQ(f.left.size(), cv::Size(64, 48));
      EXPECT_LT(cv::mean(f.left)[0], 80);
      EXPECT_GT(cv::mean(f.right)[0], 180);
      EXPECT_NEAR(f.stamp_s, n / 10.0, 1e-9);
      ++n;
    }
    EXPECT_EQ(n, 4);
  }
}

TEST(Sequence, TheSharedScaredKeyframeReadsWithItsCalibration) {
  OpenOptions o;
  o.calibration = kScared / "calib_ds1_kf1_test_calib.json";
  auto seq = OpenSequence(kScared, o);
  EXPECT_EQ(seq->calibration().width, 1280);
  StereoFrame f;
  std::string problem;
  ASSERT_EQ(seq->Next(&f, &problem), ReadResult::kFrame) << problem;
  EXPECT_EQ(f.left.size(), cv::Size(1280, 1024));
  EXPECT_EQ(f.right.size(), cv::Size(1280, 1024));
  EXPECT_EQ(seq->Next(&f, &problem), ReadResult::kEnd);
}

TEST(Sequence, MissingCalibrationEmptySequenceAndUnknownPathsAreInputErrors) {
  // The shared SCARED folder has no endoscope_calibration.yaml: the reader must say so.
  try {
    (void)OpenSequence(kScared);
    ADD_FAILURE() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("no calibration found"), std::string::npos) << e.what();
  }
  const fs::path empty = FreshDir("empty");
  fs::create_directories(empty / "left");
  fs::create_directories(empty / "right");
  EXPECT_THROW((void)OpenSequence(empty), ConfigError);
  EXPECT_THROW((void)OpenSequence(FreshDir("nothing")), ConfigError);
  EXPECT_THROW((void)OpenSequence(empty / "nope.mp4"), ConfigError);
  std::ofstream(FreshDir("badjson") / "sequence.json") << "{\"format\": 3";
  EXPECT_THROW((void)OpenSequence(fs::temp_directory_path() / ("trocar_seq_" + std::to_string(::getpid())) / "badjson"),
               ConfigError);
}

}  // namespace
}  // namespace trocar::datasets
