"""ntv_bringup's launch files, exercised by what they start.

With the ``launch`` package (a real ROS 2 install): each launch description is built and
its OpaqueFunction evaluated for a set of arguments; the Node actions must carry the
plan's executables, namespace and parameters. Without it (the PyPI wheels: what CI has)
the same plan (:mod:`ntv_bringup.plans`) is started as processes with the same parameters
(:func:`ntv_bringup.plans.command`), and what they publish is checked: the namespace,
the speed, the controller closing the loop in lockstep with its law and input sync, the
estimator on the replayed bag's time.
"""
import importlib.util
from pathlib import Path
import signal
import subprocess
import xml.etree.ElementTree as ET

import pytest

REPO = Path(__file__).resolve().parents[1]
INSTALL = REPO / 'ros_ws' / 'install'
SHARE = INSTALL / 'ntv_bringup' / 'share' / 'ntv_bringup'
# the ROS launch package itself: a directory named launch on the path (a namespace
# package, no origin) is not it (once in CI: "cannot import name 'LaunchContext'")
_LAUNCH_SPEC = importlib.util.find_spec('launch')
HAVE_LAUNCH = _LAUNCH_SPEC is not None and _LAUNCH_SPEC.origin not in (None, 'namespace')


def _load(name):
    spec = importlib.util.spec_from_file_location(name.replace('.', '_'),
                                                  SHARE / 'launch' / name)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_launch_and_config_files_are_installed():
    for name in ('closed_loop.launch.py', 'replay_estimation.launch.py', 'record.launch.xml'):
        assert (SHARE / 'launch' / name).is_file(), name
    for name in ('closed_loop.yaml', 'replay_estimation.yaml'):
        assert (SHARE / 'config' / name).is_file(), name


def test_xml_launch_starts_an_installed_executable():
    node = ET.parse(SHARE / 'launch' / 'record.launch.xml').getroot().find('node')
    pkg, exe = node.get('pkg'), node.get('exec')
    assert (INSTALL / pkg / 'lib' / pkg / exe).is_file(), (pkg, exe)
    assert '--out $(var out)' in node.get('args')


@pytest.mark.skipif(not HAVE_LAUNCH, reason='no launch package (PyPI wheels): the '
                    'processes are run instead (test_closed_loop_plan_runs_as_launched)')
def test_launch_descriptions_build_with_the_plans_parameters():
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch_ros.actions import Node
    mod = _load('closed_loop.launch.py')
    ld = mod.generate_launch_description()
    declared = {e.name for e in ld.entities if isinstance(e, DeclareLaunchArgument)}
    assert declared == {'namespace', 'vehicle_file', 'speed_mps', 'tilt', 'law',
                        'use_sim_time'}
    ctx = LaunchContext()
    ctx.launch_configurations.update({'namespace': 'car1', 'vehicle_file': '',
                                      'speed_mps': '6.0', 'tilt': 'controller',
                                      'law': 'steering', 'use_sim_time': 'false'})
    opaque = next(e for e in ld.entities if isinstance(e, OpaqueFunction))
    group = opaque.execute(ctx)[0]
    nodes = [a for a in group.get_sub_entities() if isinstance(a, Node)]
    assert sorted(n.node_executable for n in nodes) == ['estimator_node', 'sim_node',
                                                        'tilt_controller_node']


def _start(cmd, env):
    return subprocess.Popen([str(c) for c in cmd], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def _stop_all(procs):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    outs = []
    for p in procs:
        try:
            outs.append(p.communicate(timeout=20)[0])
        except subprocess.TimeoutExpired:
            p.kill()
            outs.append(p.communicate()[0])
    return outs


def test_closed_loop_plan_runs_as_launched(ros_graph, ws_env):
    """closed_loop.launch.py namespace:=car1 speed_mps:=6.0, started as its processes."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from ntv_bringup import plans

    from ntv_msgs.msg import GroundForces, TiltCommand
    g = ros_graph
    cmds = g.collect(TiltCommand, '/car1/ntv/tilt/command')
    forces = g.collect(GroundForces, '/car1/ntv/ground_forces')
    odom = g.collect(Odometry, '/car1/ntv/odom')
    root = g.collect(TiltCommand, '/ntv/tilt/command')
    diags = g.collect(DiagnosticArray, '/diagnostics')
    plan = plans.closed_loop('car1', speed_mps=6.0)
    procs = [_start(plans.command(plan, p, SHARE / 'config', INSTALL), ws_env)
             for p in plan.processes]
    try:
        ok = g.wait_for(lambda: len(cmds) >= 200 and len(forces) >= 100, 120)
        g.spin(1.2)
    finally:
        outs = _stop_all(procs)
    assert ok, f'{len(cmds)} commands, {len(forces)} estimates: {outs[0][-1500:]}'
    assert not root, 'commands on the root namespace'
    assert all(abs(m.twist.twist.linear.x - 6.0) < 0.5 for m in odom), 'speed_mps'
    assert any(m.mode == 1 for m in cmds), 'never tracking'
    sim = g.diag(diags, '/car1 ntv_sim')[-1][2]
    ctrl = g.diag(diags, '/car1 ntv_control')[-1][2]
    assert 'lockstep_timeouts' in sim and int(sim['commands_received']) > 0, sim
    assert ctrl['law'] == 'steering' and ctrl['input_sync_s'] == '0.1', ctrl
    for p, out in zip(procs, outs):
        assert p.returncode == 0 and 'Traceback' not in out, out[-2000:]


@pytest.mark.parametrize('namespace', ['', 'car1'])
def test_replay_estimation_plan_runs_as_launched(ros_graph, ws_env, tmp_path, namespace):
    """replay_estimation.launch.py [namespace:=car1]: both processes of the plan, the
    replay started while the estimator is still finding it; the replay waits for the
    estimator (discovery under load takes seconds: started without waiting, the estimator
    heard the last 0.5 s of 2 s). The test's own probe must have found the estimator's
    publisher before the replay starts: under a loaded suite it found it 1.4 s into the
    2 s bag (41 estimates heard) and once not at all (make test, fresh clones)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from ntv_bringup import plans

    from ntv_msgs.msg import GroundForces
    bag = tmp_path / 'bag'
    subprocess.run(['ntv', 'sim', '--duration', '2', '--out', str(bag)], env=ws_env,
                   check=True, capture_output=True, timeout=300)
    g = ros_graph
    prefix = f'/{namespace}' if namespace else ''
    forces = g.collect(GroundForces, f'{prefix}/ntv/ground_forces')
    diags = g.collect(DiagnosticArray, '/diagnostics')
    plan = plans.replay_estimation(str(bag), namespace)
    est = _start(plans.command(plan, plan.processes[1], SHARE / 'config', INSTALL), ws_env)
    try:
        heard = g.wait_for(
            lambda: g.node.count_publishers(f'{prefix}/ntv/ground_forces') > 0, 60)
        play = _start(plans.command(plan, plan.processes[0], SHARE / 'config', INSTALL),
                      ws_env)
        play_out = play.communicate(timeout=90)[0]
        g.spin(1.5)              # the estimator's next 1 Hz report counts the whole bag
    finally:
        outs = _stop_all([est])
    # the estimator on the bag's time (use_sim_time from the /** file) from the bag's first
    # samples (not the first one: a late /clock or a queue full under load may refuse a
    # few) to its last, on most of its 201 (best-effort inputs may drop some under load)
    assert heard, 'the probe never found the publisher of the estimates'
    assert play.returncode == 0 and 'warning' not in play_out, play_out[-1500:]
    t = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in forces]
    # on failure, where the samples went: the estimator's own counts (received, rejected
    # by reason, published) against what the probe heard
    counts = (g.diag(diags, 'ground force estimator') or [(0, '', {})])[-1][2]
    assert len(t) > 150 and t[0] <= 0.1 and t[-1] >= 1.9, (len(t), t[:3], counts,
                                                           outs[0][-1500:])
    assert est.returncode == 0, outs[0][-2000:]
