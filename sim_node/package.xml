<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>navhd_sim</name>
  <version>0.1.0</version>
  <description>Simulated SparkFun micro:bot: pymunk world, ultrasound sensors, chasing obstacles, a Gymnasium env and its ROS 2 node.</description>
  <maintainer email="navhd@example.org">NavHD developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>navhd_msgs</exec_depend>
  <exec_depend>navhd</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pymunk</exec_depend>
  <exec_depend>python3-gymnasium</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
