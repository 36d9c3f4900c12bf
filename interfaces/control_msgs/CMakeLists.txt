cmake_minimum_required(VERSION 3.16)
project(control_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)
include(${CMAKE_CURRENT_SOURCE_DIR}/../wheel_targets.cmake)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/JointTrajectoryControllerState.msg"
  DEPENDENCIES std_msgs trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
