<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_sim</name>
  <version>0.1.0</version>
  <description>heli-sil in-process simulation (pure Python, no rclpy): the closed loop plant - estimator - controller, the open-loop identification experiment, and typed scenario runs that the ROS graph must reproduce to 1e-9.</description>
  <maintainer email="maintainers@heli-sil.org">heli-sil developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_plant</exec_depend>
  <exec_depend>heli_estimator</exec_depend>
  <exec_depend>heli_controller</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
