r"""The nominal model replayed against a measured run (the observation model of the gap).

A measured run (a "real" bag: two IMUs, potentiometer, steering, odometry) is replayed
through the roll-plane model the way seed 000 section VI drives its model with what the
vehicle measured: theta_d from the potentiometer (smoothed by a zero-phase low-pass well
above the driver's tilt bandwidth, so that its derivatives exist without adding lag; the
paper's causal 3 Hz filter belongs to ``ntv compare``, not to this model), and the path
from the odometry: its speed and yaw rate as functions of time (zero-phase low-passed
alike), the lateral ground force m v(t) r(t) and the heading from them. Nothing is taken
from a course: the run may be any manoeuvre. The model's sensor readings (noise-free, the
vehicle's IMU mountings) are then the prediction the measurement is compared with. The
model is the run's vehicle file (:mod:`ntv_sim.vehicle`): its multibody data, its IMUs
where and as they are mounted, and its potentiometer calibration, through which the
reading is turned into theta_d.

Candidate effects act on this replay as on a simulation: dynamics effects change the
model, IMU-side sensor effects change the predicted readings, and the potentiometer
effect changes the input (the model is driven by the true theta_d the reading implies).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import signal

from ntv_sim import effects as fx
from ntv_sim import ipm_sim, vehicle
from ntv_sim.model import ipm
from ntv_sim.model.motion import VehicleMotion
from ntv_sim.sensors import models as sensors
from ntv_sim.vehicle import Vehicle

Array = npt.NDArray[np.float64]
INPUT_CUTOFF_HZ = 8.0        # zero phase; the driver tilts below ~1.5 Hz


@dataclass(frozen=True)
class MeasuredRun:
    """What a real vehicle measured on one run, on one uniform grid, and the vehicle."""

    name: str
    streams: sensors.SensorStreams       # t starts at 0
    speed: Array                         # (N,) m/s, odometry, on streams.t
    yaw_rate: Array                      # (N,) rad/s, odometry, on streams.t
    vehicle: Vehicle

    @property
    def theta_d(self) -> Array:
        """theta_d (rad) the potentiometer's reading implies (the vehicle's calibration)."""
        return self.vehicle.potentiometer.theta_d(self.streams.tilt)

    @property
    def speed_mps(self) -> float:
        """Mean speed (what the report says of a run)."""
        return float(np.mean(self.speed))

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(self.streams.t[1] - self.streams.t[0])

    @property
    def tilted(self) -> bool:
        return bool(np.abs(self.theta_d).max() > 0.03)


def from_streams(name: str, streams: sensors.SensorStreams,
                 v: Vehicle | None = None) -> MeasuredRun:
    """The run of ``streams`` of the vehicle ``v`` (default: the paper's): the odometry's
    speed and yaw rate on the IMU grid."""
    t = streams.t
    return MeasuredRun(name, streams, np.interp(t, streams.odom_t, streams.odom_speed),
                       np.interp(t, streams.odom_t, streams.odom_yaw_rate),
                       v or vehicle.load())


def zero_phase_lowpass(x: Array, rate_hz: float, cutoff_hz: float = INPUT_CUTOFF_HZ) -> Array:
    sos = signal.butter(2, cutoff_hz, fs=rate_hz, output='sos')
    return signal.sosfiltfilt(sos, x, axis=0)


def predict(run: MeasuredRun, candidate: Sequence[tuple[str, Mapping[str, Any]]] = (),
            model: ipm.IpmModel | None = None, dt_s: float = 0.0,
            input_cutoff_hz: float = INPUT_CUTOFF_HZ
            ) -> tuple[sensors.SensorStreams, VehicleMotion]:
    """The model's noise-free readings for ``run`` with the candidate effects added
    (``model``: default the run's vehicle's; ``input_cutoff_hz``: of the zero-phase
    low-pass on every input: the potentiometer, the speed and the yaw rate)."""
    return predict_many([Request(run, candidate, model, dt_s, input_cutoff_hz)])[0]


@dataclass(frozen=True)
class Request:
    """The arguments of one :func:`predict`."""

    run: MeasuredRun
    candidate: Sequence[tuple[str, Mapping[str, Any]]] = ()
    model: ipm.IpmModel | None = None
    dt_s: float = 0.0
    input_cutoff_hz: float = INPUT_CUTOFF_HZ


def predict_many(requests: Sequence[Request]) -> list[tuple[sensors.SensorStreams,
                                                             VehicleMotion]]:
    """:func:`predict` of each request, the same numbers: their rest states are found side
    by side (:func:`ntv_sim.ipm_sim.rest_equilibria`), and the replays without force
    plugins advance side by side (:func:`ntv_sim.ipm_sim.run_batch`, in this thread: the
    variants of one step, length and topology in the batched kernel, SIMD across them),
    any other by itself."""
    setups = [_setup(r) for r in requests]
    ipm_sim.rest_equilibria([setup for setup, _ in setups])
    made = [(ipm_sim.IpmSimulator(setup), sen) for setup, sen in setups]
    together = [i for i, (sim, _) in enumerate(made) if not sim.plugins]
    motions: dict[int, VehicleMotion] = dict(zip(together, ipm_sim.run_batch(
        [made[i][0] for i in together], threads=1)))
    out = []
    for i, (r, (sim, sen)) in enumerate(zip(requests, made)):
        motion = motions[i] if i in motions else sim.run()
        pred = sensors.measure(motion, r.run.vehicle.sensors, noise=False)
        out.append((fx.apply_sensor_effects(pred, sen), motion))
    return out


def _setup(r: Request) -> tuple[ipm_sim.RunSetup, list]:
    """The setup of the replay of ``r`` and its sensor effects (applied to its readings)."""
    run = r.run
    model = r.model or run.vehicle.model
    dyn, sen = fx.split(list(r.candidate))
    s = run.streams
    rate = 1.0 / float(s.t[1] - s.t[0])
    tilt = s.tilt
    for e, p in sen:
        if e.name == 'pot_offset':      # the model is driven by the theta_d the reading implies
            tilt = (tilt - p['offset_rad']) / (1.0 + p['gain_error'])
    tilt = run.vehicle.potentiometer.theta_d(tilt)     # the effect acts on the reading
    theta = zero_phase_lowpass(tilt, rate, r.input_cutoff_hz)
    cfg = ipm_sim.RunConfig.for_record(s.t, run.speed_mps, r.dt_s).for_effects(dyn)
    t_half = cfg.t_half
    path = zero_phase_lowpass(np.column_stack([run.speed, run.yaw_rate]), rate,
                              r.input_cutoff_hz)
    inputs = {'theta': ipm_sim.sampled_tilt(s.t, theta, t_half),
              'speed': np.interp(t_half, s.t, path[:, 0]),
              'yaw_rate': np.interp(t_half, s.t, path[:, 1])}
    return ipm_sim.make_setup(model, cfg, inputs=inputs, dynamics=dyn), sen
