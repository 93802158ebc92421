cmake_minimum_required(VERSION 3.16)
project(navhd_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/SensorInfo.msg"
  "msg/SensorLayout.msg"
  "msg/RangeArray.msg"
  "msg/Action.msg"
  "msg/Transition.msg"
  "msg/ModelUpdate.msg"
  "msg/ModelChunk.msg"
  "msg/Telemetry.msg"
  "msg/Hello.msg"
  "msg/DriveMode.msg"
  "msg/AdaptCommand.msg"
  "msg/AdaptRequest.msg"
  "msg/AdaptReply.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
