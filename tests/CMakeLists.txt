include(GoogleTest)

# The shared real data (../shared/data beside the checkout; see its MANIFEST.md).
set(TROCAR_SHARED_DATA "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH "Shared third-party test data")

# Test-only helpers (oracles, generators, seeds): tests/lib.
add_library(trocar_test_support INTERFACE)
target_include_directories(trocar_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/lib)
target_link_libraries(trocar_test_support INTERFACE trocar::common fcl)

if(TROCAR_BUILD_TESTS)
  # One unit-test executable per module, mirroring its sources.
  add_executable(common_tests common/segment_test.cpp common/rcm_test.cpp common/status_test.cpp)
  trocar_target_defaults(common_tests)
  target_link_libraries(common_tests PRIVATE trocar::common trocar_test_support GTest::gtest_main)
  gtest_discover_tests(common_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)

  add_executable(planning_tests planning/hermite_test.cpp planning/ds_modulation_test.cpp
                                planning/closed_loop_test.cpp planning/dtr_test.cpp
                                lib/alloc_counter.cpp)
  trocar_target_defaults(planning_tests)
  target_link_libraries(planning_tests PRIVATE trocar::planning trocar_test_support GTest::gtest_main)
  gtest_discover_tests(planning_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)

  add_executable(mapping_tests mapping/depth_map_test.cpp mapping/raycast_scene_test.cpp
                               mapping/tissue_map_test.cpp mapping/instrument_tracks_test.cpp
                               mapping/scene_snapshots_test.cpp)
  trocar_target_defaults(mapping_tests)
  target_link_libraries(mapping_tests PRIVATE trocar::mapping trocar_test_support octomap
                        GTest::gtest_main)
  target_compile_definitions(mapping_tests PRIVATE TROCAR_SHARED_DATA="${TROCAR_SHARED_DATA}")
  gtest_discover_tests(mapping_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)

  add_executable(golden_tests mapping/golden_test.cpp)
  trocar_target_defaults(golden_tests)
  target_link_libraries(golden_tests PRIVATE trocar::mapping trocar::datasets trocar_test_support
                        octomap GTest::gtest_main)
  target_compile_definitions(golden_tests PRIVATE TROCAR_SHARED_DATA="${TROCAR_SHARED_DATA}"
                             TROCAR_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  gtest_discover_tests(golden_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)

  add_executable(datasets_tests datasets/image_io_test.cpp)
  trocar_target_defaults(datasets_tests)
  target_link_libraries(datasets_tests PRIVATE trocar::datasets GTest::gtest_main)
  gtest_discover_tests(datasets_tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)

  if(TROCAR_BUILD_PIPELINES)
    add_test(NAME cli.trocar_command
             COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.sh $<TARGET_FILE:trocar>
                     ${CMAKE_CURRENT_SOURCE_DIR}/data)
    set_tests_properties(cli.trocar_command PROPERTIES LABELS integration
                         ENVIRONMENT TROCAR_SHARED_DATA=${TROCAR_SHARED_DATA})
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
