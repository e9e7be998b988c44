"""The contract topics this layer reads (CONTRACT.md, "Topics"), their types and roles."""
from __future__ import annotations

CHASSIS = '/ntv/imu/chassis'
BODY = '/ntv/imu/body'
POT = '/ntv/tilt/potentiometer'
STEERING = '/ntv/steering'
ODOM = '/ntv/odom'
TRUTH = '/ntv/sim/truth'

# The five topics a real vehicle measures, in the order reasons are looked for.
MEASURED = (CHASSIS, BODY, POT, STEERING, ODOM)
# Streams put on the common uniform grid; odometry and truth keep their own times.
GRIDDED = (CHASSIS, BODY, POT, STEERING)
IMU_NAMES = {CHASSIS: 'chassis', BODY: 'body'}

TYPES = {
    CHASSIS: 'sensor_msgs/msg/Imu',
    BODY: 'sensor_msgs/msg/Imu',
    POT: 'sensor_msgs/msg/JointState',
    STEERING: 'sensor_msgs/msg/JointState',
    ODOM: 'nav_msgs/msg/Odometry',
    TRUTH: 'ntv_msgs/msg/VehicleTruth',
}
# The joint a JointState topic is read by when the message holds several.
DEFAULT_JOINTS = {POT: 'tilt_joint', STEERING: 'steering_joint'}
