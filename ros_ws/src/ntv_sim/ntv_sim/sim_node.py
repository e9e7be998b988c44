"""``sim_node``: the simulator on the ROS graph (thin over :mod:`ntv_sim.live`).

Publishes the contract's IMU, potentiometer, steering, odometry and truth topics at the
sensor rate, stamped with sim time; real time by default, faster with
``real_time_factor``; with ``publish_clock`` it also drives ``/clock`` so nodes with
``use_sim_time`` follow the simulation. In ``tilt: controller`` mode the torque comes from
``/ntv/tilt/command``; a command that is non-finite, absurd or stale is rejected, counted
and reported on ``/diagnostics``, and the motor is then commanded zero torque.

``lockstep`` (tilt: controller only): after publishing sample k the node waits for the
/ntv/tilt/command stamped with sample k's stamp (the controller stamps each command with
the stamp of the inputs it used) and steps to k+1 with that torque, so the controller's
latency no longer enters the loop. It still never runs faster than ``real_time_factor``
allows. A wait longer than ``lockstep_timeout_s`` (wall) applies zero torque for that
step, counted and reported on /diagnostics. Before sample 0 it waits (at most
``lockstep_start_timeout_s``) until the potentiometer, steering and odometry topics have
a subscriber and /ntv/tilt/command a publisher, then ``lockstep_settle_s`` for the other
endpoints to match. Without ``lockstep`` nothing changes.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState

from ntv_bag.node_main import spin_node
from ntv_bag.stamps import seconds_ns, stamp_ns
from ntv_msgs.msg import TiltCommand, VehicleTruth
from ntv_sim.live import LiveRun
from ntv_sim.run import DEFAULT_SPEED, MODELS, RunRequest
from ntv_sim.topics import stamp

TOPIC_TYPES = {'/ntv/imu/chassis': Imu, '/ntv/imu/body': Imu,
               '/ntv/tilt/potentiometer': JointState, '/ntv/steering': JointState,
               '/ntv/odom': Odometry, '/ntv/sim/truth': VehicleTruth}
SENSOR_TOPICS = ('/ntv/imu/chassis', '/ntv/imu/body', '/ntv/tilt/potentiometer')
MAX_TORQUE_NM = 3000.0        # a command beyond 10x the motor's limit is not a command


def fill(msg: Any, fields: dict[str, Any]) -> Any:
    """Set an rclpy message's fields from a nested dict (the :mod:`ntv_sim.topics` trees)."""
    for name, value in fields.items():
        if isinstance(value, dict):
            fill(getattr(msg, name), value)
        elif isinstance(value, list):
            setattr(msg, name, [float(v) if isinstance(v, float) else v for v in value])
        else:
            setattr(msg, name, value)
    return msg


@dataclass(frozen=True)
class SimNodeConfig:
    model: str
    scenario: str
    speed_mps: float
    tilt: str
    duration_s: float
    seed: int
    noise: bool
    effects_file: str
    sample_rate_hz: float             # 0: the vehicle file's sensor rate
    real_time_factor: float
    publish_clock: bool
    publish_truth: bool
    command_timeout_s: float
    exit_at_end: bool
    wait_for_subscribers: int = 0
    lockstep: bool = False
    lockstep_timeout_s: float = 2.0
    lockstep_start_timeout_s: float = 30.0
    lockstep_settle_s: float = 0.5
    vehicle_file: str = ''             # '': the paper's IPM tables

    def __post_init__(self) -> None:
        for name in ('lockstep_timeout_s', 'lockstep_start_timeout_s'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be > 0, got {v}')
        if not (math.isfinite(self.lockstep_settle_s) and self.lockstep_settle_s >= 0):
            raise ValueError(f'lockstep_settle_s must be >= 0, got {self.lockstep_settle_s}')
        if not (self.real_time_factor > 0 and math.isfinite(self.real_time_factor)):
            raise ValueError(f'real_time_factor must be > 0, got {self.real_time_factor}')
        if not self.command_timeout_s > 0:
            raise ValueError(f'command_timeout_s must be > 0, got {self.command_timeout_s}')

    def request(self) -> RunRequest:
        return RunRequest(model=self.model, scenario=self.scenario or MODELS[self.model][0],
                          speed_mps=(self.speed_mps if self.speed_mps >= 0
                                     else DEFAULT_SPEED.get(self.model, 8.0)),
                          tilt=self.tilt, duration_s=self.duration_s or None, seed=self.seed,
                          noise=self.noise, effects_path=self.effects_file or None,
                          sample_rate_hz=self.sample_rate_hz or None,
                          vehicle_path=self.vehicle_file or None)


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__('sim_node')

        def param(name: str, default: Any, text: str, lo: float | None = None,
                  hi: float | None = None) -> Any:
            d = ParameterDescriptor(description=text)
            if lo is not None:
                d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
            return self.declare_parameter(name, default, d).value
        self.cfg = SimNodeConfig(
            model=param('model', 'ipm', 'vehicle model: ipm, trike, flue'),
            scenario=param('scenario', '', "scenario (default: the model's first)"),
            speed_mps=param('speed_mps', -1.0, 'forward speed, m/s (-1: the model default)'),
            tilt=param('tilt', 'driver', 'ipm tilt at J_r,d: none, driver, controller'),
            duration_s=param('duration_s', 0.0, 'run length, s (0: the scenario default)'),
            seed=param('seed', 0, 'seed of the sensor errors'),
            noise=param('noise', True, 'sensor noise, bias and quantisation on'),
            effects_file=param('effects_file', '', 'effects YAML (CONTRACT.md), or empty'),
            sample_rate_hz=param('sample_rate_hz', 0.0, "sensor rate, Hz (0: the vehicle "
                                 "file's)", 0.0, 1000.0),
            real_time_factor=param('real_time_factor', 1.0, 'sim seconds per wall second',
                                   0.01, 1000.0),
            publish_clock=param('publish_clock', False, 'publish /clock from sim time'),
            publish_truth=param('publish_truth', True, 'publish /ntv/sim/truth'),
            command_timeout_s=param('command_timeout_s', 0.1,
                                    'tilt command older than this is stale, s', 0.001, 10.0),
            exit_at_end=param('exit_at_end', False, 'shut down when the run ends'),
            wait_for_subscribers=param('wait_for_subscribers', 0,
                                       'start the run once /ntv/imu/chassis (or the first '
                                       'sensor topic) has this many subscribers'),
            lockstep=param('lockstep', False, 'tilt controller: wait for the command of '
                           'sample k (same stamp) before stepping to k+1'),
            lockstep_timeout_s=param('lockstep_timeout_s', 2.0, 'lockstep: wall wait for a '
                                     'command before zero torque, s', 0.001, 60.0),
            lockstep_start_timeout_s=param('lockstep_start_timeout_s', 30.0,
                                           'lockstep: wall wait for the controller at '
                                           'start, s', 0.001, 600.0),
            lockstep_settle_s=param('lockstep_settle_s', 0.5, 'lockstep: wall wait after '
                                    'the controller is matched, s', 0.0, 60.0),
            vehicle_file=param('vehicle_file', '', "vehicle file (YAML; '': the paper's "
                               "IPM tables)"))
        self.run = LiveRun(self.cfg.request(), truth=self.cfg.publish_truth)
        self.pubs = {}
        for topic, typ in TOPIC_TYPES.items():
            if topic == '/ntv/sim/truth' and not self.cfg.publish_truth:
                continue
            qos = qos_profile_sensor_data if topic in SENSOR_TOPICS else 10
            self.pubs[topic] = self.create_publisher(typ, topic, qos)
        self.clock_pub = (self.create_publisher(ClockMsg, '/clock', 10)
                          if self.cfg.publish_clock else None)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.cmd_sub = self.create_subscription(TiltCommand, '/ntv/tilt/command',
                                                self.on_command, 10)
        self.torque = 0.0
        self.command_wall = -math.inf
        self.rejected = {'non_finite': 0, 'absurd': 0, 'stale': 0}
        self.lockstep = self.cfg.lockstep and self.run.req.tilt == 'controller'
        self.lock = {'timeouts': 0, 'wait_wall_s': 0.0, 'max_wait_wall_s': 0.0,
                     'foreign_stamp': 0}
        self.lock_started = not self.lockstep    # endpoints matched (lockstep only)
        self.lock_matched_wall: float | None = None
        self.wait_stamp_ns: int | None = None    # stamp of the sample whose command is due
        self.wait_wall = 0.0
        self.lock_torque: float | None = None
        self.published = 0
        self.end_wall: float | None = None        # when the run ended (exit_at_end)
        self.wall_start = time.monotonic()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = 1.0 / (self.run.rate_hz * self.cfg.real_time_factor)
        self.next_deadline = time.monotonic()
        self.period = period
        # lockstep steps from on_command; the timer only keeps deadlines and timeouts
        tick = max(period / 4, 0.001) if self.lockstep else period / 4
        self.timer = self.create_timer(tick, self.on_tick, clock=steady)
        self.create_timer(1.0, self.on_diagnostics, clock=steady)
        self.get_logger().info(
            f'{self.run.req.model} {self.run.req.scenario} at {self.run.req.speed_mps:g} m/s, '
            f'tilt {self.run.req.tilt}, {self.run.n_samples} samples at '
            f'{self.run.rate_hz:g} Hz, x{self.cfg.real_time_factor:g} real time')

    def on_command(self, msg: TiltCommand) -> None:
        if not math.isfinite(msg.torque):
            self.rejected['non_finite'] += 1
            return
        if abs(msg.torque) > MAX_TORQUE_NM:
            self.rejected['absurd'] += 1
            return
        self.torque = float(msg.torque)
        self.command_wall = time.monotonic()
        if self.lockstep:
            ns = stamp_ns(msg.header.stamp)
            if self.wait_stamp_ns is not None and ns == self.wait_stamp_ns:
                self.lock_torque = float(msg.torque)
                self.lockstep_tick()
            else:
                self.lock['foreign_stamp'] += 1      # late (after a timeout) or not ours

    def _lockstep_ready(self, now: float) -> bool:
        """Endpoints matched (or the start timeout passed) and the settle time over."""
        if self.lock_started:
            return True
        if self.lock_matched_wall is None:
            subs_ok = all(self.pubs[t].get_subscription_count() > 0 for t in
                          ('/ntv/tilt/potentiometer', '/ntv/steering', '/ntv/odom'))
            if subs_ok and self.cmd_sub.get_publisher_count() > 0:
                self.lock_matched_wall = now
            elif now - self.wall_start > self.cfg.lockstep_start_timeout_s:
                self.get_logger().warning('lockstep: no controller matched; starting anyway')
                self.lock_matched_wall = now - self.cfg.lockstep_settle_s
            else:
                return False
        if now - self.lock_matched_wall < self.cfg.lockstep_settle_s:
            return False
        self.lock_started = True
        self.next_deadline = now
        return True

    def lockstep_tick(self) -> None:
        """Step while the due command is in (or its wait timed out) and the clock allows."""
        now = time.monotonic()
        if not self._lockstep_ready(now):
            return
        while not self.run.done:
            torque = 0.0
            if self.wait_stamp_ns is not None:
                waited = now - self.wait_wall
                if self.lock_torque is not None:
                    torque = self.lock_torque
                elif waited > self.cfg.lockstep_timeout_s:
                    self.lock['timeouts'] += 1
                    self.get_logger().warning(
                        f'lockstep: no command for stamp {self.wait_stamp_ns * 1e-9:.3f} s in '
                        f'{waited:.2f} s: zero torque for this step')
                else:
                    return
            if now < self.next_deadline:
                return                                 # not faster than real_time_factor
            if self.wait_stamp_ns is not None:
                w = now - self.wait_wall
                self.lock['wait_wall_s'] += w
                self.lock['max_wait_wall_s'] = max(self.lock['max_wait_wall_s'], w)
            # behind schedule (a slow controller): restart the schedule here, no burst
            self.next_deadline = max(self.next_deadline + self.period, now)
            messages = self.run.step(torque)
            self._publish(messages)
            self.lock_torque = None
            self.wait_stamp_ns = None
            if messages and not self.run.done:
                self.wait_stamp_ns = seconds_ns(messages[0][1])
                self.wait_wall = time.monotonic()
            now = time.monotonic()
        self._finish()

    def _publish(self, messages: list) -> None:
        for topic, _, fields in messages:
            pub = self.pubs.get(topic)
            if pub is not None:
                pub.publish(fill(TOPIC_TYPES[topic](), fields))
                self.published += 1
        if self.clock_pub is not None and messages:
            self.clock_pub.publish(fill(ClockMsg(), {'clock': stamp(messages[0][1])}))

    def _finish(self) -> None:
        if not (self.run.done and self.cfg.exit_at_end):
            return
        if self.end_wall is None:
            # the final status first, and half a second for it (and the last samples) to
            # reach the subscribers before the publishers go away
            self.on_diagnostics()
            self.end_wall = time.monotonic()
        elif time.monotonic() - self.end_wall >= 0.5:
            raise SystemExit(0)

    def on_tick(self) -> None:
        if self.lockstep:
            self.lockstep_tick()
            return
        now = time.monotonic()
        if self.run.k == 0 and self.cfg.wait_for_subscribers > 0:
            # A recorder or a test that must see sample 0: start when it listens.
            first = next(p for t, p in self.pubs.items() if t in SENSOR_TOPICS)
            if first.get_subscription_count() < self.cfg.wait_for_subscribers:
                self.next_deadline = now + 0.5       # then half a second to match the rest
                return
        # Absolute deadlines: the rate holds on average however the timer jitters.
        while now >= self.next_deadline and not self.run.done:
            self.next_deadline += self.period
            torque = 0.0
            if self.run.req.tilt == 'controller':
                fresh = (now - self.command_wall) <= self.cfg.command_timeout_s * max(
                    1.0, 1.0 / self.cfg.real_time_factor)
                if fresh:
                    torque = self.torque
                elif self.run.k > 0:
                    self.rejected['stale'] += 1
            self._publish(self.run.step(torque))
        self._finish()

    def on_diagnostics(self) -> None:
        st = DiagnosticStatus(name='ntv_sim: sim_node', hardware_id=self.run.req.model)
        problems = sum(self.rejected.values()) + self.lock['timeouts']
        st.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        st.message = ('run complete' if self.run.done else 'running') + (
            f', {sum(self.rejected.values())} tilt commands rejected'
            if sum(self.rejected.values()) else '') + (
            f', {self.lock["timeouts"]} lockstep timeouts (zero torque)'
            if self.lock['timeouts'] else '')
        values = {'samples': self.run.k, 'messages_published': self.published,
                  'max_constraint_violation': self.run.max_constraint_violation,
                  **{f'rejected_{k}': v for k, v in self.rejected.items()}}
        if self.lockstep:
            n = max(1, self.run.k - 1)
            values.update(lockstep_timeouts=self.lock['timeouts'],
                          lockstep_foreign_stamps=self.lock['foreign_stamp'],
                          lockstep_mean_wait_ms=f'{1e3 * self.lock["wait_wall_s"] / n:.3f}',
                          lockstep_max_wait_ms=f'{1e3 * self.lock["max_wait_wall_s"]:.3f}')
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)


def main(args: list[str] | None = None) -> int:
    return spin_node('sim_node', SimNode, args)


if __name__ == '__main__':
    sys.exit(main())
