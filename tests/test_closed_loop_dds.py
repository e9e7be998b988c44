"""The closed tilt loop as processes over DDS (loopback): sim_node (lockstep) +
tilt_controller_node (+ estimator_node), against the same loop offline in one process
(ntv_control.offline).

Slalom at 8.0 m/s, seed 0, sensor noise on. sim_node runs with ``lockstep:=true``: after
publishing sample k it steps to k+1 only with the command stamped k, so the loop's timing
is fixed (the offline loop's: the command of sample k acts over [k, k+1)), at up to
``REAL_TIME_FACTOR`` x real time. The controller runs with ``input_sync_s`` > 0: it
answers the potentiometer sample k once steering, due odometry (and, for zero_torque, the
ground forces) of k are in, so its inputs are those of sample k whatever the delivery
order. The test process relays /ntv/odom to the controller (remapped to /test/odom) and
withholds it for 1.0 s on the straight after the arcs (t = 6.0 .. 7.0 s): the command
must go to safe hold (visible on /diagnostics) 0.5 s into the gap and recover when odom
returns. The offline loop drops the same odom messages.

Tolerances, derived (notes/control.md "DDS vs offline"):
- Trajectory agreement: same inputs (the sensor errors are drawn up front from the
  seed), same code (the same TiltController core, the same estimator pairing core), the
  same floats (every field is float64 on the wire and the stamps are read back the same
  way), so the two loops compute the same numbers: the difference should be exactly 0.
  Bound: 1e-9 rad on theta_d and 1e-6 N m on the torque command, per sample (room only
  for a last-bit difference amplified by an unstable pole over 20 s; measured: 0).
- Tracking: theta_d RMS error against the loop's target on the DDS run below
  ``RMS_BOUND_RAD`` = 0.030 rad: the offline run gives 0.0268 rad (steering law) /
  0.0318 (zero_torque law, bound 0.035) on the current course; the margin (~ 10 %) is
  for changes of the simulator, not for DDS (that part is the 1e-9 above). The DDS RMS
  must also equal the offline RMS over the same stamps within 1e-9.
"""
import os
from pathlib import Path
import subprocess
import time

import numpy as np
import pytest

from ntv_bag.stamps import header_ns
from ntv_control.input_sync import header_s

rclpy = pytest.importorskip('rclpy')

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'ros_ws' / 'install'
ESTIMATOR = INSTALL / 'ntv_estimation' / 'lib' / 'ntv_estimation' / 'estimator_node'
SIM = INSTALL / 'ntv_sim' / 'lib' / 'ntv_sim' / 'sim_node'
CTRL = INSTALL / 'ntv_control' / 'lib' / 'ntv_control' / 'tilt_controller_node'
GAP = (6.0, 7.0)
REAL_TIME_FACTOR = 10.0
INPUT_SYNC_S = 0.1
RMS_BOUND_RAD = {'steering': 0.030, 'zero_torque': 0.035}
AGREE_THETA_RAD = 1e-9
AGREE_TORQUE_NM = 1e-6
SIM_DEADLINE_S = 180.0


def _env() -> dict:
    # conftest.py puts this session's ROS_DOMAIN_ID and the loopback range in os.environ
    return dict(os.environ,
                RMW_IMPLEMENTATION=os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp'))


def _start(exe: Path, args: list[str], env: dict) -> subprocess.Popen:
    return subprocess.Popen([str(exe), '--ros-args', *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(2)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()


def _closed_loop(law: str, with_estimator: bool) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor

    from ntv_msgs.msg import TiltCommand, VehicleTruth
    env = _env()
    procs = [_start(CTRL, ['-p', f'law:={law}', '-p', f'input_sync_s:={INPUT_SYNC_S}',
                           '-r', '/ntv/odom:=/test/odom'], env)]
    if with_estimator:
        procs.append(_start(ESTIMATOR, [], env))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('closed_loop_test', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got = {'truth': [], 'cmd': [], 'diag': [], 'sim_values': {}, 'ctrl_values': {},
           'withheld': 0}
    relay = node.create_publisher(Odometry, '/test/odom', 10)

    def on_odom(msg):
        t = header_s(msg)
        if not (GAP[0] <= t < GAP[1]):
            relay.publish(msg)
        else:
            got['withheld'] += 1

    def on_diag(m):
        for st in m.status:
            got['diag'].append((st.name, st.level, st.message))
            if 'sim_node' in st.name:
                got['sim_values'] = {kv.key: kv.value for kv in st.values}
            if 'tilt_controller' in st.name:
                got['ctrl_values'] = {kv.key: kv.value for kv in st.values}
    node.create_subscription(Odometry, '/ntv/odom', on_odom, 10)
    node.create_subscription(VehicleTruth, '/ntv/sim/truth', lambda m: got['truth'].append(
        (header_ns(m), m.theta_d, m.tilt_torque)), 500)
    node.create_subscription(TiltCommand, '/ntv/tilt/command', lambda m: got['cmd'].append(
        (header_ns(m), m.theta_d_target, m.mode, m.torque)), 500)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    try:
        # the controller linearises its loop at start (~ 3 s): wait for its diagnostics
        want = ['tilt_controller'] + (['estimat'] if with_estimator else [])
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(
                any(w in d[0] for d in got['diag']) for w in want):
            ex.spin_once(timeout_sec=0.1)
            for p in procs:
                if p.poll() is not None:
                    pytest.fail(f'{p.args[0]} exited: {p.stdout.read()}')
        sim = _start(SIM, ['-p', 'tilt:=controller', '-p', 'speed_mps:=8.0', '-p', 'seed:=0',
                           '-p', 'exit_at_end:=true', '-p', 'lockstep:=true',
                           '-p', f'real_time_factor:={REAL_TIME_FACTOR}'], env)
        procs.append(sim)
        t0 = time.monotonic()
        # the lockstep sim takes 23-29 s idle (notes/control.md), over 50 s on CI cores
        # shared with the rest of the suite: the bound is for a hang, not for speed
        deadline = t0 + SIM_DEADLINE_S
        while time.monotonic() < deadline and sim.poll() is None:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.05)
        got['sim_wall_s'] = time.monotonic() - t0
        if sim.poll() is None:
            sim.send_signal(2)
            out = sim.communicate(timeout=10)[0]
            pytest.fail(f'sim_node did not finish the slalom in time: {out[-3000:]}')
        assert sim.returncode == 0, sim.stdout.read()[-3000:]
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        _stop(procs)
    return got


def _offline(law: str):
    from ntv_control import offline
    return offline.run_closed_loop(
        8.0, law=law, seed=0, noise=True,
        drop=lambda topic, t: topic == '/ntv/odom' and GAP[0] <= t < GAP[1])


def _check(got: dict, law: str) -> None:
    truth = np.array(sorted(got['truth']), dtype=object)
    cmd = np.array(sorted(got['cmd']), dtype=object)
    # the run is 2001 samples; the test process may miss a few under load
    assert truth.shape[0] >= 1900 and truth[-1, 0] > 19.9e9, f'only {truth.shape[0]} truth samples'
    theta = truth[:, 1].astype(float)
    assert np.abs(theta).max() < 0.5, 'the body fell onto a limiter'
    sv = got['sim_values']
    assert sv.get('lockstep_timeouts') == '0', f'sim_node lockstep: {sv}'
    assert sv.get('samples') == '2001', sv
    t_cmd = cmd[:, 0].astype(float) * 1e-9
    mode = cmd[:, 2].astype(int)
    # DDS vs offline, sample by sample (same stamps)
    off = _offline(law)
    idx = {int(round(t * 1e9)): i for i, t in enumerate(off.t)}
    i_truth = np.array([idx[int(ns)] for ns in truth[:, 0]])
    i_cmd = np.array([idx[int(ns)] for ns in cmd[:, 0]])
    d_theta = np.abs(theta - off.theta_d[i_truth]).max()
    d_torque = np.abs(cmd[:, 3].astype(float) - off.torque_cmd[i_cmd]).max()
    d_mode = int(np.sum(mode != off.mode[i_cmd]))
    target = dict(zip(cmd[:, 0].astype(int), cmd[:, 1].astype(float)))
    have = np.array([int(ns) in target for ns in truth[:, 0]])
    err = theta[have] - np.array([target[int(ns)] for ns in truth[have, 0]])
    rms = float(np.sqrt(np.mean(err ** 2)))
    err_off = off.theta_d[i_truth[have]] - off.target[i_truth[have]]
    rms_off = float(np.sqrt(np.mean(err_off ** 2)))
    print(f'\n{law}: {truth.shape[0]} truth / {cmd.shape[0]} commands received, sim wall '
          f'{got["sim_wall_s"]:.1f} s; RMS error vs target DDS {rms:.6f} rad, offline '
          f'{rms_off:.6f} rad; max |DDS - offline| theta_d {d_theta:.3e} rad, torque '
          f'{d_torque:.3e} N m, modes differing {d_mode}; sim lockstep {sv}; controller '
          f'{got["ctrl_values"]}')
    # The controller's input-sync waits expire in the odom gap (once per withheld odom,
    # +1 measured). More means an input other than odom came later than input_sync_s of
    # wall time: the machine stalled (seen once: a 368 ms lockstep wait), not the code.
    expired = int(got['ctrl_values'].get('sync_waits_expired', 0))
    assert expired <= got['withheld'] + 1, (
        f'machine stall: {expired} input-sync waits expired for {got["withheld"]} withheld '
        f'odom messages (lockstep max wait {sv.get("lockstep_max_wait_ms")} ms)')
    assert d_theta <= AGREE_THETA_RAD, f'max |DDS - offline theta_d| {d_theta:.3e} rad'
    assert d_torque <= AGREE_TORQUE_NM, f'max |DDS - offline torque| {d_torque:.3e} N m'
    assert d_mode == 0
    assert abs(rms - rms_off) <= AGREE_THETA_RAD
    assert rms < RMS_BOUND_RAD[law], f'theta_d RMS error {rms:.4f} rad'
    if law == 'steering':
        # the odom gap: safe hold on /diagnostics and on the commands, then recovery
        # (zero_torque does not use odom; its hold is exercised offline). WARN at least;
        # ERROR when the odometry is also silent for stale_error_s on the node's steady
        # clock (the lockstep loop waits input_sync_s for each odometry sample due in the
        # gap: 1 s of sim time is about 5 s of wall time)
        assert any('tilt_controller' in n and 'safe hold' in msg
                   and lvl in (1, 2, b'\x01', b'\x02')
                   for n, lvl, msg in got['diag'])
        hold_t = t_cmd[(mode == 2) & (t_cmd > 1.0)]
        assert hold_t.size and GAP[0] + 0.45 < hold_t.min() < GAP[0] + 0.6
        assert hold_t.max() < GAP[1] + 0.1
        assert np.all(mode[t_cmd > GAP[1] + 0.2] == 1)


@pytest.mark.skipif(not (SIM.exists() and CTRL.exists()), reason='workspace not built')
def test_slalom_8mps_steering_law_over_dds():
    _check(_closed_loop('steering', with_estimator=False), 'steering')


@pytest.mark.skipif(not (SIM.exists() and CTRL.exists() and ESTIMATOR.exists()),
                    reason='workspace not built (zero_torque needs estimator_node)')
@pytest.mark.flaky(reruns=2, only_rerun=['machine stall'])
def test_slalom_8mps_zero_torque_law_three_processes():
    _check(_closed_loop('zero_torque', with_estimator=True), 'zero_torque')


@pytest.mark.skipif(not CTRL.exists(), reason='workspace not built')
def test_unstable_gains_refused_at_start():
    p = subprocess.run([str(CTRL), '--ros-args', '-p', 'kd_nm_s_per_rad:=0.0'],
                       env=_env(), capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert 'unstable' in p.stderr and 'Routh' in p.stderr
