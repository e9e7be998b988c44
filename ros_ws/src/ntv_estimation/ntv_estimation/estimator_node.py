"""ROS 2 node: both IMUs and the theta_d potentiometer in, /ntv/ground_forces out.

Pairing: the two IMU streams are matched by header stamp; a stamp is estimated as soon
as both IMUs have it, or, when one stream skipped it (its next stamp is already newer),
with that stream's latest earlier sample. theta_d is the latest potentiometer sample at
or before the stamp. One GroundForces per estimated stamp, carrying that stamp.

Rejected inputs are counted by reason (reported on /diagnostics at 1 Hz): non-finite
values, absurd magnitudes, stamps that go backwards or repeat (per stream), a partner
stream that is stale (its newest sample older than ``stale_timeout_s`` before the
stamp), and samples that arrive after their stamp was already estimated.
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from ntv_msgs.msg import GroundForces
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState

from ntv_estimation import ground_forces as gf
from ntv_estimation.errors import ConfigError
from ntv_estimation.pipeline import EstimatorConfig, OnlineEstimator

_FLOAT_PARAMS = {
    # name: (default, description, low, high)
    'cutoff_hz': (3.0, 'Hz, low-pass cutoff of the paper method (seed 000: 3 Hz)', 0.1, 20.0),
    'rate_hz': (100.0, 'Hz, nominal IMU rate (filter design)', 1.0, 2000.0),
    'a_y_min_mps2': (0.5, 'm/s^2, vertical specific force below which all forces are zero',
                     0.01, 9.0),
    'stale_timeout_s': (0.2, 's, a partner stream older than this rejects the sample',
                        0.01, 10.0),
    'max_accel_mps2': (150.0, 'm/s^2, larger specific-force magnitudes are rejected',
                       10.0, 1000.0),
    'max_rate_radps': (20.0, 'rad/s, larger angular rates are rejected', 1.0, 100.0),
    'max_tilt_rad': (1.0, 'rad, larger |theta_d| readings are rejected', 0.1, 1.5),
}
_STR_PARAMS = {
    'method': ('kalman', "estimator: 'kalman' (default) or 'paper' (3 Hz low-pass)"),
    'geometry': ('exact', "lever arms: 'exact' (simulator geometry) or 'paper' (as printed)"),
    'mass_centre': ('exact', "(10)-(11): 'exact' or 'paper' two-mass approximation"),
    'side_lever': ('l_ob', "side-wheel pitch lever in (F7), (F8), (F11): 'l_ob' or 'l_c'"),
    'frame_id': ('base_link', 'frame_id of the published GroundForces'),
    'vehicle_data': ('', 'vehicle YAML file; empty: ntv_sim data/ipm.yaml'),
}


@dataclass(frozen=True)
class NodeParams:
    """The node's parameters, validated (the same checks run in unit tests)."""

    method: str = 'kalman'
    geometry: str = 'exact'
    mass_centre: str = 'exact'
    side_lever: str = 'l_ob'
    frame_id: str = 'base_link'
    vehicle_data: str = ''
    cutoff_hz: float = 3.0
    rate_hz: float = 100.0
    a_y_min_mps2: float = 0.5
    stale_timeout_s: float = 0.2
    max_accel_mps2: float = 150.0
    max_rate_radps: float = 20.0
    max_tilt_rad: float = 1.0

    def __post_init__(self) -> None:
        for name, (_, _, lo, hi) in _FLOAT_PARAMS.items():
            v = getattr(self, name)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f'{name} must be in [{lo}, {hi}], got {v}')
        if not self.frame_id:
            raise ConfigError('frame_id must not be empty')
        self.estimator_config()                  # validates method, geometry, ...

    def estimator_config(self) -> EstimatorConfig:
        return EstimatorConfig(method=self.method, geometry=self.geometry,
                               mass_centre=self.mass_centre, side_lever=self.side_lever,
                               cutoff_hz=self.cutoff_hz, rate_hz=self.rate_hz,
                               a_y_min_mps2=self.a_y_min_mps2)


def _stamp_ns(msg: Imu | JointState) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def imu_row(msg: Imu) -> np.ndarray:
    o, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
    return np.array([o.x, o.y, o.z, o.w, w.x, w.y, w.z, a.x, a.y, a.z], dtype=float)


def check_imu(row: np.ndarray, p: NodeParams) -> str | None:
    """Reason to reject an IMU sample, or None."""
    if not np.all(np.isfinite(row)):
        return 'non_finite'
    qn = float(np.linalg.norm(row[:4]))
    if not 0.5 < qn < 1.5:
        return 'bad_quaternion'
    if np.linalg.norm(row[4:7]) > p.max_rate_radps:
        return 'absurd_rate'
    if np.linalg.norm(row[7:10]) > p.max_accel_mps2:
        return 'absurd_accel'
    return None


class EstimatorCore:
    """Pairing, validation and counting, free of rclpy (so tests can drive it directly)."""

    def __init__(self, params: NodeParams) -> None:
        self.params = params
        self.estimator = OnlineEstimator(params.estimator_config(), params.vehicle_data or None)
        self.rejected: Counter[str] = Counter()
        self.status_counts: Counter[int] = Counter()
        self.published = 0
        self._last_stamp = {'chassis': -1, 'body': -1, 'tilt': -1}
        self._hist = {'chassis': deque(maxlen=64), 'body': deque(maxlen=64)}
        self._tilt: deque[tuple[int, float]] = deque(maxlen=64)
        self._pending: dict[int, dict[str, np.ndarray]] = {}
        self._done = -1

    def _stamp_ok(self, stream: str, stamp: int) -> bool:
        if stamp <= self._last_stamp[stream]:
            self.rejected[f'{stream}_stamp_not_increasing'] += 1
            return False
        return True

    def add_tilt(self, stamp: int, names: list[str], positions: list[float]
                 ) -> list[tuple[int, gf.Any]]:
        """Store one potentiometer sample; returns the estimates now ready (IMU samples
        that were waiting for the theta_d of their own stamp)."""
        if len(positions) < 1:
            self.rejected['tilt_empty'] += 1
            return []
        k = names.index('tilt_joint') if 'tilt_joint' in names else 0
        if k >= len(positions):
            self.rejected['tilt_empty'] += 1
            return []
        v = float(positions[k])
        if not math.isfinite(v):
            self.rejected['tilt_non_finite'] += 1
            return []
        if abs(v) > self.params.max_tilt_rad:
            self.rejected['tilt_absurd'] += 1
            return []
        if not self._stamp_ok('tilt', stamp):
            return []
        self._last_stamp['tilt'] = stamp
        self._tilt.append((stamp, v))
        return self._flush()

    def add_imu(self, stream: str, stamp: int, row: np.ndarray) -> list[tuple[int, gf.Any]]:
        """Store one IMU sample; returns the (stamp, OnlineSample) estimates now ready."""
        reason = check_imu(row, self.params)
        if reason is not None:
            self.rejected[f'{stream}_{reason}'] += 1
            return []
        if not self._stamp_ok(stream, stamp):
            return []
        self._last_stamp[stream] = stamp
        if stamp <= self._done:
            self.rejected[f'{stream}_late'] += 1
            return []
        self._hist[stream].append((stamp, row))
        self._pending.setdefault(stamp, {})[stream] = row
        return self._flush()

    def _latest_before(self, stream: str, stamp: int) -> tuple[int, np.ndarray] | None:
        best = None
        for s, r in self._hist[stream]:
            if s <= stamp:
                best = (s, r)
        return best

    def _flush(self) -> list[tuple[int, gf.Any]]:
        out = []
        stale_ns = int(self.params.stale_timeout_s * 1e9)
        for stamp in sorted(self._pending):
            have = self._pending[stamp]
            if len(have) < 2:
                other = 'body' if 'chassis' in have else 'chassis'
                if self._last_stamp[other] < stamp:
                    # the partner may still bring this stamp: wait, until this stream is
                    # stale_timeout_s ahead of it (then the partner is stale, or dead)
                    mine = 'chassis' if other == 'body' else 'body'
                    if self._last_stamp[mine] - stamp <= stale_ns:
                        break
                held = self._latest_before(other, stamp)
                if held is None or stamp - held[0] > stale_ns:
                    del self._pending[stamp]
                    self._done = max(self._done, stamp)
                    self.rejected[f'stale_{other}'] += 1
                    continue
                have = dict(have)
                have[other] = held[1]
            if self._last_stamp['tilt'] < stamp:
                # pair by stamp: theta_d of this very sample may still be on its way; wait
                # for it until the IMUs are stale_timeout_s ahead (then use the latest)
                newest = max(self._last_stamp['chassis'], self._last_stamp['body'])
                if newest - stamp <= stale_ns:
                    break
            del self._pending[stamp]
            self._done = max(self._done, stamp)
            tilt = None
            for s, v in self._tilt:
                if s <= stamp:
                    tilt = (s, v)
            if tilt is None and self._tilt:
                tilt = self._tilt[0]
            if tilt is None or abs(stamp - tilt[0]) > stale_ns:
                self.rejected['stale_tilt'] += 1
                continue
            sample = self.estimator.step(stamp * 1e-9, have['chassis'], have['body'], tilt[1])
            out.append((stamp, sample))
        return out


def to_message(stamp_ns: int, s: gf.Any, frame_id: str, method: str) -> GroundForces | None:
    """GroundForces of one estimate, or None if any number is not finite."""
    values = np.concatenate([s.force.ravel(), s.spring, s.acceleration,
                             [s.heave, s.pitch, s.roll_deflection, s.theta_d, s.theta_m, s.l_mo]])
    if not np.all(np.isfinite(values)):
        return None
    msg = GroundForces()
    msg.header.stamp.sec = stamp_ns // 1_000_000_000
    msg.header.stamp.nanosec = stamp_ns % 1_000_000_000
    msg.header.frame_id = frame_id
    for vec, f in zip((msg.front, msg.rear, msg.left, msg.right), s.force):
        vec.x, vec.y, vec.z = float(f[0]), float(f[1]), float(f[2])
    msg.f1, msg.f2, msg.f3, msg.f4 = (float(v) for v in s.spring)
    msg.heave, msg.pitch, msg.roll_deflection = float(s.heave), float(s.pitch), float(s.roll_deflection)
    (msg.front_contact, msg.rear_contact, msg.left_contact,
     msg.right_contact) = (bool(c) for c in s.contact)
    a = s.acceleration
    msg.acceleration.x, msg.acceleration.y, msg.acceleration.z = float(a[0]), float(a[1]), float(a[2])
    msg.theta_d, msg.theta_m, msg.l_mo = float(s.theta_d), float(s.theta_m), float(s.l_mo)
    msg.method = method
    msg.status = int(s.status)
    return msg


class EstimatorNode(Node):
    def __init__(self) -> None:
        super().__init__('ntv_estimator')
        for name, (default, desc, lo, hi) in _FLOAT_PARAMS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=desc, floating_point_range=[FloatingPointRange(
                    from_value=lo, to_value=hi, step=0.0)]))
        for name, (default, desc) in _STR_PARAMS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=desc))
        values = {n: self.get_parameter(n).value for n in (*_FLOAT_PARAMS, *_STR_PARAMS)}
        self.params = NodeParams(**values)
        self.add_on_set_parameters_callback(self._on_set)
        self.core = EstimatorCore(self.params)
        self.pub = self.create_publisher(GroundForces, '/ntv/ground_forces', 50)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(Imu, '/ntv/imu/chassis', lambda m: self._imu('chassis', m),
                                 qos_profile_sensor_data)
        self.create_subscription(Imu, '/ntv/imu/body', lambda m: self._imu('body', m),
                                 qos_profile_sensor_data)
        self.create_subscription(JointState, '/ntv/tilt/potentiometer', self._tilt,
                                 qos_profile_sensor_data)
        self.create_timer(1.0, self._diagnostics)
        self.get_logger().info(f'estimator ready: method {self.params.method}, '
                               f'geometry {self.params.geometry}')

    def _on_set(self, params: list) -> SetParametersResult:
        for p in params:
            if p.name in _FLOAT_PARAMS or p.name in _STR_PARAMS:
                return SetParametersResult(
                    successful=False, reason=f'{p.name}: restart the node to change it')
        return SetParametersResult(successful=True)

    def _tilt(self, msg: JointState) -> None:
        self._publish(self.core.add_tilt(_stamp_ns(msg), list(msg.name), list(msg.position)))

    def _imu(self, stream: str, msg: Imu) -> None:
        self._publish(self.core.add_imu(stream, _stamp_ns(msg), imu_row(msg)))

    def _publish(self, ready: list) -> None:
        for stamp, sample in ready:
            out = to_message(stamp, sample, self.params.frame_id, self.params.method)
            if out is None:
                self.core.rejected['non_finite_output'] += 1
                continue
            self.core.status_counts[int(sample.status)] += 1
            self.core.published += 1
            self.pub.publish(out)

    def _diagnostics(self) -> None:
        c = self.core
        st = DiagnosticStatus()
        st.name = 'ntv_estimation: ground force estimator'
        st.hardware_id = 'ipm'
        rejected = sum(c.rejected.values())
        singular = c.status_counts[gf.STATUS_SINGULAR]
        st.level = DiagnosticStatus.OK if rejected == 0 and singular == 0 else DiagnosticStatus.WARN
        st.message = f'published {c.published}, rejected {rejected}, singular {singular}'
        values = [KeyValue(key='published', value=str(c.published)),
                  KeyValue(key='rejected_total', value=str(rejected)),
                  KeyValue(key='method', value=self.params.method)]
        values += [KeyValue(key=f'rejected_{k}', value=str(v)) for k, v in sorted(c.rejected.items())]
        names = {gf.STATUS_OK: 'ok', gf.STATUS_TIRE_LIFTED: 'tire_lifted',
                 gf.STATUS_NO_LOAD: 'no_load', gf.STATUS_SINGULAR: 'singular'}
        values += [KeyValue(key=f'status_{names[k]}', value=str(c.status_counts[k])) for k in names]
        st.values = values
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = EstimatorNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
