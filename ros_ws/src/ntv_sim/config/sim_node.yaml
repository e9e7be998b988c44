# Parameters of sim_node (ros2 run ntv_sim sim_node --ros-args --params-file <this file>).
# Units in the names; defaults as declared by the node.
sim_node:
  ros__parameters:
    model: ipm                 # ipm | trike | flue
    scenario: ""               # "" = the model's first: slalom | elk | accelerate
    speed_mps: 8.0             # -1 = the model's default speed
    tilt: driver               # ipm: none | driver | controller
    duration_s: 20.0           # 0 = the scenario's default
    seed: 0                    # seed of the sensor errors
    noise: true                # sensor noise, bias, quantisation
    effects_file: ""           # effects YAML (CONTRACT.md), "" = the nominal vehicle
    vehicle_file: ""           # vehicle file (ntv_sim/vehicle.py), "" = the paper's IPM tables
    sample_rate_hz: 0.0        # sensor rate, 0 = the vehicle file's (100 Hz)
    real_time_factor: 1.0      # sim seconds per wall second
    publish_clock: false       # drive /clock from sim time
    publish_truth: true        # /ntv/sim/truth
    command_timeout_s: 0.1     # older tilt commands are stale (controller mode)
    exit_at_end: false         # shut down when the run ends
    wait_for_subscribers: 0    # start once /ntv/imu/chassis has this many subscribers
    lockstep: false            # tilt controller: step only when the command of the sample came
