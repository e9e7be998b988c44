"""``sim_node``: the simulator on the ROS graph (thin over :mod:`ntv_sim.live`).

Publishes the contract's IMU, potentiometer, steering, odometry and truth topics at the
sensor rate, stamped with sim time; real time by default, faster with
``real_time_factor``; it also drives ``/clock`` (``publish_clock``, on by default) so
nodes with ``use_sim_time`` follow the simulation. In ``tilt: controller`` mode the
torque comes from ``/ntv/tilt/command`` (:class:`ntv_sim.live.CommandInput`): a command
outside its envelope or with a bad stamp is rejected and counted; without a fresh one the
motor is commanded zero torque; both are reported on ``/diagnostics``.

A run that leaves what its model represents (rolled over, left the model's validity:
:mod:`ntv_sim.validity`) ends at that sample: ``/diagnostics`` turns ERROR with the
status, its time and reason, and with ``exit_at_end`` the node exits with status 3.
Every parameter is checked at start (one line, exit 2); the run's parameters are read-only
(``ros2 param set`` is refused with the reason), the health bounds of
:class:`ntv_bag.input_guard.InputParams` take effect at the next report.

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
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, TransformStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from ntv_bag.input_guard import ERROR, OK, WARN, InputHealth, InputParams
from ntv_bag.node_main import (
    declare_record,
    diagnostics,
    on_set_record,
    relative,
    spin_node,
)
from ntv_bag.params import check_ranges, param
from ntv_bag.stamps import seconds_ns
from ntv_msgs.msg import TiltCommand, VehicleTruth
from ntv_sim import scene
from ntv_sim.ipm_sim import RunInterrupted
from ntv_sim.live import CommandInput, LiveRun
from ntv_sim.run import DEFAULT_SPEED, MAX_DURATION_S, MAX_SPEED_MPS, MODELS, RunRequest
from ntv_sim.topics import stamp

TOPIC_TYPES = {'/ntv/imu/chassis': Imu, '/ntv/imu/body': Imu,
               '/ntv/tilt/potentiometer': JointState, '/ntv/steering': JointState,
               '/ntv/odom': Odometry, '/ntv/sim/truth': VehicleTruth}
SENSOR_TOPICS = ('/ntv/imu/chassis', '/ntv/imu/body', '/ntv/tilt/potentiometer')
COMMAND_TOPIC = '/ntv/tilt/command'
# free-running: samples stepped in one timer tick at most (0.05 s of sim time at 100 Hz)
MAX_LAG_STEPS = 5
MARKERS_TOPIC = '/ntv/markers'    # not a contract topic: the vehicle drawn, for a viewer
MARKER_PERIOD_S = 0.05            # sim time between two MarkerArrays and /tf (20 Hz: smooth)
EXIT_LEFT_MODEL = 3               # exit_at_end: the run rolled over or left the model


def marker_array(tree: dict[str, Any]) -> MarkerArray:
    """The MarkerArray of :func:`ntv_sim.scene.markers` (nested dicts) as a message."""
    out = []
    for m in tree['markers']:
        fields = dict(m)
        points = fields.pop('points', [])
        msg = fill(Marker(), fields)
        msg.points = [Point(**p) for p in points]
        out.append(msg)
    return MarkerArray(markers=out)


def tf_message(frames: list[scene.Transform], t_s: float) -> TFMessage:
    out = []
    for parent, child, xyz, xyzw in frames:
        m = TransformStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = stamp(t_s)['sec'], stamp(t_s)['nanosec']
        m.header.frame_id, m.child_frame_id = parent, child
        tr, ro = m.transform.translation, m.transform.rotation
        tr.x, tr.y, tr.z = xyz
        ro.x, ro.y, ro.z, ro.w = xyzw
        out.append(m)
    return TFMessage(transforms=out)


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
    """sim_node's parameters (read-only), validated on construction."""

    model: str = param('ipm', 'vehicle model: ipm, trike, flue')
    scenario: str = param('', "scenario (default: the model's first)")
    speed_mps: float = param(-1.0, f'forward speed, m/s, in [0, {MAX_SPEED_MPS:g}] '
                             '(-1: the model default)')
    tilt: str = param('driver', 'ipm tilt at J_r,d: none, driver, controller')
    duration_s: float = param(0.0, 'run length, s (0: the scenario default)', 0.0,
                              MAX_DURATION_S)
    seed: int = param(0, 'seed of the sensor errors', 0, 2 ** 31 - 1)
    noise: bool = param(True, 'sensor noise, bias and quantisation on')
    effects_file: str = param('', 'effects YAML (CONTRACT.md), or empty')
    sample_rate_hz: float = param(0.0, "sensor rate, Hz (0: the vehicle file's)", 0.0, 1000.0)
    real_time_factor: float = param(1.0, 'sim seconds per wall second', 0.01, 1000.0)
    # on by default: the stamps are sim time from 0, which means nothing on a graph
    # without a /clock (a node with use_sim_time true would otherwise never see time move)
    publish_clock: bool = param(True, 'publish /clock from sim time (the stamps are sim '
                                'time from 0 either way)')
    publish_truth: bool = param(True, 'publish /ntv/sim/truth')
    command_timeout_s: float = param(0.1, 'tilt command older than this is stale, s',
                                     0.001, 10.0)
    exit_at_end: bool = param(True, 'exit when the run ends (false: hold, publishing '
                              '/diagnostics only)')
    wait_for_subscribers: int = param(0, 'start the run once /ntv/imu/chassis (or the '
                                      'first sensor topic) has this many subscribers',
                                      0, 1000)
    lockstep: bool = param(False, 'tilt controller: wait for the command of sample k (same '
                           'stamp) before stepping to k+1')
    lockstep_timeout_s: float = param(2.0, 'lockstep: wall wait for a command before zero '
                                      'torque, s', 0.001, 60.0)
    lockstep_start_timeout_s: float = param(30.0, 'lockstep: wall wait for the controller '
                                            'at start, s', 0.001, 600.0)
    lockstep_settle_s: float = param(0.5, 'lockstep: wall wait after the controller is '
                                     'matched, s', 0.0, 60.0)
    vehicle_file: str = param('', "vehicle file (YAML; '': the paper's IPM tables)")

    def __post_init__(self) -> None:
        check_ranges(self, ValueError)
        if self.speed_mps != -1.0 and not 0.0 <= self.speed_mps <= MAX_SPEED_MPS:
            raise ValueError(f'speed_mps must be in [0, {MAX_SPEED_MPS:g}] m/s (or -1 for '
                             f'the model default), got {self.speed_mps}')
        self.request()                     # model, scenario, tilt, ...

    def request(self) -> RunRequest:
        if self.model not in MODELS:
            raise ValueError(f'unknown model {self.model!r}: expected one of '
                             f'{", ".join(MODELS)}')
        return RunRequest(model=self.model, scenario=self.scenario or MODELS[self.model][0],
                          speed_mps=(self.speed_mps if self.speed_mps >= 0
                                     else DEFAULT_SPEED[self.model]),
                          tilt=self.tilt, duration_s=self.duration_s or None, seed=self.seed,
                          noise=self.noise, effects_path=self.effects_file or None,
                          sample_rate_hz=self.sample_rate_hz or None,
                          vehicle_path=self.vehicle_file or None)


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__('sim_node')

        self.cfg = declare_record(self, SimNodeConfig)
        inputs = declare_record(self, InputParams)
        self.run = LiveRun(self.cfg.request(), truth=self.cfg.publish_truth, prepare=False)
        # The run is computed (seconds for a long one) on a thread that stops between
        # chunks when the node shuts down: the executor stays free for signals, the
        # parameter services and /diagnostics meanwhile.
        self._stop = threading.Event()
        self._prep_error: BaseException | None = None
        self._prep = threading.Thread(target=self._prepare, name='sim_run', daemon=True)
        self._prep.start()
        self.pubs = {}
        for topic, typ in TOPIC_TYPES.items():
            if topic == '/ntv/sim/truth' and not self.cfg.publish_truth:
                continue
            qos = qos_profile_sensor_data if topic in SENSOR_TOPICS else 10
            self.pubs[topic] = self.create_publisher(typ, relative(topic), qos)
        self.clock_pub = (self.create_publisher(ClockMsg, '/clock', 10)
                          if self.cfg.publish_clock else None)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.marker_pub = self.create_publisher(MarkerArray, relative(MARKERS_TOPIC), 10)
        # the frames the messages name (odom, base_link, the bodies, imu_*, road), for a
        # viewer; /tf_static as tf2's static broadcaster offers it (latched)
        self.tf_pub = self.create_publisher(TFMessage, '/tf', 100)
        self.tf_static_pub = self.create_publisher(TFMessage, '/tf_static', QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self._model: Any = None                   # the IPM model and its body outlines,
        self._outlines: list | None = None        # loaded at the first MarkerArray
        self.cmd_sub = self.create_subscription(TiltCommand, relative(COMMAND_TOPIC),
                                                self.on_command, 10)
        self.lockstep = self.cfg.lockstep and self.run.req.tilt == 'controller'
        self.commands = CommandInput(inputs, self.cfg.command_timeout_s, self.lockstep)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.health = InputHealth([COMMAND_TOPIC] if self.run.req.tilt == 'controller'
                                  else [], inputs, self._steady_s())
        # the health bounds change at run time (the rest is read-only: a run is fixed)
        on_set_record(self, lambda: self.health.params, self._set_inputs)
        self.zero_torque_steps = 0       # steps without a fresh command (controller mode)
        self.schedule_restarts = 0       # times the node fell behind real time (free-running)
        self._reported = (0, 0, 0)       # samples, zero-torque steps, lockstep timeouts
        self.lock = {'timeouts': 0, 'wait_wall_s': 0.0, 'max_wait_wall_s': 0.0}
        self.lock_started = not self.lockstep    # endpoints matched (lockstep only)
        self.lock_matched_wall: float | None = None
        self.wait_stamp_ns: int | None = None    # stamp of the sample whose command is due
        self.wait_wall = 0.0
        self.lock_torque: float | None = None
        self.published = 0
        self.published_by_topic: dict[str, int] = {}
        self.end_wall: float | None = None        # when the run ended
        self.failed = 0                           # exit status of a run that could not start
        self.wall_start = time.monotonic()
        period = 1.0 / (self.run.rate_hz * self.cfg.real_time_factor)
        self.next_deadline = time.monotonic()
        self.period = period
        # lockstep steps from on_command; the timer only keeps deadlines and timeouts
        tick = max(period / 4, 0.001) if self.lockstep else period / 4
        self.timer = self.create_timer(tick, self.on_tick, clock=self.steady)
        self.create_timer(1.0, self.on_diagnostics, clock=self.steady)

    def _prepare(self) -> None:
        try:
            self.run.prepare(self._stop.is_set)
        except RunInterrupted:
            pass
        except BaseException as exc:       # handed to the executor thread (_started)
            self._prep_error = exc

    def _started(self) -> bool:
        """The run is computed (log it once); a run that cannot be made (a bad effects
        file) ends the node with its one-line reason and exit 2; a bug keeps its
        traceback."""
        if self.run.ready:
            return True
        if self._prep.is_alive():
            return False
        if isinstance(self._prep_error, ValueError):
            print(f'sim_node: error: {self._prep_error}', file=sys.stderr, flush=True)
            self.failed = 2
            raise SystemExit(2)
        if self._prep_error is not None:
            raise self._prep_error
        r = self.run
        self.get_logger().info(
            f'{r.req.model} {r.req.scenario} at {r.req.speed_mps:g} m/s, tilt {r.req.tilt}, '
            f'{r.n_samples} samples at {r.rate_hz:g} Hz, x{self.cfg.real_time_factor:g} '
            f'real time')
        self.wall_start = self.next_deadline = time.monotonic()
        return r.ready

    def destroy_node(self) -> None:
        # The run stops at its next chunk; the simulator's tables of a long run (7 s for
        # 900 s) are built in one call that cannot stop: the daemon thread is then left
        # to die with the process, which it shares nothing with but the run.
        self._stop.set()
        self._prep.join(timeout=1.0)
        super().destroy_node()

    def _steady_s(self) -> float:
        return self.steady.now().nanoseconds * 1e-9

    def _set_inputs(self, new: InputParams) -> None:
        self.health.params = new

    def on_command(self, msg: TiltCommand) -> None:
        self.health.received(COMMAND_TOPIC, self._steady_s())
        accepted = self.commands.on_command(msg, self.get_clock().now().nanoseconds,
                                            time.monotonic(), self.wait_stamp_ns)
        if accepted and self.lockstep:
            self.lock_torque = self.commands.torque
            self.lockstep_tick()

    def _lockstep_ready(self, now: float) -> bool:
        """Endpoints matched (or the start timeout passed) and the settle time over."""
        if self.lock_started:
            return True
        if not self._started():
            return False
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
                self.published_by_topic[topic] = self.published_by_topic.get(topic, 0) + 1
        if self.clock_pub is not None and messages:
            self.clock_pub.publish(fill(ClockMsg(), {'clock': stamp(messages[0][1])}))
        every = max(1, round(MARKER_PERIOD_S * self.run.rate_hz))
        if messages and self.run.last_q is not None and (self.run.k - 1) % every == 0:
            model = self.run.req.load_vehicle().model if self._outlines is None else None
            if model is not None:
                self._model = model
                self._outlines = scene.body_points(model)
                self.tf_static_pub.publish(tf_message(scene.static_transforms(model),
                                                      messages[0][1]))
            t = messages[0][1]
            self.marker_pub.publish(marker_array(scene.markers(
                self._model, self.run.last_q, t, outlines=self._outlines)))
            self.tf_pub.publish(tf_message(scene.transforms(
                self._model, self.run.last_q, *self.run.last_pose), t))

    def _finish(self) -> None:
        if not self.run.done:
            return
        if self.end_wall is None:
            # the final status first, and half a second for it (and the last samples) to
            # reach the subscribers before the publishers go away
            self.on_diagnostics()
            self.end_wall = time.monotonic()
            st = self.run.status
            self.get_logger().info(
                f'run complete: {self.run.k} samples, {self.published} messages, '
                f'{"ok" if st.ok else st.line()}; '
                + ('exiting' if self.cfg.exit_at_end else 'holding (exit_at_end false)'))
        elif self.cfg.exit_at_end and time.monotonic() - self.end_wall >= 0.5:
            raise SystemExit(0)

    def exit_code(self) -> int:
        """The process's exit status at the end: 2 when the run could not be made, 3
        when it left its model."""
        if self.failed:
            return self.failed
        return 0 if self.run.status.ok else EXIT_LEFT_MODEL

    def on_tick(self) -> None:
        if self.lockstep:
            self.lockstep_tick()
            return
        if not self._started():
            return
        now = time.monotonic()
        if self.run.k == 0 and self.cfg.wait_for_subscribers > 0:
            # A recorder or a test that must see sample 0: start when it listens.
            first = next(p for t, p in self.pubs.items() if t in SENSOR_TOPICS)
            if first.get_subscription_count() < self.cfg.wait_for_subscribers:
                self.next_deadline = now + 0.5       # then half a second to match the rest
                return
        # Absolute deadlines: the rate holds on average however the timer jitters. A node
        # slower than real time (shared cores) does not catch up in one burst: that would
        # starve its other callbacks (commands, /diagnostics); it steps what a tick allows
        # and, more than MAX_LAG_STEPS behind, restarts the schedule (counted)
        steps = 0
        while now >= self.next_deadline and not self.run.done and steps < MAX_LAG_STEPS:
            steps += 1
            self.next_deadline += self.period
            torque = 0.0
            if self.run.req.tilt == 'controller':
                if self.commands.fresh(now, self.cfg.real_time_factor):
                    torque = self.commands.torque
                elif self.run.k > 0:
                    self.zero_torque_steps += 1
            self._publish(self.run.step(torque))
        if now - self.next_deadline > MAX_LAG_STEPS * self.period:
            self.next_deadline = now
            self.schedule_restarts += 1
        self._finish()

    def on_diagnostics(self) -> None:
        """Health at 1 Hz: ERROR once the run left its model; WARN for stale or rejected
        commands, steps without a fresh command or lockstep timeouts beyond the bound
        (controller mode); else OK."""
        run, cmd = self.run, self.commands
        rejected = sum(cmd.rejected.values())
        h = self.health.report(self._steady_s(), cmd.received, rejected)
        samples, zero, timeouts = self._reported
        self._reported = (run.k, self.zero_torque_steps, self.lock['timeouts'])
        steps = max(1, run.k - samples)
        share = (self.zero_torque_steps - zero) / steps
        level, message = OK, ('run complete' if run.done else 'running' if run.ready
                              else 'computing the run')
        if not run.status.ok:
            level, message = ERROR, run.status.line()
        elif not run.done and h.level != OK:
            level, message = h.level, f'{message}; {h.message}'
        elif not run.done and self.lock['timeouts'] > timeouts:
            level = WARN
            message += f', {self.lock["timeouts"] - timeouts} lockstep timeouts (zero torque)'
        elif not run.done and share > self.health.params.max_reject_fraction:
            level = WARN
            message += f', {share:.0%} of the last steps without a fresh command (zero torque)'
        values: dict[str, Any] = {
            'samples': run.k, 'messages_published': self.published,
            **{f'published_{t}': n for t, n in sorted(self.published_by_topic.items())},
            'max_constraint_violation': run.max_constraint_violation,
            **run.status.as_dict(), 'commands_received': cmd.received,
            'zero_torque_steps': self.zero_torque_steps,
            'schedule_restarts': self.schedule_restarts,
            **{f'rejected_{k}': v for k, v in sorted(cmd.rejected.items())}}
        if self.lockstep:
            n = max(1, run.k - 1)
            values.update(lockstep_timeouts=self.lock['timeouts'],
                          lockstep_foreign_stamps=cmd.rejected['foreign_stamp'],
                          lockstep_mean_wait_ms=f'{1e3 * self.lock["wait_wall_s"] / n:.3f}',
                          lockstep_max_wait_ms=f'{1e3 * self.lock["max_wait_wall_s"]:.3f}')
        self.diag_pub.publish(diagnostics(self, 'ntv_sim: sim_node', run.req.model, level,
                                          message, values))


def main(args: list[str] | None = None) -> int:
    return spin_node('sim_node', SimNode, args,
                     exit_code=lambda node: node.exit_code())   # type: ignore[attr-defined]


if __name__ == '__main__':
    sys.exit(main())
