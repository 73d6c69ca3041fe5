# Pinocchio's full step, for the tick table of scripts/bench: built against
# the `pin` wheel's headers and library (its CMake config), with Eigen and
# urdfdom headers from the pip packages cmeel-eigen and cmeel-urdfdom-headers.
cmake_minimum_required(VERSION 3.16)
project(dpik_pinocchio_step CXX)
set(CMAKE_CXX_STANDARD 17)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
find_package(pinocchio REQUIRED)
add_executable(pinocchio_step step.cpp)
target_link_libraries(pinocchio_step PRIVATE pinocchio::pinocchio)
