#include "sequences.hpp"

#include "trocar/common/status.hpp"

#if defined(TROCAR_HAVE_ROS)
#include "rosbag_sequence.hpp"
#endif

namespace trocar::cli {

bool HaveRos() {
#if defined(TROCAR_HAVE_ROS)
  return true;
#else
  return false;
#endif
}

std::unique_ptr<datasets::StereoSequence> OpenAnySequence(const std::filesystem::path& path,
                                                          const datasets::OpenOptions& options,
                                                          const BagTopics& topics) {
  if (path.extension() == ".bag") {
#if defined(TROCAR_HAVE_ROS)
    roslink::RosbagOptions ro;
    ro.calibration = options.calibration;
    ro.topics.left_image = topics.left;
    ro.topics.right_image = topics.right;
    return roslink::OpenRosbagSequence(path, ro);
#else
    throw InputError(path.string() + ": a ROS bag, but this trocar was built without its ROS component "
                     "(TROCAR_WITH_ROS; scripts/setup installs Debian's ROS packages)");
#endif
  }
  if (!topics.left.empty() || !topics.right.empty()) {
    throw InputError(path.string() + ": --left-topic/--right-topic apply to ROS bags only");
  }
  return datasets::OpenSequence(path, options);
}

}  // namespace trocar::cli
