# trocar::datasets: readers and writers of images, calibrations and sequences (OpenCV); no algorithms.
# The reports' charts inline Chart.js (Debian's libjs-chart.js) as a string compiled in.
find_file(TROCAR_CHARTJS chart.min.js PATHS /usr/share/javascript/chart.js NO_DEFAULT_PATH)
if(NOT TROCAR_CHARTJS)
  message(FATAL_ERROR "Chart.js not found (/usr/share/javascript/chart.js/chart.min.js: Debian's libjs-chart.js; scripts/setup installs it)")
endif()
file(READ ${TROCAR_CHARTJS} TROCAR_CHARTJS_TEXT)
configure_file(src/chartjs_library.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/chartjs_library.cpp @ONLY)
trocar_add_module(datasets
  SOURCES src/all_or_nothing.cpp src/image_io.cpp src/charts.cpp ${CMAKE_CURRENT_BINARY_DIR}/chartjs_library.cpp
          src/calibration_io.cpp src/frame_io.cpp src/sequence.cpp src/dvrk_io.cpp
          src/synthetic_scene.cpp src/default_scenario.cpp src/simulated_endoscope.cpp src/key_reader.cpp
          src/scenario_generator.cpp
  PUBLIC_DEPS trocar::common opencv_core nlohmann_json::nlohmann_json
  PRIVATE_DEPS embree opencv_imgcodecs opencv_imgproc opencv_videoio yaml-cpp)
# The renderer's per-packet shading and noise loops (synthetic_scene.cpp) vectorise only when the
# compiler may evaluate both sides of a select and call sqrt without setting errno: neither
# floating-point exceptions nor errno are read anywhere in trocar.
set_source_files_properties(src/synthetic_scene.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-fno-trapping-math")
