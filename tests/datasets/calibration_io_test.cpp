#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "trocar/common/status.hpp"
#include "trocar/datasets/calibration_io.hpp"

namespace trocar::datasets {
namespace {

const std::filesystem::path kScaredCalib =
    std::filesystem::path(TROCAR_SHARED_DATA) / "scared_ds1_kf1" / "calib_ds1_kf1_test_calib.json";

std::filesystem::path TempDir() {
  auto d = std::filesystem::temp_directory_path() / ("trocar_calib_" + std::to_string(::getpid()));
  std::filesystem::create_directories(d);
  return d;
}

TEST(CalibrationIo, ReadsTheScaredJsonInMetres) {
  const StereoCalibration c = ReadStereoCalibration(kScaredCalib);
  EXPECT_EQ(c.width, 1280);
  EXPECT_EQ(c.height, 1024);
  EXPECT_NEAR(c.left.K(0, 0), 1035.30811, 1e-3);
  EXPECT_NEAR(c.right.K(0, 2), 688.361877, 1e-3);
  EXPECT_EQ(c.left.distortion.size(), 5u);
  EXPECT_NEAR(c.t_right_left_m.x(), -4.14339018e-3, 1e-9);  // stored as mm (1x3)
  EXPECT_NEAR(c.baseline_m(), 4.1435e-3, 1e-6);
}

TEST(CalibrationIo, RoundTripsThroughYamlXmlAndJson) {
  const StereoCalibration c = ReadStereoCalibration(kScaredCalib);
  for (const char* ext : {".yaml", ".xml", ".json"}) {
    const auto path = TempDir() / (std::string("calib") + ext);
    WriteStereoCalibration(path, c, 0.25);
    const StereoCalibration r = ReadStereoCalibration(path);
    EXPECT_EQ(r.width, c.width);
    EXPECT_EQ(r.height, c.height);
    EXPECT_LT((r.left.K - c.left.K).norm(), 1e-9) << ext;
    EXPECT_LT((r.R_right_left - c.R_right_left).norm(), 1e-12) << ext;
    EXPECT_LT((r.t_right_left_m - c.t_right_left_m).norm(), 1e-12) << ext;
    EXPECT_EQ(r.right.distortion, c.right.distortion) << ext;
  }
}

// A camera without distortion coefficients (the distortion-free model) is written as its five
// zeros and reads back as that model (found by the fuzz harness of recordings: OpenCV threw on the
// empty matrix).
TEST(CalibrationIo, NoDistortionIsWrittenAsFiveZeros) {
  StereoCalibration c = ReadStereoCalibration(kScaredCalib);
  c.left.distortion.clear();
  c.right.distortion.clear();
  for (const char* ext : {".yaml", ".xml", ".json"}) {
    const auto path = TempDir() / (std::string("nodist") + ext);
    WriteStereoCalibration(path, c, -1.0);
    const StereoCalibration r = ReadStereoCalibration(path);
    EXPECT_EQ(r.left.distortion, std::vector<double>(5, 0.0)) << ext;
    EXPECT_EQ(r.right.distortion, std::vector<double>(5, 0.0)) << ext;
  }
}

void ExpectError(const std::string& yaml, const std::string& fragment) {
  const auto path = TempDir() / "bad.yaml";
  std::ofstream(path) << "%YAML:1.0\n---\n" << yaml;
  try {
    (void)ReadStereoCalibration(path);
    ADD_FAILURE() << "no error for: " << yaml;
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("bad.yaml"), std::string::npos) << e.what();
  }
}

const std::string kK = "!!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1000., 0., 320., 0., 1000., 240., 0., 0., 1. ]\n";
const std::string kD = "!!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n";
const std::string kR = "!!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\n";
const std::string kT31 = "!!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ -4.1, 0., 0. ]\n";

TEST(CalibrationIo, ScaredYamlKeysWithA3x1T) {
  const auto path = TempDir() / "endoscope_calibration.yaml";
  std::ofstream(path) << "%YAML:1.0\n---\nM1: " << kK << "D1: " << kD << "M2: " << kK << "D2: " << kD << "R: " << kR
                      << "T: " << kT31;
  const StereoCalibration c = ReadStereoCalibration(path);
  EXPECT_NEAR(c.t_right_left_m.x(), -4.1e-3, 1e-12);
  EXPECT_EQ(c.width, 0);  // no size in the file: taken from the images
}

TEST(CalibrationIo, ErrorsNameTheFileAndTheKey) {
  ExpectError("K1: " + kK + "D1: " + kD + "K2: " + kK + "D2: " + kD + "R: " + kR, "T: missing");
  ExpectError("K1: " + kK + "D1: " + kD + "D2: " + kD + "R: " + kR + "T: " + kT31, "K2 or M2: missing");
  ExpectError("K1: " + kR.substr(0, 0) + kD + "D1: " + kD + "K2: " + kK + "D2: " + kD + "R: " + kR + "T: " + kT31,
              "K1: expected a 3x3 camera matrix, got 1x5");
  ExpectError("K1: " + kK + "D1: " + kK + "K2: " + kK + "D2: " + kD + "R: " + kR + "T: " + kT31, "D1: expected a 1xN");
  ExpectError("K1: " + kK + "D1: " + kD + "K2: " + kK + "D2: " + kD + "R: " + kK + "T: " + kT31, "R: not a rotation");
  ExpectError("K1: " + kK + "D1: " + kD + "K2: " + kK + "D2: " + kD + "R: " + kR + "T: " + kT31 + "length_unit: m\n",
              "T: baseline 4.1");
  ExpectError("K1: " + kK + "D1: " + kD + "K2: " + kK + "D2: " + kD + "R: " + kR + "T: " + kT31 + "length_unit: inch\n",
              "length_unit");
  EXPECT_THROW((void)ReadStereoCalibration(TempDir() / "missing.yaml"), ConfigError);
  // Implausible values (the shared bad inputs: cx = 10^6, distortion 10^10) that made the
  // rectification allocate gigabytes or abort inside OpenCV.
  const std::string rest = "K2: " + kK + "D2: " + kD + "R: " + kR + "T: " + kT31;
  const std::string size = "image_width: 640\nimage_height: 480\n";
  std::string far_cx = kK;
  far_cx.replace(far_cx.find("320."), 4, "1e6");
  ExpectError("K1: " + far_cx + "D1: " + kD + rest + size, "K1: principal point (1000000.000000, 240.000000) outside the 640x480 image");
  std::string huge_d = kD;
  huge_d.replace(huge_d.find("0., 0., 0., 0., 0."), 18, "1e10, 0., 0., 0., 0.");
  ExpectError("K1: " + kK + "D1: " + huge_d + rest, "D1: coefficient 0 = 10000000000.000000 is outside [-1000, 1000]");
  std::string long_f = kK;
  long_f.replace(long_f.find("1000., 0., 320."), 15, "1e7, 0., 320.");
  ExpectError("K1: " + long_f + "D1: " + kD + rest, "K1: focal length");
}

}  // namespace
}  // namespace trocar::datasets
