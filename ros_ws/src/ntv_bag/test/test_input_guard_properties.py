"""Property-based: the stamp gate, the envelopes and the health levels (hypothesis).

* :func:`out_of_envelope` never raises and accepts exactly the finite values inside the
  declared limits;
* :class:`StampGate`: on a stream whose clock runs at any rate against the node's (a
  replay at 0.2x .. 5x, a clock 0.5 % fast) with delivery jitter, or that pauses for any
  time (a lockstep wait), every sample is accepted; one stamp far off (ahead, or behind
  and older than the stream) inserted anywhere is rejected and leaves the reference
  alone; a first sample that is the bad
  one costs at most ``CONFIRM`` samples; a source restarted on a new clock is
  re-anchored after ``CONFIRM`` samples;
* :class:`InputHealth`: ERROR exactly when an input was silent longer than
  ``stale_error_s``, WARN when longer than ``stale_warn_s`` or when the rejected share
  exceeds the bound, the silent inputs named.
"""
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from ntv_bag.input_guard import (
    ENVELOPES,
    ERROR,
    OK,
    WARN,
    InputHealth,
    InputParams,
    StampGate,
    out_of_envelope,
)

NS = 1_000_000_000
PERIOD = 10_000_000
TOL_S = 1.0


@settings(max_examples=2500, deadline=None)
@given(st.sampled_from(sorted(ENVELOPES)), st.data())
def test_envelope_accepts_exactly_finite_values_in_their_limits(topic, data):
    limits = ENVELOPES[topic]
    values = {name: data.draw(st.one_of(st.floats(), st.floats(lim.lo, lim.hi),
                                        st.sampled_from([None, 'x', 10 ** 400])))
              for name, lim in limits.items()}
    reason = out_of_envelope(topic, values)

    def ok(v, lim):
        return (isinstance(v, float) and math.isfinite(v) and lim.lo <= v <= lim.hi)
    assert (reason is None) == all(ok(v, limits[n]) for n, v in values.items())


def _stream(n: int, rate: float, jitter: list[int], start: int, clock: int):
    """(stamp, now) of a clean stream: stamps every PERIOD, the node's clock advancing
    PERIOD / rate per sample, plus delivery jitter (ns)."""
    return [(start + k * PERIOD, clock + int(k * PERIOD / rate) + jitter[k % len(jitter)])
            for k in range(n)]


rates = st.floats(0.2, 5.0)
jitters = st.lists(st.integers(0, 50_000_000), min_size=1, max_size=8)   # up to 50 ms late
offsets = st.integers(-2 ** 61, 2 ** 61)


@settings(max_examples=3000, deadline=None)
@given(rates, jitters, offsets, st.integers(1, 58), st.sampled_from([1, -1]),
       st.integers(int(1.05 * TOL_S * NS), 10 ** 7 * NS))
def test_gate_rejects_one_far_stamp_and_keeps_the_stream(rate, jitter, offset, at, sign, far):
    gate = StampGate(TOL_S)
    clean = _stream(60, rate, jitter, 10 ** 6 * NS, 10 ** 6 * NS + offset)
    for k, (stamp, now) in enumerate(clean):
        if k == at:
            bad_stamp = stamp + sign * far + 60 * PERIOD * (sign > 0)
            bad = gate.admit(bad_stamp, now)
            if sign > 0:
                assert not bad.accepted and bad.reason == 'stamp_ahead'
            else:       # older than the stream's newest: rejected here or by the order check
                assert bad_stamp < stamp - PERIOD
                assert not bad.accepted or not bad.reset
        v = gate.admit(stamp, now)
        assert v.accepted and not v.reset, (k, v)


@settings(max_examples=1000, deadline=None)
@given(jitters, offsets, st.lists(st.tuples(st.integers(1, 58), st.integers(0, 10 ** 4 * NS)),
                                  max_size=5))
def test_gate_takes_a_stream_that_paused_for_any_time(jitter, offset, pauses):
    # a paused simulator, a lockstep step that waited for a lost command: the node's
    # clock goes on while the stamps do not; every sample after the pause is taken
    gate = StampGate(TOL_S)
    waits = dict(pauses)
    clock = 10 ** 6 * NS + offset
    for k, (stamp, now) in enumerate(_stream(60, 1.0, jitter, 10 ** 6 * NS, 0)):
        clock += waits.get(k, 0)
        v = gate.admit(stamp, now + clock)
        assert v.accepted and not v.reset, (k, v)


@settings(max_examples=500, deadline=None)
@given(rates, jitters, offsets, st.sampled_from([1, -1]),
       st.integers(int(1.05 * TOL_S * NS), 10 ** 7 * NS))
def test_gate_recovers_from_a_bad_first_stamp(rate, jitter, offset, sign, far):
    gate = StampGate(TOL_S)
    clean = _stream(40, rate, jitter, 10 ** 6 * NS, 10 ** 6 * NS + offset)
    assert gate.admit(clean[0][0] + sign * far, clean[0][1]).accepted     # the anchor
    verdicts = [gate.admit(s, n) for s, n in clean[1:]]
    # the stream drifts back within the tolerance, or its CONFIRM-th departure
    # re-anchors it (samples let through before are no newer than the bad anchor: the
    # caller's order check drops them)
    assert sum(v.reset for v in verdicts) <= 1
    assert all(v.accepted for v in verdicts[StampGate.CONFIRM - 1:]), verdicts


@settings(max_examples=500, deadline=None)
@given(rates, jitters, offsets, st.integers(-10 ** 6 * NS, 10 ** 6 * NS))
def test_gate_reanchors_a_restarted_source(rate, jitter, offset, jump):
    gate = StampGate(TOL_S)
    clock = 10 ** 7 * NS + offset
    before = _stream(30, rate, jitter, 10 ** 6 * NS, clock)
    after = _stream(30, rate, jitter, max(0, 10 ** 6 * NS + jump), before[-1][1] + PERIOD)
    assert all(gate.admit(s, n).accepted for s, n in before)
    verdicts = [gate.admit(s, n) for s, n in after]
    assert all(v.accepted for v in verdicts[StampGate.CONFIRM:]), verdicts


@settings(max_examples=2500, deadline=None)
@given(st.lists(st.floats(0.0, 5.0), min_size=1, max_size=4), st.floats(0.0, 6.0),
       st.integers(0, 500), st.integers(0, 500))
def test_health_levels(silences, now_after, received, rejected):
    p = InputParams()
    topics = [f'/t{i}' for i in range(len(silences))]
    h = InputHealth(topics, p, start_s=0.0)
    now = max(silences) + now_after
    for t, s in zip(topics, silences):
        h.received(t, now - s)
    r = h.report(now, received + rejected, rejected)
    silent = {t for t, s in zip(topics, silences) if s > p.stale_warn_s}
    if any(s > p.stale_error_s for s in silences):
        assert r.level == ERROR
    elif silent:
        assert r.level == WARN
    elif received + rejected and rejected / (received + rejected) > p.max_reject_fraction:
        assert r.level == WARN and 'rejected' in r.message
    else:
        assert r.level == OK
    assert set(r.stale) == silent and all(t in r.message for t in silent)
