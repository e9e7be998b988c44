"""Offline input is rejected as the online estimator node rejects it: the same samples,
for the same reasons (ntv_ingest.samples against ntv_estimation.estimator_core; both
judge by ``ntv_bag.input_guard.ENVELOPES``).

Each defect the node knows at and around its bounds, then generated values (hypothesis):
any float in any field, unit and broken quaternions, rates and accelerations at and
beyond their bounds, fed one by one to the node's core as estimator_node receives them
(:meth:`EstimatorCore.on_imu`, :meth:`~EstimatorCore.on_tilt`) and as one recording to
:func:`ntv_ingest.samples.read_samples`. Stamps are clean and increasing here (the stamp
rules differ by design: the node judges them against its clock, ntv_ingest against the
whole recording).
"""
from collections import Counter
import copy
import math
from types import SimpleNamespace as NS

from hypothesis import given, settings
from hypothesis import strategies as st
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
    names = {'tilt_non_finite': 'non_finite', 'tilt_absurd': 'absurd'}
    online = {names[k]: v for k, v in core.rejected.items() if k in names}
    assert offline == online == {'non_finite': 2, 'absurd': 2}


# -- generated ----------------------------------------------------------------------------

NS_PER_S = 1_000_000_000
CORE = EstimatorCore(NodeParams())
values = st.one_of(st.floats(), st.floats(-30, 30), st.sampled_from(
    [0.0, 1.0, 0.5, 1.5, 1.5000001, 0.4999999, 20.0, 20.0000001, 150.0, 150.0001, 1e200,
     math.nan, math.inf, -math.inf]))


def header(k: int) -> NS:
    return NS(stamp=NS(sec=1000 + k // 100, nanosec=(k % 100) * 10_000_000))


def imu(k: int, v: list[float]) -> NS:
    return NS(header=header(k), orientation=NS(x=v[0], y=v[1], z=v[2], w=v[3]),
              angular_velocity=NS(x=v[4], y=v[5], z=v[6]),
              linear_acceleration=NS(x=v[7], y=v[8], z=v[9]))


def online_reason(stream: str, msg: NS, k: int) -> str:
    """The reason estimator_node's core rejects ``msg`` with ('' when it takes it)."""
    core = copy.deepcopy(CORE)
    now = (1000 * NS_PER_S) + k * 10_000_000
    (core.on_tilt(msg, now) if stream == 'tilt' else core.on_imu(stream, msg, now))
    assert sum(core.rejected.values()) <= 1
    if not core.rejected:
        return ''
    reason = next(iter(core.rejected)).removeprefix(f'{stream}_')
    return 'joint_missing' if reason == 'empty' else reason


def offline(topic: str, msgs: list[NS]) -> tuple[list[bool], dict[str, int]]:
    """Which messages ntv_ingest keeps, and its rejection counts by reason."""
    joint = 'tilt_joint' if topic == topics.POT else None
    s = read_samples(topic, topic, [(k * 10_000_000, m) for k, m in enumerate(msgs)], joint)
    kept = set(s.stamp_ns.tolist())
    stamps = [m.header.stamp.sec * NS_PER_S + m.header.stamp.nanosec for m in msgs]
    return [t in kept for t in stamps], s.rejected


def _check(stream: str, topic: str, msgs: list[NS]) -> None:
    online = [online_reason(stream, m, k) for k, m in enumerate(msgs)]
    kept, counted = offline(topic, msgs)
    assert [r == '' for r in online] == kept, (online, kept)
    want: dict[str, int] = {}
    for r in online:
        if r:
            want[r] = want.get(r, 0) + 1
    assert counted == want, (counted, want)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.lists(values, min_size=10, max_size=10), min_size=1, max_size=6),
       st.sampled_from(['chassis', 'body']))
def test_imu_rejections_online_equal_offline(rows, stream):
    _check(stream, topics.CHASSIS if stream == 'chassis' else topics.BODY,
           [imu(k, v) for k, v in enumerate(rows)])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(values, st.booleans()), min_size=1, max_size=6))
def test_potentiometer_rejections_online_equal_offline(samples):
    msgs = [NS(header=header(k), name=['tilt_joint'], position=[v] if present else [])
            for k, (v, present) in enumerate(samples)]
    _check('tilt', topics.POT, msgs)
