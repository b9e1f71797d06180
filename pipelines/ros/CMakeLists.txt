# trocar's optional ROS 1 component (Debian 12's ROS packages): conversions, the rosbag sequence
# reader and output writer, the CRTK arm bridge, and the nodes. Nothing here is linked into an
# algorithm library; the trocar command links trocar_ros only to read and write bags.

# crtk_msgs/operating_state (the dVRK's <arm>/operating_state) is not packaged by Debian: its C++
# header is generated from msg/crtk_msgs/operating_state.msg by gencpp, which checks it against
# std_msgs/Header (msg/std_msgs/Header.msg, the canonical text: MD5 2176decaecbce78abc3b96ef049fabed,
# the same as Debian's std_msgs/Header.h). The generated MD5 b1bd4021639d9d9c5fbfff78d6ff3158 is
# the dVRK's.
#
# octomap_msgs/Octomap (octomap_server's map message, which RViz's OctoMap plugin displays) is not
# packaged by Debian either: msg/octomap_msgs/Octomap.msg is its definition, its generated MD5
# 9a45536b45c5e409cd49f04bb2d9999f the upstream one.
set(_gen ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(_gen_headers)
foreach(_m crtk_msgs/operating_state octomap_msgs/Octomap)
  get_filename_component(_pkg ${_m} DIRECTORY)
  add_custom_command(
    OUTPUT ${_gen}/${_m}.h
    COMMAND ${TROCAR_ROS_PYTHON} ${TROCAR_GENCPP} -p ${_pkg} -o ${_gen}/${_pkg}
            -I ${_pkg}:${CMAKE_CURRENT_SOURCE_DIR}/msg/${_pkg} -I std_msgs:${CMAKE_CURRENT_SOURCE_DIR}/msg/std_msgs
            -e ${TROCAR_GENCPP_TEMPLATES} ${CMAKE_CURRENT_SOURCE_DIR}/msg/${_m}.msg
    DEPENDS msg/${_m}.msg msg/std_msgs/Header.msg
    COMMENT "gencpp: ${_m}")
  list(APPEND _gen_headers ${_gen}/${_m}.h)
endforeach()
# trocar_msgs/Task.action (the planner's /trocar/task action): genaction.py (Debian's actionlib_msgs)
# writes its seven messages, gencpp their headers; actionlib_msgs' GoalID and GoalStatus
# definitions (Debian packages only their headers) are msg/actionlib_msgs/, MD5s equal to Debian's.
set(_action_msgs ${CMAKE_CURRENT_BINARY_DIR}/action_msg/trocar_msgs)
set(_action_cmds COMMAND ${TROCAR_ROS_PYTHON} ${TROCAR_GENACTION} -o ${_action_msgs}
                 ${CMAKE_CURRENT_SOURCE_DIR}/action/trocar_msgs/Task.action)
foreach(_m TaskGoal TaskResult TaskFeedback TaskActionGoal TaskActionResult TaskActionFeedback TaskAction)
  list(APPEND _action_cmds COMMAND ${TROCAR_ROS_PYTHON} ${TROCAR_GENCPP} -p trocar_msgs -o ${_gen}/trocar_msgs
       -I trocar_msgs:${_action_msgs} -I actionlib_msgs:${CMAKE_CURRENT_SOURCE_DIR}/msg/actionlib_msgs
       -I std_msgs:${CMAKE_CURRENT_SOURCE_DIR}/msg/std_msgs -e ${TROCAR_GENCPP_TEMPLATES} ${_action_msgs}/${_m}.msg)
  list(APPEND _gen_headers ${_gen}/trocar_msgs/${_m}.h)
endforeach()
add_custom_command(OUTPUT ${_gen}/trocar_msgs/TaskAction.h ${_gen}/trocar_msgs/TaskGoal.h ${_gen}/trocar_msgs/TaskResult.h
                          ${_gen}/trocar_msgs/TaskFeedback.h ${_gen}/trocar_msgs/TaskActionGoal.h
                          ${_gen}/trocar_msgs/TaskActionResult.h ${_gen}/trocar_msgs/TaskActionFeedback.h
                   ${_action_cmds}
                   DEPENDS action/trocar_msgs/Task.action msg/actionlib_msgs/GoalID.msg msg/actionlib_msgs/GoalStatus.msg
                           msg/std_msgs/Header.msg
                   COMMENT "genaction + gencpp: trocar_msgs/Task.action")
add_custom_target(trocar_ros_msgs DEPENDS ${_gen_headers})

add_library(trocar_ros STATIC src/convert.cpp src/rosbag_sequence.cpp src/bag_check.cpp)
add_dependencies(trocar_ros trocar_ros_msgs)
trocar_target_defaults(trocar_ros)
# ROS 1's generated messages use std::allocator<void>::rebind, which C++20 removed: the sources
# that include ROS headers are C++17 (the flag after CMake's -std=c++20 wins). Their headers that
# C++20 code includes (rosbag_sequence.hpp) include no ROS header.
set_source_files_properties(src/convert.cpp src/rosbag_sequence.cpp PROPERTIES COMPILE_OPTIONS -std=c++17)
target_include_directories(trocar_ros PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src ${_gen})
# ROS headers are third-party: as system includes, their warnings are not ours.
target_include_directories(trocar_ros SYSTEM PUBLIC ${roscpp_INCLUDE_DIRS} ${rosbag_storage_INCLUDE_DIRS}
                           ${sensor_msgs_INCLUDE_DIRS} ${geometry_msgs_INCLUDE_DIRS}
                           ${visualization_msgs_INCLUDE_DIRS} ${std_msgs_INCLUDE_DIRS} ${TROCAR_ACTIONLIB_INCLUDE}
                           ${TROCAR_ACTIONLIB_MSGS_INCLUDE})
target_link_libraries(trocar_ros PUBLIC trocar::common trocar::control trocar::datasets opencv_imgproc opencv_imgcodecs opencv_calib3d
                                        ${roscpp_LIBRARIES} ${rosbag_storage_LIBRARIES} ${TROCAR_ACTIONLIB_LIBRARY} PRIVATE octomap)

# The bag structure check decompresses chunks itself (bz2, and ROS's lz4 framing).
find_library(TROCAR_ROSLZ4_LIBRARY roslz4 REQUIRED)
find_library(TROCAR_BZ2_LIBRARY bz2 REQUIRED)
target_link_libraries(trocar_ros PRIVATE ${TROCAR_ROSLZ4_LIBRARY} ${TROCAR_BZ2_LIBRARY})

set_source_files_properties(src/arm_bridge.cpp src/output_bag.cpp PROPERTIES COMPILE_OPTIONS -std=c++17)
target_sources(trocar_ros PRIVATE src/arm_bridge.cpp src/output_bag.cpp)
target_link_libraries(trocar_ros PRIVATE nlohmann_json::nlohmann_json)

# The runtime's loop, PSM and front end for the nodes (C++20 TUs behind C++17-safe headers).
add_library(trocar_ros_psm STATIC src/psm_model.cpp src/node_parts.cpp)
trocar_target_defaults(trocar_ros_psm)
target_include_directories(trocar_ros_psm PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(trocar_ros_psm PUBLIC trocar::common trocar::control trocar::mapping opencv_core
                      PRIVATE trocar::runtime trocar::datasets nlohmann_json::nlohmann_json)

# The simulated PSM behind the dVRK's CRTK topics (the closed loop's arm, as a node).
add_executable(trocar_sim_psm_node src/sim_psm_node.cpp)
set_source_files_properties(src/sim_psm_node.cpp PROPERTIES COMPILE_OPTIONS -std=c++17)
trocar_target_defaults(trocar_sim_psm_node)
target_link_libraries(trocar_sim_psm_node PRIVATE trocar_ros trocar_ros_psm trocar::common)
install(TARGETS trocar_sim_psm_node RUNTIME DESTINATION ${CMAKE_INSTALL_LIBDIR}/trocar)

# The planner node: the task's planner threads driving the arm through the CRTK bridge.
add_executable(trocar_planner_node src/planner_node.cpp)
set_source_files_properties(src/planner_node.cpp PROPERTIES COMPILE_OPTIONS -std=c++17)
trocar_target_defaults(trocar_planner_node)
target_link_libraries(trocar_planner_node PRIVATE trocar_ros trocar_ros_psm trocar::common nlohmann_json::nlohmann_json)
install(TARGETS trocar_planner_node RUNTIME DESTINATION ${CMAKE_INSTALL_LIBDIR}/trocar)

# The perception-and-mapping node, and the scenario's simulated endoscope as a node.
foreach(_node perception sim_endoscope)
  add_executable(trocar_${_node}_node src/${_node}_node.cpp)
  set_source_files_properties(src/${_node}_node.cpp PROPERTIES COMPILE_OPTIONS -std=c++17)
  trocar_target_defaults(trocar_${_node}_node)
  target_link_libraries(trocar_${_node}_node PRIVATE trocar_ros trocar_ros_psm trocar::common trocar::control
                        trocar::datasets nlohmann_json::nlohmann_json)
  install(TARGETS trocar_${_node}_node RUNTIME DESTINATION ${CMAKE_INSTALL_LIBDIR}/trocar)
endforeach()

# trocar as a ROS package (package.xml, launch/, rviz/): the build tree, where the node binaries
# are, is one (ROS_PACKAGE_PATH=<build>/pipelines/ros roslaunch trocar trocar.launch), and so is
# the install (share/trocar, the nodes in lib/trocar where roslaunch and rosrun look for a
# package's executables).
configure_file(package.xml.in ${CMAKE_CURRENT_BINARY_DIR}/package.xml @ONLY)
configure_file(launch/trocar.launch ${CMAKE_CURRENT_BINARY_DIR}/launch/trocar.launch COPYONLY)
configure_file(rviz/trocar.rviz ${CMAKE_CURRENT_BINARY_DIR}/rviz/trocar.rviz COPYONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/package.xml DESTINATION ${CMAKE_INSTALL_DATADIR}/trocar)
configure_file(${CMAKE_SOURCE_DIR}/datasets/tasks/bladder_pushing.yaml ${CMAKE_CURRENT_BINARY_DIR}/tasks/bladder_pushing.yaml COPYONLY)
install(DIRECTORY launch rviz DESTINATION ${CMAKE_INSTALL_DATADIR}/trocar)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/datasets/tasks DESTINATION ${CMAKE_INSTALL_DATADIR}/trocar)
