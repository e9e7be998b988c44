"""A run advanced one sensor sample at a time, for ``sim_node`` (plain Python, no rclpy).

The IPM model is stepped online (so a tilt controller can close the loop through
``/ntv/tilt/command``); the trike and Flue runs are computed at start and streamed. The
sensor errors are drawn up front with the run's seed, so a live run publishes exactly the
messages that ``ntv sim`` writes into a bag for the same request.
"""
from __future__ import annotations

from typing import Any, Iterator

import numpy as np

from ntv_sim import topics
from ntv_sim.run import RunRequest, simulate_run
from ntv_sim.sensors import models as sensors

Message = tuple[str, float, dict[str, Any]]


class LiveRun:
    """Produces the messages of one run, sample by sample."""

    def __init__(self, req: RunRequest, truth: bool = True) -> None:
        self.req = req
        self.truth = truth
        self.spec = sensors.load_spec()
        self.k = 0
        self._odom_every = max(1, int(round(req.sample_rate_hz / float(self.spec['odom_rate_hz']))))
        if req.model == 'ipm':
            from ntv_sim import effects_file, ipm_sim
            from ntv_sim.model import ipm
            model = ipm.load()
            duration = req.duration_s or float(model.data['course']['duration_s'])
            cfg = ipm_sim.RunConfig(req.speed_mps, req.tilt, duration_s=duration,
                                    sample_rate_hz=req.sample_rate_hz, mirror=req.mirror)
            plugins, road = (), None
            if req.effects_path:
                spec = effects_file.load(req.effects_path)
                plugins, road = spec.plugins, spec.road
            self.sim: Any = ipm_sim.IpmSimulator(model, cfg, plugins=plugins, road=road)
            self.n_samples = cfg.n_samples + 1
            self.result = None
        else:
            self.sim = None
            self.result = simulate_run(req)
            self.n_samples = self.result.motion.t.size
        n_imu = 2 if req.model == 'ipm' else 1
        self.errors = (sensors.SensorErrors.draw(self.n_samples, n_imu, req.sample_rate_hz,
                                                 self.spec, np.random.default_rng(req.seed))
                       if req.noise else None)
        self.covariance = {}
        if req.noise:
            from ntv_sim.run import _noise_covariance
            self.covariance = _noise_covariance(req.sample_rate_hz, True)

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
            motion = self.sim.motion(start=self.k)
            k_local = 0
        else:
            motion = self.result.motion
            k_local = self.k
        out = list(self._messages(motion, k_local))
        self.k += 1
        return out

    def _messages(self, motion: Any, i: int) -> Iterator[Message]:
        sub = _slice_motion(motion, i)
        imus, tilt, steer = sensors.apply_errors(sub, self.errors, self.spec, start=self.k)
        t = sub.t
        streams = sensors.SensorStreams(
            t=t, imus=imus, tilt=tilt, steering=steer, odom_t=t, odom_position=sub.position,
            odom_yaw=sub.yaw, odom_speed=sub.speed,
            odom_yaw_rate=sub.imus[0].angular_velocity[:, 2])
        yield from topics.imu_messages(streams, 0, self.covariance)
        yield from topics.joint_messages(streams, 0)
        if self.k % self._odom_every == 0:
            yield topics.odom_message(streams, 0)
        if self.truth:
            yield topics.truth_message(sub, 0)


def _slice_motion(m: Any, i: int) -> Any:
    """Sample i of a VehicleMotion as a one-sample VehicleMotion."""
    from dataclasses import replace
    from ntv_sim.model.motion import BodyMotion
    s = slice(i, i + 1)
    extra = {k: (v[s] if isinstance(v, np.ndarray) and v.shape[:1] == m.t.shape else v)
             for k, v in m.extra.items()}
    return replace(
        m, t=m.t[s], imus=tuple(BodyMotion(b.name, b.orientation_rpy[s], b.angular_velocity[s],
                                           b.acceleration[s]) for b in m.imus),
        tilt_angle=m.tilt_angle[s], tilt_rate=m.tilt_rate[s], steering=m.steering[s],
        speed=m.speed[s], position=m.position[s], yaw=m.yaw[s], body_roll=m.body_roll[s],
        body_roll_rate=m.body_roll_rate[s], tire_normal_force=m.tire_normal_force[s],
        tire_lateral_force=m.tire_lateral_force[s], tilt_torque=m.tilt_torque[s],
        lateral_acceleration=m.lateral_acceleration[s], extra=extra)
