"""The topic boundary: simulator results as message field trees (CONTRACT.md "Topics").

This is the one place where the models' outputs become ROS messages. Each function
returns plain dicts shaped like the message (nested dicts for sub-messages), which the
bag writer turns into rosbags messages and ``sim_node`` into ROS messages, so both
carry identical content. Frames: the paper's roll-plane (x lateral-left, y up) is REP 103
(y, z) of the road frame; roll is + leaning right.
"""
from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from ntv_bag.stamps import ns_fields, seconds_ns
from ntv_sim.model.motion import VehicleMotion
from ntv_sim.sensors.models import SensorStreams, quaternion_rpy

# IMU name (BodyMotion.name) -> topic and frame: the IPM has both, the trike and the Flue
# (one rigid tilting body) only 'body'.
IMU_TOPICS = {'chassis': ('/ntv/imu/chassis', 'imu_chassis'), 'body': ('/ntv/imu/body', 'imu_body')}
MEASURED_TOPICS = {
    '/ntv/imu/chassis': 'sensor_msgs/msg/Imu',
    '/ntv/imu/body': 'sensor_msgs/msg/Imu',
    '/ntv/tilt/potentiometer': 'sensor_msgs/msg/JointState',
    '/ntv/steering': 'sensor_msgs/msg/JointState',
    '/ntv/odom': 'nav_msgs/msg/Odometry',
}
TRUTH_TOPIC = ('/ntv/sim/truth', 'ntv_msgs/msg/VehicleTruth')


def stamp(t_s: float) -> dict[str, int]:
    """The ``builtin_interfaces/Time`` fields of sim time ``t_s``."""
    return ns_fields(seconds_ns(t_s))


def _diag(v: float) -> list[float]:
    """A diagonal 3x3 covariance, row-major. The IMU covariances are the sensor model's
    white noise at the sample rate (REP 145: -1 in element 0 would mean "not provided";
    we provide them)."""
    return [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v]


def imu_messages(streams: SensorStreams, k: int, cov: dict[str, float] | None = None
                 ) -> Iterator[tuple[str, float, dict[str, Any]]]:
    """(topic, t, fields) of both IMUs at sample k."""
    t = float(streams.t[k])
    c = cov or {}
    for imu in streams.imus:
        topic, frame = IMU_TOPICS[imu.name]
        q = imu.orientation[k]
        w = imu.angular_velocity[k]
        a = imu.linear_acceleration[k]
        yield topic, t, {
            'header': {'stamp': stamp(t), 'frame_id': frame},
            'orientation': {'x': q[0], 'y': q[1], 'z': q[2], 'w': q[3]},
            'orientation_covariance': _diag(c.get('orientation', 0.0)),
            'angular_velocity': {'x': w[0], 'y': w[1], 'z': w[2]},
            'angular_velocity_covariance': _diag(c.get('gyro', 0.0)),
            'linear_acceleration': {'x': a[0], 'y': a[1], 'z': a[2]},
            'linear_acceleration_covariance': _diag(c.get('accel', 0.0)),
        }


def joint_messages(streams: SensorStreams, k: int) -> Iterator[tuple[str, float, dict[str, Any]]]:
    t = float(streams.t[k])
    yield '/ntv/tilt/potentiometer', t, {
        'header': {'stamp': stamp(t), 'frame_id': ''}, 'name': ['tilt_joint'],
        'position': [float(streams.tilt[k])], 'velocity': [], 'effort': []}
    yield '/ntv/steering', t, {
        'header': {'stamp': stamp(t), 'frame_id': ''}, 'name': ['steering_joint'],
        'position': [float(streams.steering[k])], 'velocity': [], 'effort': []}


def odom_message(streams: SensorStreams, j: int) -> tuple[str, float, dict[str, Any]]:
    t = float(streams.odom_t[j])
    yaw = float(streams.odom_yaw[j])
    q = quaternion_rpy(np.array([[0.0, 0.0, yaw]]))[0]
    x, y = streams.odom_position[j]
    return '/ntv/odom', t, {
        'header': {'stamp': stamp(t), 'frame_id': 'odom'}, 'child_frame_id': 'base_link',
        'pose': {'pose': {'position': {'x': float(x), 'y': float(y), 'z': 0.0},
                          'orientation': {'x': q[0], 'y': q[1], 'z': q[2], 'w': q[3]}},
                 'covariance': [0.0] * 36},
        'twist': {'twist': {'linear': {'x': float(streams.odom_speed[j]), 'y': 0.0, 'z': 0.0},
                            'angular': {'x': 0.0, 'y': 0.0,
                                        'z': float(streams.odom_yaw_rate[j])}},
                  'covariance': [0.0] * 36},
    }


def truth_message(motion: VehicleMotion, k: int) -> tuple[str, float, dict[str, Any]]:
    t = float(motion.t[k])
    fn = motion.tire_normal_force[k]
    j2 = motion.extra.get('j2_reaction_on_m_b1')
    j2k = np.asarray(j2)[k] if j2 is not None else np.zeros(2)
    return TRUTH_TOPIC[0], t, {
        'header': {'stamp': stamp(t), 'frame_id': 'road'},
        'model': motion.model,
        'body_names': list(motion.body_names),
        'body_roll': [float(v) for v in motion.body_roll[k]],
        'body_roll_rate': [float(v) for v in motion.body_roll_rate[k]],
        'theta_d': float(motion.tilt_angle[k]),
        'theta_d_rate': float(motion.tilt_rate[k]),
        'tire_names': list(motion.tire_names),
        'tire_normal_force': [float(v) for v in fn],
        'tire_lateral_force': [float(v) for v in motion.tire_lateral_force[k]],
        'tire_contact': [bool(v > 0) for v in fn],
        'tilt_torque': float(motion.tilt_torque[k]),
        # paper (x lateral-left, y up) -> REP 103 (y, z)
        'j2_reaction': {'x': 0.0, 'y': float(j2k[0]), 'z': float(j2k[1])},
        'lateral_acceleration': float(motion.lateral_acceleration[k]),
        'max_constraint_violation': float(motion.max_constraint_violation),
    }


def measured_topics(streams: SensorStreams) -> dict[str, str]:
    """The measured topics a run has (an IMU topic only where the vehicle has that IMU)."""
    present = {IMU_TOPICS[imu.name][0] for imu in streams.imus}
    return {t: m for t, m in MEASURED_TOPICS.items()
            if not t.startswith('/ntv/imu/') or t in present}


def all_messages(motion: VehicleMotion, streams: SensorStreams, truth: bool = True
                 ) -> Iterator[tuple[str, float, dict[str, Any]]]:
    """Every message of a run in time order (ties: the contract's topic order)."""
    odom_iter = iter(range(streams.odom_t.size))
    next_odom = next(odom_iter, None)
    for k in range(streams.t.size):
        t = streams.t[k]
        yield from imu_messages(streams, k)
        yield from joint_messages(streams, k)
        while next_odom is not None and streams.odom_t[next_odom] <= t + 1e-12:
            yield odom_message(streams, next_odom)
            next_odom = next(odom_iter, None)
        if truth:
            yield truth_message(motion, k)
