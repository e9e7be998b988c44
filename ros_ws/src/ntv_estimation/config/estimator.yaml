# Parameters of estimator_node (ntv_estimation). Units in the names or comments.
# `ros2 run ntv_estimation estimator_node --ros-args --params-file config/estimator.yaml`
ntv_estimator:
  ros__parameters:
    method: kalman          # 'kalman' (default, less lag) or 'paper' (3 Hz Butterworth, seed 000)
    geometry: exact         # lever arms: 'exact' (simulator geometry) or 'paper' (as printed in (F10))
    mass_centre: exact      # (10)-(11): 'exact' or 'paper' (two-mass approximation)
    side_lever: l_ob        # side-wheel pitch lever of (F7), (F8), (F11): 'l_ob' (reading) or 'l_c' (print)
    frame_id: base_link
    vehicle_file: ''        # vehicle file (ntv_sim/vehicle.py): geometry, IMU mounting, pot calibration, IMU rate; empty: the paper's tables
    cutoff_hz: 3.0          # Hz, paper method
    a_y_min_mps2: 0.5       # m/s^2, below: STATUS_NO_LOAD, all forces zero
    stale_timeout_s: 0.2    # s
    max_accel_mps2: 150.0   # m/s^2, 3DM-GX1 range is 49 m/s^2
    max_rate_radps: 20.0    # rad/s, 3DM-GX1 range is 5.2 rad/s
    max_tilt_rad: 1.0       # rad, the tilt limiters stop at 0.35 rad
