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

Inputs are checked by :class:`.input_sync.ControllerInputs` (stamps against the node's
clock, joints) and the core (physical envelopes): a bad message is rejected and counted,
never raised. Health (/diagnostics, the levels of :mod:`ntv_bag.input_guard`) comes from
the node's steady clock: an input silent for ``stale_warn_s`` is WARN, for
``stale_error_s`` ERROR, each named. The safe hold itself follows the stamps (a law
input whose stamp trails the potentiometer's by ``input_timeout_s``), not this clock: a
loop slower than real time (lockstep under load) must give the commands the offline loop
gives. The safe hold is WARN at least. Every parameter is checked at start (one line,
exit 2) and on ``ros2 param set`` (refused with the reason): the gains also against the
loop analysis.
"""
from __future__ import annotations

from dataclasses import dataclass
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from ntv_bag.input_guard import WARN, InputHealth, InputParams
from ntv_bag.node_main import (
    declare_record,
    diagnostics,
    on_set_record,
    relative,
    spin_node,
)
from ntv_bag.params import check_ranges, param
from ntv_bag.stamps import ns_fields
from ntv_control import loop_analysis
from ntv_control.errors import ControlError
from ntv_control.input_sync import TOPICS, ControllerInputs, InputSync
from ntv_control.laws import LAWS, MODE_HOLD, ControllerConfig, TiltController
from ntv_control.pi import TiltGains
from ntv_msgs.msg import GroundForces, TiltCommand


@dataclass(frozen=True)
class NodeParams:
    """The controller's parameters read at start (the gains: :class:`~.pi.TiltGains`)."""

    law: str = param('steering', 'desired-tilt law: steering (seed 001 eq. 7), zero_torque '
                     '(seed 000 Figs. 23-24), off')
    input_timeout_s: float = param(0.5, 'law input older than this (by stamps) -> safe '
                                   'hold, s', 0.01, 10.0)
    min_phase_margin_deg: float = param(20.0, 'refuse gains below this phase margin, deg',
                                        0.0, 90.0)
    input_sync_s: float = param(0.0, 'wall wait for the other inputs of a potentiometer '
                                'stamp, s (0: answer at once)', 0.0, 10.0)

    def __post_init__(self) -> None:
        check_ranges(self, ControlError)
        if self.law not in LAWS:
            raise ControlError(f'law must be one of {", ".join(LAWS)}, got {self.law!r}')


class TiltControllerNode(Node):
    def __init__(self) -> None:
        super().__init__('tilt_controller_node')
        self.params = p = declare_record(self, NodeParams)
        gains = declare_record(self, TiltGains)
        inputs = declare_record(self, InputParams)
        self.report = loop_analysis.check(gains, min_phase_margin_deg=p.min_phase_margin_deg)
        from ntv_control.offline import default_config
        cfg: ControllerConfig = default_config(p.law, input_timeout_s=p.input_timeout_s)
        self.core = TiltController(cfg, gains)
        self.sync = InputSync(p.law)
        self.inputs = ControllerInputs(self.core, self.sync, inputs)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        needed = ('potentiometer',) + self.core.law_input_names()
        self.health = InputHealth([TOPICS[n] for n in needed], inputs, self._steady_s())
        self.pub = self.create_publisher(TiltCommand, relative('/ntv/tilt/command'), 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointState, relative('/ntv/tilt/potentiometer'), self.on_pot,
                                 qos_profile_sensor_data)
        self.create_subscription(JointState, relative('/ntv/steering'), self.on_steering,
                                 qos_profile_sensor_data)
        self.create_subscription(Odometry, relative('/ntv/odom'), self.on_odom,
                                 qos_profile_sensor_data)
        self.create_subscription(GroundForces, relative('/ntv/ground_forces'), self.on_forces,
                                 qos_profile_sensor_data)
        self.last_mode = -1
        self._jumps = 0                        # time jumps back, each a state reset
        self._jump_note = ''                   # the last one, on the next report
        self.pending: tuple[int, float, float] | None = None   # stamp ns, theta, wall
        self.sync_counts = {'sync_waits_expired': 0, 'sync_superseded': 0}
        if p.input_sync_s > 0:
            self.create_timer(min(0.005, p.input_sync_s / 4), self.on_sync_timer,
                              clock=self.steady)
        on_set_record(self, lambda: self.core.pi.gains, self.set_gains)
        on_set_record(self, lambda: self.health.params, self.set_inputs)
        self.create_timer(1.0, self.on_diagnostics, clock=self.steady)
        r = self.report
        self.get_logger().info(
            f'law {p.law}; loop: phase margin {r.phase_margin_deg:.1f} deg at '
            f'{r.crossover_hz:.2f} Hz, gain margins x{r.gain_margin_low:.2f} .. '
            f'x{r.gain_margin_high:.2f}, bandwidth {r.bandwidth_hz:.2f} Hz')

    def _steady_s(self) -> float:
        return self.steady.now().nanoseconds * 1e-9

    def _now_ns(self, name: str) -> int:
        self._log_jumps()
        self.health.received(TOPICS[name], self._steady_s())
        return self.get_clock().now().nanoseconds

    def _log_jumps(self) -> None:
        """Log a time jump back of the inputs (each a state reset) and keep it for the
        next report."""
        while self.inputs.time_jumps:
            self._jump_note = self.inputs.time_jumps.pop(0)
            self._jumps += 1
            self.get_logger().warning(self._jump_note)

    # -- parameters -----------------------------------------------------------------------
    def set_gains(self, gains: TiltGains) -> None:
        """A gain change: refused (ControlError) unless the loop stays stable with margin."""
        rep = loop_analysis.check(gains, min_phase_margin_deg=self.params.min_phase_margin_deg)
        self.core.set_gains(gains)
        self.report = rep
        self.get_logger().info(f'gains changed: {gains}; phase margin '
                               f'{rep.phase_margin_deg:.1f} deg')

    def set_inputs(self, new: InputParams) -> None:
        self.health.params = new

    # -- inputs ---------------------------------------------------------------------------
    def on_odom(self, msg: Odometry) -> None:
        self.inputs.on_odom(msg, self._now_ns('odom'))
        self._try_release()

    def on_steering(self, msg: JointState) -> None:
        self.inputs.on_steering(msg, self._now_ns('steering'))
        self._try_release()

    def on_forces(self, msg: GroundForces) -> None:
        self.inputs.on_forces(msg, self._now_ns('ground_forces'))
        self._try_release()

    def on_pot(self, msg: JointState) -> None:
        sample = self.inputs.potentiometer(msg, self._now_ns('potentiometer'))
        if sample is None:
            return
        if self.params.input_sync_s <= 0:
            self._answer(*sample)
            return
        if self.pending is not None:            # its inputs never came: answer it now
            self.sync_counts['sync_superseded'] += 1
            self._answer(*self.pending[:2])
        self.pending = (*sample, time.monotonic())
        self._try_release()

    def _try_release(self) -> None:
        if self.pending is None:
            return
        stamp, theta, wall = self.pending
        if self.sync.missing(stamp):
            if time.monotonic() - wall < self.params.input_sync_s:
                return
            self.sync_counts['sync_waits_expired'] += 1
        self.pending = None
        self._answer(stamp, theta)

    def on_sync_timer(self) -> None:
        self._try_release()

    def _answer(self, stamp_ns: int, theta: float) -> None:
        cmd = self.inputs.answer(stamp_ns, theta)
        if cmd is None:
            return
        out = TiltCommand()
        stamp = ns_fields(stamp_ns)
        out.header.stamp.sec, out.header.stamp.nanosec = stamp['sec'], stamp['nanosec']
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
        rejected = self.inputs.rejected_total()
        h = self.health.report(self._steady_s(), self.inputs.received, rejected)
        last = core.last
        level, message = h.level, h.message
        if last is not None and core.mode == MODE_HOLD:
            stale = core.stale_inputs(last.t_s)
            level = max(level, WARN)
            message = (f'safe hold: stale input(s): {", ".join(stale) or "silent"}; holding '
                       f'theta_d target {core.held_target:.3f} rad; {h.message}')
        elif level == 0:
            message = f'tracking ({core.config.law})'
        self._log_jumps()
        if self._jump_note:
            level, message = max(level, WARN), f'{self._jump_note}; {message}'
            self._jump_note = ''
        mode_name = {0: 'off', 1: 'tracking', 2: 'hold'}.get(core.mode, '?')
        values: dict[str, Any] = {
            'mode': mode_name, 'law': core.config.law, 'stale_inputs': ','.join(h.stale),
            'received': self.inputs.received, 'rejected_total': rejected,
            'restarts': self.inputs.restarts, 'time_jumps': self._jumps, **core.counts,
            **{f'rejected_{k}': v for k, v in sorted((self.inputs.rejected
                                                       + core.rejected).items())},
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
        self.diag_pub.publish(diagnostics(self, 'ntv_control: tilt_controller_node', 'ipm',
                                          level, message, values))


def main(args: list[str] | None = None) -> int:
    # bad or unstable gains, bad parameters: one line and exit 2
    return spin_node('tilt_controller_node', TiltControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())
