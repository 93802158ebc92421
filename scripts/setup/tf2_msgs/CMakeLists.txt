# tf2_msgs/msg/TFMessage only, for installs without the tf2_msgs wheel (there is none on PyPI).
# scripts/setup.sh builds it into the venv when `import tf2_msgs.msg` fails; a ROS install has the
# real package, so COLCON_IGNORE keeps colcon from building this one over it.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
