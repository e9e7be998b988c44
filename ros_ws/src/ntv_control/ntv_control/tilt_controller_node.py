"""``tilt_controller_node``: the tilt controller on the ROS graph (thin over :mod:`.laws`).

Subscribes /ntv/tilt/potentiometer, /ntv/steering, /ntv/odom (sensor-data QoS) and, for
the ``zero_torque`` law, /ntv/ground_forces; publishes one /ntv/tilt/command per
potentiometer sample and /diagnostics at 1 Hz (and at once on a mode change). At start
the gains are checked against the linearised loop with the motor model
(:mod:`.loop_analysis`); an unstable or fragile loop is refused with the reason, at start
(exit 2) and at run time (the parameter change is rejected).

Every command carries the stamp of the potentiometer sample it answers, and every
accepted potentiometer sample is answered (in safe hold while the law's inputs are
missing, as at start before the first odometry), so a lockstep simulator
(``sim_node lockstep:=true``) cannot deadlock on it. With ``input_sync_s`` > 0 the node
answers the potentiometer sample of stamp t only once the other inputs of stamp t are in
(steering; ground forces for ``zero_torque``; odometry when one is due at t: the first
ever, and then on the grid of the odometry stamps seen), or after ``input_sync_s`` of wall
time, or when a newer potentiometer sample arrives. Then the command of sample k uses the
inputs of sample k whatever the DDS delivery order -- the rule ntv_control.offline models.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
import math
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from ntv_bag.node_main import spin_node
from ntv_bag.stamps import header_ns
from ntv_control import loop_analysis
from ntv_control.errors import ControlError
from ntv_control.input_sync import InputSync, header_s
from ntv_control.laws import LAWS, MODE_HOLD, ControllerConfig, TiltController
from ntv_control.pi import TiltGains
from ntv_msgs.msg import GroundForces, TiltCommand

GAINS = fields(TiltGains)          # each gain a parameter: description and range there


@dataclass(frozen=True)
class NodeParams:
    law: str
    gains: TiltGains
    input_timeout_s: float
    min_phase_margin_deg: float
    input_sync_s: float = 0.0

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise ControlError(f'law must be one of {", ".join(LAWS)}, got {self.law!r}')
        if not (math.isfinite(self.input_timeout_s) and 0.01 <= self.input_timeout_s <= 10):
            raise ControlError(f'input_timeout_s must be in [0.01, 10], got '
                               f'{self.input_timeout_s}')
        if not (math.isfinite(self.input_sync_s) and 0.0 <= self.input_sync_s <= 10):
            raise ControlError(f'input_sync_s must be in [0, 10], got {self.input_sync_s}')


class TiltControllerNode(Node):
    def __init__(self) -> None:
        super().__init__('tilt_controller_node')

        def param(name: str, default: Any, text: str, lo: float | None = None,
                  hi: float | None = None) -> Any:
            d = ParameterDescriptor(description=text)
            if lo is not None:
                d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi,
                                                             step=0.0)]
            return self.declare_parameter(name, default, d).value
        law = param('law', 'steering', 'desired-tilt law: steering (seed 001 eq. 7), '
                    'zero_torque (seed 000 Figs. 23-24), off')
        gains = TiltGains(**{f.name: float(param(f.name, f.default, f.metadata['description'],
                                                 *f.metadata['range'])) for f in GAINS})
        self.params = NodeParams(
            law=law, gains=gains,
            input_timeout_s=param('input_timeout_s', 0.5,
                                  'law input older than this -> safe hold, s', 0.01, 10.0),
            min_phase_margin_deg=param('min_phase_margin_deg', 20.0,
                                       'refuse gains below this phase margin, deg', 0.0, 90.0),
            input_sync_s=param('input_sync_s', 0.0, 'wall wait for the other inputs of a '
                               'potentiometer stamp, s (0: answer at once)', 0.0, 10.0))
        self.report = loop_analysis.check(gains, min_phase_margin_deg=self.params
                                          .min_phase_margin_deg)
        from ntv_control.offline import default_config
        cfg: ControllerConfig = default_config(law, input_timeout_s=self.params.input_timeout_s)
        self.core = TiltController(cfg, gains)
        self.pub = self.create_publisher(TiltCommand, '/ntv/tilt/command', 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointState, '/ntv/tilt/potentiometer', self.on_pot,
                                 qos_profile_sensor_data)
        self.create_subscription(JointState, '/ntv/steering', self.on_steering,
                                 qos_profile_sensor_data)
        self.create_subscription(Odometry, '/ntv/odom', self.on_odom, qos_profile_sensor_data)
        self.create_subscription(GroundForces, '/ntv/ground_forces', self.on_forces,
                                 qos_profile_sensor_data)
        self.bad_messages = 0
        self.last_mode = -1
        self.sync = InputSync(law)
        self.pending: tuple[JointState, float, float] | None = None   # msg, theta, wall
        self.sync_counts = {'sync_waits_expired': 0, 'sync_superseded': 0}
        if self.params.input_sync_s > 0:
            self.create_timer(min(0.005, self.params.input_sync_s / 4), self.on_sync_timer,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.add_on_set_parameters_callback(self.on_set)
        self.create_timer(1.0, self.on_diagnostics)
        r = self.report
        self.get_logger().info(
            f'law {law}; loop: phase margin {r.phase_margin_deg:.1f} deg at '
            f'{r.crossover_hz:.2f} Hz, gain margins x{r.gain_margin_low:.2f} .. '
            f'x{r.gain_margin_high:.2f}, bandwidth {r.bandwidth_hz:.2f} Hz')

    # -- parameters -----------------------------------------------------------------------
    def on_set(self, params: list) -> SetParametersResult:
        names = {f.name for f in GAINS}
        changes = {p.name: p.value for p in params if p.name in names}
        if not changes:
            names = {p.name for p in params}
            if names & {'law', 'input_timeout_s', 'min_phase_margin_deg', 'input_sync_s'}:
                return SetParametersResult(successful=False,
                                           reason='law and timeouts are read at start only')
            return SetParametersResult(successful=True)
        try:
            gains = replace(self.core.pi.gains, **{k: float(v) for k, v in changes.items()})
            rep = loop_analysis.check(gains, min_phase_margin_deg=self.params
                                      .min_phase_margin_deg)
            self.core.set_gains(gains)
        except ControlError as e:
            self.get_logger().warning(f'gain change refused: {e}')
            return SetParametersResult(successful=False, reason=str(e))
        self.report = rep
        self.get_logger().info(f'gains changed: {changes}; phase margin '
                               f'{rep.phase_margin_deg:.1f} deg')
        return SetParametersResult(successful=True)

    # -- inputs ---------------------------------------------------------------------------
    def _joint(self, msg: JointState, name: str) -> float | None:
        if name in msg.name and len(msg.position) == len(msg.name):
            return float(msg.position[msg.name.index(name)])
        self.bad_messages += 1
        return None

    def on_odom(self, msg: Odometry) -> None:
        self.core.on_odom(header_s(msg), float(msg.twist.twist.linear.x))
        self.sync.on_odom(header_ns(msg))
        self._try_release()

    def on_steering(self, msg: JointState) -> None:
        d = self._joint(msg, 'steering_joint')
        if d is not None:
            self.core.on_steering(header_s(msg), d)
            self.sync.steering_ns = max(self.sync.steering_ns, header_ns(msg))
        self._try_release()

    def on_forces(self, msg: GroundForces) -> None:
        self.core.on_ground_forces(header_s(msg), float(msg.acceleration.y),
                                   float(msg.acceleration.z))
        self.sync.forces_ns = max(self.sync.forces_ns, header_ns(msg))
        self._try_release()

    def on_pot(self, msg: JointState) -> None:
        theta = self._joint(msg, 'tilt_joint')
        if theta is None:
            return
        if self.params.input_sync_s <= 0:
            self._answer(msg, theta)
            return
        if self.pending is not None:            # its inputs never came: answer it now
            self.sync_counts['sync_superseded'] += 1
            self._answer(self.pending[0], self.pending[1])
        self.pending = (msg, theta, time.monotonic())
        self._try_release()

    def _try_release(self) -> None:
        if self.pending is None:
            return
        msg, theta, wall = self.pending
        if self.sync.missing(header_ns(msg)):
            if time.monotonic() - wall < self.params.input_sync_s:
                return
            self.sync_counts['sync_waits_expired'] += 1
        self.pending = None
        self._answer(msg, theta)

    def on_sync_timer(self) -> None:
        self._try_release()

    def _answer(self, msg: JointState, theta: float) -> None:
        cmd = self.core.on_potentiometer(header_s(msg), theta)
        if cmd is None:
            return
        out = TiltCommand()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'tilt_joint'
        out.theta_d_target = float(cmd.theta_d_target)
        out.theta_d_measured = float(cmd.theta_d_measured)
        out.torque = float(cmd.torque)
        out.law = cmd.law
        out.mode = int(cmd.mode)
        self.pub.publish(out)
        if cmd.mode != self.last_mode:
            self.last_mode = cmd.mode
            self.on_diagnostics()

    # -- diagnostics ----------------------------------------------------------------------
    def on_diagnostics(self) -> None:
        core = self.core
        st = DiagnosticStatus(name='ntv_control: tilt_controller_node', hardware_id='ipm')
        last = core.last
        stale = core.stale_inputs(last.t_s) if last is not None else ['tilt/potentiometer']
        if last is None:
            st.level, st.message = DiagnosticStatus.WARN, 'no potentiometer sample yet'
        elif core.mode == MODE_HOLD:
            st.level = DiagnosticStatus.WARN
            st.message = f'safe hold: stale input(s): {", ".join(stale)}; holding ' \
                         f'theta_d target {core.held_target:.3f} rad'
        else:
            st.level, st.message = DiagnosticStatus.OK, f'tracking ({core.config.law})'
        mode_name = {0: 'off', 1: 'tracking', 2: 'hold'}.get(core.mode, '?')
        values: dict[str, Any] = {'mode': mode_name, 'law': core.config.law,
                                  'stale_inputs': ','.join(stale),
                                  'bad_messages': self.bad_messages, **core.counts,
                                  'input_sync_s': self.params.input_sync_s, **self.sync_counts}
        if last is not None:
            values.update(theta_d_target_rad=f'{last.theta_d_target:.4f}',
                          theta_d_measured_rad=f'{last.theta_d_measured:.4f}',
                          torque_nm=f'{last.torque:.1f}', p2_m=f'{last.p2_m:.4f}',
                          p2_over_half_track=f'{last.p2_m / core.config.half_track_m:.3f}')
        r = self.report
        values.update(phase_margin_deg=f'{r.phase_margin_deg:.1f}',
                      gain_margin_range=f'{r.gain_margin_low:.3f}..{r.gain_margin_high:.3f}',
                      bandwidth_hz=f'{r.bandwidth_hz:.2f}')
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)


def main(args: list[str] | None = None) -> int:
    # bad or unstable gains (ControlError): one line and exit 2
    return spin_node('tilt_controller_node', TiltControllerNode, args,
                     config_errors=(ControlError,))


if __name__ == '__main__':
    sys.exit(main())
