"""Property-based: sim_node's tilt commands and the live run they drive (hypothesis).

* :class:`~ntv_sim.live.CommandInput` over any TiltCommand fields (any torque, any stamp,
  lockstep or not): nothing raises, a torque is applied only when it is inside its
  envelope, every command is received and, if not applied, counted by reason;
* :class:`~ntv_sim.live.LiveRun` (the IPM with free tilt) stepped with any accepted
  torques, changing every sample: every message it publishes is finite, and a run that
  ends early ends with a status (rolled over, left the model's validity) and its time.
"""
import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np

from ntv_bag.input_guard import ENVELOPES, InputParams
from ntv_sim.live import CommandInput, LiveRun
from ntv_sim.run import RunRequest

NS = 1_000_000_000
LIMIT = ENVELOPES['/ntv/tilt/command']['torque']
torques = st.one_of(st.floats(), st.floats(LIMIT.lo, LIMIT.hi),
                    st.sampled_from([1e200, -1e200, math.nan, 'x', None]))


def command(stamp_ns, torque) -> dict:
    return {'header': {'stamp': {'sec': stamp_ns // NS, 'nanosec': stamp_ns % NS}},
            'torque': torque}


@settings(max_examples=2000, deadline=None)
@given(st.booleans(), st.lists(st.tuples(
    torques, st.one_of(st.integers(0, 2 ** 62), st.integers(10 ** 12, 10 ** 12 + 10 * NS)),
    st.booleans()), max_size=20))
def test_commands_are_applied_only_inside_their_envelope(lockstep, events):
    cmd = CommandInput(InputParams(), timeout_s=0.1, lockstep=lockstep)
    applied = 0
    for i, (torque, stamp, awaited) in enumerate(events):
        before = cmd.torque
        ok = cmd.on_command(command(stamp, torque), 10 ** 12 + i * 10_000_000, 0.01 * i,
                            stamp if awaited else None)
        if ok:
            applied += 1
            assert isinstance(torque, float) and LIMIT.holds(torque)
            assert cmd.torque == torque and cmd.wall_s == 0.01 * i
        else:
            assert cmd.torque == before
    assert cmd.received == len(events)
    assert sum(cmd.rejected.values()) == len(events) - applied


def _finite(fields) -> bool:
    if isinstance(fields, dict):
        return all(_finite(v) for v in fields.values())
    if isinstance(fields, (list, tuple, np.ndarray)):
        return all(_finite(v) for v in fields)
    return not isinstance(fields, float) or math.isfinite(fields)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(LIMIT.lo, LIMIT.hi), min_size=30, max_size=30),
       st.floats(0.0, 20.0))
def test_live_run_with_any_torques_publishes_finite_or_ends_with_a_status(torques, speed):
    run = LiveRun(RunRequest(speed_mps=speed, tilt='controller', duration_s=0.3, seed=1))
    for k in range(31):
        msgs = run.step(torques[k % 30])
        assert all(_finite(f) for _, _, f in msgs)
        if run.done:
            break
    if run.k < 31:
        assert run.status.status in ('rolled_over', 'left_model_validity')
        assert 0.0 <= run.status.t_s <= 0.3 + 1e-9 and run.status.reason
    else:
        assert run.status.ok
