// Stereo calibrations (datasets/calibration_io.hpp) in the three formats OpenCV's FileStorage
// reads: the first byte picks YAML, JSON or XML, the rest is the file.
#include "fuzz_support.hpp"
#include "trocar/datasets/calibration_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  static const char* const kExt[] = {"calib.yaml", "calib.json", "calib.xml"};
  const auto p = trocar::fuzz::WriteInput(kExt[data[0] % 3], trocar::fuzz::Bytes(data + 1, size - 1));
  trocar::fuzz::Expect([&] { (void)trocar::datasets::ReadStereoCalibration(p); });
  return 0;
}
