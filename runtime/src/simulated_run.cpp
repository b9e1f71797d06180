#include "trocar/runtime/simulated_run.hpp"

#include "trocar/datasets/simulated_endoscope.hpp"

namespace trocar::runtime {

ClosedLoopResult RunSimulated(const SimulatedRunOptions& o, const LoopHooks& hooks) {
  const datasets::Scenario sc =
      datasets::RenderedScenario(o.scenario, o.render_width > 0 ? o.render_width : o.working_width, o.goal_W);
  SimulatedSource source(sc, o.faults);
  CommandedTask task = TaskFromScenario(sc, "scenario");
  task.tip0_W = source.camera().first_tip_W();
  const std::unique_ptr<control::SimulatedRcmArm> psm =
      MakeSimulatedPsm(o.arm_file, o.tool_file, task.trocar_W, task.task.goal_W, task.tip0_W, o.latency_s,
                       "scenario: instrument '" + source.camera().tool().name + "'");
  control::ArmPort* arm = o.external_arm != nullptr ? o.external_arm : psm.get();
  FrontEndOptions fe;
  fe.working_width = o.working_width;
  fe.map_resolution_m = o.map_resolution_m;
  ClosedLoop loop(task, FrontEndParams(fe, task), TaskParamsFor(task, o.map_resolution_m), &source, arm, o.loop);
  return loop.Run(hooks);
}

}  // namespace trocar::runtime
