// A recording's sequence.json (datasets/sequence.hpp OpenSequence): the input is the index beside a
// valid calibration and no frame files; opened and read to the end (missing frames are skipped).
#include "fuzz_support.hpp"
#include "trocar/datasets/calibration_io.hpp"
#include "trocar/datasets/sequence.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path dir = [] {
    const std::filesystem::path d = trocar::fuzz::ScratchDir() / "rec";
    std::filesystem::create_directories(d / "frames");
    trocar::StereoCalibration c;
    c.width = 64;
    c.height = 48;
    c.left.K << 50, 0, 32, 0, 50, 24, 0, 0, 1;
    c.right = c.left;
    c.R_right_left.setIdentity();
    c.t_right_left_m = trocar::Vec3(-0.005, 0, 0);
    trocar::datasets::WriteStereoCalibration(d / "calibration.yaml", c, -1.0);
    return d;
  }();
  trocar::fuzz::WriteInput("rec/sequence.json", trocar::fuzz::Bytes(data, size));
  trocar::fuzz::Expect([&] {
    const auto seq = trocar::datasets::OpenSequence(dir);
    trocar::datasets::StereoFrame f;
    std::string problem;
    for (int i = 0; i < 10000 && seq->Next(&f, &problem) != trocar::datasets::ReadResult::kEnd; ++i) {
    }
  });
  return 0;
}
