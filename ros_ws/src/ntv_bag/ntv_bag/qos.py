"""The contract's topics, their types and QoS profiles as rosbag2 stores them.

A bag keeps each topic's ``offered_qos_profiles`` so a replay restores them: the
publishers' own (:func:`to_bag_qos`) when the recorder sees them, else the named
profiles (the simulator, a topic subscribed to before its publisher appeared).
"""
from __future__ import annotations

from typing import Any

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

# The contract's topics and their types (CONTRACT.md, "Topics").
CONTRACT_TOPICS: dict[str, str] = {
    '/ntv/imu/chassis': 'sensor_msgs/msg/Imu',
    '/ntv/imu/body': 'sensor_msgs/msg/Imu',
    '/ntv/tilt/potentiometer': 'sensor_msgs/msg/JointState',
    '/ntv/steering': 'sensor_msgs/msg/JointState',
    '/ntv/odom': 'nav_msgs/msg/Odometry',
    '/ntv/sim/truth': 'ntv_msgs/msg/VehicleTruth',
    '/ntv/ground_forces': 'ntv_msgs/msg/GroundForces',
    '/ntv/tilt/command': 'ntv_msgs/msg/TiltCommand',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
# Topics on the sensor-data QoS profile (CONTRACT.md: "IMU and potentiometer topics").
SENSOR_TOPICS: frozenset[str] = frozenset(
    {'/ntv/imu/chassis', '/ntv/imu/body', '/ntv/tilt/potentiometer'})

# rosbag2 writes an infinite duration as the largest rmw_time_t it can represent.
_INFINITE = QosTime(9223372036, 854775807)


def qos_profile(kind: str, depth: int | None = None) -> Qos:
    """A named QoS profile as rosbag2 stores it in ``offered_qos_profiles``.

    Parameters
    ----------
    kind : {'sensor', 'default', 'latched'}
        ``sensor``: rmw_qos_profile_sensor_data (best effort, volatile, keep last 5);
        ``default``: reliable, volatile, keep last 10; ``latched``: reliable,
        transient local, keep last 1.
    depth : int, optional
        History depth instead of the profile's.
    """
    table = {
        'sensor': (QosReliability.BEST_EFFORT, QosDurability.VOLATILE, 5),
        'default': (QosReliability.RELIABLE, QosDurability.VOLATILE, 10),
        'latched': (QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1),
    }
    if kind not in table:
        raise ValueError(f'unknown QoS profile {kind!r}: expected one of {sorted(table)}')
    reliability, durability, default_depth = table[kind]
    return Qos(QosHistory.KEEP_LAST, default_depth if depth is None else depth,
               reliability, durability, _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC,
               _INFINITE, False)


def default_qos_kind(topic: str) -> str:
    """``'sensor'`` for the contract's sensor topics, ``'default'`` otherwise."""
    return 'sensor' if topic in SENSOR_TOPICS else 'default'


def _qos_time(duration: Any) -> QosTime:
    ns = duration.nanoseconds
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def to_bag_qos(profile: Any) -> Qos:
    """A ROS QoSProfile as rosbags' Qos (what rosbag2 stores as offered_qos_profiles).

    The profile is read by attribute, so this module needs no ROS client library (the recorder node
    passes what its publishers offer).
    """
    return Qos(QosHistory(int(profile.history)), int(profile.depth),
               QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
               _qos_time(profile.deadline), _qos_time(profile.lifespan),
               QosLiveliness(int(profile.liveliness)),
               _qos_time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))
