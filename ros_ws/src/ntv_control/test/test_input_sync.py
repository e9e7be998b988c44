"""The controller node's input gate (which inputs of a potentiometer stamp are due) and
the offline loop's input rule (the command of sample k uses the inputs of sample k)."""
from ntv_control.input_sync import InputSync

MS = 1_000_000


def test_first_odom_is_awaited_then_the_grid_is_learned():
    s = InputSync('steering')
    s.steering_ns = 0
    assert s.missing(0) == ['odom']                 # no odom ever: wait for the first
    s.on_odom(0)
    assert s.missing(0) == []
    s.steering_ns = 10 * MS
    assert s.missing(10 * MS) == ['odom']           # period unknown: wait for the next
    s.steering_ns = 20 * MS
    s.on_odom(20 * MS)
    assert s.odom_period_ns == 20 * MS
    s.steering_ns = 30 * MS
    assert s.missing(30 * MS) == []                 # off the 50 Hz grid: none due
    s.steering_ns = 40 * MS
    assert s.missing(40 * MS) == ['odom']


def test_a_gap_keeps_the_grid_and_forces_are_awaited_for_zero_torque():
    s = InputSync('zero_torque')
    for k in range(0, 100, 2):
        s.on_odom(k * 10 * MS)
    s.on_odom(200 * 10 * MS)                         # after a 1 s gap
    assert s.odom_period_ns == 20 * MS
    s.steering_ns = 202 * 10 * MS
    assert s.missing(202 * 10 * MS) == ['ground_forces', 'odom']
    s.forces_ns = 202 * 10 * MS
    assert s.missing(201 * 10 * MS) == []


def test_offline_command_of_sample_k_uses_steering_of_sample_k():
    from ntv_control import offline
    from ntv_control.laws import TiltController
    from ntv_control.pi import TiltGains
    ctrl = TiltController(offline.default_config('steering'), TiltGains())
    feeder = offline.MessageFeeder(ctrl)

    def hdr(t):
        return {'stamp': {'sec': int(t), 'nanosec': int(round((t % 1) * 1e9))}}
    msgs = [('/ntv/tilt/potentiometer', 0.0, {'header': hdr(0.0), 'name': ['tilt_joint'],
                                              'position': [0.0]}),
            ('/ntv/steering', 0.0, {'header': hdr(0.0), 'name': ['steering_joint'],
                                    'position': [0.05]}),
            ('/ntv/odom', 0.0, {'header': hdr(0.0),
                                'twist': {'twist': {'linear': {'x': 8.0}}}})]
    cmd = feeder.feed_sample(msgs)
    assert cmd is not None and cmd.mode == 1         # tracking at once: inputs of sample 0
    assert cmd.theta_star < -0.3


def test_time_jump_back_restarts_the_controller_and_it_answers_again():
    """Stamps and the node's clock going back together (a looped replay on sim time):
    the state is reset with a note, and the next samples are answered (before, each was
    ``potentiometer_stamp_not_increasing`` until the old stamps were passed)."""
    from ntv_bag.input_guard import InputParams
    from ntv_control import offline
    from ntv_control.input_sync import ControllerInputs
    from ntv_control.laws import TiltController
    from ntv_control.pi import TiltGains
    core = TiltController(offline.default_config('steering'), TiltGains())
    inputs = ControllerInputs(core, InputSync('steering'), InputParams())

    def pot(ns):
        msg = {'header': {'stamp': {'sec': ns // 10**9, 'nanosec': ns % 10**9}},
               'name': ['tilt_joint'], 'position': [0.01]}
        sample = inputs.potentiometer(msg, ns)          # the clock reads the stamp
        return None if sample is None else inputs.answer(*sample)
    answered = [pot(k * 10 * MS) for k in range(500)]   # 0 .. 4.99 s
    assert all(c is not None for c in answered)
    again = [pot(k * 10 * MS) for k in range(50)]       # back to 0 s
    assert all(c is not None for c in again), core.rejected
    assert inputs.time_jumps and 'time jumped back 4.990 s' in inputs.time_jumps[0]
    assert len(inputs.time_jumps) == 1
