// The rosbag stereo reader (pipelines/ros rosbag_sequence.hpp OpenRosbagSequence): the input is a
// whole .bag file; its topics are detected, the calibration taken from its CameraInfo, and every
// frame read to the end. Seeds: two-frame 32x24 bags written by `trocar to-bag` (raw images, and
// PNG CompressedImage).
#include <dlfcn.h>

#include "fuzz_support.hpp"
#include "rosbag_sequence.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  // rosbag loads its encryptor plugin (pluginlib) at every open and unloads it at every close;
  // kept loaded here, an open costs milliseconds instead of 0.4 s of dynamic linking (the harness's
  // speed only: what is read is the same).
  static void* const plugin = ::dlopen("/usr/lib/x86_64-linux-gnu/ros/librosbag_default_encryption_plugins.so",
                                       RTLD_NOW | RTLD_NODELETE);
  (void)plugin;
  const std::filesystem::path bag = trocar::fuzz::WriteInput("in.bag", trocar::fuzz::Bytes(data, size));
  trocar::fuzz::Expect([&] {
    const auto seq = trocar::roslink::OpenRosbagSequence(bag);
    trocar::datasets::StereoFrame f;
    std::string problem;
    for (int i = 0; i < 10000 && seq->Next(&f, &problem) != trocar::datasets::ReadResult::kEnd; ++i) {
    }
  });
  return 0;
}
