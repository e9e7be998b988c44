"""Fault suite: kill -9 of each node of the three-process loop at a random time.

sim_node (IPM, tilt by the controller, real time) + estimator_node + tilt_controller_node
(zero_torque law, so it needs the estimator's /ntv/ground_forces) run over DDS. Once every
node has reported on /diagnostics, one of them is killed with SIGKILL at a time drawn
from [0.5, 3.0] s (seeded: the same times on every run). Over the next 4.5 s:

* the survivors are still running (no exit, no traceback on stderr);
* each survivor goes on reporting on /diagnostics (at 1 Hz: at least 3 reports);
* a survivor that reads a topic of the killed node reports it: WARN or ERROR, the silent
  topic named (stale_warn_s 0.5 s, stale_error_s 2.0 s: both are crossed in 4.5 s);
  the simulator whose controller died may instead end its run (rolled over, ERROR with
  the status) -- it then says so.
"""
import random
import signal
import time

import pytest

pytest.importorskip('rclpy')

DIAG_NAMES = {'sim_node': 'ntv_sim: sim_node',
              'estimator_node': 'ntv_estimation',
              'tilt_controller_node': 'ntv_control: tilt_controller_node'}
# what each node reads from the others: (reader, topic) for each killed node
READS_FROM = {
    'sim_node': [('estimator_node', '/ntv/imu/chassis'),
                 ('tilt_controller_node', '/ntv/tilt/potentiometer')],
    'estimator_node': [('tilt_controller_node', '/ntv/ground_forces')],
    'tilt_controller_node': [('sim_node', '/ntv/tilt/command')],
}
AFTER_S = 4.5
_RNG = random.Random(17)
KILL_AT = {victim: _RNG.uniform(0.5, 3.0) for victim in READS_FROM}


# a wall-clock bound (each survivor reports at least 3 times in AFTER_S): beside the
# other worker of a fresh clone's parallel pass a survivor once reported once in 4.5 s
# (alone: passed 6 of 6)
@pytest.mark.timing
@pytest.mark.timeout(240)
@pytest.mark.parametrize('victim', list(READS_FROM))
def test_kill_9_of_one_node_leaves_the_others_up_and_reporting(ros_graph, victim):
    from diagnostic_msgs.msg import DiagnosticArray
    diags = ros_graph.collect(DiagnosticArray, '/diagnostics')
    procs = {
        # exit_at_end false: a run that rolls over (its controller killed) holds, so the
        # simulator keeps reporting like the other survivors
        'sim_node': ros_graph.start('sim_node', '-p', 'tilt:=controller',
                                    '-p', 'duration_s:=120.0', '-p', 'exit_at_end:=false'),
        'estimator_node': ros_graph.start('estimator_node'),
        'tilt_controller_node': ros_graph.start('tilt_controller_node',
                                                '-p', 'law:=zero_torque'),
    }
    up = ros_graph.wait_for(lambda: all(ros_graph.diag(diags, n) for n in DIAG_NAMES.values()),
                            90.0)
    assert up, {n: len(ros_graph.diag(diags, d)) for n, d in DIAG_NAMES.items()}
    ros_graph.spin(KILL_AT[victim])
    procs[victim].send_signal(signal.SIGKILL)
    procs[victim].wait(timeout=10)
    n0 = len(diags)
    t0 = time.monotonic()
    ros_graph.spin(AFTER_S)
    after = diags[n0:]
    for name, p in procs.items():
        if name == victim:
            continue
        assert p.poll() is None, (name, p.returncode, p.stderr.read() if p.stderr else '')
        reports = ros_graph.diag(after, DIAG_NAMES[name])
        assert len(reports) >= 3, (name, len(reports), time.monotonic() - t0)
    for reader, topic in READS_FROM[victim]:
        reports = ros_graph.diag(after, DIAG_NAMES[reader])
        said = [(lv, msg) for lv, msg, values in reports
                if lv >= 1 and (topic in msg or values.get('status') == 'rolled_over')]
        assert said, (reader, topic, reports)
    for name, p in procs.items():
        if name != victim:
            p.send_signal(signal.SIGINT)
    for name, p in procs.items():
        if name != victim:
            p.wait(timeout=20)
            err = p.stderr.read() if p.stderr else ''
            assert 'Traceback' not in err, (name, err[-3000:])
