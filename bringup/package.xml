<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_bringup</name>
  <version>0.1.0</version>
  <description>heli-sil bringup: scenario files, process supervisor, MCAP recorder, in-process reference loop.</description>
  <maintainer email="maintainers@heli-sil.org">heli-sil developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>heli_msgs</exec_depend>
  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_plant</exec_depend>
  <exec_depend>heli_estimator</exec_depend>
  <exec_depend>heli_controller</exec_depend>
  <exec_depend>heli_sim</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- pip-only (no rosdep key; pinned in requirements.txt): rosbags, mcap, mcap-ros2-support -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
