# The vehicle of the logger-form test set (bags/README.md): the paper's IPM (base: ipm)
# with its sensors as a real installation has them. Frames as in the default vehicle file
# (ros_ws/src/ntv_sim/ntv_sim/data/ipm.yaml): IMU positions in the body frame, REP 103
# (x forward, y left, z up) from the body's mass centre, m; orientations the sensor frame
# relative to the body frame, quaternion [x, y, z, w].
base: ipm
imus:
  - name: chassis           # 6 cm behind, 4 cm left of, 5 cm above m_b1's mass centre;
    position_m: [-0.06, 0.04, 0.05]
    # turned roll 0.8, pitch -1.2, yaw 2.0 deg (ZYX)
    orientation_xyzw: [0.007162568, -0.010348101, 0.017524119, 0.999767233]
  - name: body              # 0.28 m ahead of and 3 cm right of m_b2's mass centre, 14 cm
    position_m: [0.28, -0.03, -0.02]    # above the paper's reading (-0.1605 m)
    # turned roll -1.5, pitch 2.5, yaw -3.0 deg (ZYX)
    orientation_xyzw: [-0.012510998, 0.022148105, -0.025883027, 0.999341286]
sensors:
  potentiometer:            # reading = offset_rad + gain * theta_d
    offset_rad: 0.012
    gain: 0.97
