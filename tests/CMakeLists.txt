include(GoogleTest)

# The shared real data (../shared/data beside the checkout; see its MANIFEST.md).
set(TROCAR_SHARED_DATA "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH "Shared third-party test data")

# Test-only helpers (oracles, generators, seeds): tests/lib.
add_library(trocar_test_support INTERFACE)
target_include_directories(trocar_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/lib)
target_link_libraries(trocar_test_support INTERFACE trocar::common fcl)

# Every executable of the `unit` label (`cmake --build B --target unit_tests` builds only those,
# as the sanitizer stage of CI does), and every libFuzzer harness.
add_custom_target(unit_tests)
add_custom_target(fuzz_harnesses)

# A gtest executable labelled `unit`, with the project's warnings and the paths of the data.
function(trocar_add_unit_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  trocar_target_defaults(${name})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE TROCAR_SHARED_DATA="${TROCAR_SHARED_DATA}"
                             TROCAR_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  gtest_discover_tests(${name} PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)
  add_dependencies(unit_tests ${name})
endfunction()

if(TROCAR_BUILD_TESTS)
  # One unit-test executable per module, mirroring its sources.
  trocar_add_unit_test(common_tests
    SOURCES common/segment_test.cpp common/rcm_test.cpp common/status_test.cpp common/dh_chain_test.cpp
    LIBS trocar::common trocar_test_support)
  trocar_add_unit_test(planning_tests
    SOURCES planning/hermite_test.cpp planning/ds_modulation_test.cpp planning/closed_loop_test.cpp
            planning/dtr_test.cpp planning/jerk_limited_filter_test.cpp lib/alloc_counter.cpp
    LIBS trocar::common trocar::mapping trocar::planning trocar_test_support)
  trocar_add_unit_test(mapping_tests
    SOURCES mapping/depth_map_test.cpp mapping/raycast_scene_test.cpp mapping/tissue_map_test.cpp
            mapping/instrument_tracks_test.cpp mapping/scene_snapshots_test.cpp
            mapping/scene_update_test.cpp
    LIBS trocar::common trocar::mapping trocar_test_support octomap)
  trocar_add_unit_test(golden_tests
    SOURCES mapping/golden_test.cpp
    LIBS trocar::mapping trocar::datasets trocar_test_support octomap)
  trocar_add_unit_test(perception_tests
    SOURCES perception/stereo_matcher_test.cpp perception/stereo_depth_test.cpp perception/segmentation_test.cpp perception/synthetic_stereo_test.cpp
            perception/stereo_calibration_test.cpp perception/extrinsics_refinement_test.cpp perception/depth_confidence_test.cpp
    LIBS trocar::common trocar::perception trocar::datasets trocar_test_support opencv_core opencv_imgproc
         opencv_imgcodecs opencv_calib3d pcl_common)
  trocar_add_unit_test(control_tests
    SOURCES control/task_fsm_test.cpp control/simulated_arm_test.cpp control/scheduler_test.cpp
            control/task_controller_test.cpp control/world_model_test.cpp control/pi_mutex_test.cpp
            lib/alloc_counter.cpp
    LIBS trocar::common trocar::mapping trocar::control trocar::datasets trocar_test_support)
  trocar_add_unit_test(datasets_tests
    SOURCES datasets/image_io_test.cpp datasets/calibration_io_test.cpp datasets/sequence_test.cpp datasets/synthetic_scene_test.cpp
            datasets/dvrk_io_test.cpp datasets/key_reader_test.cpp datasets/scenario_generator_test.cpp datasets/charts_test.cpp
    LIBS trocar::common trocar::datasets opencv_imgcodecs opencv_imgproc opencv_videoio nlohmann_json::nlohmann_json)

  # The runtime: its input parsers (scenario YAML) and the closed loop of `trocar demo`.
  trocar_add_unit_test(runtime_tests
    SOURCES runtime/scenario_yaml_test.cpp runtime/closed_loop_test.cpp runtime/motion_quality_test.cpp
    LIBS trocar::common trocar::runtime trocar::control trocar::datasets)
  # scripts/check-deps rejects its broken fixture (the real tree is checked by scripts/test).
  add_test(NAME deps.check_rejects_fixture
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/deps/check_deps_test.sh ${CMAKE_SOURCE_DIR}/scripts/check-deps
                   ${CMAKE_CURRENT_SOURCE_DIR}/deps/fixture ${CMAKE_CURRENT_BINARY_DIR}/check_deps)
  set_tests_properties(deps.check_rejects_fixture PROPERTIES LABELS unit)

  if(TROCAR_BUILD_PIPELINES)
    add_test(NAME cli.trocar_command
             COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.sh $<TARGET_FILE:trocar>
                     ${CMAKE_CURRENT_SOURCE_DIR}/data)
    set_tests_properties(cli.trocar_command PROPERTIES LABELS integration
                         ENVIRONMENT TROCAR_SHARED_DATA=${TROCAR_SHARED_DATA})
    # Every reproduction of the shared bad inputs (issue 22), replayed from the project root.
    add_test(NAME cli.bad_inputs
             COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/bad_inputs_test.sh $<TARGET_FILE:trocar>
                     ${TROCAR_SHARED_DATA} ${CMAKE_CURRENT_SOURCE_DIR}/data/bad_inputs
             WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
    set_tests_properties(cli.bad_inputs PROPERTIES LABELS integration TIMEOUT 900)
    # Random invocations of every subcommand (300 here; TROCAR_CLI_PROPERTY_N=1000 by hand).
    add_test(NAME cli.property
             COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/property_test.py $<TARGET_FILE:trocar> ${TROCAR_SHARED_DATA}
             WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
    set_tests_properties(cli.property PROPERTIES LABELS integration TIMEOUT 1200)
  endif()

  # The depth-map regression suite, as users run it; and a swapped golden must fail it.
  if(TROCAR_BUILD_PIPELINES)
    add_test(NAME regress.depthmaps
             COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/regress_test.sh $<TARGET_FILE:trocar>
                     ${CMAKE_CURRENT_SOURCE_DIR}/data/depthmaps ${CMAKE_CURRENT_BINARY_DIR}/regress)
    set_tests_properties(regress.depthmaps PROPERTIES LABELS integration)
  endif()

  # Installs this build into a temporary prefix and builds a downstream project against it.
  add_test(NAME install.downstream_find_package
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install/install_test.sh
                   ${CMAKE_BINARY_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/install/downstream
                   ${CMAKE_COMMAND} ${CMAKE_CURRENT_BINARY_DIR}/install_test)
  set_tests_properties(install.downstream_find_package PROPERTIES LABELS integration)
endif()

if(TROCAR_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()

# trocar's ROS 1 component (pipelines/ros), where it is built: conversions and bags (no roscore).
if(TROCAR_BUILD_TESTS AND TROCAR_HAVE_ROS)
  trocar_add_unit_test(ros_tests
    SOURCES ros/convert_test.cpp
    LIBS trocar_ros trocar::common trocar::datasets opencv_core opencv_imgproc opencv_imgcodecs octomap)
  # The planner node's world from topics (C++20: the scene and snapshots), against full rebuilds.
  trocar_add_unit_test(ros_world_tests
    SOURCES ros/topic_world_test.cpp
    LIBS trocar_ros_psm trocar::control trocar::mapping)
  # ROS 1 headers need C++17 (see pipelines/ros/CMakeLists.txt).
  set_source_files_properties(ros/convert_test.cpp ros/arm_bridge_test.cpp PROPERTIES COMPILE_OPTIONS -std=c++17)
  # The arm bridge against the simulated PSM node, through a real roscore on loopback.
  add_executable(ros_roscore_tests ros/arm_bridge_test.cpp)
  trocar_target_defaults(ros_roscore_tests)
  target_link_libraries(ros_roscore_tests PRIVATE trocar_ros trocar_ros_psm GTest::gtest_main)
  target_compile_definitions(ros_roscore_tests PRIVATE TROCAR_SIM_PSM_NODE="$<TARGET_FILE:trocar_sim_psm_node>")
  add_dependencies(ros_roscore_tests trocar_sim_psm_node)
  # A separate process on the arm's set-point topics (the closed-loop test's CRTK checks).
  add_executable(trocar_setpoint_probe ros/setpoint_probe.cpp)
  set_source_files_properties(ros/setpoint_probe.cpp PROPERTIES COMPILE_OPTIONS -std=c++17)
  trocar_target_defaults(trocar_setpoint_probe)
  target_link_libraries(trocar_setpoint_probe PRIVATE trocar_ros)
  # A console's side of /trocar/task (the closed-loop test's action checks).
  add_executable(trocar_task_client ros/task_client.cpp)
  set_source_files_properties(ros/task_client.cpp PROPERTIES COMPILE_OPTIONS -std=c++17)
  trocar_target_defaults(trocar_task_client)
  target_link_libraries(trocar_task_client PRIVATE trocar_ros)
  add_dependencies(trocar_task_client trocar_ros_msgs)
  add_test(NAME ros.arm_bridge_with_roscore
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/ros/with_roscore.sh $<TARGET_FILE:ros_roscore_tests>)
  set_tests_properties(ros.arm_bridge_with_roscore PROPERTIES LABELS integration TIMEOUT 120)
  # The closed loop through ROS in the paper's node layout, on the wall clock: alone on the machine
  # (RUN_SERIAL), as its timing is real. By hand:
  #   tests/ros/with_roscore.sh bash tests/ros/closed_loop_ros.sh build/pipelines/ros build/pipelines/trocar WORKDIR
  option(TROCAR_ROS_CLOSED_LOOP_TEST "Register the wall-clock ROS closed-loop test" ON)
  if(TROCAR_ROS_CLOSED_LOOP_TEST)
    add_test(NAME ros.closed_loop_with_roscore
             COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/ros/with_roscore.sh bash ${CMAKE_CURRENT_SOURCE_DIR}/ros/closed_loop_ros.sh
                     $<TARGET_FILE_DIR:trocar_planner_node> $<TARGET_FILE:trocar> ${CMAKE_CURRENT_BINARY_DIR}/ros_closed_loop
                     $<TARGET_FILE:trocar_setpoint_probe> $<TARGET_FILE:trocar_task_client>)
    set_tests_properties(ros.closed_loop_with_roscore PROPERTIES LABELS integration TIMEOUT 600 RUN_SERIAL TRUE)
    # Safe under load: both cores saturated by busy loops, 5 runs each of `trocar demo --clock wall`
    # and of the launched four-node loop (tests/load/under_load.sh; figures in docs/ros.md).
    add_test(NAME load.safe_under_cpu_starvation
             COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/ros/with_roscore.sh bash ${CMAKE_CURRENT_SOURCE_DIR}/load/under_load.sh
                     $<TARGET_FILE:trocar> $<TARGET_FILE_DIR:trocar_planner_node> ${CMAKE_CURRENT_BINARY_DIR}/under_load 5)
    set_tests_properties(load.safe_under_cpu_starvation PROPERTIES LABELS integration TIMEOUT 1200 RUN_SERIAL TRUE)
  endif()
endif()

# The HTML reports in a real browser (Debian's chromium, headless): charts drawn, no script error.
find_program(TROCAR_CHROMIUM chromium)
if(TROCAR_BUILD_TESTS AND TROCAR_BUILD_PIPELINES AND TROCAR_CHROMIUM)
  add_test(NAME report.browser
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/report/browser_test.sh $<TARGET_FILE:trocar>
                   ${CMAKE_CURRENT_BINARY_DIR}/report_browser ${TROCAR_CHROMIUM})
  set_tests_properties(report.browser PROPERTIES LABELS integration TIMEOUT 300)
endif()

# ---- fuzz harnesses of the readers (tests/fuzz; docs/testing.md "Fuzzing") ----
# Each harness is built twice: fuzz_replay_NAME (any compiler) replays its corpus as the unit test
# fuzz.replay.NAME, and with TROCAR_FUZZ (clang) fuzz_NAME is the libFuzzer binary scripts/fuzz runs.
function(trocar_add_fuzz_harness name)
  cmake_parse_arguments(ARG "" "" "LIBS" ${ARGN})
  set(src ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/fuzz_${name}.cpp)
  add_executable(fuzz_replay_${name} ${src} fuzz/replay_main.cpp)
  trocar_target_defaults(fuzz_replay_${name})
  target_link_libraries(fuzz_replay_${name} PRIVATE ${ARG_LIBS})
  target_compile_definitions(fuzz_replay_${name} PRIVATE TROCAR_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  add_test(NAME fuzz.replay.${name} COMMAND fuzz_replay_${name} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus/${name})
  set_tests_properties(fuzz.replay.${name} PROPERTIES LABELS unit)
  add_dependencies(unit_tests fuzz_replay_${name})
  if(TROCAR_FUZZ)
    add_executable(fuzz_${name} ${src})
    trocar_target_defaults(fuzz_${name})
    target_link_libraries(fuzz_${name} PRIVATE ${ARG_LIBS})
    target_compile_definitions(fuzz_${name} PRIVATE TROCAR_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
    add_dependencies(fuzz_harnesses fuzz_${name})
  endif()
endfunction()
if(TROCAR_BUILD_TESTS)
trocar_add_fuzz_harness(key_reader LIBS trocar::datasets nlohmann_json::nlohmann_json)
trocar_add_fuzz_harness(calibration LIBS trocar::datasets)
trocar_add_fuzz_harness(dvrk LIBS trocar::datasets)
trocar_add_fuzz_harness(sequence LIBS trocar::datasets)
trocar_add_fuzz_harness(octomap LIBS trocar::mapping)
trocar_add_fuzz_harness(scenario LIBS trocar::runtime)
trocar_add_fuzz_harness(task LIBS trocar::runtime)
trocar_add_fuzz_harness(online_config LIBS trocar::runtime)
trocar_add_fuzz_harness(scene_files LIBS trocar::runtime)
trocar_add_fuzz_harness(checkpoint LIBS trocar::runtime)
# The rosbag stereo reader, where the ROS component is built (scripts/fuzz configures its tree so).
if(TROCAR_HAVE_ROS)
  trocar_add_fuzz_harness(rosbag LIBS trocar_ros trocar::datasets)
endif()
endif()
