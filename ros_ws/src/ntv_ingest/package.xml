<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ntv_ingest</name>
  <version>0.1.0</version>
  <description>Measured data in: a recording read, checked and conditioned once, the same way for every consumer (forces, compare, gap diagnosis).</description>
  <maintainer email="maintainers@ntv-stack.org">NTV stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ntv_bag</exec_depend>
  <exec_depend>ntv_sim</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
