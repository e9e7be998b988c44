"""Tilt controller of narrow tilting vehicles (desired-tilt laws, PI tilt loop), and the
ROS 2 tilt controller node."""
