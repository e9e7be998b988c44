# Parameters of estimator_node (ntv_estimation). Units in the names or comments.
# `ros2 run ntv_estimation estimator_node --ros-args --params-file config/estimator.yaml`
# Only values that differ from the node's defaults belong here: a value given under
# the node's name beats one a launch file gives every node (`/**`, SetParameter).
# This file sets none; the lines below are the defaults, for reference (the node's
# parameter descriptors say the same: unit, range).
ntv_estimator:
  ros__parameters: {}
#   method: kalman          # 'kalman' (default, less lag) or 'paper' (3 Hz Butterworth, seed 000)
#   geometry: exact         # lever arms: 'exact' (simulator geometry) or 'paper' (as printed in (F10))
#   mass_centre: exact      # (10)-(11): 'exact' or 'paper' (two-mass approximation)
#   side_lever: l_ob        # side-wheel pitch lever of (F7), (F8), (F11): 'l_ob' (reading) or 'l_c' (print)
#   frame_id: base_link
#   vehicle_file: ''        # vehicle file (ntv_sim/vehicle.py): geometry, IMU mounting, pot calibration, IMU rate; empty: the paper's tables
#   cutoff_hz: 3.0          # Hz, paper method
#   a_y_min_mps2: 0.5       # m/s^2, below: STATUS_NO_LOAD, all forces zero
#   stale_timeout_s: 0.2    # s
#   # the physical envelopes of the inputs are fixed: ntv_bag.input_guard.ENVELOPES
#   # input checks and health (ntv_bag.input_guard.InputParams, the same in every node)
#   stamp_tolerance_s: 1.0     # s, a stamp this far from its stream's relation to the clock is refused
#   stale_warn_s: 0.5          # s without a message on an input: WARN on /diagnostics
#   stale_error_s: 2.0         # s without a message on an input: ERROR (the controller: safe hold)
#   max_reject_fraction: 0.1   # rejected share of the messages between two reports above which WARN
