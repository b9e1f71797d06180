// `trocar offline SEQUENCE --out DIR`: a recorded stereo sequence through perception and mapping,
// frame by frame (depth, labels, instrument capsules, map snapshots, RCM depth maps), with the
// commanded tool's task planned against it; a rerun resumes without redoing finished frames.
#include <nlohmann/json.hpp>

#include <filesystem>
#include <iostream>
#include <memory>

#include "commands.hpp"
#include "progress_bar.hpp"
#include "trocar/runtime/offline.hpp"
#include "trocar/runtime/psm.hpp"
#include "trocar/runtime/run_record.hpp"
#include "trocar/common/status.hpp"

#if defined(TROCAR_HAVE_ROS)
#include "output_bag.hpp"
#endif

namespace trocar::cli {

Action AddOfflineCommand(CLI::App& app) {
  namespace fs = std::filesystem;
  auto* cmd = app.add_subcommand("offline", "A recorded stereo sequence: per-frame depth, labels, instruments, maps; the "
                                            "task planned against it; the report (resumable)");
  auto o = std::make_shared<runtime::OfflineOptions>();
  auto seq = std::make_shared<std::string>(), out = std::make_shared<std::string>(),
       calib = std::make_shared<std::string>(), task = std::make_shared<std::string>(),
       arm = std::make_shared<std::string>(runtime::DefaultArmFile().string()),
       tool = std::make_shared<std::string>(runtime::DefaultToolFile().string());
  cmd->add_option("sequence", *seq,
                  "Sequence: a recording (sequence.json), a SCARED keyframe folder, left/ and right/ folders, or a "
                  "stereo video")
      ->required();
  cmd->add_option("--out", *out, "Output folder (frames/NNNNNN/, metrics.json, report.html, ...)")
      ->required()
      ->check(OutputFolder());
  cmd->add_option("--calib", *calib, "Stereo calibration (default: the sequence's own)");
  cmd->add_option("--task", *task,
                  "Task file (YAML), or a scenario YAML giving the endoscope pose, commanded instrument and task "
                  "(default: the recording's scenario.yaml, else derived from the first frame)");
  cmd->add_option("--arm", *arm, "dVRK arm kinematics (JSON)")->capture_default_str();
  cmd->add_option("--tool", *tool, "dVRK tool kinematics (JSON)")->capture_default_str();
  cmd->add_option("--working-width", o->working_width, "Stereo matching width [px]")->check(FiniteIn(16, 8192))
      ->capture_default_str();
  cmd->add_option("--latency", o->latency_s, "Arm command latency [s]")->check(FiniteIn(0, 10))->capture_default_str();
  cmd->add_option("--overlay-every", o->overlay_every, "Keep a frame with overlays every N frames (0: none)")
      ->check(FiniteIn(0, 1e6))->capture_default_str();
  cmd->add_option("--checkpoint-every", o->checkpoint_every,
                  "Save the front end's state every N frames (a resumed run redoes at most N - 1)")
      ->check(FiniteIn(1, 1e6))->capture_default_str();
  cmd->add_option("--max-frames", o->max_frames, "Read at most N frames (default: all)");
  cmd->add_flag("--restart", o->restart, "Discard an earlier run in --out instead of resuming it");
  cmd->add_option("--left-topic", o->left_topic, "ROS bag: the left image topic (default: detected)");
  cmd->add_option("--right-topic", o->right_topic, "ROS bag: the right image topic (default: detected)");
  auto bag = std::make_shared<bool>(false);
  cmd->add_flag("--bag", *bag,
                "Also write the outputs as a ROS bag, DIR/outputs.bag (depth, instruments, trajectories, FSM state; "
                "needs trocar's ROS component)");
  return [o, seq, out, calib, task, arm, tool, bag] {
    if (*bag && !HaveRos()) {
      throw ConfigError("offline --bag: this trocar was built without its ROS component (TROCAR_WITH_ROS)");
    }
    o->sequence = *seq;
    o->out = *out;
    o->calibration = *calib;
    o->task_file = *task;
    o->arm_file = *arm;
    o->tool_file = *tool;
    ProgressBar bar("frames");
    const runtime::OfflineResult r = runtime::RunOffline(*o, [&](long done, std::optional<long> total) {
      bar.Update(static_cast<double>(done), static_cast<double>(total.value_or(done)));
    });
    bar.Finish();
    nlohmann::json metrics = runtime::WriteOfflineOutputs(*o, r);
#if defined(TROCAR_HAVE_ROS)
    if (*bag) {
      const roslink::OutputBagCounts n = roslink::WriteOutputBag(o->out, o->out / "outputs.bag");
      metrics["bag"] = {{"file", (o->out / "outputs.bag").string()}, {"frames", n.frames}, {"planned", n.planned},
                        {"executed", n.executed}, {"transitions", n.transitions}};
    }
#endif
    std::cout << metrics.dump() << std::endl;
    return runtime::TaskExitCode("offline", r.loop);  // 0 only when the task completed, as demo and online
  };
}

}  // namespace trocar::cli
