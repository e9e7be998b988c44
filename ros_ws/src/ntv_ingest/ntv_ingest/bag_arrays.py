"""A bag's measured topics as arrays (the inverse of :mod:`ntv_sim.topics`).

Sensor times are the messages' header stamps (the time of the measurement), shifted so
the run starts at 0; every IMU sample is kept, the potentiometer, steering and odometry
are matched to the chassis IMU's times by the latest sample at or before.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_bag.errors import BagReadError
from ntv_bag.reader import load_topics
from ntv_bag.stamps import header_ns
from ntv_sim.sensors.models import ImuStream, SensorStreams

Array = npt.NDArray[np.float64]
IMU_TOPICS = {'/ntv/imu/chassis': 'chassis', '/ntv/imu/body': 'body'}


@dataclass(frozen=True)
class BagRun:
    path: Path
    t0_ns: int
    streams: SensorStreams
    truth: dict[str, Any] | None     # /ntv/sim/truth when the bag has it: arrays and name lists


def _stamps(msgs: list) -> Array:
    return np.array([header_ns(m) for _, m in msgs], dtype=np.int64)


def _imu(name: str, msgs: list) -> ImuStream:
    o = np.array([[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w]
                  for _, m in msgs])
    w = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                  for _, m in msgs])
    a = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                  for _, m in msgs])
    return ImuStream(name, o, w, a)


def _hold(t_src: Array, v: Array, t: Array) -> Array:
    idx = np.clip(np.searchsorted(t_src, t, side='right') - 1, 0, len(t_src) - 1)
    return v[idx]


def imu_rows(imu: ImuStream) -> Array:
    """(N, 10) [qx, qy, qz, qw, wx, wy, wz, fx, fy, fz] (the estimator's input layout)."""
    return np.hstack([imu.orientation, imu.angular_velocity, imu.linear_acceleration])


def load(path: str | Path) -> BagRun:
    """Read a bag's measured topics (and truth, when present) into arrays."""
    p = Path(path)
    topics = load_topics(p)
    imus = [(name, topics[t]) for t, name in IMU_TOPICS.items() if topics.get(t)]
    if not imus:
        raise BagReadError(f'{p}: no IMU messages (expected /ntv/imu/chassis or /ntv/imu/body)')
    for needed in ('/ntv/tilt/potentiometer', '/ntv/odom'):
        if not topics.get(needed):
            raise BagReadError(f'{p}: no {needed} messages')
    ref = _stamps(imus[0][1])
    t0 = int(ref[0])
    t = (ref - t0) * 1e-9
    streams_imu = []
    for name, msgs in imus:
        st = (_stamps(msgs) - t0) * 1e-9
        imu = _imu(name, msgs)
        if st.shape != t.shape or np.abs(st - t).max() > 1e-6:
            imu = ImuStream(name, *(_hold(st, x, t) for x in (imu.orientation,
                                                             imu.angular_velocity,
                                                             imu.linear_acceleration)))
        streams_imu.append(imu)

    def joint(topic: str) -> Array:
        msgs = topics.get(topic) or []
        if not msgs:
            return np.zeros_like(t)
        return _hold((_stamps(msgs) - t0) * 1e-9,
                     np.array([float(m.position[0]) for _, m in msgs]), t)
    odom = topics['/ntv/odom']
    ot = (_stamps(odom) - t0) * 1e-9
    pos = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for _, m in odom])
    q = np.array([[m.pose.pose.orientation.z, m.pose.pose.orientation.w] for _, m in odom])
    yaw = 2 * np.arctan2(q[:, 0], q[:, 1])
    streams = SensorStreams(
        t=t, imus=tuple(streams_imu), tilt=joint('/ntv/tilt/potentiometer'),
        steering=joint('/ntv/steering'), odom_t=ot, odom_position=pos, odom_yaw=yaw,
        odom_speed=np.array([m.twist.twist.linear.x for _, m in odom]),
        odom_yaw_rate=np.array([m.twist.twist.angular.z for _, m in odom]))
    truth = None
    if topics.get('/ntv/sim/truth'):
        tm = topics['/ntv/sim/truth']
        truth = {
            't': (_stamps(tm) - t0) * 1e-9,
            'tire_names': list(tm[0][1].tire_names),
            'body_names': list(tm[0][1].body_names),
            'tire_normal_force': np.array([list(m.tire_normal_force) for _, m in tm]),
            'tire_lateral_force': np.array([list(m.tire_lateral_force) for _, m in tm]),
            'body_roll': np.array([list(m.body_roll) for _, m in tm]),
            'theta_d': np.array([m.theta_d for _, m in tm]),
            'tilt_torque': np.array([m.tilt_torque for _, m in tm]),
            'j2_reaction': np.array([[m.j2_reaction.y, m.j2_reaction.z] for _, m in tm]),
        }
    return BagRun(p, t0, streams, truth)
