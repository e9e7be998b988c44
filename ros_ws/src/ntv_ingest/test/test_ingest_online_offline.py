"""Offline (ntv_ingest) and online (estimator_node's core) reject the same samples.

The same IMU and potentiometer messages go one by one into
:class:`ntv_estimation.estimator_core.EstimatorCore` (as estimator_node receives them)
and as one recording into :func:`ntv_ingest.samples.read_samples`; every message is
rejected by both or by neither, for the same reason (both judge by
``ntv_bag.input_guard.ENVELOPES``). Values are generated (hypothesis): any float in any
field, unit and broken quaternions, rates and accelerations at and beyond their bounds.
Stamps are clean and increasing here (the stamp rules differ by design: the node judges
them against its clock, ntv_ingest against the whole recording).
"""
import copy
import math
from types import SimpleNamespace as NS

from hypothesis import given, settings
from hypothesis import strategies as st

from ntv_estimation.estimator_core import EstimatorCore, NodeParams
from ntv_ingest import topics
from ntv_ingest.samples import read_samples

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
