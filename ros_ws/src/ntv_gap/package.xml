<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ntv_gap</name>
  <version>0.1.0</version>
  <description>The paper's offline verification and the sim-to-real gap diagnosis: residuals, candidate effects, verdict, report and the blind validation suite.</description>
  <maintainer email="maintainers@ntv-stack.org">NTV stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ntv_estimation</exec_depend>
  <exec_depend>ntv_ingest</exec_depend>
  <exec_depend>ntv_sim</exec_depend>

  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- pip only, no rosdep key: numba (the blind truth's compiled force plugins) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
