"""Property-based: the estimator node's core over generated messages (hypothesis).

Messages are mappings of the sensor_msgs fields, as :meth:`EstimatorCore.on_imu` and
:meth:`~EstimatorCore.on_tilt` take them from the node: any float in any field (NaN, Inf,
1e300, subnormals), any stamp (valid, far ahead or behind the node's clock, negative,
``nanosec`` out of range), any order of the three streams. Properties:

* nothing raises, every estimate that comes out is finite, every message is counted;
* one bad message of any kind anywhere in a clean 100 Hz run costs at most
  ``2 * StampGate.CONFIRM + 1`` estimates (the pairing recovers);
* after any prefix of garbage, a clean run on a new clock is estimated in full once each
  stream has re-anchored (the last 20 samples of 45).

Seeded (tests/conftest.py's hypothesis profile): the same cases on every run.
"""
import copy
import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np

from ntv_bag.input_guard import StampGate
from ntv_estimation.estimator_core import EstimatorCore, NodeParams

NS = 1_000_000_000
PERIOD = 10_000_000
CORE = EstimatorCore(NodeParams(method='kalman'))      # copied per case: 0.4 ms, not 26


def fresh() -> EstimatorCore:
    return copy.deepcopy(CORE)


weird = st.one_of(st.floats(), st.sampled_from(
    [0.0, -0.0, 1e300, -1e300, 5e-324, math.nan, math.inf, -math.inf, 9.81, 1.0]))
sane = st.floats(-5.0, 5.0)


def header(stamp_ns: int) -> dict:
    return {'stamp': {'sec': stamp_ns // NS, 'nanosec': stamp_ns % NS}}


def imu(stamp_ns: int, q=(0.0, 0.0, 0.0, 1.0), w=(0.0, 0.0, 0.0), f=(0.0, 0.3, 9.81)) -> dict:
    return {'header': header(stamp_ns),
            'orientation': dict(zip('xyzw', q)), 'angular_velocity': dict(zip('xyz', w)),
            'linear_acceleration': dict(zip('xyz', f))}


def tilt(stamp_ns: int, value=0.05, name='tilt_joint') -> dict:
    return {'header': header(stamp_ns), 'name': [name], 'position': [value]}


def finite(sample) -> bool:
    parts = [sample.force.ravel(), sample.spring, sample.acceleration,
             [sample.heave, sample.pitch, sample.roll_deflection, sample.theta_d,
              sample.theta_m, sample.l_mo]]
    return all(np.all(np.isfinite(np.asarray(p, float))) for p in parts)


@st.composite
def stamps(draw, base: int) -> dict:
    """A header: near the run's clock, far from it, or no valid Time at all."""
    kind = draw(st.sampled_from(['near', 'near', 'far', 'invalid']))
    if kind == 'near':
        return header(base + draw(st.integers(-3 * NS, 3 * NS)))
    if kind == 'far':
        return header(max(0, base + draw(st.sampled_from([1, -1])) * draw(
            st.integers(2 * NS, 10 ** 7 * NS))))
    return {'stamp': {'sec': draw(st.sampled_from([-1, -2 ** 31, 2 ** 31 - 1])),
                      'nanosec': draw(st.sampled_from([0, NS, 2 ** 32 - 1]))}}


@st.composite
def message(draw, base: int) -> tuple[str, dict]:
    stream = draw(st.sampled_from(['chassis', 'body', 'tilt']))
    h = draw(stamps(base))
    if stream == 'tilt':
        names = draw(st.sampled_from([['tilt_joint'], [], ['other'], ['a', 'tilt_joint']]))
        positions = draw(st.lists(st.one_of(weird, sane), max_size=3))
        return stream, {'header': h, 'name': names, 'position': positions}
    vals = draw(st.lists(st.one_of(weird, sane), min_size=10, max_size=10))
    m = imu(0, vals[:4], vals[4:7], vals[7:])
    m['header'] = h
    return stream, m


def feed(core: EstimatorCore, stream: str, msg: dict, now: int) -> list:
    out = (core.on_tilt(msg, now) if stream == 'tilt' else core.on_imu(stream, msg, now))
    assert all(finite(s) for _, s in out)
    return out


def clean_sample(core: EstimatorCore, stamp: int, now: int, order: list[str]) -> list:
    out = []
    for stream in order:
        msg = tilt(stamp) if stream == 'tilt' else imu(stamp)
        out += feed(core, stream, msg, now)
    return out


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2 * NS), st.data()), max_size=12))
def test_any_messages_no_exception_finite_out_all_counted(events):
    core = fresh()
    base = 1_700_000_000 * NS
    n = 0
    for i, (dt, data) in enumerate(events):
        stream, msg = data.draw(message(base + dt))
        feed(core, stream, msg, base + i * 3_333_333)
        n += 1
    assert core.received == n
    # every message is an estimate's input, waiting, or counted rejected: never lost
    assert sum(core.rejected.values()) <= n


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 38), st.data(),
       st.permutations(['chassis', 'body', 'tilt']))
def test_one_bad_message_anywhere_costs_a_bounded_number_of_estimates(at, data, order):
    core = fresh()
    base = 1_000 * NS
    offset = -1_700_000_000 * NS             # sim time against a wall clock
    got = []
    for k in range(40):
        stamp = base + k * PERIOD
        now = stamp - offset
        if k == at:
            stream, msg = data.draw(message(stamp))
            got += feed(core, stream, msg, now)
        got += clean_sample(core, stamp, now, order)
    stamps_out = [s for s, _ in got]
    assert stamps_out == sorted(set(stamps_out))          # one estimate per stamp, in order
    assert len(got) >= 40 - 1 - 2 * StampGate.CONFIRM - 1, (len(got), core.rejected)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2 * NS), st.data()), min_size=1, max_size=10),
       st.integers(-10 ** 6, 10 ** 6))
def test_after_any_garbage_a_clean_run_is_estimated(events, jump_s):
    core = fresh()
    base = 5_000 * NS
    for i, (dt, data) in enumerate(events):
        stream, msg = data.draw(message(base + dt))
        feed(core, stream, msg, base + i * 3_333_333)
    start = max(0, base + jump_s * NS)           # a source restarted anywhere in time
    clock = base + 10 * NS                       # the node's clock went on
    tail = []
    for k in range(45):
        tail.append(clean_sample(core, start + k * PERIOD, clock + k * PERIOD,
                                 ['tilt', 'chassis', 'body']))
    assert all(len(out) == 1 for out in tail[-20:]), ([len(o) for o in tail], core.rejected)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 10 ** 4), st.sampled_from([-1, 1]), st.integers(0, 30))
def test_a_new_clock_is_estimated_from_its_first_sample_though_the_node_clock_lags(
        jump_s, sign, lag):
    """A looped replay or restarted source: the stamps jump (by 2 s to 10^4 s), and
    the node's clock follows ``lag`` samples later (a loaded node takes messages before
    the /clock tick that moved it, lag 0 is sim time that moved first) or, from 11 on,
    after its gates re-anchored on their own. Every sample of the new clock is estimated,
    the first included; none is left counted as rejected."""
    core = fresh()
    base = 20_000 * NS
    for k in range(50):
        clean_sample(core, base + k * PERIOD, base + k * PERIOD, ['chassis', 'body', 'tilt'])
    start = base + 50 * PERIOD + sign * jump_s * NS
    got = []
    for k in range(60):
        stamp = start + k * PERIOD
        now = base + (50 + k) * PERIOD if k < lag else stamp
        got += clean_sample(core, stamp, now, ['chassis', 'body', 'tilt'])
    stamps_out = [s for s, _ in got if s >= start]
    assert stamps_out[0] == start, (stamps_out[:3], core.rejected)
    assert stamps_out == sorted(set(stamps_out))
    assert len(stamps_out) >= 59, (len(stamps_out), core.rejected)   # the last may wait
    assert not core.rejected, core.rejected
    # a restart when the stamps went back, one when the gates saw the source's clock move
    # without the node's (CONFIRM samples of lag); a jump ahead needs none
    assert core.restarts == (sign < 0) + (lag >= StampGate.CONFIRM), core.restarts
