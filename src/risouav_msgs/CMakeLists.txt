cmake_minimum_required(VERSION 3.8)
project(risouav_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(action_msgs REQUIRED)

# rclpy needs only the C typesupports and the Python extension: with RISOUAV_PYTHON_ONLY (set by
# ros2_ws/bootstrap.sh) the C++ generators, most of the compile, are not run.
if(RISOUAV_PYTHON_ONLY)
  list(FILTER AMENT_EXTENSIONS_rosidl_generate_idl_interfaces EXCLUDE REGEX "_cpp:")
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/MapRoute.msg"
  "msg/TubeSphere.msg"
  "msg/TubePath.msg"
  "msg/Setpoint.msg"
  "msg/PhaseShifts.msg"
  "msg/LinkQuality.msg"
  "msg/VehicleState.msg"
  "msg/AmbulanceState.msg"
  "msg/MissionStatus.msg"
  "msg/MavlinkPacket.msg"
  "msg/Authentication.msg"
  "msg/GroundCommand.msg"
  "action/FlyMission.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
