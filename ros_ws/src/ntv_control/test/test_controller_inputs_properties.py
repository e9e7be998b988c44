"""Property-based: the controller node's message handling and core over generated inputs.

:class:`~ntv_control.input_sync.ControllerInputs` takes the potentiometer, steering,
odometry and ground-force messages (mappings of their fields) with the node's clock, as
tilt_controller_node does; every field may hold any float, every stamp any value, in any
order. Properties:

* nothing raises; every command is finite, its torque within the PI's limit and its
  target within the angle limit, whatever came in (an odometry speed of 1e200 included);
* every message is received and either used or counted rejected;
* one bad message of any kind anywhere in a clean run costs at most
  ``2 * StampGate.CONFIRM + 1`` commands.
"""
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from ntv_bag.input_guard import InputParams, StampGate
from ntv_control.input_sync import ControllerInputs, InputSync
from ntv_control.laws import TiltController
from ntv_control.offline import default_config
from ntv_control.pi import TiltGains

NS = 1_000_000_000
PERIOD = 10_000_000
CONFIG = {law: default_config(law) for law in ('steering', 'zero_torque')}
GAINS = TiltGains()

weird = st.one_of(st.floats(), st.sampled_from(
    [0.0, 1e200, -1e200, 5e-324, math.nan, math.inf, -math.inf, 8.0, 0.3, 1.0, 9.81]))


def make(law: str) -> ControllerInputs:
    return ControllerInputs(TiltController(CONFIG[law], GAINS), InputSync(law), InputParams())


def header(stamp_ns: int) -> dict:
    return {'stamp': {'sec': stamp_ns // NS, 'nanosec': stamp_ns % NS}}


def message(kind: str, stamp_ns: int, value: float) -> dict:
    h = {'header': header(stamp_ns)}
    if kind == 'potentiometer':
        return {**h, 'name': ['tilt_joint'], 'position': [value]}
    if kind == 'steering':
        return {**h, 'name': ['steering_joint'], 'position': [value]}
    if kind == 'odom':
        return {**h, 'twist': {'twist': {'linear': {'x': value}}}}
    return {**h, 'acceleration': {'x': 0.0, 'y': value, 'z': 9.81}}


@st.composite
def any_message(draw, base: int) -> tuple[str, dict]:
    kind = draw(st.sampled_from(['potentiometer', 'steering', 'odom', 'ground_forces']))
    stamp = draw(st.one_of(st.integers(base - 3 * NS, base + 3 * NS),
                           st.integers(0, 2 ** 62), st.just(base + 10 ** 6 * NS)))
    msg = message(kind, stamp, draw(weird))
    damage = draw(st.sampled_from(['none', 'none', 'none', 'stamp', 'joint', 'field']))
    if damage == 'stamp':
        msg['header'] = {'stamp': {'sec': draw(st.sampled_from([-1, 2 ** 31])),
                                   'nanosec': draw(st.sampled_from([NS, -1, 7]))}}
    elif damage == 'joint' and 'name' in msg:
        msg['name'] = draw(st.sampled_from([[], ['x'], ['tilt_joint', 'steering_joint']]))
    elif damage == 'field':
        key = 'position' if 'name' in msg else next(k for k in msg if k != 'header')
        msg[key] = draw(st.sampled_from([[], None, 'text', {'x': 1}]))
    return kind, msg


def take(inputs: ControllerInputs, kind: str, msg: dict, now: int) -> list:
    """Feed one message as the node does; the commands it produces."""
    if kind == 'potentiometer':
        sample = inputs.potentiometer(msg, now)
        cmd = None if sample is None else inputs.answer(*sample)
        return [] if cmd is None else [cmd]
    {'steering': inputs.on_steering, 'odom': inputs.on_odom,
     'ground_forces': inputs.on_forces}[kind](msg, now)
    return []


def sane(cmd) -> bool:
    g = GAINS
    return (all(math.isfinite(v) for v in (cmd.torque, cmd.theta_d_target, cmd.theta_star,
                                           cmd.theta_d_measured, cmd.p2_m))
            and abs(cmd.torque) <= g.max_torque_nm and abs(cmd.theta_d_target)
            <= g.angle_limit_rad + 1e-12)


def clean(inputs: ControllerInputs, k: int, base: int, offset: int) -> list:
    stamp = base + k * PERIOD
    out = []
    for kind, value in (('steering', 0.02), ('ground_forces', 0.5), ('odom', 8.0),
                        ('potentiometer', 0.0)):
        if kind != 'odom' or k % 2 == 0:
            out += take(inputs, kind, message(kind, stamp, value), stamp - offset)
    return out


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(['steering', 'zero_torque']),
       st.lists(st.tuples(st.integers(0, 2 * NS), st.data()), max_size=25))
def test_any_messages_give_sane_commands_and_are_counted(law, events):
    inputs = make(law)
    base = 1_700_000_000 * NS
    for i, (dt, data) in enumerate(events):
        kind, msg = data.draw(any_message(base + dt))
        assert all(sane(c) for c in take(inputs, kind, msg, base + i * 2_500_000))
    assert inputs.received == len(events)
    assert inputs.rejected_total() <= len(events)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(['steering', 'zero_torque']), st.integers(2, 58), st.data())
def test_one_bad_message_costs_a_bounded_number_of_commands(law, at, data):
    inputs = make(law)
    base, offset = 1_000 * NS, -1_700_000_000 * NS
    cmds = []
    for k in range(60):
        if k == at:
            kind, msg = data.draw(any_message(base + k * PERIOD))
            cmds += take(inputs, kind, msg, base + k * PERIOD - offset)
        cmds += clean(inputs, k, base, offset)
    assert all(sane(c) for c in cmds)
    assert len(cmds) >= 60 - 1 - 2 * StampGate.CONFIRM - 1, (len(cmds), inputs.rejected)
