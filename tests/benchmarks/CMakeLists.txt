# Google Benchmark executables; scripts/bench builds them (TROCAR_BUILD_BENCHMARKS=ON) and runs all.
add_executable(bench_geometry geometry_bench.cpp)
trocar_target_defaults(bench_geometry)
target_link_libraries(bench_geometry PRIVATE trocar::common trocar_test_support fcl benchmark::benchmark)

add_executable(bench_planning planning_bench.cpp)
trocar_target_defaults(bench_planning)
target_link_libraries(bench_planning PRIVATE trocar::planning trocar::mapping trocar_test_support benchmark::benchmark)

add_executable(bench_mapping mapping_bench.cpp)
trocar_target_defaults(bench_mapping)
target_link_libraries(bench_mapping PRIVATE trocar::common trocar::mapping trocar::datasets trocar_test_support octomap
                      benchmark::benchmark)
# OctoMap's dynamicEDT3D (Debian libdynamicedt3d-dev), the distance-query alternative measured
# against Embree's point queries; the benchmark is left out where it is not installed.
find_library(TROCAR_DYNAMICEDT3D_LIB dynamicedt3d)
if(TROCAR_DYNAMICEDT3D_LIB)
  target_link_libraries(bench_mapping PRIVATE ${TROCAR_DYNAMICEDT3D_LIB})
  target_compile_definitions(bench_mapping PRIVATE TROCAR_HAVE_DYNAMICEDT3D)
endif()

add_executable(bench_perception perception_bench.cpp)
trocar_target_defaults(bench_perception)
target_link_libraries(bench_perception PRIVATE trocar::perception trocar::datasets trocar_test_support
                      opencv_imgcodecs pcl_common benchmark::benchmark)
target_compile_definitions(bench_perception PRIVATE TROCAR_SHARED_DATA="${TROCAR_SHARED_DATA}")

add_executable(bench_datasets datasets_bench.cpp)
trocar_target_defaults(bench_datasets)
target_link_libraries(bench_datasets PRIVATE trocar::datasets opencv_core benchmark::benchmark)

# Not a Google Benchmark: the wake-up latency of a SCHED_FIFO 200 Hz thread under load (the wall
# clock's floor on this machine, and what control::PrepareRealtimeMemory changes).
add_executable(wakeup_probe wakeup_probe.cpp)
trocar_target_defaults(wakeup_probe)
target_link_libraries(wakeup_probe PRIVATE trocar::control)
