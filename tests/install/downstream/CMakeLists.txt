# A minimal downstream project: links the installed trocar libraries through the CMake package.
cmake_minimum_required(VERSION 3.22)
project(trocar_downstream LANGUAGES CXX)
find_package(trocar 0.1 CONFIG REQUIRED)
add_executable(downstream main.cpp)
target_link_libraries(downstream PRIVATE trocar::common trocar::mapping trocar::planning
                      trocar::control trocar::perception trocar::datasets trocar::runtime)
