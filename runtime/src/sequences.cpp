#include "trocar/runtime/sequences.hpp"

#include <map>
#include <mutex>

#include "trocar/common/status.hpp"

namespace trocar::runtime {
namespace {

std::mutex& OpenersMutex() {
  static std::mutex mu;
  return mu;
}
std::map<std::string, SequenceOpener>& Openers() {
  static std::map<std::string, SequenceOpener> openers;
  return openers;
}

}  // namespace

void RegisterSequenceOpener(const std::string& extension, SequenceOpener opener) {
  std::lock_guard<std::mutex> lock(OpenersMutex());
  Openers()[extension] = std::move(opener);
}

bool HaveSequenceOpener(const std::string& extension) {
  std::lock_guard<std::mutex> lock(OpenersMutex());
  return Openers().count(extension) > 0;
}

std::unique_ptr<datasets::StereoSequence> OpenAnySequence(const std::filesystem::path& path,
                                                          const datasets::OpenOptions& options,
                                                          const BagTopics& topics) {
  const std::string ext = path.extension().string();
  SequenceOpener opener;
  {
    std::lock_guard<std::mutex> lock(OpenersMutex());
    if (const auto it = Openers().find(ext); it != Openers().end()) opener = it->second;
  }
  if (opener) return opener(path, options, topics);
  if (ext == ".bag") {
    throw ConfigError(path.string() + ": a ROS bag, but this trocar was built without its ROS component "
                     "(TROCAR_WITH_ROS; scripts/setup installs Debian's ROS packages)");
  }
  if (!topics.left.empty() || !topics.right.empty()) {
    throw ConfigError(path.string() + ": --left-topic/--right-topic apply to ROS bags only");
  }
  return datasets::OpenSequence(path, options);
}

}  // namespace trocar::runtime
