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
