<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ntv_bag</name>
  <version>0.1.0</version>
  <description>rosbag2 bags for the whole stack: typestore with the custom types, QoS profiles, writer, reader, crash recovery, and the bag recorder and player nodes.</description>
  <maintainer email="maintainers@ntv-stack.org">NTV stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ntv_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <!-- pip only, no rosdep key: rosbags (typestore, rosbag2 layer, sqlite3 storage),
       mcap (MCAP files: CRC'd chunks, flush, stream reading), ruamel.yaml (rosbag2
       metadata); installed by requirements/venv.txt here and by the pip step of
       docker/Dockerfile. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
