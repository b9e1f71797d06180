// trocar: one executable, one subcommand per job (DESIGN.md "What a user runs").
#include <exception>
#include <iostream>
#include <map>
#include <string>

#include "commands.hpp"
#include "trocar/common/status.hpp"
#include "trocar/common/version.hpp"

#if defined(TROCAR_HAVE_ROS)
#include "rosbag_sequence.hpp"
#endif
#include "trocar/runtime/sequences.hpp"

const char* const trocar::cli::kVersionString = trocar::kVersion;

bool trocar::cli::HaveRos() {
#if defined(TROCAR_HAVE_ROS)
  return true;
#else
  return false;
#endif
}

void trocar::cli::RegisterComponents() {
#if defined(TROCAR_HAVE_ROS)
  trocar::runtime::RegisterSequenceOpener(".bag", [](const std::filesystem::path& path, const trocar::datasets::OpenOptions& o,
                                                     const trocar::runtime::BagTopics& topics) {
    trocar::roslink::RosbagOptions ro;
    ro.calibration = o.calibration;
    ro.topics.left_image = topics.left;
    ro.topics.right_image = topics.right;
    return trocar::roslink::OpenRosbagSequence(path, ro);
  });
#endif
}

int main(int argc, char** argv) {
  trocar::cli::RegisterComponents();
  CLI::App app{"trocar: perception and motion planning for laparoscopic assistant instruments"};
  app.set_version_flag("--version", std::string("trocar ") + trocar::kVersion);
  // At most one subcommand; "none" is reported after parsing, so that an unknown option is named
  // first ("--bogus was not expected" rather than "a subcommand is required").
  app.require_subcommand(0, 1);

  std::map<const CLI::App*, trocar::cli::Action> actions;
  const auto add = [&](trocar::cli::Action action) {
    actions.emplace(app.get_subcommands({}).back(), std::move(action));
  };
  add(trocar::cli::AddInfoCommand(app));
  add(trocar::cli::AddModulateCommand(app));
  add(trocar::cli::AddDepthmapCommand(app));
  add(trocar::cli::AddDepthmapRegressCommand(app));
  add(trocar::cli::AddDtrCommand(app));
  add(trocar::cli::AddDepthCommand(app));
  add(trocar::cli::AddSegmentCommand(app));
  add(trocar::cli::AddCalibrateCommand(app));
  add(trocar::cli::AddSimCommand(app));
  add(trocar::cli::AddDemoCommand(app));
  add(trocar::cli::AddOfflineCommand(app));
  add(trocar::cli::AddOnlineCommand(app));
  add(trocar::cli::AddToBagCommand(app));
  add(trocar::cli::AddBenchCommand(app));

  // CLI11 reports an unknown first word as "A subcommand is required"; name it instead.
  const auto is_subcommand = [&](const std::string& word) {
    for (const CLI::App* sub : app.get_subcommands({})) {
      if (sub->check_name(word)) return true;
    }
    return false;
  };
  if (argc > 1 && argv[1][0] != '-' && !is_subcommand(argv[1])) {
    std::cerr << "trocar: error: unknown subcommand '" << argv[1] << "' (known:";
    for (const CLI::App* sub : app.get_subcommands({})) std::cerr << " " << sub->get_name();
    std::cerr << ")\nRun 'trocar --help' for more information.\n";
    return trocar::cli::kExitUsage;
  }

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "trocar: error: " << e.what() << "\nRun 'trocar --help' for more information.\n";
    return trocar::cli::kExitUsage;
  }

  for (const auto& [sub, action] : actions) {
    if (sub->parsed()) {
      try {
        return action();
      } catch (const trocar::ConfigError& e) {
        std::cerr << "trocar " << sub->get_name() << ": error: " << e.what() << "\n";
        return trocar::cli::kExitUsage;
      } catch (const std::exception& e) {
        std::cerr << "trocar " << sub->get_name() << ": error: " << e.what() << "\n";
        return trocar::cli::kExitFailure;
      }
    }
  }
  std::cerr << "trocar: error: a subcommand is required\nRun 'trocar --help' for more information.\n";
  return trocar::cli::kExitUsage;
}
