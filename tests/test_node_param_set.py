"""``ros2 param set`` on a running sim_node: a change takes effect or is refused with a
reason, judged by what the node publishes.

sim_node in ``tilt: controller`` mode with no controller: its /diagnostics turn ERROR
once /ntv/tilt/command is silent for ``stale_error_s``. Raising the health bounds at run
time must bring the next report back to OK (before, the set answered "successful" and
the report stayed ERROR). A run parameter (``speed_mps``) is refused with a reason and
the odometry keeps the speed of the run; an inconsistent pair is refused with the
record's own reason. The values read back are the ones in effect.
"""
import time

import pytest

rclpy = pytest.importorskip('rclpy')


def _set(graph, client, **values):
    from rclpy.parameter import Parameter
    fut = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    assert graph.wait_for(fut.done, 10), 'set_parameters: no answer'
    return fut.result().results[0]


def test_sim_node_param_set_takes_effect_or_is_refused(ros_graph):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.parameter_client import AsyncParameterClient
    g = ros_graph
    diags = g.collect(DiagnosticArray, '/diagnostics')
    odom = g.collect(Odometry, '/ntv/odom')
    g.start('sim_node', '-p', 'tilt:=controller', '-p', 'speed_mps:=8.0',
            '-p', 'duration_s:=60.0', '-p', 'stale_error_s:=1.0', '-p', 'stale_warn_s:=0.5')
    client = AsyncParameterClient(g.node, 'sim_node')
    assert g.wait_for(client.services_are_ready, 60), 'sim_node parameter services'

    def sim_reports():
        return g.diag(diags, 'ntv_sim: sim_node')
    assert g.wait_for(lambda: any(lvl == 2 for lvl, _, _ in sim_reports()), 30), \
        f'no ERROR for the silent command topic: {sim_reports()[-1:]}'
    assert '/ntv/tilt/command' in sim_reports()[-1][1]

    # takes effect: the next reports are OK (the command topic is within the new bounds)
    assert _set(g, client, stale_error_s=300.0).successful
    assert _set(g, client, stale_warn_s=200.0).successful
    # every step is without a command: WARN at any share below 1
    assert _set(g, client, max_reject_fraction=1.0).successful
    n = len(sim_reports())
    assert g.wait_for(lambda: len(sim_reports()) >= n + 2, 10), 'no /diagnostics'
    level, message, _ = sim_reports()[-1]
    assert level == 0, f'bounds raised, still level {level}: {message}'

    # refused with the record's reason, and not in effect
    r = _set(g, client, stale_warn_s=400.0)
    assert not r.successful and 'stale_warn_s must be <= stale_error_s' in r.reason, r
    # refused: a run parameter is read-only; the vehicle keeps its speed
    r = _set(g, client, speed_mps=3.0)
    assert not r.successful and 'read-only' in r.reason, r
    fut = client.get_parameters(['speed_mps', 'stale_warn_s', 'stale_error_s'])
    assert g.wait_for(fut.done, 10)
    assert [v.double_value for v in fut.result().values] == [8.0, 200.0, 300.0]
    t_set = time.monotonic()
    k = len(odom)
    assert g.wait_for(lambda: len(odom) >= k + 25, 10)
    assert all(abs(m.twist.twist.linear.x - 8.0) < 0.5 for m in odom[k:]), \
        f'speed changed after a refused set ({time.monotonic() - t_set:.1f} s)'
