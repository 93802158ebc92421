<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>navhd_bringup</name>
  <version>0.1.0</version>
  <description>The top of the NavHD stack: scenario parameters, launch files, the process runner and the `navhd` command line (train, eval, render, export, record, demo), which joins the learners to the simulator.</description>
  <maintainer email="navhd@example.org">NavHD developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>navhd</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>navhd_sim</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
