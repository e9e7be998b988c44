"""estimator_node as its own process, fed over DDS: one GroundForces per IMU stamp; fuzz."""
import math
from pathlib import Path
import subprocess
import time

import numpy as np
import pytest

from ntv_bag.stamps import header_ns, ns_fields

REPO = Path(__file__).resolve().parents[1]
EXE = REPO / 'ros_ws' / 'install' / 'ntv_estimation' / 'lib' / 'ntv_estimation' / 'estimator_node'

rclpy = pytest.importorskip('rclpy')


def _sim_samples(n, speed=8.0, seed=5):
    from ntv_sim import vehicle
    from ntv_sim.ipm_sim import RunConfig, simulate
    from ntv_sim.sensors.models import measure
    motion = simulate(vehicle.load().model, RunConfig(speed, 'driver', duration_s=n / 100.0))
    return measure(motion, noise=True, rng=np.random.default_rng(seed))


class _Harness:
    def __init__(self, ws_env, venv_python):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import Imu, JointState

        from ntv_msgs.msg import GroundForces
        self.proc = subprocess.Popen([venv_python, str(EXE)], env=ws_env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('estimator_test_feeder', context=self.ctx)
        self.pub = {k: self.node.create_publisher(Imu, f'/ntv/imu/{k}', qos_profile_sensor_data)
                    for k in ('chassis', 'body')}
        self.tilt = self.node.create_publisher(JointState, '/ntv/tilt/potentiometer',
                                               qos_profile_sensor_data)
        self.forces, self.diags = [], []
        self.node.create_subscription(GroundForces, '/ntv/ground_forces', self.forces.append, 1000)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 100)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def wait_ready(self, timeout=60.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if (self.node.count_subscribers('/ntv/imu/body') > 0
                    and self.node.count_publishers('/ntv/ground_forces') > 0
                    and all(p.get_subscription_count() > 0 for p in self.pub.values())):
                self.spin(0.5)
                return
            assert self.proc.poll() is None, self.proc.stderr.read()
            self.spin(0.1)
        pytest.fail('estimator_node did not come up')

    def send(self, stamp, tilt, chassis_row, body_row):
        """One sample of each stream at ``stamp``: the potentiometer, then both IMUs."""
        self.tilt.publish(_tilt_msg(stamp, tilt))
        self.pub['chassis'].publish(_imu_msg(stamp, chassis_row))
        self.pub['body'].publish(_imu_msg(stamp, body_row))

    def wait_estimates(self, n, timeout=10.0):
        end = time.monotonic() + timeout
        while len(self.forces) < n and time.monotonic() < end:
            self.spin(0.1)

    def close(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def _imu_msg(stamp_ns, row):
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import Imu
    m = Imu()
    m.header.stamp = Time(**ns_fields(stamp_ns))
    (m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w,
     m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z,
     m.linear_acceleration.x, m.linear_acceleration.y,
     m.linear_acceleration.z) = (float(v) for v in row)
    return m


def _tilt_msg(stamp_ns, v):
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp = Time(**ns_fields(stamp_ns))
    m.name = ['tilt_joint']
    m.position = [float(v)]
    return m


def _rows(s):
    from ntv_estimation.pipeline import imu_array
    return imu_array(s.imus[0]), imu_array(s.imus[1])


def _finite(msg):
    vals = [msg.front.x, msg.front.y, msg.front.z, msg.rear.x, msg.rear.y, msg.rear.z,
            msg.left.x, msg.left.y, msg.left.z, msg.right.x, msg.right.y, msg.right.z,
            msg.f1, msg.f2, msg.f3, msg.f4, msg.heave, msg.pitch, msg.roll_deflection,
            msg.acceleration.x, msg.acceleration.y, msg.acceleration.z, msg.theta_d,
            msg.theta_m, msg.l_mo]
    return all(math.isfinite(v) for v in vals)


@pytest.mark.timeout(240)
def test_one_groundforces_per_imu_sample(ws_env, venv_python):
    s = _sim_samples(300)
    ch, bd = _rows(s)
    h = _Harness(ws_env, venv_python)
    try:
        h.wait_ready()
        base = 1_000_000_000_000
        sent = []
        for k in range(len(s.t)):
            stamp = base + k * 10_000_000
            h.send(stamp, s.tilt[k], ch[k], bd[k])
            sent.append(stamp)
            h.spin(0.008)
        h.wait_estimates(len(sent))
        got = [header_ns(m) for m in h.forces]
        assert got == sent
        assert all(_finite(m) for m in h.forces)
        assert {m.method for m in h.forces} == {'kalman'}
        late = h.forces[-1]
        assert 0.5 * 2646 < late.front.z + late.rear.z + late.left.z + late.right.z < 1.5 * 2646
    finally:
        h.close()


@pytest.mark.timeout(240)
def test_a_burst_of_half_a_second_loses_no_sample(ws_env, venv_python):
    """What a node that was not scheduled for 0.5 s finds on its return: 50 samples of each
    stream at once (a loaded onboard computer, a replay behind a busy process). Each is
    estimated: the inputs' queues hold a second at 100 Hz, where the sensor-data
    profile's 5 lost 0.45 s of them (once in CI: 60 of 201 estimates of a replay)."""
    s = _sim_samples(100)
    ch, bd = _rows(s)
    h = _Harness(ws_env, venv_python)
    try:
        h.wait_ready()
        base = 3_000_000_000_000
        sent = [base + k * 10_000_000 for k in range(50)]
        for k, stamp in enumerate(sent):          # no spin between: one burst
            h.send(stamp, s.tilt[k], ch[k], bd[k])
        h.wait_estimates(len(sent))
        assert [header_ns(m) for m in h.forces] == sent
    finally:
        h.close()


@pytest.mark.timeout(300)
def test_fuzz_10000_messages(ws_env, venv_python):
    rng = np.random.default_rng(11)
    s = _sim_samples(400)
    ch, bd = _rows(s)
    kinds = ['good'] * 6 + ['nan', 'inf', 'absurd_accel', 'absurd_rate', 'zero_quat',
                            'repeat', 'backwards', 'tilt_nan', 'tilt_absurd', 'tilt_empty']
    h = _Harness(ws_env, venv_python)
    sent_kinds = set()
    try:
        h.wait_ready()
        stamp = 2_000_000_000_000
        k = 0
        total = 0
        while total < 10_000:
            kind = kinds[rng.integers(len(kinds))]
            i = k % len(s.t)
            if kind == 'good' or kind.startswith('tilt'):
                stamp += 10_000_000
                k += 1
                tv = {'tilt_nan': math.nan, 'tilt_absurd': 40.0}.get(kind, s.tilt[i])
                tm = _tilt_msg(stamp, tv)
                if kind == 'tilt_empty':
                    tm.position = []
                h.tilt.publish(tm)
                total += 1
                if kind == 'good':
                    order = ['chassis', 'body'] if rng.random() < 0.5 else ['body', 'chassis']
                    for stream in order:
                        # now and then one stream falls silent for a while (stale)
                        if stream == 'body' and (stamp // 10_000_000) % 500 < 40:
                            continue
                        row = (ch if stream == 'chassis' else bd)[i]
                        h.pub[stream].publish(_imu_msg(stamp, row))
                        total += 1
            else:
                stream = 'chassis' if rng.random() < 0.5 else 'body'
                row = (ch if stream == 'chassis' else bd)[i].copy()
                st = stamp
                if kind == 'nan':
                    row[rng.integers(10)] = math.nan
                elif kind == 'inf':
                    row[7 + rng.integers(3)] = math.inf * rng.choice([-1, 1])
                elif kind == 'absurd_accel':
                    row[9] = 1e6
                elif kind == 'absurd_rate':
                    row[4] = 1e4
                elif kind == 'zero_quat':
                    row[:4] = 0.0
                elif kind == 'repeat':
                    st = stamp
                elif kind == 'backwards':
                    st = stamp - 50_000_000
                h.pub[stream].publish(_imu_msg(st, row))
                total += 1
            sent_kinds.add(kind)
            # ~1000 messages/s: above the sensors' 300/s, below what a Python node can
            # take without its best-effort queues overflowing on 2 cores
            if total % 5 == 0:
                h.spin(0.004)
        h.spin(3.0)
        assert h.proc.poll() is None, 'estimator_node died'
        assert len(h.forces) > 1000
        assert all(_finite(m) for m in h.forces)
        stamps = [header_ns(m) for m in h.forces]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))
        end = time.monotonic() + 5
        while not h.diags and time.monotonic() < end:
            h.spin(0.2)
        assert h.diags
        values = {kv.key: kv.value for kv in h.diags[-1].status[0].values}
        assert int(values['rejected_total']) > 1000
        for reason in ('non_finite', 'absurd_accel', 'absurd_rate', 'bad_quaternion'):
            assert any(k.endswith(reason) and int(v) > 0 for k, v in values.items()), reason
        assert any('stamp_not_increasing' in k for k in values)
        assert int(values.get('rejected_tilt_non_finite', 0)) > 0
        assert int(values.get('rejected_tilt_absurd', 0)) > 0
        assert any(k.startswith('rejected_stale') for k in values)
    finally:
        h.close()
