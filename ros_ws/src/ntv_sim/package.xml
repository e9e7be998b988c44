<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ntv_sim</name>
  <version>0.1.0</version>
  <description>Simulator of narrow tilting vehicles: multibody roll-plane models (IPM six-link, trike, FLUE), sensors, and the ROS 2 sim node.</description>
  <maintainer email="maintainers@ntv-stack.org">NTV stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>ntv_bag</exec_depend>
  <exec_depend>ntv_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip only, no rosdep key: mujoco (optional: the bench baseline), numba (numerics of the multibody model),
       llvmlite (numba's LLVM binding: one option of the batched kernel's loops),
       distributed (Dask distributed, the fan-out engine of ntv_sim.fanout);
       installed by requirements/venv.txt here and by the pip step of docker/Dockerfile. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
