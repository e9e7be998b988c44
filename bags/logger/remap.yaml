# The logger's topic names read as the contract's (ntv ... --map bags/logger/remap.yaml).
remap:
  /vehicle/imu_lower/data: /ntv/imu/chassis
  /vehicle/imu_upper/data: /ntv/imu/body
  /vehicle/lean_pot: /ntv/tilt/potentiometer
  /vehicle/steering_angle: /ntv/steering
  /vehicle/odom: /ntv/odom
