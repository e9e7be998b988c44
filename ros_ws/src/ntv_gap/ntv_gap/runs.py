"""Bags -> :class:`~ntv_sim.replay.MeasuredRun`: what the diagnosis sees of a real run.

A "real" bag holds the five measured topics (CONTRACT.md): both IMUs, potentiometer,
steering, odometry. Stamps are the measurement times (header stamps); every stream is
put on one uniform grid, the chassis IMU's, starting at 0 s.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from ntv_bag.reader import load_topics
from ntv_sim import replay
from ntv_sim.sensors import models as sensors

Array = npt.NDArray[np.float64]
IMU_TOPICS = {'chassis': '/ntv/imu/chassis', 'body': '/ntv/imu/body'}
POT_TOPIC = '/ntv/tilt/potentiometer'
STEER_TOPIC = '/ntv/steering'
ODOM_TOPIC = '/ntv/odom'
MEASURED = (IMU_TOPICS['chassis'], IMU_TOPICS['body'], POT_TOPIC, STEER_TOPIC, ODOM_TOPIC)
MIN_SAMPLES = 200


class GapInputError(ValueError):
    """A bag the diagnosis cannot use (missing topic, too short, broken grid)."""


@dataclass(frozen=True)
class RunInfo:
    """What the diagnosis reports about a run besides its data."""

    name: str
    path: str
    speed_mps: float
    tilt: str              # 'driver' (tilted) or 'none'
    mirrored: bool         # the run turned right first
    duration_s: float


def _stamp(msg, t_ns: int) -> float:
    h = getattr(msg, 'header', None)
    if h is not None and (h.stamp.sec or h.stamp.nanosec):
        return h.stamp.sec + h.stamp.nanosec * 1e-9
    return t_ns * 1e-9


def _sorted(items: list, key) -> tuple[Array, list]:
    t = np.array([key(m, tn) for tn, m in items], float)
    order = np.argsort(t, kind='stable')
    t = t[order]
    msgs = [items[i][1] for i in order]
    keep = np.concatenate([[True], np.diff(t) > 0])       # drop duplicated stamps
    return t[keep], [m for m, k in zip(msgs, keep) if k]


def _interp_cols(t_new: Array, t: Array, x: Array) -> Array:
    return np.column_stack([np.interp(t_new, t, x[:, j]) for j in range(x.shape[1])])


def streams_from_topics(topics: dict[str, list], where: str = 'bag') -> sensors.SensorStreams:
    """The measured topics of one run -> :class:`SensorStreams` on a uniform grid."""
    for name in MEASURED:
        if not topics.get(name):
            raise GapInputError(f'{where}: no messages on {name} (a run needs the five '
                                f'measured topics: {", ".join(MEASURED)})')
    t_ref, _ = _sorted(topics[IMU_TOPICS['chassis']], _stamp)
    if t_ref.size < MIN_SAMPLES:
        raise GapInputError(f'{where}: {t_ref.size} chassis IMU samples, need at least '
                            f'{MIN_SAMPLES}')
    dt = float(np.median(np.diff(t_ref)))
    if not dt > 0:
        raise GapInputError(f'{where}: chassis IMU stamps do not increase')
    t0 = t_ref[0]
    n = int(np.floor((t_ref[-1] - t0) / dt + 1e-6)) + 1
    grid = t0 + np.arange(n) * dt
    imus = []
    for name, topic in IMU_TOPICS.items():
        t, msgs = _sorted(topics[topic], _stamp)
        q = np.array([[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w]
                      for m in msgs])
        w = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                      for m in msgs])
        a = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                       m.linear_acceleration.z] for m in msgs])
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(w)) and np.all(np.isfinite(a))):
            raise GapInputError(f'{where}: non-finite values on {topic}')
        rpy = np.unwrap(sensors.rpy_quaternion(q), axis=0)
        imus.append(sensors.ImuStream(name, sensors.quaternion_rpy(_interp_cols(grid, t, rpy)),
                                      _interp_cols(grid, t, w), _interp_cols(grid, t, a)))
    joints = []
    for topic in (POT_TOPIC, STEER_TOPIC):
        t, msgs = _sorted(topics[topic], _stamp)
        x = np.array([float(m.position[0]) if len(m.position) else np.nan for m in msgs])
        ok = np.isfinite(x)
        if ok.sum() < MIN_SAMPLES // 2:
            raise GapInputError(f'{where}: {topic} has too few valid positions')
        joints.append(np.interp(grid, t[ok], x[ok]))
    to, msgs = _sorted(topics[ODOM_TOPIC], _stamp)
    pos = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in msgs])
    qo = np.array([[m.pose.pose.orientation.x, m.pose.pose.orientation.y,
                    m.pose.pose.orientation.z, m.pose.pose.orientation.w] for m in msgs])
    yaw = np.unwrap(sensors.rpy_quaternion(qo)[:, 2])
    speed = np.array([m.twist.twist.linear.x for m in msgs])
    yaw_rate = np.array([m.twist.twist.angular.z for m in msgs])
    return sensors.SensorStreams(t=grid - t0, imus=tuple(imus), tilt=joints[0],
                                 steering=joints[1], odom_t=to - t0, odom_position=pos,
                                 odom_yaw=yaw, odom_speed=speed, odom_yaw_rate=yaw_rate)


def info(name: str, path: str, run: replay.MeasuredRun) -> RunInfo:
    # the first turn (half the largest yaw rate) is to the right: the paper's slalom mirrored
    r = run.yaw_rate
    first = np.argmax(np.abs(r) > 0.5 * np.abs(r).max())
    return RunInfo(name, path, run.speed_mps, 'driver' if run.tilted else 'none',
                   bool(r[first] < 0), float(run.streams.t[-1]))


def load_run(path: str | Path) -> tuple[replay.MeasuredRun, RunInfo]:
    """A bag directory -> the measured run and what the report says about it."""
    p = Path(path)
    name = p.name or str(p)
    topics = load_topics(p, topics=list(MEASURED))
    streams = streams_from_topics(topics, str(p))
    if not np.mean(streams.odom_speed) > 0.5:
        raise GapInputError(f'{p}: mean odometry speed {np.mean(streams.odom_speed):.2f} m/s; '
                            f'the diagnosis needs a moving run (> 0.5 m/s)')
    run = replay.from_streams(name, streams)
    return run, info(name, str(p), run)
