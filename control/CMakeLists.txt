# trocar::control: the task state machine, the arm port and a simulated RCM arm, the multi-rate
# scheduler, the planner threads of the task, and the perception–mapping front end of the loop.
trocar_add_module(control
  SOURCES src/task_fsm.cpp src/simulated_arm.cpp src/scheduler.cpp src/task_controller.cpp
          src/world_model.cpp
  PUBLIC_DEPS trocar::common trocar::mapping trocar::planning trocar::perception opencv_core
  PRIVATE_DEPS opencv_imgproc opencv_calib3d)
