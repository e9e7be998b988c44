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

from dataclasses import dataclass, replace
import math
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from ntv_msgs.msg import GroundForces, TiltCommand
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rcl_interfaces.msg import (FloatingPointRange, ParameterDescriptor,
                                SetParametersResult)
from sensor_msgs.msg import JointState

from ntv_control import loop_analysis
from ntv_control.errors import ControlError
from ntv_control.laws import LAWS, MODE_HOLD, ControllerConfig, TiltController
from ntv_control.pi import TiltGains

# name: (default, description, lo, hi)
GAIN_PARAMS: dict[str, tuple[float, str, float, float]] = {
    'kp_nm_per_rad': (TiltGains.kp_nm_per_rad, 'proportional gain on theta_d, N m/rad',
                      0.0, 1e6),
    'ki_nm_per_rad_s': (TiltGains.ki_nm_per_rad_s, 'integral gain, N m/(rad s)', 0.0, 1e6),
    'kd_nm_s_per_rad': (TiltGains.kd_nm_s_per_rad,
                        'rate feedback on the differentiated potentiometer, N m s/rad',
                        0.0, 1e6),
    'rate_filter_hz': (TiltGains.rate_filter_hz, 'low-pass of the theta_d rate, Hz', 0.5, 49.0),
    'max_torque_nm': (TiltGains.max_torque_nm, 'torque command limit, N m', 1.0, 3000.0),
    'max_rate_radps': (TiltGains.max_rate_radps, 'target rate limit, rad/s', 0.01, 20.0),
    'angle_limit_rad': (TiltGains.angle_limit_rad,
                        'target angle limit, rad (at most the tilt limiters)', 0.0, 1.0),
    'aw_time_s': (TiltGains.aw_time_s, 'anti-windup back-calculation time, s', 0.001, 10.0),
}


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


def _stamp_s(msg: Any) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


class InputSync:
    """Which inputs of stamp t are still due (plain Python; stamps in ns)."""

    GRID_TOL_NS = 1000

    def __init__(self, law: str) -> None:
        self.need_forces = law == 'zero_torque'
        self.steering_ns = -1
        self.forces_ns = -1
        self.odom_ns: list[int] = []           # the last two odometry stamps
        self.odom_period_ns: int | None = None

    def on_odom(self, ns: int) -> None:
        if self.odom_ns and ns > self.odom_ns[-1]:
            d = ns - self.odom_ns[-1]
            # the smallest spacing seen is the period (a gap only widens one)
            self.odom_period_ns = d if self.odom_period_ns is None else min(
                self.odom_period_ns, d)
        self.odom_ns = (self.odom_ns + [ns])[-2:]

    def odom_due(self, ns: int) -> bool:
        if not self.odom_ns:
            return True                        # the first ever: wait for it
        last = self.odom_ns[-1]
        if last >= ns:
            return False
        if self.odom_period_ns is None:
            return True                        # period not known yet: wait for the next
        r = (ns - last) % self.odom_period_ns
        return min(r, self.odom_period_ns - r) <= self.GRID_TOL_NS

    def missing(self, ns: int) -> list[str]:
        out = []
        if self.steering_ns < ns:
            out.append('steering')
        if self.need_forces and self.forces_ns < ns:
            out.append('ground_forces')
        if self.odom_due(ns):
            out.append('odom')
        return out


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
        gains = TiltGains(**{k: float(param(k, v[0], v[1], v[2], v[3]))
                             for k, v in GAIN_PARAMS.items()})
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
        changes = {p.name: p.value for p in params if p.name in GAIN_PARAMS}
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
        self.core.on_odom(_stamp_s(msg), float(msg.twist.twist.linear.x))
        self.sync.on_odom(_stamp_ns(msg))
        self._try_release()

    def on_steering(self, msg: JointState) -> None:
        d = self._joint(msg, 'steering_joint')
        if d is not None:
            self.core.on_steering(_stamp_s(msg), d)
            self.sync.steering_ns = max(self.sync.steering_ns, _stamp_ns(msg))
        self._try_release()

    def on_forces(self, msg: GroundForces) -> None:
        self.core.on_ground_forces(_stamp_s(msg), float(msg.acceleration.y),
                                   float(msg.acceleration.z))
        self.sync.forces_ns = max(self.sync.forces_ns, _stamp_ns(msg))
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
        if self.sync.missing(_stamp_ns(msg)):
            if time.monotonic() - wall < self.params.input_sync_s:
                return
            self.sync_counts['sync_waits_expired'] += 1
        self.pending = None
        self._answer(msg, theta)

    def on_sync_timer(self) -> None:
        self._try_release()

    def _answer(self, msg: JointState, theta: float) -> None:
        cmd = self.core.on_potentiometer(_stamp_s(msg), theta)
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
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = TiltControllerNode()
        rclpy.spin(node)
    except ControlError as e:        # bad or unstable gains: one line, non-zero exit
        print(f'tilt_controller_node: error: {e}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
