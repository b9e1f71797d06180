cmake_minimum_required(VERSION 3.22)
project(trocar VERSION 0.1.0 DESCRIPTION "Perception and motion planning for laparoscopic assistant instruments" LANGUAGES CXX)

# Release by default, but never override a choice the user made.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
  set_property(CACHE CMAKE_BUILD_TYPE PROPERTY STRINGS Debug Release RelWithDebInfo MinSizeRel)
endif()

option(TROCAR_BUILD_TESTS "Build the unit and integration tests" ON)
option(TROCAR_BUILD_BENCHMARKS "Build the Google Benchmark executables" OFF)
option(TROCAR_BUILD_PIPELINES "Build the trocar command" ON)
option(TROCAR_WERROR "Treat compiler warnings as errors (CI)" OFF)
option(TROCAR_SANITIZE "Build everything with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(TROCAR_FUZZ "Build the libFuzzer harnesses of the readers (clang only; use with TROCAR_SANITIZE)" OFF)
set(TROCAR_WITH_ROS AUTO CACHE STRING "The ROS 1 component in pipelines/ros (AUTO: where Debian's ROS packages are found)")
set_property(CACHE TROCAR_WITH_ROS PROPERTY STRINGS AUTO ON OFF)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
include(TrocarTargetDefaults)

# ---- dependencies: found once, here, from Debian 12 packages ----
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(embree 3 REQUIRED)
find_package(octomap REQUIRED)
# PCL: only the components perception uses. Debian 12's PCLConfig loads VTK 9.1 even for these,
# and VTK's exported targets need MPI::MPI_C: find MPI first (see docs/decisions.md).
enable_language(C)
find_package(MPI COMPONENTS C QUIET)
find_package(PCL 1.12 REQUIRED COMPONENTS common kdtree search features sample_consensus segmentation)
find_package(OpenCV 4.5 REQUIRED COMPONENTS core imgcodecs imgproc calib3d video videoio ximgproc)
find_package(nlohmann_json 3.10 REQUIRED)  # trocar recordings (datasets), run records and JSON inputs
find_package(yaml-cpp 0.7 REQUIRED)  # scenario, task and online files (parsed only by datasets/key_reader)
if(TROCAR_BUILD_PIPELINES)
  find_package(CLI11 2.1 REQUIRED)
endif()
if(TROCAR_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
if(TROCAR_BUILD_TESTS OR TROCAR_BUILD_BENCHMARKS)
  find_package(fcl 0.7 REQUIRED)  # test oracle only, never linked into a library
endif()
if(TROCAR_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

# ---- modules: dependencies one way, enforced by target_link_libraries ----
#   common <- perception, mapping <- planning <- control <- runtime <- pipelines;  datasets <- common;
#   runtime uses datasets
add_subdirectory(common)
add_subdirectory(perception)
add_subdirectory(mapping)
add_subdirectory(planning)
add_subdirectory(control)
add_subdirectory(datasets)
add_subdirectory(runtime)
if(TROCAR_BUILD_PIPELINES)
  add_subdirectory(pipelines)
endif()

if(TROCAR_BUILD_TESTS OR TROCAR_BUILD_BENCHMARKS)
  enable_testing()
  add_subdirectory(tests)
endif()

# ---- CMake package: find_package(trocar CONFIG REQUIRED) ----
set(TROCAR_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/trocar)
install(EXPORT trocarTargets NAMESPACE trocar:: DESTINATION ${TROCAR_CMAKE_DIR})
configure_package_config_file(cmake/trocarConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/trocarConfig.cmake INSTALL_DESTINATION ${TROCAR_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/trocarConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/trocarConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/trocarConfigVersion.cmake
        DESTINATION ${TROCAR_CMAKE_DIR})
