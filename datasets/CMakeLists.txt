# trocar::datasets: readers and writers of images and sequences (OpenCV imgcodecs); no algorithms.
trocar_add_module(datasets
  SOURCES src/image_io.cpp src/plot.cpp
  PUBLIC_DEPS trocar::common
  PRIVATE_DEPS opencv_core opencv_imgcodecs opencv_imgproc)
