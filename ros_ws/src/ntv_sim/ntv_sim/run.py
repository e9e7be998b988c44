"""One offline run of any seed vehicle: model + scenario + sensors, as ``ntv sim`` does it.

Plain Python: ``ntv sim`` (bags), ``sim_node`` (topics), the estimator and the gap
diagnosis all get their runs through :func:`simulate_run`; a run stepped sample by sample
(the IPM with its tilt controller in the loop) gets its simulator from
:func:`ipm_simulator`. Either reads and splits the effects file once (:func:`load_effects`).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import time

import numpy as np

from ntv_bag.input_guard import ENVELOPES
from ntv_sim import effects_file, ipm_sim, vehicle
from ntv_sim.effects import EFFECT_NAMES, Effect, apply_sensor_effects, split
from ntv_sim.model.motion import VehicleMotion
from ntv_sim.sensors import models as sensors
from ntv_sim.validity import RunStatus, first_departure

MODELS = {'ipm': ('slalom',), 'trike': ('elk', 'turn'),
          'flue': ('accelerate', 'steer', 'accelerate_steer')}
DEFAULT_SPEED = {'ipm': 8.0, 'trike': 60 / 3.6, 'flue': 15.0}
# The odometry's physical envelope: no narrow tilting vehicle runs faster.
MAX_SPEED_MPS = ENVELOPES['/ntv/odom']['speed'].hi
# Assumed: 30 min of sim time; the input tables of a run at 1 ms steps then take about
# 0.3 GB (the longest run anything here needs is the 10-min soak).
MAX_DURATION_S = 1800.0


@dataclass(frozen=True)
class RunRequest:
    model: str = 'ipm'
    scenario: str = 'slalom'
    speed_mps: float = 8.0
    tilt: str = 'driver'
    duration_s: float | None = None
    seed: int = 0
    noise: bool = True
    effects_path: str | None = None
    mirror: bool = False
    sample_rate_hz: float | None = None    # None: the vehicle file's sensor rate
    vehicle_path: str | None = None        # None: the paper's IPM tables

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f'unknown model {self.model!r}: expected one of {", ".join(MODELS)}')
        if self.scenario not in MODELS[self.model]:
            raise ValueError(f'unknown scenario {self.scenario!r} for model {self.model}: '
                             f'expected one of {", ".join(MODELS[self.model])}')
        if not (np.isfinite(self.speed_mps) and 0 <= self.speed_mps <= MAX_SPEED_MPS):
            raise ValueError(f'speed must be in [0, {MAX_SPEED_MPS:g}] m/s, got '
                             f'{self.speed_mps}')
        if self.duration_s is not None and not (np.isfinite(self.duration_s)
                                                and 0 < self.duration_s <= MAX_DURATION_S):
            raise ValueError(f'duration must be in (0, {MAX_DURATION_S:g}] s, got '
                             f'{self.duration_s}')
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f'seed must be a whole number >= 0, got {self.seed!r}')
        if self.sample_rate_hz is not None and not (np.isfinite(self.sample_rate_hz)
                                                    and 1 <= self.sample_rate_hz <= 1000):
            raise ValueError(f'sample rate must be in [1, 1000] Hz, got {self.sample_rate_hz}')
        if self.model != 'ipm' and self.effects_path is not None:
            raise ValueError('--effects applies to the ipm roll-plane model only')
        if self.model != 'ipm' and self.vehicle_path is not None:
            raise ValueError('--vehicle applies to the ipm vehicle only')

    def load_vehicle(self) -> vehicle.Vehicle:
        """The vehicle file of the request, read and checked."""
        return vehicle.load(self.vehicle_path)

    def rate_hz(self, v: vehicle.Vehicle) -> float:
        """The sample rate: the request's, else the vehicle's, whose IMUs, potentiometer
        and steering the simulator samples on one clock."""
        if self.sample_rate_hz is not None:
            return self.sample_rate_hz
        rates = {k: float(v.sensors[k]['rate_hz']) for k in ('imu', 'potentiometer',
                                                              'steering')}
        if len(set(rates.values())) > 1:
            raise ValueError(f'{v.source}: the simulator samples the IMUs, potentiometer and '
                             f'steering on one clock; sensors rates differ: '
                             + ', '.join(f'{k} {r:g} Hz' for k, r in rates.items()))
        return rates['imu']


@dataclass(frozen=True)
class RunResult:
    request: RunRequest
    motion: VehicleMotion
    streams: sensors.SensorStreams
    wall_s: float
    covariance: dict[str, float] = field(default_factory=dict)


def noise_covariance(rate_hz: float, noise: bool, spec: dict | None = None
                     ) -> dict[str, float]:
    """Diagonal covariances of the IMU readings at ``rate_hz`` (REP 145; empty without
    noise): white noise of the data sheet's densities, the orientation's accuracy;
    ``spec``: a vehicle file's ``sensors`` (default the paper's)."""
    if not noise:
        return {}
    s = (spec or vehicle.load().sensors)['imu']
    return {'accel': float(s['accel_noise_density_mps2_rthz']) ** 2 * rate_hz / 2,
            'gyro': float(s['gyro_noise_density_radps_rthz']) ** 2 * rate_hz / 2,
            'orientation': float(s['orientation_accuracy_rad']) ** 2}


@dataclass(frozen=True)
class RequestEffects:
    """A request's effects file, read and validated once."""

    spec: effects_file.EffectsSpec | None = None
    dynamics: list[tuple[Effect, dict]] = field(default_factory=list)
    sensor: list[tuple[Effect, dict]] = field(default_factory=list)


def load_effects(req: RunRequest) -> RequestEffects:
    """The effects of ``req`` (none without an effects file), split by kind."""
    if req.effects_path is None:
        return RequestEffects()
    spec = effects_file.load(req.effects_path, library=EFFECT_NAMES)
    dynamics, sensor = split(list(spec.effects))
    return RequestEffects(spec, dynamics, sensor)


def ipm_simulator(req: RunRequest, fx: RequestEffects) -> ipm_sim.IpmSimulator:
    """The IPM simulator of a request: its vehicle file, the course's duration unless the
    request sets one, its sample rate (any: the integration step is the one nearest
    ``ipm_sim.DT_S`` that divides the sample period, ``ipm_sim.RunConfig``), the effects
    file's dynamics effects, force plugins and road profile."""
    v = req.load_vehicle()
    model = v.model
    duration = req.duration_s or float(model.data['course']['duration_s'])
    rate = req.rate_hz(v)
    cfg = ipm_sim.RunConfig(req.speed_mps, req.tilt, duration_s=duration,
                            sample_rate_hz=rate, mirror=req.mirror)
    spec = fx.spec
    return ipm_sim.make_simulator(model, cfg, plugins=spec.plugins if spec else (),
                                  road=spec.road if spec else None, dynamics=fx.dynamics)


def simulate_run(req: RunRequest, should_stop: Callable[[], bool] | None = None
                 ) -> RunResult:
    """Simulate, then measure with the sensor models of the request's vehicle file
    (seeded by ``req.seed``). ``should_stop``: asked between the IPM's chunks
    (:meth:`ntv_sim.ipm_sim.IpmSimulator.run`)."""
    t0 = time.perf_counter()
    fx = load_effects(req)
    v = req.load_vehicle()
    rate = req.rate_hz(v)
    if req.model == 'ipm':
        if req.tilt == 'controller':
            raise ValueError('tilt controller: the controller closes the loop sample by '
                             'sample (ntv_control.offline.closed_loop_messages, or sim_node)')
        motion = ipm_simulator(req, fx).run(should_stop)
    elif req.model == 'trike':
        from ntv_sim.model import trike
        motion = trike.simulate(trike.load_params(), req.scenario, req.speed_mps,
                                duration_s=req.duration_s, sample_rate_hz=rate,
                                mirror=req.mirror)
    else:
        from ntv_sim.model import flue
        motion = flue.simulate(flue.load_params(), req.scenario, req.speed_mps,
                               duration_s=req.duration_s, sample_rate_hz=rate,
                               mirror=req.mirror)
    return _measured(req, fx, v, _ended(motion), t0)


def _measured(req: RunRequest, fx: RequestEffects, v: vehicle.Vehicle, motion: VehicleMotion,
              t0: float) -> RunResult:
    """A run's result from its motion: the sensor models (seeded by ``req.seed``)."""
    rate = req.rate_hz(v)
    streams = sensors.measure(motion, v.sensors, rng=np.random.default_rng(req.seed),
                              noise=req.noise)
    streams = apply_sensor_effects(streams, fx.sensor)
    return RunResult(req, motion, streams, time.perf_counter() - t0,
                     noise_covariance(rate, req.noise, v.sensors))


def batchable(model: str, tilt: str) -> bool:
    """Whether :func:`simulate_runs` may run a request of this model and tilt with others
    (an IPM run whose tilt is not the closed loop); force plugins are found when its
    simulator is made."""
    return model == 'ipm' and tilt != 'controller'


def simulate_runs(reqs: Sequence[RunRequest], threads: int = 0) -> list[RunResult]:
    """:func:`simulate_run` of each request, the same results: the IPM runs without force
    plugins through :func:`ntv_sim.ipm_sim.run_batch` (the variants of one topology in the
    batched kernel; ``threads`` as there), any other by itself. ``wall_s`` of a batched run
    is the batch's wall time (set-up and kernel) shared equally, plus its own measuring."""
    t0 = time.perf_counter()
    out: list[RunResult | None] = [None] * len(reqs)
    together: list[tuple[int, RequestEffects, vehicle.Vehicle, ipm_sim.IpmSimulator]] = []
    alone = []
    for i, req in enumerate(reqs):
        if batchable(req.model, req.tilt):
            fx = load_effects(req)
            sim = ipm_simulator(req, fx)
            if not sim.plugins:
                together.append((i, fx, req.load_vehicle(), sim))
                continue
        alone.append(i)
    if together:
        motions = ipm_sim.run_batch([sim for _, _, _, sim in together], threads)
        share = (time.perf_counter() - t0) / len(together)
        for (i, fx, v, _), motion in zip(together, motions):
            out[i] = _measured(reqs[i], fx, v, motion, time.perf_counter() - share)
    for i in alone:
        out[i] = simulate_run(reqs[i])
    return [r for r in out if r is not None]


def _ended(motion: VehicleMotion) -> VehicleMotion:
    """The trike's and the Flue's run ended where the model stops holding: the trike
    fallen (state T4), a state that is no longer finite (the IPM ends its own runs)."""
    if motion.model == 'ipm':
        return motion
    rate = 1.0 / float(motion.t[1] - motion.t[0]) if motion.t.size > 1 else 1.0
    found = first_departure(motion.t, motion.body_roll[:, 0], motion.tire_normal_force,
                            np.inf, motion.body_names[0])
    transitions = motion.extra.get('transitions', [])
    fall = next((tr['t'] for tr in transitions if tr['to'] == 'T4'), None)   # type: ignore
    if fall is not None and (found is None or motion.t[found[0]] > fall):
        i = min(int(np.ceil(float(fall) * rate - 1e-9)), motion.t.size - 1)
        found = (i, RunStatus('rolled_over', float(motion.t[i]),
                              'the trike fell (state T4: the body reached its fall angle)'))
    return motion if found is None else motion.until(found[0] + 1, found[1])
