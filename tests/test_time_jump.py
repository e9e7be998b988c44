"""Time going back: ``ntv replay --loop --clock`` with the estimator on ``use_sim_time``.

At each loop the bag's stamps and the /clock jump back by the bag's length. The
estimator must estimate in the second loop from its start (before, the first 10 samples
of each stream were refused until the stamp gate re-anchored), say so in a log line, and
note it on /diagnostics (``time_jumps``, the reason in the message).
"""
import signal
import subprocess

import pytest

rclpy = pytest.importorskip('rclpy')

BAG_S = 2.0


# Timing: the samples lost at the jump depend on when the loaded node takes the /clock
# tick against the new loop's first samples; beside a busy test worker 10 were lost once
# in CI (none in 6 runs beside 2 and 6 busy loops alone).
@pytest.mark.timing
def test_looped_replay_keeps_the_estimator_publishing(ros_graph, tmp_path, ws_env):
    from diagnostic_msgs.msg import DiagnosticArray

    from ntv_msgs.msg import GroundForces
    bag = tmp_path / 'bag'
    subprocess.run(['ntv', 'sim', '--duration', str(BAG_S), '--out', str(bag)], env=ws_env,
                   check=True, capture_output=True, timeout=300)
    g = ros_graph
    forces = g.collect(GroundForces, '/ntv/ground_forces')
    diags = g.collect(DiagnosticArray, '/diagnostics')
    est = g.start('estimator_node', '-p', 'use_sim_time:=true')
    assert g.wait_for(lambda: g.node.count_subscribers('/ntv/imu/body') > 0, 60)
    play = subprocess.Popen(['ntv', 'replay', str(bag), '--loop', '--clock', '--topics',
                             '/ntv/imu/chassis', '/ntv/imu/body', '/ntv/tilt/potentiometer'],
                            env=ws_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    try:
        def second_loop():
            """Estimates of the second loop: after the first stamp that went back."""
            stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in forces]
            back = next((i for i in range(1, len(stamps)) if stamps[i] < stamps[i - 1]), None)
            return [] if back is None else stamps[back:]
        # three bag lengths: the first loop, the second, and start-up on shared cores
        g.wait_for(lambda: len(second_loop()) > 0.5 * 100 * BAG_S, 8 * BAG_S + 20)
    finally:
        play.send_signal(signal.SIGINT)
        play.wait(timeout=20)
    loop2 = second_loop()
    assert forces, f'no estimates at all: {est.poll()}'
    assert len(loop2) > 0.5 * 100 * BAG_S, (
        f'{len(loop2)} estimates in the second loop of {100 * BAG_S:.0f} samples '
        f'({len(forces)} in all)')
    # At most 5 samples lost at the jump. A loaded node takes the new loop's first
    # samples before the /clock tick that moves its clock; its gates refuse them and the
    # restart estimates them after all (before, the first 10 of each stream were lost).
    assert loop2[0] <= 0.05e9, f'second loop starts at {loop2[0] * 1e-9:.3f} s'
    g.spin(1.2)
    reports = g.diag(diags, 'ntv_estimation')
    assert int(reports[-1][2]['time_jumps']) >= 1, reports[-1]
    assert any('time jumped back' in message for _, message, _ in reports), reports
