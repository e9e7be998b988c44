"""Offline input is rejected as the online estimator node rejects it: the same samples,
for the same reasons (ntv_ingest.samples against ntv_estimation.estimator_core)."""
from collections import Counter

import numpy as np

from ntv_estimation.estimator_core import EstimatorCore, NodeParams, imu_row
from ntv_ingest import topics
from ntv_ingest.samples import read_samples

from .conftest import T, _header, _quat, _vec

GOOD = np.array([0.0, 0.0, 0.0, 1.0, 0.1, 0.0, 0.3, 0.5, 2.0, 9.81])
# (row index, field slice, value): every defect the node knows, and borderline good ones
DEFECTS = [(3, slice(0, 4), 0.0),            # zero quaternion
           (5, slice(8, 9), np.nan), (6, slice(5, 6), np.inf), (7, slice(2, 3), -np.inf),
           (9, slice(4, 7), 12.0),           # |w| 20.8 rad/s
           (11, slice(7, 10), 90.0),         # |f| 156 m/s^2
           (13, slice(0, 4), 0.2),           # |q| 0.4
           (15, slice(0, 4), 0.76),          # |q| 1.52
           (17, slice(0, 4), 0.74),          # |q| 1.48: kept (normalised)
           (19, slice(4, 7), 11.0)]          # |w| 19.1 rad/s: kept
TILTS = [0.1, np.nan, 0.2, 1.2, -1.01, 0.99, np.inf, 0.3]


def _imu(row: np.ndarray, stamp: int):
    return T['sensor_msgs/msg/Imu'](
        header=_header(stamp, 'imu'), orientation=_quat(row[:4]),
        orientation_covariance=np.zeros(9), angular_velocity=_vec(*row[4:7]),
        angular_velocity_covariance=np.zeros(9), linear_acceleration=_vec(*row[7:10]),
        linear_acceleration_covariance=np.zeros(9))


def test_imu_samples_are_rejected_alike():
    rows = np.tile(GOOD, (24, 1))
    for i, cols, v in DEFECTS:
        rows[i, cols] = v
    stamps = 1_000_000_000 + 10_000_000 * np.arange(rows.shape[0])
    msgs = [(int(s), _imu(r, int(s))) for r, s in zip(rows, stamps)]
    offline = read_samples(topics.CHASSIS, topics.CHASSIS, msgs).rejected
    core = EstimatorCore(NodeParams())
    for s, m in msgs:
        core.add_imu('chassis', s, imu_row(m))
    online = Counter({k.removeprefix('chassis_'): v for k, v in core.rejected.items()
                      if k.startswith('chassis_')})
    assert offline == dict(online) == {'bad_quaternion': 3, 'non_finite': 3,
                                       'absurd_rate': 1, 'absurd_accel': 1}


def test_potentiometer_samples_are_rejected_alike():
    stamps = 1_000_000_000 + 10_000_000 * np.arange(len(TILTS))
    msgs = [(int(s), T['sensor_msgs/msg/JointState'](
        header=_header(int(s), ''), name=['tilt_joint'], position=np.array([x]),
        velocity=np.zeros(0), effort=np.zeros(0))) for x, s in zip(TILTS, stamps)]
    offline = read_samples(topics.POT, topics.POT, msgs, 'tilt_joint').rejected
    core = EstimatorCore(NodeParams())
    for s, m in msgs:
        core.add_tilt(s, list(m.name), list(m.position))
    names = {'tilt_non_finite': 'non_finite', 'tilt_absurd': 'absurd_tilt'}
    online = {names[k]: v for k, v in core.rejected.items() if k in names}
    assert offline == online == {'non_finite': 2, 'absurd_tilt': 2}
