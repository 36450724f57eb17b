<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_sweep</name>
  <version>0.1.0</version>
  <description>heli-sil sweeps: Monte Carlo studies from a sweep file (grid and seeded random axes, repeats), run on the batched in-process engine, through real ROS graphs or on a Dask cluster; a resumable results table (Parquet) with statistics and a study report; controller tuning with Optuna on validation plants (heli-sil tune).</description>
  <maintainer email="maintainers@heli-sil.org">heli-sil developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_controller</exec_depend>
  <exec_depend>heli_estimator</exec_depend>
  <exec_depend>heli_sim</exec_depend>
  <!-- the graph backend is not a dependency: heli_bringup declares it (entry point heli_sil.sweep_backends) -->
  <exec_depend>heli_analysis</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- optuna (heli-sil tune): from the pinned requirements.txt, no rosdep key -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
