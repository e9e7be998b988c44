# Parameters of sim_node (ros2 run ntv_sim sim_node --ros-args --params-file <this file>).
# Units in the names; defaults as declared by the node.
# Only values that differ from the node's defaults belong here: a value given under
# the node's name beats one a launch file gives every node (`/**`, SetParameter).
# This file sets none; the lines below are the defaults, for reference (the node's
# parameter descriptors say the same: unit, range).
sim_node:
  ros__parameters: {}
#   model: ipm                 # ipm | trike | flue
#   scenario: ""               # "" = the model's first: slalom | elk | accelerate
#   speed_mps: -1.0            # -1 = the model's default speed (ipm: 8 m/s)
#   tilt: driver               # ipm: none | driver | controller
#   duration_s: 0.0            # 0 = the scenario's default (slalom: 20 s)
#   seed: 0                    # seed of the sensor errors
#   noise: true                # sensor noise, bias, quantisation
#   effects_file: ""           # effects YAML (CONTRACT.md), "" = the nominal vehicle
#   vehicle_file: ""           # vehicle file (ntv_sim/vehicle.py), "" = the paper's IPM tables
#   sample_rate_hz: 0.0        # sensor rate, 0 = the vehicle file's (100 Hz)
#   real_time_factor: 1.0      # sim seconds per wall second
#   publish_clock: true        # drive /clock from sim time (the stamps are sim time from 0)
#   publish_truth: true        # /ntv/sim/truth
#   command_timeout_s: 0.1     # older tilt commands are stale (controller mode)
#   exit_at_end: true          # exit when the run ends (false: hold)
#   wait_for_subscribers: 0    # start once /ntv/imu/chassis has this many subscribers
#   lockstep: false            # tilt controller: step only when the command of the sample came
#   lockstep_timeout_s: 2.0    # s, lockstep: wall wait for a command before zero torque
#   lockstep_start_timeout_s: 30.0  # s, lockstep: wall wait for the controller at start
#   lockstep_settle_s: 0.5     # s, lockstep: wall wait after the controller is matched
#   # input checks and health (ntv_bag.input_guard.InputParams, the same in every node)
#   stamp_tolerance_s: 1.0     # s, a stamp this far from its stream's relation to the clock is refused
#   stale_warn_s: 0.5          # s without a message on an input: WARN on /diagnostics
#   stale_error_s: 2.0         # s without a message on an input: ERROR (the controller: safe hold)
#   max_reject_fraction: 0.1   # rejected share of the messages between two reports above which WARN
