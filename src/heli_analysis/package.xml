<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_analysis</name>
  <version>0.1.0</version>
  <description>heli-sil offline analysis: IE/IAE/MSE metrics (Tables 5-7), velocity-estimate and PWM statistics, Markdown/PNG report from recorded bags.</description>
  <maintainer email="maintainers@heli-sil.org">heli-sil developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- pip-only (no rosdep key; pinned in requirements.txt): rosbags (bags are read through heli_common.bags;
       the tests write synthetic bags with it) -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
