<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ntv_estimation</name>
  <version>0.1.0</version>
  <description>Ground force estimation from two IMUs and the tilt potentiometer (3 Hz low-pass, six-link kinematics, F1-F19), and the ROS 2 estimator node.</description>
  <maintainer email="maintainers@ntv-stack.org">NTV stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ntv_bag</exec_depend>
  <exec_depend>ntv_msgs</exec_depend>
  <exec_depend>ntv_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- pip only, no rosdep key: filterpy (Kalman filter), numba (the online sample step);
       installed by requirements/venv.txt here and by the pip step of docker/Dockerfile. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
