# trocar::runtime: the one closed loop every job runs (a task -> the loop's parameters, a frame
# source, the simulated PSM, the clearance meter, the run record), and the jobs' inputs (scenario
# and online YAML, sequences).
trocar_add_module(runtime
  SOURCES src/task.cpp src/psm.cpp src/closed_loop.cpp src/sources.cpp src/simulated_run.cpp src/sequences.cpp
          src/run_record.cpp src/offline.cpp src/online.cpp src/scenario_yaml.cpp src/motion_quality.cpp
          src/closed_loop_bench.cpp src/scene_files.cpp
  PUBLIC_DEPS trocar::common trocar::control trocar::datasets trocar::mapping trocar::planning opencv_core nlohmann_json::nlohmann_json
  PRIVATE_DEPS trocar::perception opencv_imgproc opencv_imgcodecs yaml-cpp)
# trocar's shipped dVRK kinematics (DefaultArmFile, DefaultToolFile).
target_compile_definitions(trocar_runtime PRIVATE TROCAR_DATA_DIR="${CMAKE_SOURCE_DIR}/datasets")
