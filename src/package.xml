<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>navhd</name>
  <version>0.1.0</version>
  <description>NavHD: the ROS-free core (sensor layout, action set, models, checkpoints, wire codec, export, bag datasets, learners), its ROS plumbing, and the robot-side nodes (policy, learner, bridge, teleop, demonstrator, recorder). Depends on neither the simulator nor the bring-up.</description>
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
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>rosbag2_py</exec_depend>
  <!-- pip only (no rosdep key): foxglove-sdk, the live view's WebSocket server -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
