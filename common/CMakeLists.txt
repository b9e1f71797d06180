configure_file(version.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/include/trocar/common/version.hpp @ONLY)

trocar_add_module(common
  SOURCES src/status.cpp src/segment.cpp src/rcm.cpp src/camera.cpp src/dh_chain.cpp
  PUBLIC_DEPS Eigen3::Eigen)
target_include_directories(trocar_common PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/include>)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/include/trocar/common/version.hpp
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/trocar/common)
