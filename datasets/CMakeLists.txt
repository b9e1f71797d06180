# trocar::datasets: readers and writers of images, calibrations and sequences (OpenCV); no algorithms.
trocar_add_module(datasets
  SOURCES src/all_or_nothing.cpp src/image_io.cpp src/plot.cpp src/calibration_io.cpp src/frame_io.cpp src/sequence.cpp src/dvrk_io.cpp
          src/synthetic_scene.cpp src/default_scenario.cpp src/simulated_endoscope.cpp src/key_reader.cpp
          src/scenario_generator.cpp
  PUBLIC_DEPS trocar::common opencv_core nlohmann_json::nlohmann_json
  PRIVATE_DEPS embree opencv_imgcodecs opencv_imgproc opencv_videoio yaml-cpp)
# The renderer's per-packet shading and noise loops (synthetic_scene.cpp) vectorise only when the
# compiler may evaluate both sides of a select and call sqrt without setting errno: neither
# floating-point exceptions nor errno are read anywhere in trocar.
set_source_files_properties(src/synthetic_scene.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-fno-trapping-math")
