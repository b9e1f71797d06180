// `trocar info`: what this build is, as one line of JSON (for bug reports and CI logs).
#include <Eigen/Core>
#include <iostream>

#include "commands.hpp"
#include "trocar/common/version.hpp"

namespace trocar::cli {

Action AddInfoCommand(CLI::App& app) {
  app.add_subcommand("info", "Print the version and build configuration as JSON");
  return [] {
    std::cout << "{\"version\":\"" << kVersion << "\",\"compiler\":\"" << __VERSION__
              << "\",\"cplusplus\":" << __cplusplus << ",\"eigen\":\"" << EIGEN_WORLD_VERSION << "."
              << EIGEN_MAJOR_VERSION << "." << EIGEN_MINOR_VERSION << "\",\"assertions\":"
#ifdef NDEBUG
              << "false"
#else
              << "true"
#endif
              << ",\"ros\":" << (HaveRos() ? "true" : "false") << "}\n";
    return kExitOk;
  };
}

}  // namespace trocar::cli
