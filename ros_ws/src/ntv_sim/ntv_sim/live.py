"""A run advanced one sensor sample at a time, for ``sim_node`` (plain Python: no ROS graph).

With the IPM in ``tilt: controller`` mode the model is stepped online, so a tilt
controller closes the loop through ``/ntv/tilt/command``; every other run is computed at
start exactly as ``ntv sim`` computes it (effects included) and streamed. The sensor
errors are drawn up front with the run's seed, so a live run publishes exactly the
messages that ``ntv sim`` writes into a bag for the same request.
"""
from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from ntv_sim import topics
from ntv_sim.run import RunRequest, ipm_simulator, load_effects, noise_covariance, simulate_run
from ntv_sim.sensors import models as sensors

Message = tuple[str, float, dict[str, Any]]


class LiveRun:
    """Produces the messages of one run, sample by sample."""

    def __init__(self, req: RunRequest, truth: bool = True) -> None:
        self.req = req
        self.truth = truth
        v = req.load_vehicle()
        self.spec = v.sensors
        self.rate_hz = rate = req.rate_hz(v)
        self.k = 0
        self._odom_every = max(1, int(round(rate / float(self.spec['odom']['rate_hz']))))
        if req.model == 'ipm' and req.tilt == 'controller':
            fx = load_effects(req)
            if fx.sensor:
                raise ValueError('sensor effects need the whole run: not available with '
                                 'tilt controller on the live graph')
            self.sim: Any = ipm_simulator(req, fx)
            self.n_samples = self.sim.config.n_samples + 1
            self.result = None
        else:
            self.sim = None
            self.result = simulate_run(req)
            self.n_samples = self.result.motion.t.size
        # streamed runs carry their readings already; online runs draw the errors up front
        self.errors = (sensors.SensorErrors.draw(self.n_samples,
                                                 tuple(m.name for m in self.sim.model.imus),
                                                 rate, self.spec,
                                                 np.random.default_rng(req.seed))
                       if req.noise and self.sim is not None else None)
        self.covariance = noise_covariance(rate, req.noise, self.spec)

    @property
    def done(self) -> bool:
        return self.k >= self.n_samples

    @property
    def max_constraint_violation(self) -> float:
        return float(self.sim.max_violation) if self.sim is not None else 0.0

    def step(self, torque_cmd: float = 0.0) -> list[Message]:
        """Messages of the next sample (the first call gives t = 0)."""
        if self.done:
            return []
        if self.sim is not None:
            if self.k > 0:
                self.sim.advance(torque_cmd)
            sub = self.sim.motion(start=self.k)
            imus, tilt, steer = sensors.apply_errors(sub, self.errors, self.spec, start=self.k)
            streams = sensors.SensorStreams(
                t=sub.t, imus=imus, tilt=tilt, steering=steer, odom_t=sub.t,
                odom_position=sub.position, odom_yaw=sub.yaw, odom_speed=sub.speed,
                odom_yaw_rate=sub.imus[0].angular_velocity[:, 2])
            i = 0
        elif self.result is not None:
            sub, streams, i = self.result.motion, self.result.streams, self.k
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

