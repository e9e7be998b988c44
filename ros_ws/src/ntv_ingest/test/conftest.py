"""A synthetic logger for the ingestion tests: known signals, stamped as a real logger
stamps them, written with rosbags' own Writer (not the simulator's bag writer).

Every channel is a multi-sine with the slalom's kind of spectrum: 40 tones from 0.1 to
10 Hz, amplitude falling as 1/f, random phases (seeded), scaled to a given RMS. The
sensor samples channel x at its own clock, sample i at true time T_i = i / rate; the
logger stamps it T_i + clock offset + jitter (header) and logs it a transport delay
later (log time), from a wall-clock epoch start in 2023 with sub-microsecond grain.
``truth(topic, t_s)`` gives the exact value of every channel at any true time.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
import sys
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ntv_sim.sensors.models import quaternion_rpy, rpy_quaternion

START_NS = 1_690_000_000_123_456_789        # 2023-07-22, epoch ns, sub-microsecond grain
CHASSIS, BODY = '/ntv/imu/chassis', '/ntv/imu/body'
POT, STEERING, ODOM = '/ntv/tilt/potentiometer', '/ntv/steering', '/ntv/odom'
STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types


def multisine(seed: int, rms: float, f_lo: float = 0.1, f_hi: float = 10.0, n: int = 40
              ) -> Callable[[np.ndarray], np.ndarray]:
    rng = np.random.default_rng(seed)
    f = np.geomspace(f_lo, f_hi, n)
    a = 1.0 / f
    a *= rms / np.sqrt(0.5 * np.sum(a * a))
    ph = rng.uniform(0, 2 * np.pi, n)
    return lambda t: np.sin(2 * np.pi * np.multiply.outer(np.asarray(t, float), f) + ph) @ a


# Channels of each stream: (seed, rms) per column; shared seeds are common signals.
YAW_RATE, HEAVE = (1, 0.3), (2, 0.8)
CHANNELS = {
    CHASSIS: {'roll': (10, 0.03), 'yaw': (11, 0.2), 'wx': (12, 0.1), 'wy': (13, 0.05),
              'wz': YAW_RATE, 'fx': (14, 0.4), 'fy': (15, 1.5), 'fz': HEAVE},
    BODY: {'roll': (20, 0.1), 'yaw': (11, 0.2), 'wx': (22, 0.2), 'wy': (23, 0.05),
           'wz': YAW_RATE, 'fx': (24, 0.4), 'fy': (25, 1.0), 'fz': HEAVE},
    POT: {'x': (30, 0.1)},
    STEERING: {'x': (31, 0.03)},
    ODOM: {'speed': (32, 0.2), 'yaw_rate': YAW_RATE},
}
SIGNALS = {topic: {k: multisine(*v) for k, v in ch.items()} for topic, ch in CHANNELS.items()}


def truth(topic: str, t_s: np.ndarray) -> dict[str, np.ndarray]:
    """Every channel of ``topic`` at true times ``t_s`` (IMUs: also the quaternion)."""
    out = {k: f(t_s) for k, f in SIGNALS[topic].items()}
    if topic in (CHASSIS, BODY):
        out['fz'] = 9.81 + out['fz']
        out['q'] = quaternion_rpy(np.column_stack([out['roll'], 0 * t_s, out['yaw']]))
    if topic == ODOM:
        out['speed'] = 6.0 + out['speed']
    return out


@dataclass
class Logger:
    """How the synthetic logger samples, stamps and drops; every field per topic."""

    duration_s: float = 10.0
    rate_hz: dict[str, float] = field(default_factory=lambda: {
        CHASSIS: 100.0001, BODY: 100.0001, POT: 100.0001, STEERING: 100.0001, ODOM: 50.0})
    jitter: Callable[[np.random.Generator, int], np.ndarray] | None = None   # ns
    clock_offset_ns: dict[str, int] = field(default_factory=dict)
    drop_s: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    # sample index -> 'nan', 'zero_q', 'dup' (logged twice), 'future' (stamp 1 s ahead)
    bad: dict[str, dict[int, str]] = field(default_factory=dict)
    names: dict[str, str] = field(default_factory=dict)            # contract -> bag topic
    joints: dict[str, list[str]] = field(default_factory=dict)     # JointState names
    joint_index: dict[str, int] = field(default_factory=dict)      # where the reading sits
    skip: tuple[str, ...] = ()
    log_delay_ns: int = 2_345_678
    header_stamps: bool = True            # False: every header stamp zero (log time only)
    storage: str = 'mcap'
    seed: int = 7

    def sample_times(self, topic: str) -> np.ndarray:
        """True times (s from the start) of the samples the logger keeps."""
        t = np.arange(int(self.duration_s * self.rate_hz[topic]) + 1) / self.rate_hz[topic]
        keep = np.ones(t.size, bool)
        for a, length in self.drop_s.get(topic, []):
            keep &= ~((t >= a) & (t < a + length - 1e-9))
        return t[keep]


def _time(ns: int) -> Any:
    return T['builtin_interfaces/msg/Time'](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(ns: int, frame: str) -> Any:
    return T['std_msgs/msg/Header'](stamp=_time(ns), frame_id=frame)


def _vec(x: float, y: float, z: float) -> Any:
    return T['geometry_msgs/msg/Vector3'](x=x, y=y, z=z)


def _quat(q: np.ndarray) -> Any:
    return T['geometry_msgs/msg/Quaternion'](x=q[0], y=q[1], z=q[2], w=q[3])


def _message(topic: str, v: dict[str, Any], stamp_ns: int, lg: Logger) -> Any:
    if topic in (CHASSIS, BODY):
        return T['sensor_msgs/msg/Imu'](
            header=_header(stamp_ns, 'imu'), orientation=_quat(v['q']),
            orientation_covariance=np.zeros(9), angular_velocity=_vec(v['wx'], v['wy'], v['wz']),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=_vec(v['fx'], v['fy'], v['fz']),
            linear_acceleration_covariance=np.zeros(9))
    if topic == ODOM:
        pose = T['geometry_msgs/msg/PoseWithCovariance'](
            pose=T['geometry_msgs/msg/Pose'](
                position=T['geometry_msgs/msg/Point'](x=v['x'], y=0.0, z=0.0),
                orientation=_quat(np.array([0.0, 0.0, 0.0, 1.0]))), covariance=np.zeros(36))
        twist = T['geometry_msgs/msg/TwistWithCovariance'](
            twist=T['geometry_msgs/msg/Twist'](linear=_vec(v['speed'], 0.0, 0.0),
                                               angular=_vec(0.0, 0.0, v['yaw_rate'])),
            covariance=np.zeros(36))
        return T['nav_msgs/msg/Odometry'](header=_header(stamp_ns, 'odom'),
                                          child_frame_id='base_link', pose=pose, twist=twist)
    names = lg.joints.get(topic, ['tilt_joint' if topic == POT else 'steering_joint'])
    pos = np.zeros(len(names))
    pos[lg.joint_index.get(topic, 0)] = v['x']
    return T['sensor_msgs/msg/JointState'](header=_header(stamp_ns, ''), name=names,
                                           position=pos, velocity=np.zeros(0),
                                           effort=np.zeros(0))


def write_bag(path: Path, lg: Logger) -> Path:
    """Write the logger's bag; returns its path."""
    rng = np.random.default_rng(lg.seed)
    records = []
    for topic in (CHASSIS, BODY, POT, STEERING, ODOM):
        if topic in lg.skip:
            continue
        t = lg.sample_times(topic)
        v = truth(topic, t)
        if topic == ODOM:
            v['x'] = 6.0 * t
        jit = lg.jitter(rng, t.size) if lg.jitter else np.zeros(t.size)
        # integer ns throughout: float64 at 1.7e18 ns would have a grain of 256 ns; a host
        # queue keeps the samples in order (a sample stamped 1 us after a late one)
        stamps = (START_NS + np.round(t * 1e9).astype(np.int64)
                  + lg.clock_offset_ns.get(topic, 0) + np.round(jit).astype(np.int64))
        stamps = np.maximum.accumulate(stamps + 1000 * np.arange(t.size)) - 1000 * np.arange(
            t.size)
        for i in range(t.size):
            row = {k: x[i] for k, x in v.items()}
            bad = lg.bad.get(topic, {}).get(i)
            if bad == 'nan':
                row['fy' if 'fy' in row else 'x'] = np.nan
            elif bad == 'zero_q':
                row['q'] = np.zeros(4)
            stamp = int(stamps[i]) + (1_000_000_000 if bad == 'future' else 0)
            msg = _message(topic, row, stamp if lg.header_stamps else 0, lg)
            log_ns = int(stamps[i]) + lg.log_delay_ns
            for _ in range(2 if bad == 'dup' else 1):
                records.append((log_ns, lg.names.get(topic, topic), msg))
    records.sort(key=lambda r: r[0])            # stable: a duplicate follows its original
    plugin = StoragePlugin.MCAP if lg.storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {}
        for _, name, msg in records:
            if name not in conns:
                conns[name] = w.add_connection(name, msg.__msgtype__, typestore=STORE)
        for log_ns, name, msg in records:
            w.write(conns[name], log_ns, STORE.serialize_cdr(msg, msg.__msgtype__))
    return path


@pytest.fixture
def logger_bag(tmp_path: Path) -> Callable[..., Path]:
    """``logger_bag(**Logger fields)`` -> the path of a freshly written bag."""
    count = iter(range(1000))

    def make(**kw: Any) -> Path:
        return write_bag(tmp_path / f'bag{next(count)}', Logger(**kw))
    return make


def grid_values(rec: Any, topic: str) -> dict[str, np.ndarray]:
    """The channels of ``topic`` as the recording holds them on its grid."""
    s = rec.streams
    if topic in (POT, STEERING):
        return {'x': s.tilt if topic == POT else s.steering}
    imu = {i.name: i for i in s.imus}['chassis' if topic == CHASSIS else 'body']
    return {'wz': imu.angular_velocity[:, 2], 'fy': imu.linear_acceleration[:, 1],
            'fz': imu.linear_acceleration[:, 2], 'roll': rpy_quaternion(imu.orientation)[:, 0]}


def grid_truth_times(rec: Any) -> np.ndarray:
    """True times (s from the logger's start) of the recording's grid."""
    return (rec.t0_ns - START_NS) * 1e-9 + rec.streams.t


def rel_errors(rec: Any, topic: str, where: np.ndarray | None = None) -> dict[str, float]:
    """RMS error against the truth, relative to the channel's standard deviation."""
    tr = truth(topic, grid_truth_times(rec))
    sel = slice(None) if where is None else where
    return {k: float(np.sqrt(np.mean((v - tr[k])[sel] ** 2)) / np.std(tr[k]))
            for k, v in grid_values(rec, topic).items()}


@pytest.fixture
def synth() -> ModuleType:
    """This module: the signals, their truth and the error helpers, for the tests."""
    return sys.modules[__name__]
