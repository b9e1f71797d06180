# trocar::perception: stereo depth (OpenCV) and segmentation of organs and instruments (PCL).
# Its public headers carry cv::Mat images (the image vocabulary of the field).
trocar_add_module(perception
  SOURCES src/stereo_rectifier.cpp src/rectification_check.cpp src/extrinsics_refinement.cpp src/stereo_matcher.cpp src/stereo_depth.cpp src/depth_confidence.cpp
          src/segmentation.cpp src/stereo_calibration.cpp
  PUBLIC_DEPS trocar::common opencv_core
  PRIVATE_DEPS opencv_imgproc opencv_calib3d opencv_video opencv_ximgproc
               pcl_common pcl_kdtree pcl_search pcl_features pcl_sample_consensus pcl_segmentation)
