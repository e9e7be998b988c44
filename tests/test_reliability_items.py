"""The eight failures of issue 17, each as it was reproduced: no single message, parameter
or fault takes a node down or makes a tool lie.

Each test drives what a user drives (the ``ntv`` CLI, the node executables over DDS on
loopback, the controller core), so it runs on the code before the fix too, and fails
there: 1 the controller dies on a finite odometry speed of 1e200; 2 one message stamped
1e6 s ahead stops the estimator and the controller for good; 3 the controller reports OK
with its inputs dead or all rejected; 4 a held-out bag given under a second name is
fitted; 5 a run that rolled over, a speed of 1e6 m/s and a tilt below the road exit 0;
6 bad node parameters run silently or end in tracebacks; 7 a killed or disk-full
recorder leaves a bag the plain rosbags Reader refuses; 8 cryptic one-line errors.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
import resource
import shutil
import signal
import subprocess

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SLALOM_BAG = REPO / 'bags' / 'slalom' / '8.0_driver'
BASE_NS = 1_000_000_000_000            # stamps of the hand-fed runs start at 1000 s
PERIOD_NS = 10_000_000


def _ntv(ws_env, *args, timeout=300, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(['ntv', *map(str, args)], env=ws_env, capture_output=True,
                          text=True, timeout=timeout, **kw)


def _one_line_error(p: subprocess.CompletedProcess, *words: str) -> str:
    """The process failed with exit 2 and one line on stderr naming ``words``."""
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert 'Traceback' not in p.stderr and len(lines) == 1, p.stderr[-2000:]
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def _wait_matched(g, topic: str, n_subs: int = 1, timeout_s: float = 60) -> None:
    assert g.wait_for(lambda: g.node.count_subscribers(topic) >= n_subs, timeout_s), (
        f'nobody subscribed {topic}: ' + ' | '.join(
            p.stderr.read()[-500:] for p in g.procs if p.poll() is not None))
    g.spin(1.0)


def _feed(g, make_msg, n: int, bad: dict | None = None, imus: bool = True,
          pot=lambda k: 0.0, gap_after: int | None = None) -> None:
    """``n`` samples at 100 Hz of both IMUs, the potentiometer, steering and (every other
    sample) odometry; ``bad[k]``: message builders replacing sample k's."""
    bad = bad or {}
    for k in range(n):
        t = BASE_NS + k * PERIOD_NS
        msgs = {'/ntv/tilt/potentiometer': make_msg['joint'](t, 'tilt_joint', pot(k)),
                '/ntv/steering': make_msg['joint'](t, 'steering_joint', 0.02)}
        if imus:
            msgs['/ntv/imu/chassis'] = make_msg['imu'](t)
            msgs['/ntv/imu/body'] = make_msg['imu'](t)
        if k % 2 == 0:
            msgs['/ntv/odom'] = make_msg['odom'](t, 8.0)
        msgs.update(bad.get(k, {}))
        for topic in ('/ntv/odom', '/ntv/steering', '/ntv/imu/chassis', '/ntv/imu/body',
                      '/ntv/tilt/potentiometer'):
            if topic in msgs:
                g.publish(topic, msgs[topic])
        g.spin(0.008)


def _stamp(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


# -- 1: one finite odometry value crashed the controller ----------------------------------

def test_1_controller_core_rejects_a_speed_beyond_its_envelope():
    from ntv_control.laws import TiltController
    from ntv_control.offline import default_config
    from ntv_control.pi import TiltGains
    c = TiltController(default_config('steering'), TiltGains())
    c.on_odom(0.0, 1e200)
    c.on_steering(0.0, 0.1)
    cmd = c.on_potentiometer(0.01, 0.0)
    assert cmd is not None and math.isfinite(cmd.torque)
    assert c.counts['rejected_inputs'] == 1


@pytest.mark.timeout(240)
def test_1_controller_node_survives_odometry_of_1e200(ros_graph, make_msg):
    from ntv_msgs.msg import TiltCommand
    cmds = ros_graph.collect(TiltCommand, '/ntv/tilt/command')
    proc = ros_graph.start('tilt_controller_node')
    _wait_matched(ros_graph, '/ntv/odom')
    bad = {100: {'/ntv/odom': make_msg['odom'](BASE_NS + 100 * PERIOD_NS, 1e200)}}
    _feed(ros_graph, make_msg, 300, bad, imus=False)
    ros_graph.spin(1.0)
    assert proc.poll() is None, proc.stderr.read()[-2000:]
    after = [c for c in cmds if _stamp(c) > BASE_NS + 100 * PERIOD_NS]
    # It commands on to the end. A controller behind its best-effort inputs on 2 shared
    # cores drops some (91 of 200 once, beside a busy test worker and a diagnosis).
    assert len(after) > 50, len(after)
    assert max(map(_stamp, after)) >= BASE_NS + 280 * PERIOD_NS
    assert all(math.isfinite(c.torque) and math.isfinite(c.theta_d_target) for c in cmds)


# -- 2: one stamp 1e6 s ahead stopped the estimator and the controller for good -----------

@pytest.mark.timeout(300)
def test_2_one_future_stamp_is_rejected_and_pairing_recovers(ros_graph, make_msg):
    from ntv_msgs.msg import GroundForces, TiltCommand
    forces = ros_graph.collect(GroundForces, '/ntv/ground_forces')
    cmds = ros_graph.collect(TiltCommand, '/ntv/tilt/command')
    ros_graph.start('estimator_node')
    ros_graph.start('tilt_controller_node')
    _wait_matched(ros_graph, '/ntv/imu/body')
    _wait_matched(ros_graph, '/ntv/odom')
    future = BASE_NS + 100 * PERIOD_NS + 1_000_000 * 1_000_000_000
    bad = {100: {'/ntv/imu/chassis': make_msg['imu'](future),
                 '/ntv/imu/body': make_msg['imu'](future),
                 '/ntv/tilt/potentiometer': make_msg['joint'](future, 'tilt_joint', 0.0),
                 '/ntv/steering': make_msg['joint'](future, 'steering_joint', 0.02),
                 '/ntv/odom': make_msg['odom'](future, 8.0)}}
    _feed(ros_graph, make_msg, 300, bad)
    ros_graph.wait_for(lambda: len(forces) >= 290 and len(cmds) >= 290, 10)
    cut = BASE_NS + 101 * PERIOD_NS
    f_after = [_stamp(m) for m in forces if _stamp(m) >= cut]
    c_after = [_stamp(m) for m in cmds if _stamp(m) >= cut]
    # best effort on a loaded machine: most of the 199 samples after, none of the future
    assert len(f_after) > 150 and len(c_after) > 150, (len(f_after), len(c_after))
    assert max(f_after) < future and max(c_after) < future


# -- 3: the controller stayed OK with its inputs dead or rejected -------------------------

@pytest.mark.timeout(300)
def test_3_controller_health_from_its_own_clock(ros_graph, make_msg):
    from diagnostic_msgs.msg import DiagnosticArray
    diags = ros_graph.collect(DiagnosticArray, '/diagnostics')
    ros_graph.start('tilt_controller_node')
    _wait_matched(ros_graph, '/ntv/odom')
    _feed(ros_graph, make_msg, 200, imus=False)
    n0 = len(diags)
    ros_graph.spin(4.0)                               # the publisher is gone (killed sim)
    silent = ros_graph.diag(diags[n0:], 'tilt_controller')
    levels = [lv for lv, _, _ in silent]
    assert 1 in levels and 2 in levels, silent        # WARN, then ERROR
    assert levels.index(1) < levels.index(2)
    # every report names inputs that fell silent; the odometry (every other sample) falls
    # silent 10 ms before the potentiometer, so a report in between names it alone
    fed = ('/ntv/tilt/potentiometer', '/ntv/odom', '/ntv/steering')
    assert all(any(t in msg for t in fed) for lv, msg, _ in silent if lv), silent
    assert all('/ntv/tilt/potentiometer' in msg + str(kv.get('stale_inputs', ''))
               for lv, msg, kv in silent if lv == 2), silent
    n1 = len(diags)
    _feed(ros_graph, make_msg, 300, imus=False, pot=lambda k: math.nan)   # 300 NaN in a row
    rejecting = ros_graph.diag(diags[n1:], 'tilt_controller')
    assert rejecting and any(lv >= 1 and 'rejected' in msg for lv, msg, _ in rejecting), \
        rejecting


# -- 4: held-out data leaked into the fit under a second name ------------------------------

@pytest.mark.parametrize('alias', ['trailing_slash', 'symlink', 'copy', 'storage_file'])
def test_4_fit_and_holdout_that_are_one_recording_are_refused(ws_env, tmp_path, alias):
    if alias == 'trailing_slash':
        other = f'{SLALOM_BAG}/'
    elif alias == 'symlink':
        other = tmp_path / 'again'
        other.symlink_to(SLALOM_BAG, target_is_directory=True)
    elif alias == 'copy':
        other = tmp_path / 'copy'
        shutil.copytree(SLALOM_BAG, other)
    else:
        other = SLALOM_BAG / '8.0_driver.mcap'
    try:
        p = _ntv(ws_env, 'gap', 'diagnose', '--fit', SLALOM_BAG, '--holdout', other,
                 '--workers', '1', timeout=90)
    except subprocess.TimeoutExpired:
        pytest.fail('the diagnosis ran on a held-out bag that is the fit bag')
    _one_line_error(p, 'same recording')


# -- 5: physically impossible results with exit 0 -----------------------------------------

def test_5_a_run_that_rolls_over_ends_there_and_says_so(ws_env, tmp_path):
    from ntv_bag.reader import load_topics
    js = tmp_path / 'sim.json'
    p = _ntv(ws_env, 'sim', '--speed', 60, '--duration', 2, '--out', tmp_path / 'b',
             '--json', js)
    assert p.returncode == 3, p.stderr[-2000:]
    assert 'rolled_over' in p.stderr and 'Traceback' not in p.stderr
    out = json.loads(js.read_text())
    assert out['status'] == 'rolled_over'
    t_end = out['status_t_s']
    assert 0 < t_end < 2.0 and out['duration_s'] == pytest.approx(t_end, abs=0.011)
    # it ended because the chassis rolled past the static rollover angle (about 0.7 rad),
    # not after a full turn
    assert 0.6 < out['max_abs_roll_rad']['m_b1'] < 1.5
    truth = load_topics(tmp_path / 'b', topics=['/ntv/sim/truth'])['/ntv/sim/truth']
    assert truth[-1][1].header.stamp.sec + 1e-9 * truth[-1][1].header.stamp.nanosec \
        == pytest.approx(t_end, abs=1e-6)
    again = _ntv(ws_env, 'sim', '--speed', 60, '--duration', 2, '--out', tmp_path / 'c',
                 '--json', tmp_path / 'c.json', '--allow-rollover')
    assert again.returncode == 0
    assert json.loads((tmp_path / 'c.json').read_text())['status'] == 'rolled_over'


def test_5_speed_and_tilt_outside_what_the_model_represents_are_refused(ws_env, tmp_path):
    _one_line_error(_ntv(ws_env, 'sim', '--speed', 1e6, '--out', tmp_path / 'b'), 'speed')
    _one_line_error(_ntv(ws_env, 'equilibrium', '--theta-d', 3), 'theta_d', '0.35')


# -- 6: bad parameters ran silently or ended in tracebacks ---------------------------------

@pytest.mark.parametrize('node,param', [
    ('sim_node', 'speed_mps:=.nan'), ('sim_node', 'speed_mps:=-5.0'),
    ('sim_node', 'model:=bogus'), ('estimator_node', 'method:=bogus'),
    ('tilt_controller_node', 'input_timeout_s:=-1.0')])
def test_6_bad_node_parameter_is_one_line_and_exit_2(ws_env, node_exe, node, param):
    try:
        p = subprocess.run([str(node_exe(node)), '--ros-args', '-p', param], env=ws_env,
                           capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail(f'{node} ran with {param}')
    _one_line_error(p, param.split(':=')[0])


def test_6_cli_huge_duration_and_raising_user_code_are_one_line(ws_env, tmp_path):
    _one_line_error(_ntv(ws_env, 'sim', '--duration', 1e12, '--out', tmp_path / 'a'),
                    'duration')
    (tmp_path / 'user.py').write_text(
        'def force(t, q, qd, params):\n    raise ZeroDivisionError("boom")\n'
        'def road(s, tire, params):\n    raise KeyError(tire)\n')
    (tmp_path / 'plug.yaml').write_text(
        'plugins: [{path: user.py, function: force, params: {}}]\n')
    (tmp_path / 'road.yaml').write_text('road_profile: {path: user.py, function: road}\n')
    _one_line_error(_ntv(ws_env, 'sim', '--duration', 0.5, '--effects', tmp_path / 'plug.yaml',
                         '--out', tmp_path / 'b'), 'force', 'ZeroDivisionError')
    _one_line_error(_ntv(ws_env, 'sim', '--duration', 0.5, '--effects', tmp_path / 'road.yaml',
                         '--out', tmp_path / 'c'), 'road', 'KeyError')


@pytest.mark.timeout(240)
def test_6_param_set_is_checked_at_run_time(ros_graph):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    ros_graph.start('tilt_controller_node')
    client = ros_graph.node.create_client(SetParameters, '/tilt_controller_node/set_parameters')
    assert ros_graph.wait_for(client.service_is_ready, 60)

    def set_double(name, value):
        req = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
        fut = client.call_async(req)
        assert ros_graph.wait_for(fut.done, 30)
        return fut.result().results[0]
    assert not set_double('input_timeout_s', 1.0).successful       # read at start only
    r = set_double('kd_nm_s_per_rad', 0.0)
    assert not r.successful and 'unstable' in r.reason and '\n' not in r.reason
    r = set_double('stale_warn_s', 5.0)
    assert not r.successful and 'stale_error_s' in r.reason
    assert set_double('stale_error_s', 3.0).successful
    assert set_double('kp_nm_per_rad', 2100.0).successful


# -- 7: a killed or disk-full recorder left a bag the plain rosbags Reader refused ----------

def _plain_reader_count(bag: Path) -> int:
    from rosbags.rosbag2 import Reader
    with Reader(bag) as r:
        return sum(1 for _ in r.messages())


def _recorded(bag: Path) -> int:
    """Messages the project's reader finds in a bag being recorded (0 before it has any)."""
    from ntv_bag.errors import BagReadError
    from ntv_bag.reader import bag_info
    try:
        return bag_info(bag)['message_count'] if bag.is_dir() else 0
    except BagReadError:
        return 0


def _recording(ros_graph, ws_env, out: Path, preexec=None, *extra) -> subprocess.Popen:
    ros_graph.start('sim_node', '-p', 'duration_s:=60.0', '-p', 'tilt:=driver')
    rec = subprocess.Popen(['ntv', 'record', '--out', str(out), '--json',
                            str(out.parent / f'{out.name}.json'), *extra], env=ws_env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=preexec)
    ros_graph.procs.append(rec)
    return rec


@pytest.mark.timeout(300)
def test_7_bag_of_a_killed_recorder_is_repaired_for_any_reader(ros_graph, ws_env, tmp_path):
    bag = tmp_path / 'killed'
    rec = _recording(ros_graph, ws_env, bag)
    assert ros_graph.wait_for(lambda: _recorded(bag) > 300, 90), rec.poll()
    rec.send_signal(signal.SIGKILL)
    rec.wait(timeout=20)
    recovered = _recorded(bag)
    with pytest.raises(Exception, match='magic'):
        _plain_reader_count(bag)
    p = _ntv(ws_env, 'bag', 'repair', bag, '--json', tmp_path / 'repair.json')
    assert p.returncode == 0, p.stderr[-2000:]
    assert _plain_reader_count(bag) == recovered
    report = json.loads((tmp_path / 'repair.json').read_text())
    assert sum(report['messages'].values()) == recovered


@pytest.mark.timeout(300)
def test_7_recorder_on_a_full_disk_finishes_a_complete_bag(ros_graph, ws_env, tmp_path):
    bag = tmp_path / 'full'
    limit = 300_000                    # bytes: a file-size limit in the recorder's process

    def small_disk():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    rec = _recording(ros_graph, ws_env, bag, small_disk)
    try:
        code = rec.wait(timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail('the recorder did not stop at the full disk')
    stderr = rec.stderr.read()
    assert code == 3 and 'Traceback' not in stderr, stderr[-2000:]
    report = json.loads((tmp_path / 'full.json').read_text())
    assert 'error' in report
    n = _plain_reader_count(bag)
    assert n == sum(report['messages'].values()) > 100
    assert (bag / 'full.mcap').stat().st_size <= limit


@pytest.mark.timeout(300)
@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT])
def test_7_recorder_stopped_by_a_signal_leaves_a_complete_bag(ros_graph, ws_env, tmp_path,
                                                              sig):
    bag = tmp_path / 'stopped'
    rec = _recording(ros_graph, ws_env, bag)
    assert ros_graph.wait_for(lambda: _recorded(bag) > 200, 90), rec.poll()
    rec.send_signal(sig)
    assert rec.wait(timeout=60) == 0, rec.stderr.read()[-2000:]
    report = json.loads((tmp_path / 'stopped.json').read_text())
    assert _plain_reader_count(bag) == sum(report['messages'].values())


# -- 8: cryptic one-liners ------------------------------------------------------------------

def test_8_nan_potentiometer_in_compare_names_the_topic(ws_env, tmp_path):
    from ntv_bag.reader import bag_info, read_bag
    from ntv_bag.writer import BagWriter
    src = tmp_path / 'src'
    assert _ntv(ws_env, 'sim', '--duration', 3, '--out', src).returncode == 0
    bag = tmp_path / 'nan_pot'
    with BagWriter(bag) as w:
        for topic, v in bag_info(src)['topics'].items():
            w.add_topic(topic, v['type'], qos=v['qos'] or 'default')
        k = 0
        for topic, _, t_ns, msg in read_bag(src):
            if topic == '/ntv/tilt/potentiometer':
                k += 1
                if k % 40 == 5:
                    msg.position = np.array([math.nan])
            w.write(topic, t_ns, msg)
    p = _ntv(ws_env, 'compare', bag, '--json', tmp_path / 'c.json')
    if p.returncode == 0:          # conditioned (the bad samples rejected): finite numbers
        out = json.loads((tmp_path / 'c.json').read_text())
        assert all(math.isfinite(v) for v in out['rms_roll_rad'].values())
    else:
        _one_line_error(p, '/ntv/tilt/potentiometer', 'non-finite')


def test_8_nan_tilt_and_nan_seed_are_named(ws_env, tmp_path):
    _one_line_error(_ntv(ws_env, 'equilibrium', '--theta-d', 'nan'), 'theta_d', 'finite')
    (tmp_path / 'fx.yaml').write_text(
        'effects: [{name: road_roughness, params: {gd_n0_m3: 6.4e-5, seed: .nan}}]\n')
    _one_line_error(_ntv(ws_env, 'sim', '--duration', 0.5, '--effects', tmp_path / 'fx.yaml',
                         '--out', tmp_path / 'b'), 'seed')


def test_8_a_road_1_km_up_says_where_the_model_stopped(ws_env, tmp_path):
    (tmp_path / 'road.py').write_text(
        'import numpy as np\n'
        'def road(s, tire, params):\n'
        '    s = np.asarray(s, float)\n'
        '    return np.where(s > 4.0, 1000.0, 0.0) if tire == "W3" else np.zeros_like(s)\n')
    (tmp_path / 'road.yaml').write_text('road_profile: {path: road.py, function: road}\n')
    js = tmp_path / 'sim.json'
    p = _ntv(ws_env, 'sim', '--duration', 1, '--effects', tmp_path / 'road.yaml', '--out',
             tmp_path / 'b', '--json', js)
    assert p.returncode == 3 and 'Traceback' not in p.stderr, p.stderr[-2000:]
    out = json.loads(js.read_text())
    assert out['status'] == 'left_model_validity'
    assert out['status_t_s'] == pytest.approx(4.0 / 8.0, abs=0.02)     # s = 4 m at 8 m/s
    assert 'road' in out['status_reason'] and 'W3 1e+03 m' in out['status_reason']
