"""Ground force estimation from two IMUs and the tilt potentiometer (3 Hz low-pass,
six-link kinematics, F1-F19), and the ROS 2 estimator node."""
