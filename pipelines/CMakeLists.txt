# The `trocar` command: thin subcommands composing the module libraries.
add_executable(trocar src/main.cpp src/info_command.cpp src/modulate_command.cpp src/json_input.cpp
                      src/depthmap_command.cpp src/scene_io.cpp src/depthmap_regress_command.cpp
                      src/dtr_command.cpp src/perception_commands.cpp
                      src/sim_command.cpp src/scenario_yaml.cpp
                      src/closed_loop.cpp src/run_outputs.cpp src/demo_command.cpp
                      src/offline.cpp src/offline_command.cpp src/online.cpp src/online_command.cpp)
trocar_target_defaults(trocar)
target_compile_definitions(trocar PRIVATE TROCAR_DATA_DIR="${CMAKE_SOURCE_DIR}/datasets")
target_link_libraries(trocar PRIVATE trocar::common trocar::control trocar::perception trocar::datasets
                                     opencv_imgproc opencv_calib3d CLI11::CLI11 yaml-cpp
                                     nlohmann_json::nlohmann_json)
install(TARGETS trocar EXPORT trocarTargets RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
