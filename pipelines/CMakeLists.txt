# The `trocar` command: thin subcommands composing the module libraries.
add_executable(trocar src/main.cpp src/info_command.cpp src/modulate_command.cpp
                      src/depthmap_command.cpp src/depthmap_regress_command.cpp
                      src/dtr_command.cpp src/perception_commands.cpp src/sim_command.cpp src/progress_bar.cpp
                      src/demo_command.cpp src/offline_command.cpp src/bag_command.cpp src/online_command.cpp
                      src/bench_command.cpp)
trocar_target_defaults(trocar)
target_link_libraries(trocar PRIVATE trocar::common trocar::mapping trocar::planning trocar::control trocar::perception
                                     trocar::datasets trocar::runtime opencv_core opencv_imgcodecs CLI11::CLI11
                                     nlohmann_json::nlohmann_json)
install(TARGETS trocar EXPORT trocarTargets RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# ---- the optional ROS 1 component (pipelines/ros) ----
set(TROCAR_HAVE_ROS OFF)
if(NOT TROCAR_WITH_ROS STREQUAL "OFF")
  # Debian's rosbag_storage CMake package pulls pluginlib's ament extras, which run Python with
  # ament_package: the system interpreter has it, a pyenv one first on PATH does not.
  find_program(TROCAR_ROS_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
  if(TROCAR_ROS_PYTHON)
    set(Python3_EXECUTABLE ${TROCAR_ROS_PYTHON})
  endif()
  find_program(TROCAR_GENCPP gen_cpp.py PATHS /usr/lib/gencpp NO_DEFAULT_PATH)
  find_path(TROCAR_GENCPP_TEMPLATES msg.h.template PATHS /usr/share/gencpp NO_DEFAULT_PATH)
  set(_ros_ok TRUE)
  foreach(pkg roscpp rosbag_storage sensor_msgs geometry_msgs visualization_msgs std_msgs)
    find_package(${pkg} QUIET)
    if(NOT ${pkg}_FOUND)
      set(_ros_ok FALSE)
      list(APPEND _ros_missing ${pkg})
    endif()
  endforeach()
  # actionlib: its CMake package needs catkin (genmsg's extras), which Debian does not ship: the
  # library and the headers are found directly.
  find_library(TROCAR_ACTIONLIB_LIBRARY actionlib)
  find_path(TROCAR_ACTIONLIB_INCLUDE actionlib/server/simple_action_server.h)
  find_path(TROCAR_ACTIONLIB_MSGS_INCLUDE actionlib_msgs/GoalStatusArray.h)
  find_program(TROCAR_GENACTION genaction.py PATHS /usr/lib/actionlib_msgs NO_DEFAULT_PATH)
  if(NOT TROCAR_ACTIONLIB_LIBRARY OR NOT TROCAR_ACTIONLIB_INCLUDE OR NOT TROCAR_ACTIONLIB_MSGS_INCLUDE OR NOT TROCAR_GENACTION)
    set(_ros_ok FALSE)
    list(APPEND _ros_missing "libactionlib-dev")
  endif()
  if(NOT TROCAR_ROS_PYTHON OR NOT TROCAR_GENCPP OR NOT TROCAR_GENCPP_TEMPLATES)
    set(_ros_ok FALSE)
    list(APPEND _ros_missing "python3-gencpp")
  endif()
  if(_ros_ok)
    set(TROCAR_HAVE_ROS ON)
    add_subdirectory(ros)
    target_link_libraries(trocar PRIVATE trocar_ros)
    target_compile_definitions(trocar PRIVATE TROCAR_HAVE_ROS=1)
    message(STATUS "trocar: ROS component on (pipelines/ros)")
  elseif(TROCAR_WITH_ROS STREQUAL "ON")
    message(FATAL_ERROR "TROCAR_WITH_ROS=ON but not found: ${_ros_missing} (scripts/setup installs them)")
  else()
    message(STATUS "trocar: ROS component off (not found: ${_ros_missing})")
  endif()
endif()
set(TROCAR_HAVE_ROS ${TROCAR_HAVE_ROS} PARENT_SCOPE)
