"""The closed tilt loop as processes over DDS (loopback): sim_node + tilt_controller_node
(+ estimator_node), against the same loop offline in one process (ntv_control.offline).

Slalom at 8.0 m/s, seed 0, sensor noise on, real time. The test process relays /ntv/odom
to the controller (remapped to /test/odom) and withholds it for 1.0 s on the straight
after the arcs (t = 6.0 .. 7.0 s): the command must go to safe hold (visible on
/diagnostics) 0.5 s into the gap and recover when odom returns. The offline loop drops
the same odom messages, so both loops see the same inputs.

Bounds (notes/control.md): theta_d RMS error against the loop's target below 0.15 rad.
Offline the loop gives 0.056 rad (0.058 rad with one period of extra command latency);
the error is made where the arcs meet, where the target steps by 0.53 rad at the rate
limit and the error peaks at ~ 0.35 rad for ~ 0.4 s; over DDS the measured RMS was
0.108 rad (commands late by more than a period at times, inside the 0.08 s delay
margin); 0.15 rad is that plus ~ 40 %. This is a measured bound, not a derived one.
DDS vs offline tolerance: max |theta_d difference| < 0.25 rad, RMS < 0.08 rad (the
trajectories agree on the straights and differ at the arc changes by the latency).
"""
import math
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'ros_ws' / 'install'
ESTIMATOR = INSTALL / 'ntv_estimation' / 'lib' / 'ntv_estimation' / 'estimator_node'
SIM = INSTALL / 'ntv_sim' / 'lib' / 'ntv_sim' / 'sim_node'
CTRL = INSTALL / 'ntv_control' / 'lib' / 'ntv_control' / 'tilt_controller_node'
GAP = (6.0, 7.0)
RMS_BOUND_RAD = 0.15
DDS_OFFLINE_MAX_RAD = 0.25
DDS_OFFLINE_RMS_RAD = 0.08


def _env(domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_LOCALHOST_ONLY='1',
               RMW_IMPLEMENTATION=os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp'))
    return env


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


def _closed_loop(law: str, domain: int, with_estimator: bool) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from ntv_msgs.msg import TiltCommand, VehicleTruth
    from rclpy.qos import qos_profile_sensor_data
    env = _env(domain)
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_LOCALHOST_ONLY='1')
    procs = [_start(CTRL, ['-p', f'law:={law}', '-r', '/ntv/odom:=/test/odom'], env)]
    if with_estimator:
        procs.append(_start(ESTIMATOR, [], env))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('closed_loop_test', context=ctx)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got = {'truth': [], 'cmd': [], 'diag': []}
    relay = node.create_publisher(Odometry, '/test/odom', 10)

    def on_odom(msg):
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if not (GAP[0] <= t < GAP[1]):
            relay.publish(msg)
    node.create_subscription(Odometry, '/ntv/odom', on_odom, 10)
    node.create_subscription(VehicleTruth, '/ntv/sim/truth', lambda m: got['truth'].append(
        (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.theta_d, m.tilt_torque)), 500)
    node.create_subscription(TiltCommand, '/ntv/tilt/command', lambda m: got['cmd'].append(
        (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.theta_d_target, m.mode)), 500)
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: got['diag'].extend(
        (s.name, s.level, s.message) for s in m.status), 10)
    try:
        # the controller linearises its loop at start (~ 3 s): wait for its diagnostics
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not any('tilt_controller' in d[0]
                                                      for d in got['diag']):
            ex.spin_once(timeout_sec=0.1)
            if procs[0].poll() is not None:
                pytest.fail(f'tilt_controller_node exited: {procs[0].stdout.read()}')
        time.sleep(1.0 if with_estimator else 0.0)
        sim = _start(SIM, ['-p', 'tilt:=controller', '-p', 'speed_mps:=8.0', '-p', 'seed:=0',
                           '-p', 'exit_at_end:=true'], env)
        procs.append(sim)
        deadline = time.monotonic() + 45
        while time.monotonic() < deadline and sim.poll() is None:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.05)
        assert sim.poll() == 0, 'sim_node did not finish the slalom in time'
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
    truth = np.array(sorted(got['truth']))
    cmd = np.array(sorted(got['cmd']))
    # the run is 2001 samples; the test process may miss a few under load
    assert truth.shape[0] >= 1900 and truth[-1, 0] > 19.9, f'only {truth.shape[0]} truth samples'
    assert np.abs(truth[:, 1]).max() < 0.5, 'the body fell onto a limiter'
    # theta_d error against the command's target of the same stamp
    target = np.interp(truth[:, 0], cmd[:, 0], cmd[:, 1])
    rms = float(np.sqrt(np.mean((truth[:, 1] - target) ** 2)))
    assert rms < RMS_BOUND_RAD, f'theta_d RMS error {rms:.3f} rad'
    # safe hold visible on /diagnostics, and on the commands, then recovery
    assert any('tilt_controller' in n and 'safe hold' in msg and lvl in (1, b'\x01')
               for n, lvl, msg in got['diag'])             # WARN
    mode = cmd[:, 2]
    t = cmd[:, 0]
    hold_t = t[(mode == 2) & (t > 1.0)]
    assert hold_t.size and GAP[0] + 0.45 < hold_t.min() < GAP[0] + 0.6
    assert hold_t.max() < GAP[1] + 0.1
    assert np.all(mode[t > GAP[1] + 0.2] == 1)
    # DDS vs offline: same trajectory within the stated tolerance
    off = _offline(law)
    theta_off = np.interp(truth[:, 0], off.t, off.theta_d)
    diff = truth[:, 1] - theta_off
    print(f'{law}: RMS error {rms:.4f} rad, DDS-offline max {np.abs(diff).max():.4f} rad, '
          f'rms {np.sqrt(np.mean(diff ** 2)):.4f} rad')
    assert np.abs(diff).max() < DDS_OFFLINE_MAX_RAD, f'max |DDS - offline| {np.abs(diff).max():.4f}'
    assert np.sqrt(np.mean(diff ** 2)) < DDS_OFFLINE_RMS_RAD


@pytest.mark.skipif(not (SIM.exists() and CTRL.exists()), reason='workspace not built')
def test_slalom_8mps_steering_law_over_dds():
    _check(_closed_loop('steering', 71, with_estimator=False), 'steering')


@pytest.mark.xfail(reason='KNOWN FAILURE: over DDS with estimator_node the zero_torque loop '
                   'falls at the first arc change (t ~ 3.2 s) although the same law '
                   'completes offline with the estimator core (RMS 0.059 rad); the DDS '
                   'timing of /ntv/ground_forces is not yet understood (notes/control.md)',
                   strict=False)
@pytest.mark.skipif(not ESTIMATOR.exists(),
                    reason='estimator_node not installed yet (ntv_estimation): the '
                           'zero_torque variant needs /ntv/ground_forces')
def test_slalom_8mps_zero_torque_law_three_processes():
    got = _closed_loop('zero_torque', 72, with_estimator=True)
    truth = np.array(sorted(got['truth']))
    assert truth.shape[0] >= 1990 and np.abs(truth[:, 1]).max() < 0.5
    cmd = np.array(sorted(got['cmd']))
    target = np.interp(truth[:, 0], cmd[:, 0], cmd[:, 1])
    assert float(np.sqrt(np.mean((truth[:, 1] - target) ** 2))) < RMS_BOUND_RAD


@pytest.mark.skipif(not CTRL.exists(), reason='workspace not built')
def test_unstable_gains_refused_at_start():
    p = subprocess.run([str(CTRL), '--ros-args', '-p', 'kd_nm_s_per_rad:=0.0'],
                       env=_env(73), capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert 'unstable' in p.stderr and 'Routh' in p.stderr
