"""Each node stopped as a launch system, a script or CI stops it: no terminal, SIGINT
once or twice, SIGTERM, or the end of the run. Exit 0 and no traceback every time.

The processes have no controlling terminal (a new session, stdin from /dev/null), as
under ``ros2 launch`` or a CI runner. A node is "up" once its /diagnostics arrive.
"""
import signal
import subprocess
import time

import pytest

rclpy = pytest.importorskip('rclpy')

NODES = {'sim_node': ['-p', 'duration_s:=60.0'],
         'estimator_node': [],
         'tilt_controller_node': []}
DIAG_NAME = {'sim_node': 'sim_node', 'estimator_node': 'estimat',
             'tilt_controller_node': 'tilt_controller'}
STOPS = {'SIGINT': [signal.SIGINT], 'SIGINT twice': [signal.SIGINT, signal.SIGINT],
         'SIGTERM': [signal.SIGTERM]}
EXIT_WAIT_S = 15.0


def _start(node_exe, ws_env, name, args):
    return subprocess.Popen([str(node_exe(name)), '--ros-args', *args], env=ws_env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def _stopped(p, signals):
    for i, sig in enumerate(signals):
        if i:
            time.sleep(0.1)       # the second one arrives while the first is handled
        p.send_signal(sig)
    try:
        out = p.communicate(timeout=EXIT_WAIT_S)[0]
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail(f'still running {EXIT_WAIT_S} s after {signals}: {p.communicate()[0][-2000:]}')
    return out


def _clean(p, out):
    assert p.returncode == 0, f'exit {p.returncode}: {out[-3000:]}'
    for bad in ('Traceback', 'RCLError', 'Error:'):
        assert bad not in out, out[-3000:]


@pytest.mark.parametrize('stop', STOPS)
@pytest.mark.parametrize('name', NODES)
def test_signal_stops_node_cleanly(ros_graph, node_exe, ws_env, name, stop):
    from diagnostic_msgs.msg import DiagnosticArray
    diags = ros_graph.collect(DiagnosticArray, '/diagnostics')
    p = _start(node_exe, ws_env, name, NODES[name])
    try:
        assert ros_graph.wait_for(lambda: ros_graph.diag(diags, DIAG_NAME[name]), 60), \
            f'{name} never reported'
        ros_graph.spin(0.5)
    finally:
        out = _stopped(p, STOPS[stop])
    _clean(p, out)


@pytest.mark.parametrize('stop', ['SIGINT', 'SIGTERM'])
def test_sim_node_stops_while_computing_a_long_run(node_exe, ws_env, stop):
    """A 900 s run takes over 15 s to compute before its first sample: a signal then
    must not wait for it."""
    p = _start(node_exe, ws_env, 'sim_node', ['-p', 'duration_s:=900.0'])
    time.sleep(6.0)                    # start-up done (~2 s), the run being computed
    assert p.poll() is None, p.communicate()[0][-2000:]
    t0 = time.monotonic()
    out = _stopped(p, STOPS[stop])
    _clean(p, out)
    assert time.monotonic() - t0 < 5.0, f'{time.monotonic() - t0:.1f} s to stop'


def test_sim_node_exits_at_the_end_of_its_run(node_exe, ws_env):
    p = _start(node_exe, ws_env, 'sim_node', ['-p', 'duration_s:=1.0',
                                              '-p', 'real_time_factor:=2.0'])
    try:
        out = p.communicate(timeout=60)[0]
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail(f'still running after its 1 s run: {p.communicate()[0][-2000:]}')
    _clean(p, out)
    assert 'run complete: 101 samples' in out, out[-2000:]


@pytest.mark.parametrize('delay_s', [1.0, 2.5])
@pytest.mark.parametrize('name', NODES)
def test_signal_during_start_up_is_clean(node_exe, ws_env, name, delay_s):
    """A launch system stops a group that is still starting: SIGINT while the node
    imports its modules or builds itself (before, a KeyboardInterrupt traceback, exit -2;
    once a segmentation fault)."""
    p = _start(node_exe, ws_env, name, NODES[name])
    time.sleep(delay_s)
    out = _stopped(p, [signal.SIGINT])
    _clean(p, out)
