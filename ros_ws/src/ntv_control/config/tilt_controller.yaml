# tilt_controller_node parameters (ros2 run ntv_control tilt_controller_node
#   --ros-args --params-file config/tilt_controller.yaml). Design: notes/control.md.
# Only values that differ from the node's defaults belong here: a value given under
# the node's name beats one a launch file gives every node (`/**`, SetParameter).
# This file sets none; the lines below are the defaults, for reference (the node's
# parameter descriptors say the same: unit, range).
tilt_controller_node:
  ros__parameters: {}
#   law: steering              # steering (seed 001 eq. 7) | zero_torque (seed 000 Figs. 23-24) | off
#   kp_nm_per_rad: 2000.0      # > gravity stiffness of m_b2 on J1 (~945 N m/rad)
#   ki_nm_per_rad_s: 2000.0
#   kd_nm_s_per_rad: 330.0     # rate feedback: without it no PI stabilises the inverted pendulum
#   rate_filter_hz: 25.0
#   max_torque_nm: 1000.0      # = ntv_sim TiltMotor.max_torque_nm
#   max_rate_radps: 1.2
#   angle_limit_rad: 0.33      # inside the tilt limiters (0.35 rad, ipm.yaml)
#   aw_time_s: 0.1
#   input_timeout_s: 0.5       # no odom / steering / ground forces for this long -> safe hold
#   min_phase_margin_deg: 20.0
#   input_sync_s: 0.0          # s, wall wait for the other inputs of a potentiometer stamp
#   # input checks and health (ntv_bag.input_guard.InputParams, the same in every node)
#   stamp_tolerance_s: 1.0     # s, a stamp this far from its stream's relation to the clock is refused
#   stale_warn_s: 0.5          # s without a message on an input: WARN on /diagnostics
#   stale_error_s: 2.0         # s without a message on an input: ERROR (the controller: safe hold)
#   max_reject_fraction: 0.1   # rejected share of the messages between two reports above which WARN
