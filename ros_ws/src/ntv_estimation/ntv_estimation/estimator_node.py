"""ROS 2 node: both IMUs and the theta_d potentiometer in, /ntv/ground_forces out.

The ROS glue of :mod:`.estimator_core` (envelopes, stamp gate, pairing, rejection and
counting rules there): parameters (:class:`~.estimator_core.NodeParams` and the shared
:class:`ntv_bag.input_guard.InputParams`, each checked at start and on ``ros2 param
set``), subscriptions, one GroundForces per estimated stamp carrying that stamp, and the
node's health on /diagnostics at 1 Hz: the levels of :mod:`ntv_bag.input_guard` from the
node's steady clock, WARN also while estimates come out singular.
"""
from __future__ import annotations

import math
import sys

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from ntv_bag.input_guard import WARN, InputHealth, InputParams
from ntv_bag.node_main import (
    declare_record,
    diagnostics,
    on_set_record,
    relative,
    spin_node,
)
from ntv_bag.stamps import ns_fields
from ntv_estimation import ground_forces as gf
from ntv_estimation.estimator_core import STREAMS, EstimatorCore, NodeParams, Ready
from ntv_estimation.pipeline import OnlineSample
from ntv_msgs.msg import GroundForces

# The inputs best effort and volatile, as the sensors offer them (CONTRACT.md), with a
# second of samples at 100 Hz (0.3 s at the 3DM-GX1's 350 Hz): with the sensor-data
# profile's 5, every sample a loaded node took 50 ms late was lost, and each loss is a
# gap in the filters' record. The estimator takes a sample in ~10 us: it catches up.
INPUT_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)

STATUS_NAMES = {gf.STATUS_OK: 'ok', gf.STATUS_TIRE_LIFTED: 'tire_lifted',
                gf.STATUS_NO_LOAD: 'no_load', gf.STATUS_SINGULAR: 'singular'}


def to_message(stamp_ns: int, s: OnlineSample, frame_id: str, method: str
               ) -> GroundForces | None:
    """GroundForces of one estimate, or None if any number is not finite (the values as
    one list of Python floats: a float() per field cost a third of this function)."""
    v = np.concatenate([s.force.ravel(), s.spring, s.acceleration,
                        [s.heave, s.pitch, s.roll_deflection, s.theta_d, s.theta_m,
                         s.l_mo]]).tolist()
    if not all(map(math.isfinite, v)):
        return None
    msg = GroundForces()
    stamp = ns_fields(stamp_ns)
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp['sec'], stamp['nanosec']
    msg.header.frame_id = frame_id
    for k, vec in enumerate((msg.front, msg.rear, msg.left, msg.right)):
        vec.x, vec.y, vec.z = v[3 * k:3 * k + 3]
    msg.f1, msg.f2, msg.f3, msg.f4 = v[12:16]
    msg.acceleration.x, msg.acceleration.y, msg.acceleration.z = v[16:19]
    msg.heave, msg.pitch, msg.roll_deflection = v[19:22]
    msg.theta_d, msg.theta_m, msg.l_mo = v[22:25]
    (msg.front_contact, msg.rear_contact, msg.left_contact,
     msg.right_contact) = (bool(c) for c in s.contact.tolist())
    msg.method = method
    msg.status = int(s.status)
    return msg


class EstimatorNode(Node):
    def __init__(self) -> None:
        super().__init__('ntv_estimator')
        self.params = declare_record(self, NodeParams)
        inputs = declare_record(self, InputParams)
        self.core = EstimatorCore(self.params, inputs)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.health = InputHealth(STREAMS.values(), inputs, self._steady_s())
        on_set_record(self, lambda: self.health.params, self._set_inputs)
        self._singular_reported = 0
        self._jumps = 0                        # time jumps back, each a state reset
        self._jump_note = ''                   # the last one, on the next report
        self.pub = self.create_publisher(GroundForces, relative('/ntv/ground_forces'), 50)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        for stream in ('chassis', 'body'):
            self.create_subscription(Imu, relative(STREAMS[stream]),
                                     lambda m, s=stream: self._imu(s, m), INPUT_QOS)
        self.create_subscription(JointState, relative('/ntv/tilt/potentiometer'), self._tilt,
                                 INPUT_QOS)
        self.create_timer(1.0, self._diagnostics, clock=self.steady)
        self.get_logger().info(f'estimator ready: method {self.params.method}, '
                               f'geometry {self.params.geometry}')

    def _steady_s(self) -> float:
        return self.steady.now().nanoseconds * 1e-9

    def _set_inputs(self, new: InputParams) -> None:
        self.health.params = new

    def _tilt(self, msg: JointState) -> None:
        self.health.received(STREAMS['tilt'], self._steady_s())
        self._publish(self.core.on_tilt(msg, self.get_clock().now().nanoseconds))

    def _imu(self, stream: str, msg: Imu) -> None:
        self.health.received(STREAMS[stream], self._steady_s())
        self._publish(self.core.on_imu(stream, msg, self.get_clock().now().nanoseconds))

    def _publish(self, ready: Ready) -> None:
        while self.core.time_jumps:
            self._jump_note = self.core.time_jumps.pop(0)
            self._jumps += 1
            self.get_logger().warning(self._jump_note)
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
        rejected = sum(c.rejected.values())
        h = self.health.report(self._steady_s(), c.received, rejected)
        singular = c.status_counts[gf.STATUS_SINGULAR]
        level, message = h.level, h.message
        if singular > self._singular_reported and level < WARN:
            level, message = WARN, f'{singular - self._singular_reported} singular estimates'
        self._singular_reported = singular
        if self._jump_note:
            level, message = max(level, WARN), f'{self._jump_note}; {message}'
            self._jump_note = ''
        values = {'published': c.published, 'received': c.received,
                  'rejected_total': rejected, 'restarts': c.restarts,
                  'time_jumps': self._jumps, 'recovered': c.recovered,
                  'method': self.params.method, 'stale_inputs': ','.join(h.stale),
                  **{f'rejected_{k}': v for k, v in sorted(c.rejected.items())},
                  **{f'status_{n}': c.status_counts[k] for k, n in STATUS_NAMES.items()}}
        self.diag_pub.publish(diagnostics(self, 'ntv_estimation: ground force estimator',
                                          'ipm', level, message, values))


def main(args: list[str] | None = None) -> int:
    return spin_node('estimator_node', EstimatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
