# ROS 2 branch of upstream foxglove_msgs' CMakeLists.txt, without its ROS 1 branch and the
# ros_environment switch (not installable here), with the message files listed.
cmake_minimum_required(VERSION 3.8)
project(foxglove_msgs)

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)

# rclpy needs only the C typesupports and the Python extension: with RISOUAV_PYTHON_ONLY (set by
# ros2_ws/bootstrap.sh) the C++ generators, most of the compile, are not run.
if(RISOUAV_PYTHON_ONLY)
  list(FILTER AMENT_EXTENSIONS_rosidl_generate_idl_interfaces EXCLUDE REGEX "_cpp:")
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ArrowPrimitive.msg"
  "msg/Color.msg"
  "msg/CubePrimitive.msg"
  "msg/CylinderPrimitive.msg"
  "msg/KeyValuePair.msg"
  "msg/LinePrimitive.msg"
  "msg/LocationFix.msg"
  "msg/ModelPrimitive.msg"
  "msg/SceneEntity.msg"
  "msg/SceneEntityDeletion.msg"
  "msg/SceneUpdate.msg"
  "msg/SpherePrimitive.msg"
  "msg/TextPrimitive.msg"
  "msg/TriangleListPrimitive.msg"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
