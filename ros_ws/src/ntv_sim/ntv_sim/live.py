"""A run advanced one sensor sample at a time, for ``sim_node`` (plain Python: no ROS graph).

With the IPM in ``tilt: controller`` mode the model is stepped online, so a tilt
controller closes the loop through ``/ntv/tilt/command``; every other run is computed at
start exactly as ``ntv sim`` computes it (effects included) and streamed. The sensor
errors are drawn up front with the run's seed, so a live run publishes exactly the
messages that ``ntv sim`` writes into a bag for the same request.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
import math
from typing import Any

import numpy as np

from ntv_bag.input_guard import InputParams, StampGate, get_field, out_of_envelope, stamp_of
from ntv_sim import topics
from ntv_sim.run import (
    RunRequest,
    RunResult,
    ipm_simulator,
    load_effects,
    noise_covariance,
    simulate_run,
)
from ntv_sim.sensors import models as sensors
from ntv_sim.validity import RunStatus

Message = tuple[str, float, dict[str, Any]]


class LiveRun:
    """Produces the messages of one run, sample by sample."""

    def __init__(self, req: RunRequest, truth: bool = True, keep_history: bool = False,
                 prepare: bool = True) -> None:
        """``keep_history``: the simulator keeps every sample, for ``sim.motion()`` of the
        whole run at the end (a live node keeps none: its memory stays flat).
        ``prepare=False``: the caller calls :meth:`prepare` (sim_node: off its executor
        thread, so that it stays responsive to signals while a long run is computed)."""
        self.req = req
        self.truth = truth
        self.keep_history = keep_history
        v = req.load_vehicle()
        self.spec = v.sensors
        self.rate_hz = rate = req.rate_hz(v)
        self.k = 0
        self._odom_every = max(1, int(round(rate / float(self.spec['odom']['rate_hz']))))
        self.covariance = noise_covariance(rate, req.noise, self.spec)
        self.sim: Any = None
        self.result: RunResult | None = None
        self.errors: sensors.SensorErrors | None = None
        self.n_samples = 0
        self.ready = False
        self.last_q: np.ndarray | None = None   # roll-plane coordinates of the last sample
        self.last_pose = (0.0, 0.0, 0.0)
        if prepare:
            self.prepare()

    def prepare(self, should_stop: Callable[[], bool] | None = None) -> None:
        """Make the simulator, or compute the whole run (the long part: seconds for a
        long run), so that :meth:`step` can stream it. ``should_stop`` is asked between
        chunks of the computation (:class:`ntv_sim.ipm_sim.RunInterrupted`)."""
        req, rate = self.req, self.rate_hz
        if req.model == 'ipm' and req.tilt == 'controller':
            fx = load_effects(req)
            if fx.sensor:
                raise ValueError('sensor effects need the whole run: not available with '
                                 'tilt controller on the live graph')
            self.sim = ipm_simulator(req, fx)
            self.n_samples = self.sim.config.n_samples + 1
        else:
            self.result = simulate_run(req, should_stop)
            self.n_samples = self.result.motion.t.size
        # streamed runs carry their readings already; online runs draw the errors up front
        self.errors = (sensors.SensorErrors.draw(self.n_samples,
                                                 tuple(m.name for m in self.sim.model.imus),
                                                 rate, self.spec,
                                                 np.random.default_rng(req.seed))
                       if req.noise and self.sim is not None else None)
        self.ready = True

    @property
    def done(self) -> bool:
        """Every sample published, or the model stopped holding (:attr:`status`)."""
        if not self.ready:
            return False
        if self.sim is not None and not self.sim.status.ok:
            return self.k > self.sim.k
        return self.k >= self.n_samples

    @property
    def status(self) -> RunStatus:
        """How the run ends (``ok`` while it holds; see :mod:`ntv_sim.validity`)."""
        if self.sim is not None:
            return self.sim.status
        if self.result is None:
            return RunStatus()              # not computed yet
        return self.result.motion.status

    @property
    def max_constraint_violation(self) -> float:
        return float(self.sim.max_violation) if self.sim is not None else 0.0

    def step(self, torque_cmd: float = 0.0) -> list[Message]:
        """Messages of the next sample (the first call gives t = 0)."""
        if self.done or not self.ready:
            return []
        if self.sim is not None:
            if self.k > 0:
                self.sim.advance(torque_cmd)
                if self.done:                  # the step left the model: nothing to publish
                    return []
            sub = self.sim.motion(start=self.k)
            if not self.keep_history:
                self.sim.forget(self.k)        # published once: keep no history
            imus, tilt, steer = sensors.apply_errors(sub, self.errors, self.spec, start=self.k)
            streams = sensors.SensorStreams(
                t=sub.t, imus=imus, tilt=tilt, steering=steer, odom_t=sub.t,
                odom_position=sub.position, odom_yaw=sub.yaw, odom_speed=sub.speed,
                odom_yaw_rate=sub.imus[0].angular_velocity[:, 2])
            i = 0
        elif self.result is not None:
            sub, streams, i = self.result.motion, self.result.streams, self.k
        q = sub.extra.get('q')              # the IPM's (ntv_sim.scene draws it)
        self.last_q = None if q is None else np.asarray(q)[i]
        self.last_pose = (float(sub.position[i, 0]), float(sub.position[i, 1]),
                          float(sub.yaw[i]))      # odom: x, y (m), heading (rad)
        out = list(self._messages(sub, streams, i))
        self.k += 1
        return out

    def _messages(self, motion: Any, streams: sensors.SensorStreams, i: int) -> Iterator[Message]:
        yield from topics.imu_messages(streams, i, self.covariance)
        yield from topics.joint_messages(streams, i)
        if self.k % self._odom_every == 0:
            yield topics.odom_message(streams, i // self._odom_every if self.sim is None else 0)
        if self.truth:
            yield topics.truth_message(motion, i)



class CommandInput:
    """sim_node's /ntv/tilt/command without rclpy: the torque to apply, or why not.

    A command is rejected and counted when its torque is outside its envelope
    (:data:`ntv_bag.input_guard.ENVELOPES`) or its stamp is invalid or refused by the
    stream's :class:`~ntv_bag.input_guard.StampGate`; in ``lockstep`` the stamp must be
    the awaited one instead (else ``foreign_stamp``). An accepted command holds for
    ``timeout_s`` of wall time.
    """

    def __init__(self, params: InputParams, timeout_s: float, lockstep: bool = False) -> None:
        self.gate = StampGate(params.stamp_tolerance_s)
        self.timeout_s = timeout_s
        self.lockstep = lockstep
        self.rejected: Counter[str] = Counter()
        self.received = 0
        self.torque = 0.0
        self.wall_s = -math.inf

    def on_command(self, msg: Any, now_ns: int, wall_s: float,
                   awaited_ns: int | None = None) -> bool:
        """Take one TiltCommand (or a mapping of its fields) received at ``now_ns`` on
        the node's clock, ``wall_s`` on its steady clock; True if accepted.
        ``awaited_ns``: lockstep, the stamp of the command due (None: none is due)."""
        self.received += 1
        try:
            torque = float(get_field(msg, 'torque'))
        except (TypeError, ValueError, KeyError, AttributeError, OverflowError):
            torque = math.nan
        reason = out_of_envelope('/ntv/tilt/command', {'torque': torque})
        stamp = stamp_of(msg)
        if reason is None and stamp is None:
            reason = 'stamp_invalid'
        elif reason is None and self.lockstep:
            reason = None if stamp == awaited_ns else 'foreign_stamp'
        elif reason is None and stamp is not None:
            reason = self.gate.admit(stamp, now_ns).reason
        if reason is not None:
            self.rejected[reason] += 1
            return False
        self.torque = torque
        self.wall_s = wall_s
        return True

    def fresh(self, wall_s: float, real_time_factor: float) -> bool:
        """The last accepted command is recent enough to apply (its timeout stretched
        when the simulation runs slower than real time)."""
        return wall_s - self.wall_s <= self.timeout_s * max(1.0, 1.0 / real_time_factor)
