// `trocar to-bag SEQUENCE OUT.bag`: any stereo sequence trocar reads (a recording, a SCARED
// keyframe, folders of pairs, a stereo video) as a ROS bag of raw stereo images and CameraInfo,
// which ROS tools (stereo_image_proc, rviz, Foxglove) and `trocar offline OUT.bag` read.
#include <iostream>
#include <memory>

#include "commands.hpp"
#include "trocar/runtime/sequences.hpp"
#include "trocar/common/status.hpp"

#if defined(TROCAR_HAVE_ROS)
#include "rosbag_sequence.hpp"
#endif

namespace trocar::cli {

Action AddToBagCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("to-bag", "A stereo sequence as a ROS bag (raw images and CameraInfo, stereo_image_proc's "
                                           "topics); needs trocar's ROS component");
  auto seq = std::make_shared<std::string>(), bag = std::make_shared<std::string>(), calib = std::make_shared<std::string>();
  auto compressed = std::make_shared<bool>(false);
  auto chunks = std::make_shared<std::string>("none");
  cmd->add_option("sequence", *seq, "Sequence (what `trocar offline` reads)")->required();
  cmd->add_option("bag", *bag, "Output bag (written whole: a temporary file renamed)")->required()->check(OutputFile());
  cmd->add_option("--calib", *calib, "Stereo calibration (default: the sequence's own)");
  cmd->add_flag("--compressed", *compressed, "sensor_msgs/CompressedImage (PNG) instead of raw images");
  cmd->add_option("--chunk-compression", *chunks, "The bag's chunk compression (rosbag record's --bz2 / --lz4)")
      ->check(CLI::IsMember({"none", "bz2", "lz4"}))
      ->capture_default_str();
  return [=] {
    if (!HaveRos()) {
      throw ConfigError("to-bag: this trocar was built without its ROS component (TROCAR_WITH_ROS; scripts/setup installs "
                       "Debian's ROS packages)");
    }
#if defined(TROCAR_HAVE_ROS)
    datasets::OpenOptions oo;
    oo.calibration = *calib;
    auto s = runtime::OpenAnySequence(*seq, oo);
    const long n = roslink::WriteStereoBag(s.get(), *bag, *compressed, 1.0, *chunks);
    std::cout << "{\"bag\": \"" << *bag << "\", \"frames\": " << n << "}" << std::endl;
#endif
    return 0;
  };
}

}  // namespace trocar::cli
