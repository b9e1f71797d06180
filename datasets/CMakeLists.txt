# trocar::datasets: readers and writers of images, calibrations and sequences (OpenCV); no algorithms.
trocar_add_module(datasets
  SOURCES src/image_io.cpp src/plot.cpp src/calibration_io.cpp src/frame_io.cpp src/sequence.cpp
          src/synthetic_scene.cpp src/default_scenario.cpp
  PUBLIC_DEPS trocar::common opencv_core
  PRIVATE_DEPS embree opencv_imgcodecs opencv_imgproc opencv_videoio nlohmann_json::nlohmann_json)
