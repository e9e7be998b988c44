"""ROS 2 node: both IMUs and the theta_d potentiometer in, /ntv/ground_forces out.

The ROS glue of :mod:`.estimator_core` (pairing, rejection and counting rules there):
parameters, subscriptions, one GroundForces per estimated stamp carrying that stamp, and
the rejection counts by reason on /diagnostics at 1 Hz.
"""
from __future__ import annotations

from dataclasses import fields
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState

from ntv_bag.node_main import spin_node
from ntv_bag.stamps import header_ns, ns_fields
from ntv_estimation import ground_forces as gf
from ntv_estimation.estimator_core import EstimatorCore, NodeParams, Ready, imu_row
from ntv_estimation.pipeline import OnlineSample
from ntv_msgs.msg import GroundForces

PARAMS = fields(NodeParams)


def to_message(stamp_ns: int, s: OnlineSample, frame_id: str, method: str
               ) -> GroundForces | None:
    """GroundForces of one estimate, or None if any number is not finite."""
    values = np.concatenate([s.force.ravel(), s.spring, s.acceleration,
                             [s.heave, s.pitch, s.roll_deflection, s.theta_d, s.theta_m, s.l_mo]])
    if not np.all(np.isfinite(values)):
        return None
    msg = GroundForces()
    stamp = ns_fields(stamp_ns)
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp['sec'], stamp['nanosec']
    msg.header.frame_id = frame_id
    for vec, f in zip((msg.front, msg.rear, msg.left, msg.right), s.force):
        vec.x, vec.y, vec.z = float(f[0]), float(f[1]), float(f[2])
    msg.f1, msg.f2, msg.f3, msg.f4 = (float(v) for v in s.spring)
    msg.heave, msg.pitch = float(s.heave), float(s.pitch)
    msg.roll_deflection = float(s.roll_deflection)
    (msg.front_contact, msg.rear_contact, msg.left_contact,
     msg.right_contact) = (bool(c) for c in s.contact)
    a = s.acceleration
    msg.acceleration.x, msg.acceleration.y, msg.acceleration.z = (float(v) for v in a)
    msg.theta_d, msg.theta_m, msg.l_mo = float(s.theta_d), float(s.theta_m), float(s.l_mo)
    msg.method = method
    msg.status = int(s.status)
    return msg


class EstimatorNode(Node):
    def __init__(self) -> None:
        super().__init__('ntv_estimator')
        for f in PARAMS:
            d = ParameterDescriptor(description=f.metadata['description'])
            if 'range' in f.metadata:
                lo, hi = f.metadata['range']
                d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi,
                                                             step=0.0)]
            self.declare_parameter(f.name, f.default, d)
        values = {f.name: self.get_parameter(f.name).value for f in PARAMS}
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
        names = {f.name for f in PARAMS}
        for p in params:
            if p.name in names:
                return SetParametersResult(
                    successful=False, reason=f'{p.name}: restart the node to change it')
        return SetParametersResult(successful=True)

    def _tilt(self, msg: JointState) -> None:
        self._publish(self.core.add_tilt(header_ns(msg), list(msg.name), list(msg.position)))

    def _imu(self, stream: str, msg: Imu) -> None:
        self._publish(self.core.add_imu(stream, header_ns(msg), imu_row(msg)))

    def _publish(self, ready: Ready) -> None:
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
        ok = rejected == 0 and singular == 0
        st.level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
        st.message = f'published {c.published}, rejected {rejected}, singular {singular}'
        values = [KeyValue(key='published', value=str(c.published)),
                  KeyValue(key='rejected_total', value=str(rejected)),
                  KeyValue(key='method', value=self.params.method)]
        values += [KeyValue(key=f'rejected_{k}', value=str(v))
                   for k, v in sorted(c.rejected.items())]
        names = {gf.STATUS_OK: 'ok', gf.STATUS_TIRE_LIFTED: 'tire_lifted',
                 gf.STATUS_NO_LOAD: 'no_load', gf.STATUS_SINGULAR: 'singular'}
        values += [KeyValue(key=f'status_{names[k]}', value=str(c.status_counts[k]))
                   for k in names]
        st.values = values
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)


def main(args: list[str] | None = None) -> int:
    # config_errors=(): a bad parameter ends the node with its traceback, as it always has
    return spin_node('estimator_node', EstimatorNode, args, config_errors=())


if __name__ == '__main__':
    sys.exit(main())
