"""One offline run of any seed vehicle: model + scenario + sensors, as ``ntv sim`` does it.

Plain Python: ``ntv sim`` (bags), ``sim_node`` (topics), the estimator and the gap
diagnosis all get their runs through :func:`simulate_run`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time

import numpy as np

from ntv_sim import effects_file
from ntv_sim.model.motion import VehicleMotion
from ntv_sim.sensors import models as sensors

MODELS = {'ipm': ('slalom',), 'trike': ('elk', 'turn'),
          'flue': ('accelerate', 'steer', 'accelerate_steer')}
DEFAULT_SPEED = {'ipm': 8.0, 'trike': 60 / 3.6, 'flue': 15.0}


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
    sample_rate_hz: float = 100.0

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f'unknown model {self.model!r}: expected one of {", ".join(MODELS)}')
        if self.scenario not in MODELS[self.model]:
            raise ValueError(f'unknown scenario {self.scenario!r} for model {self.model}: '
                             f'expected one of {", ".join(MODELS[self.model])}')
        if not (np.isfinite(self.speed_mps) and self.speed_mps >= 0):
            raise ValueError(f'speed must be >= 0 m/s, got {self.speed_mps}')
        if self.duration_s is not None and not (np.isfinite(self.duration_s)
                                                and self.duration_s > 0):
            raise ValueError(f'duration must be > 0 s, got {self.duration_s}')
        if self.model != 'ipm' and self.effects_path is not None:
            raise ValueError('--effects applies to the ipm roll-plane model only')


@dataclass(frozen=True)
class RunResult:
    request: RunRequest
    motion: VehicleMotion
    streams: sensors.SensorStreams
    wall_s: float
    covariance: dict[str, float] = field(default_factory=dict)


def _noise_covariance(rate_hz: float, noise: bool) -> dict[str, float]:
    if not noise:
        return {}
    s = sensors.load_spec()['imu']
    return {'accel': float(s['accel_noise_density_mps2_rthz']) ** 2 * rate_hz / 2,
            'gyro': float(s['gyro_noise_density_radps_rthz']) ** 2 * rate_hz / 2,
            'orientation': float(s['orientation_accuracy_rad']) ** 2}


def simulate_run(req: RunRequest, ipm_data: str | None = None) -> RunResult:
    """Simulate, then measure with the sensor models (seeded by ``req.seed``)."""
    t0 = time.perf_counter()
    spec = _load_effects(req.effects_path) if req.effects_path is not None else None
    if req.model == 'ipm':
        motion = _simulate_ipm(req, ipm_data, spec)
    elif req.model == 'trike':
        from ntv_sim.model import trike
        motion = trike.simulate(trike.load_params(), req.scenario, req.speed_mps,
                                duration_s=req.duration_s, sample_rate_hz=req.sample_rate_hz,
                                mirror=req.mirror)
    else:
        from ntv_sim.model import flue
        motion = flue.simulate(flue.load_params(), req.scenario, req.speed_mps,
                               duration_s=req.duration_s, sample_rate_hz=req.sample_rate_hz,
                               mirror=req.mirror)
    streams = sensors.measure(motion, rng=np.random.default_rng(req.seed), noise=req.noise)
    if spec is not None:
        from ntv_sim import effects
        _, sensor_effects = effects.split(list(spec.effects))
        streams = effects.apply_sensor_effects(streams, sensor_effects)
    return RunResult(req, motion, streams, time.perf_counter() - t0,
                     _noise_covariance(req.sample_rate_hz, req.noise))


def _load_effects(path: str) -> effects_file.EffectsSpec:
    from ntv_sim.effects import EFFECT_NAMES
    return effects_file.load(path, library=EFFECT_NAMES)


def _simulate_ipm(req: RunRequest, ipm_data: str | None,
                  spec: effects_file.EffectsSpec | None) -> VehicleMotion:
    from ntv_sim import ipm_sim
    from ntv_sim.model import ipm
    model = ipm.load(ipm_data)
    duration = req.duration_s or float(model.data['course']['duration_s'])
    cfg = ipm_sim.RunConfig(req.speed_mps, req.tilt, duration_s=duration,
                            sample_rate_hz=req.sample_rate_hz, mirror=req.mirror)
    plugins: tuple = ()
    road = None
    dynamics: list = []
    if spec is not None:
        from ntv_sim import effects
        plugins, road = spec.plugins, spec.road
        dynamics, _ = effects.split(list(spec.effects))
    if req.tilt == 'controller':
        raise ValueError('tilt controller: the controller closes the loop sample by sample '
                         '(ntv_control.offline.closed_loop_messages, or sim_node)')
    return ipm_sim.IpmSimulator(model, cfg, plugins=plugins, road=road,
                                dynamics=dynamics).run()
