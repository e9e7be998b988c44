<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ntv_bringup</name>
  <version>0.1.0</version>
  <description>Launch files of the NTV stack (closed tilt loop, estimation on a replayed bag, recording) with their parameter files, and an RViz configuration.</description>
  <maintainer email="maintainers@ntv-stack.org">NTV stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- the launch files start these packages' executables and import launch, launch_ros -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ntv_bag</exec_depend>
  <exec_depend>ntv_control</exec_depend>
  <exec_depend>ntv_estimation</exec_depend>
  <exec_depend>ntv_sim</exec_depend>
  <exec_depend>ntv_tools</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
