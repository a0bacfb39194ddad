cmake_minimum_required(VERSION 3.16)
project(rgbd_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RGBD.msg"
  "msg/Marker.msg"
  "msg/MarkerArray.msg"
  "msg/JointKinematics.msg"
  "msg/JointTorques.msg"
  "msg/MuscleForces.msg"
  "msg/EmgSamples.msg"
  "msg/MuscleActivation.msg"
  "msg/StageTimings.msg"
  "srv/LabelMarkers.srv"
  "srv/ResetTracker.srv"
  "srv/MvcCalibration.srv"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs sensor_msgs
)

ament_export_dependencies(rosidl_default_runtime)

if(BUILD_TESTING)
  find_package(ament_cmake_pytest REQUIRED)
  # Every interface file must parse with the official rosidl parser.
  ament_add_pytest_test(interface_files test/test_interface_files.py
    WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
    TIMEOUT 60)
endif()

ament_package()
