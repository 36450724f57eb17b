<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_sil</name>
  <version>0.1.0</version>
  <description>heli-sil: the heli-sil command (one dispatcher for the verbs of every package) and the public Python API (scenarios, graph and in-process runs, sweeps). It sits above every layer.</description>
  <maintainer email="maintainers@heli-sil.org">heli-sil developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>heli_analysis</exec_depend>
  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_bringup</exec_depend>
  <exec_depend>heli_sim</exec_depend>
  <exec_depend>heli_sweep</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
