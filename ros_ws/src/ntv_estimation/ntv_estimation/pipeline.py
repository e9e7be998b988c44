"""From what the vehicle measures to ground forces: online (one sample) and offline (arrays).

Inputs are plain arrays, so the bag reader (``ntv forces``) and the node share this code:

* an IMU as (N, 10) ``[qx, qy, qz, qw, wx, wy, wz, fx, fy, fz]`` (sensor_msgs/Imu order:
  orientation, angular_velocity, linear_acceleration = specific force, sensor frame), or
  any object with ``orientation``, ``angular_velocity``, ``linear_acceleration`` arrays;
* theta_d (N,) from the potentiometer.

Steps: each IMU's readings are turned into its body's axes and moved to its reference
point by the vehicle file's mounting (:mod:`.mounting`), and the potentiometer's reading
into theta_d by its calibration; each IMU's specific force is rotated into the road frame
(the body's orientation with its yaw removed: x forward, y left, z up); the mass-centre
specific force is the mass-weighted mean (m_b1 at the chassis IMU, the rest of the
vehicle at the body IMU);
paper (a_x, a_y, a_z) = road (y, z, x). Then ``method='paper'``: the 3 Hz Butterworth on
[a_x, a_y, a_z, theta_d]; ``method='kalman'``: :class:`~.kalman.SignalKalman` (also fed
the roll-gyro difference). Then (6)-(13) and (F1)-(F19) (:mod:`.ground_forces`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from ntv_estimation import ground_forces as gf
from ntv_estimation import kinematics as kn
from ntv_estimation import mounting
from ntv_estimation import online_kernel as kern
from ntv_estimation.errors import ConfigError, InputError
from ntv_estimation.kalman import KalmanConfig, SignalKalman
from ntv_estimation.lowpass import LowPass, filter_offline
from ntv_sim import vehicle as vh

Array = npt.NDArray[np.float64]
METHODS = ('paper', 'kalman')
TIRE_TRUTH = {'W1': ('front', 'rear'), 'W2': ('right',), 'W3': ('left',)}


@dataclass(frozen=True)
class EstimatorConfig:
    """Everything the estimator core needs besides the vehicle data."""

    method: str = 'kalman'
    geometry: str = 'exact'          # 'paper': lever arms as printed; 'exact': sim geometry
    mass_centre: str = 'exact'       # (10)-(11) 'paper' two-mass approximation or 'exact'
    side_lever: str = 'l_ob'
    cutoff_hz: float = 3.0
    filter_order: int = 2
    rate_hz: float = 100.0
    a_y_min_mps2: float = 0.5
    kalman: KalmanConfig = field(default_factory=KalmanConfig)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f'method must be one of {METHODS}, got {self.method!r}')
        if self.geometry not in ('paper', 'exact'):
            raise ConfigError(f"geometry must be 'paper' or 'exact', got {self.geometry!r}")
        if self.mass_centre not in ('paper', 'exact'):
            raise ConfigError(f"mass_centre must be 'paper' or 'exact', got {self.mass_centre!r}")
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ConfigError(f'rate_hz must be > 0, got {self.rate_hz}')
        if not (0 < self.cutoff_hz < self.rate_hz / 2):
            raise ConfigError(f'cutoff_hz must be in (0, {self.rate_hz / 2}), got {self.cutoff_hz}')
        if not (np.isfinite(self.a_y_min_mps2) and self.a_y_min_mps2 > 0):
            raise ConfigError(f'a_y_min_mps2 must be > 0, got {self.a_y_min_mps2}')


def paper_config(**kw: Any) -> EstimatorConfig:
    """The paper's pipeline as printed: 3 Hz low-pass, (10)-(11), lever arms of (F10)."""
    base: dict[str, Any] = dict(method='paper', geometry='paper', mass_centre='paper')
    base.update(kw)
    return EstimatorConfig(**base)


# ----------------------------------------------------------------------------- inputs

def imu_array(imu: Any) -> Array:
    """An IMU as (N, 10), from such an array or an object with the three fields."""
    if hasattr(imu, 'linear_acceleration'):
        arr = np.column_stack([np.asarray(imu.orientation, float),
                               np.asarray(imu.angular_velocity, float),
                               np.asarray(imu.linear_acceleration, float)])
    else:
        arr = np.asarray(imu, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 10:
        raise InputError(f'IMU: expected (N, 10) [quaternion xyzw, rate, specific force], '
                         f'got shape {arr.shape}')
    return arr


def road_rotation(quat: Array) -> Array:
    """Sensor -> road frame (N, 3, 3): the orientation with its yaw taken out.

    A zero quaternion reads as no rotation and a non-finite one gives NaN (scipy refuses
    both), so one bad sample spoils only its own row.
    """
    q = np.array(quat, dtype=float)
    finite = np.all(np.isfinite(q), axis=1)
    q[~finite | np.all(q == 0.0, axis=1)] = (0.0, 0.0, 0.0, 1.0)
    r = Rotation.from_quat(q).as_matrix()                    # scalar last, as sensor_msgs
    r[~finite] = np.nan
    yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    return Rotation.from_euler('z', -yaw[:, None]).as_matrix() @ r


def mass_centre_signals(chassis: Array, body: Array, chassis_mass_kg: float,
                        total_mass_kg: float) -> tuple[Array, Array]:
    """Paper-frame mass-centre specific force (N, 3) and theta_d' from the gyros (N,)."""
    fc = np.einsum('nij,nj->ni', road_rotation(chassis[:, :4]), chassis[:, 7:10])
    fb = np.einsum('nij,nj->ni', road_rotation(body[:, :4]), body[:, 7:10])
    wc = chassis_mass_kg / total_mass_kg
    f = wc * fc + (1 - wc) * fb                               # road frame x fwd, y left, z up
    paper = f[:, [1, 2, 0]]                                   # (a_x, a_y, a_z) of App. F
    rate = body[:, 4] - chassis[:, 4]                         # roll-gyro difference
    return paper, rate


# ----------------------------------------------------------------------------- result

@dataclass(frozen=True)
class ForceEstimate:
    """Ground forces at the sample times; vectors in REP 103 (x fwd, y left, z up)."""

    t: Array
    method: str
    force: Array           # (N, 4, 3) N, tires front, rear, left, right
    spring: Array          # (N, 4) N, F1..F4
    heave: Array           # (N,) m, + up (= -Delta z)
    pitch: Array           # (N,) rad, psi
    roll_deflection: Array  # (N,) rad, Delta phi
    contact: Array         # (N, 4) bool
    status: npt.NDArray[np.uint8]   # (N,) GroundForces.STATUS_*
    acceleration: Array    # (N, 3) m/s^2, filtered mass-centre specific force, REP 103
    theta_d: Array         # (N,) rad, filtered
    theta_m: Array
    l_mo: Array
    residual_f9: Array     # (N,) N

    @property
    def normal(self) -> Array:
        return self.force[:, :, 2]

    def tire_normal(self) -> dict[str, Array]:
        """Normal force summed as the roll-plane model's tires W1, W2, W3."""
        return self._roll_plane_tires(2)

    def tire_lateral(self) -> dict[str, Array]:
        return self._roll_plane_tires(1)

    def _roll_plane_tires(self, axis: int) -> dict[str, Array]:
        idx = {'front': 0, 'rear': 1, 'left': 2, 'right': 3}
        return {w: np.sum([self.force[:, idx[n], axis] for n in names], axis=0)
                for w, names in TIRE_TRUTH.items()}


def _to_estimate(t: Array, method: str, sol: gf.Solution, acc: Array, theta: Array,
                 kin: kn.Kinematics) -> ForceEstimate:
    force = sol.force[:, :, [2, 0, 1]]                        # paper (x, y, z) -> REP
    return ForceEstimate(t=t, method=method, force=force, spring=sol.spring,
                         heave=-sol.heave, pitch=sol.pitch, roll_deflection=sol.roll,
                         contact=sol.contact, status=sol.status,
                         acceleration=acc[:, [2, 0, 1]], theta_d=theta,
                         theta_m=kin.theta_m, l_mo=kin.l_mo, residual_f9=sol.residual_f9)


def hold_last_valid(est: ForceEstimate) -> ForceEstimate:
    """Samples marked SINGULAR (NaN) take the last valid values (zeros before the first)."""
    bad = ~np.all(np.isfinite(est.force), axis=(1, 2))
    if not bad.any():
        return est
    idx = np.where(~bad, np.arange(bad.size), -1)
    idx = np.maximum.accumulate(idx)

    def fill(x: Array) -> Array:
        out = x[np.clip(idx, 0, None)].copy()
        out[idx < 0] = 0
        return out
    return ForceEstimate(
        t=est.t, method=est.method, force=fill(est.force), spring=fill(est.spring),
        heave=fill(est.heave), pitch=fill(est.pitch), roll_deflection=fill(est.roll_deflection),
        contact=np.where(bad[:, None], fill(est.contact), est.contact), status=est.status,
        acceleration=est.acceleration, theta_d=est.theta_d, theta_m=est.theta_m,
        l_mo=est.l_mo, residual_f9=np.where(bad, 0.0, est.residual_f9))


# ----------------------------------------------------------------------------- offline

class Estimator:
    """Vehicle file, kinematics table and configuration, built once."""

    def __init__(self, config: EstimatorConfig | None = None,
                 vehicle: vh.Vehicle | None = None) -> None:
        self.config = config or EstimatorConfig()
        self.vehicle = vehicle or vh.load()
        self.table = kn.table_for(self.vehicle.model)
        self.params = gf.params_from_model_data(self.vehicle.data, self.config.side_lever)
        self.frames = mounting.frames(self.vehicle)
        self.potentiometer = self.vehicle.potentiometer

    def reference_rows(self, name: str, rows: Array, t: Array) -> Array:
        """One IMU's (N, 10) rows at its reference point in its body's axes."""
        f = self.frames[name]
        b = f.body_rows(rows)
        return f.at_reference(b, mounting.angular_acceleration(b[:, 4:7], t))

    def solve(self, acc: Array, theta: Array) -> tuple[gf.Solution, kn.Kinematics]:
        kin = self.table.evaluate(theta, self.config.mass_centre)
        sol = gf.solve(acc, kin, self.params, self.config.geometry, self.config.a_y_min_mps2)
        return sol, kin

    def filter_arrays(self, acc: Array, theta: Array, rate: Array, dt: float,
                      zero_phase: bool = False) -> tuple[Array, Array]:
        c = self.config
        x = np.column_stack([acc, theta])
        if c.method == 'paper':
            y = filter_offline(x, c.cutoff_hz, 1.0 / dt, c.filter_order, zero_phase)
        else:
            kf = SignalKalman(c.kalman, 1.0 / dt)
            y = kf.run(np.column_stack([x, rate]), dt, smooth=zero_phase)
        return y[:, :3], y[:, 3]

    def estimate(self, t: Array, imu_chassis: Any, imu_body: Any, tilt: Array,
                 zero_phase: bool = False) -> ForceEstimate:
        t = np.asarray(t, dtype=float)
        ch = imu_array(imu_chassis)
        bd = imu_array(imu_body)
        th = np.asarray(tilt, dtype=float).ravel()
        if t.ndim != 1 or t.size < 2 or ch.shape[0] != t.size:
            raise InputError(f'expected t (N,) with N >= 2 and chassis IMU (N, 10); got '
                             f't {t.shape}, chassis {ch.shape}')
        if not np.all(np.diff(t) > 0):
            raise InputError('t must increase strictly')
        if bd.shape[0] != t.size or th.size != t.size:
            raise InputError(f'body IMU and tilt must have N = {t.size} samples (one grid); '
                             f'got {bd.shape[0]} and {th.size}')
        ch = self.reference_rows('chassis', ch, t)
        bd = self.reference_rows('body', bd, t)
        th = self.potentiometer.theta_d(th)
        acc, rate = mass_centre_signals(ch, bd, self.table.chassis_mass_kg,
                                        self.table.total_mass_kg)
        dt = float(np.median(np.diff(t)))
        acc_f, th_f = self.filter_arrays(acc, th, rate, dt, zero_phase)
        sol, kin = self.solve(acc_f, th_f)
        return hold_last_valid(_to_estimate(t, self.config.method, sol, acc_f, th_f, kin))


_ESTIMATORS: dict[tuple[Any, ...], Estimator] = {}


def _estimator(config: EstimatorConfig, vehicle: vh.Vehicle | None) -> Estimator:
    v = vehicle or vh.load()
    key = (config, v.key)
    if key not in _ESTIMATORS:
        _ESTIMATORS[key] = Estimator(config, v)
    return _ESTIMATORS[key]


def estimate_bag_arrays(t: Array, imu_chassis: Any, imu_body: Any, tilt: Array,
                        method: str = 'kalman', *, zero_phase: bool = False,
                        config: EstimatorConfig | None = None,
                        vehicle: vh.Vehicle | None = None) -> ForceEstimate:
    """The offline estimator over whole arrays (``ntv forces``).

    ``t`` (N,) s: the times of one uniform grid (:func:`ntv_ingest.read_recording`
    puts a recording on it); ``imu_chassis``, ``imu_body``: (N, 10) as the IMUs read;
    ``tilt`` (N,) the potentiometer's reading. One estimate per sample. ``method``
    'paper' (the paper as printed: 3 Hz low-pass, (10)-(11), (F10) arms) or 'kalman'
    (default: Kalman signals, exact geometry); ``config`` overrides all.
    ``vehicle``: the vehicle file (default the paper's): geometry, IMU mounting,
    potentiometer calibration.
    """
    if config is None:
        if method not in METHODS:
            raise ConfigError(f'method must be one of {METHODS}, got {method!r}')
        config = paper_config() if method == 'paper' else EstimatorConfig()
    return _estimator(config, vehicle).estimate(t, imu_chassis, imu_body, tilt, zero_phase)


# ----------------------------------------------------------------------------- metrics

def lag_s(est: Array, truth: Array, dt: float, max_lag_s: float = 0.5) -> float:
    """Delay of ``est`` behind ``truth`` by cross-correlation, sub-sample, s (+ = late)."""
    a = np.asarray(est, float) - np.mean(est)
    b = np.asarray(truth, float) - np.mean(truth)
    m = int(round(max_lag_s / dt))
    if not np.any(b) or a.size <= 2 * m + 2:
        return 0.0
    lags = np.arange(-m, m + 1)
    n = a.size
    cc = np.array([np.dot(a[max(0, k):n + min(0, k)], b[max(0, -k):n - max(0, k)])
                   for k in lags])
    i = int(np.argmax(cc))
    frac = 0.0
    if 0 < i < len(cc) - 1:
        den = cc[i - 1] - 2 * cc[i] + cc[i + 1]
        frac = 0.5 * (cc[i - 1] - cc[i + 1]) / den if den != 0 else 0.0
    return float((lags[i] + frac) * dt)


def compare_truth(est: ForceEstimate, truth_t: Array, tire_names: tuple[str, ...] | list[str],
                  normal: Array, lateral: Array, settle_s: float = 1.0) -> dict[str, Any]:
    """RMS error (N) and lag (s) per tire and axis against /ntv/sim/truth-like arrays.

    The truth is read at the estimate's times through a cubic spline of its samples
    (their own times: a recording's truth need not fall on its grid; where the times
    coincide it is the truth sample itself), over the truth's span after ``settle_s``.
    """
    tt = np.asarray(truth_t, float)
    use = (est.t >= est.t[0] + settle_s) & (est.t >= tt[0]) & (est.t <= tt[-1])
    t = est.t[use]
    dt = float(np.median(np.diff(est.t)))
    rms: dict[str, dict[str, float]] = {}
    lag: dict[str, dict[str, float]] = {}
    en, el = est.tire_normal(), est.tire_lateral()
    tn_all = CubicSpline(tt, np.asarray(normal, float), axis=0)(t)
    tl_all = CubicSpline(tt, np.asarray(lateral, float), axis=0)(t)
    for j, name in enumerate(tire_names):
        if name not in en:
            continue
        tn, tl = tn_all[:, j], tl_all[:, j]
        rms[name] = {'normal': float(np.sqrt(np.mean((en[name][use] - tn) ** 2))),
                     'lateral': float(np.sqrt(np.mean((el[name][use] - tl) ** 2)))}
        lag[name] = {'normal': lag_s(en[name][use], tn, dt),
                     'lateral': lag_s(el[name][use], tl, dt)}
    return {'samples': int(use.sum()), 'rms_error_N': rms, 'lag_s': lag}


# ----------------------------------------------------------------------------- online

@dataclass(frozen=True)
class OnlineSample:
    """One estimate of :class:`OnlineEstimator` (fields as ForceEstimate, one sample)."""

    force: Array           # (4, 3) REP 103
    spring: Array
    heave: float
    pitch: float
    roll_deflection: float
    contact: Array
    status: int
    acceleration: Array    # (3,) REP 103
    theta_d: float
    theta_m: float
    l_mo: float


class OnlineEstimator:
    """The node's core: one paired sample in, one estimate out; state carried inside.

    The step is :func:`.online_kernel.step`, compiled (and loaded from numba's cache)
    here at set-up; :class:`ArrayOnlineEstimator` is the same estimator on the array code
    of the offline path, its reference.
    """

    def __init__(self, config: EstimatorConfig | None = None,
                 vehicle: vh.Vehicle | None = None) -> None:
        self.core = c = Estimator(config, vehicle)
        self._flags, self._par, self._tab, self._st = kern.layout(
            c.config, c.vehicle, c.table, c.params, c.frames)
        self._sections = int(self._flags[kern.F_SECTIONS])
        self.reset()
        row = np.zeros(10)
        row[3] = 1.0
        kern.step(0.0, row, row, 0.0, self._flags, self._par, self._tab,   # compile or load
                  kern.new_state(self._sections), np.empty(kern.N_OUT))

    def reset(self) -> None:
        """Forget the filters' state: the next sample starts a new record."""
        self._st = kern.new_state(self._sections)
        self._last_valid: OnlineSample | None = None

    @property
    def config(self) -> EstimatorConfig:
        return self.core.config

    def step(self, t: float, chassis: Array, body: Array, theta_d: float) -> OnlineSample:
        """``chassis``, ``body``: (10,) IMU rows as the sensors give them; ``theta_d``: the
        potentiometer's reading, rad; t s (increasing)."""
        ch = np.ascontiguousarray(chassis, dtype=np.float64)
        bd = np.ascontiguousarray(body, dtype=np.float64)
        if ch.shape != (10,) or bd.shape != (10,):
            raise InputError(f'IMU rows: expected (10,) each, got {ch.shape} and {bd.shape}')
        o = np.empty(kern.N_OUT)
        kern.step(float(t), ch, bd, float(theta_d), self._flags, self._par, self._tab,
                  self._st, o)
        v = o.tolist()
        out = OnlineSample(force=o[kern.O_FORCE:kern.O_FORCE + 12].reshape(4, 3),
                           spring=o[kern.O_SPRING:kern.O_SPRING + 4], heave=v[kern.O_HEAVE],
                           pitch=v[kern.O_PITCH], roll_deflection=v[kern.O_ROLL],
                           contact=o[kern.O_CONTACT:kern.O_CONTACT + 4] != 0.0,
                           status=int(v[kern.O_STATUS]),
                           acceleration=o[kern.O_ACC:kern.O_ACC + 3], theta_d=v[kern.O_THETA_D],
                           theta_m=v[kern.O_THETA_M], l_mo=v[kern.O_L_MO])
        if v[kern.O_VALID]:
            self._last_valid = out
            return out
        return _held(out, self._last_valid)


def _held(out: OnlineSample, held: OnlineSample | None) -> OnlineSample:
    """A SINGULAR estimate: the last valid forces (zeros before the first), the signals
    of this sample (NaN as 0)."""
    zeros = np.zeros(4)
    return OnlineSample(
        force=held.force if held else np.zeros((4, 3)),
        spring=held.spring if held else zeros, heave=held.heave if held else 0.0,
        pitch=held.pitch if held else 0.0,
        roll_deflection=held.roll_deflection if held else 0.0,
        contact=held.contact if held else np.zeros(4, bool), status=gf.STATUS_SINGULAR,
        acceleration=np.nan_to_num(out.acceleration), theta_d=float(np.nan_to_num(out.theta_d)),
        theta_m=float(np.nan_to_num(out.theta_m)), l_mo=float(np.nan_to_num(out.l_mo)))


class ArrayOnlineEstimator:
    """:class:`OnlineEstimator` on the offline path's array code, one row at a time (the
    node's step before the kernel, ~0.7-3 ms a sample): the kernel's reference in the
    tests and its baseline in ``ntv bench``."""

    def __init__(self, config: EstimatorConfig | None = None,
                 vehicle: vh.Vehicle | None = None) -> None:
        self.core = Estimator(config, vehicle)
        self.reset()

    def reset(self) -> None:
        """Forget the filters' state: the next sample starts a new record."""
        c = self.core.config
        self.lowpass = LowPass(4, c.cutoff_hz, c.rate_hz, c.filter_order)
        self.kalman = SignalKalman(c.kalman, c.rate_hz)
        self._t_last: float | None = None
        self._last_valid: OnlineSample | None = None
        self._gyro: dict[str, tuple[float, Array]] = {}     # IMU -> (t, body-axes gyro)

    def _reference_row(self, name: str, t: float, row: Array) -> Array:
        """One IMU sample at its reference point; alpha by the backward difference."""
        f = self.core.frames[name]
        b = f.body_rows(np.asarray(row, float).reshape(1, 10))
        prev = self._gyro.get(name)
        alpha = (np.zeros((1, 3)) if prev is None or not t > prev[0]
                 else (b[:, 4:7] - prev[1]) / (t - prev[0]))
        if np.all(np.isfinite(b[:, 4:7])):
            self._gyro[name] = (t, b[:, 4:7])
        return f.at_reference(b, alpha)

    @property
    def config(self) -> EstimatorConfig:
        return self.core.config

    def step(self, t: float, chassis: Array, body: Array, theta_d: float) -> OnlineSample:
        """``chassis``, ``body``: (10,) IMU rows as the sensors give them; ``theta_d``: the
        potentiometer's reading, rad; t s (increasing)."""
        ch = self._reference_row('chassis', t, chassis)
        bd = self._reference_row('body', t, body)
        acc, rate = mass_centre_signals(ch, bd, self.core.table.chassis_mass_kg,
                                        self.core.table.total_mass_kg)
        theta = float(self.core.potentiometer.theta_d(np.array([theta_d]))[0])
        z = np.array([acc[0, 0], acc[0, 1], acc[0, 2], theta, rate[0]])
        dt = 1.0 / self.config.rate_hz if self._t_last is None else max(t - self._t_last, 1e-6)
        self._t_last = t
        if self.config.method == 'paper':
            y = self.lowpass.step(z[:4])
        else:
            y = self.kalman.step(z, dt)
        sol, kin = self.core.solve(y[None, :3], y[3:4])
        est = _to_estimate(np.array([t]), self.config.method, sol, y[None, :3], y[3:4], kin)
        out = OnlineSample(force=est.force[0], spring=est.spring[0], heave=float(est.heave[0]),
                           pitch=float(est.pitch[0]),
                           roll_deflection=float(est.roll_deflection[0]),
                           contact=est.contact[0], status=int(est.status[0]),
                           acceleration=est.acceleration[0], theta_d=float(y[3]),
                           theta_m=float(kin.theta_m[0]), l_mo=float(kin.l_mo[0]))
        if np.all(np.isfinite(out.force)) and np.all(np.isfinite(out.spring)):
            self._last_valid = out
            return out
        return _held(out, self._last_valid)


# ----------------------------------------------------------------------------- bench

def _bench_inputs(n: int) -> tuple[Array, Array, Array, Array]:
    rng = np.random.default_rng(0)
    t = np.arange(n, dtype=np.float64) * 0.01
    imu = np.zeros((n, 10))
    imu[:, 3] = 1.0
    imu[:, 8] = 2.0 * np.sin(2 * np.pi * 0.3 * t) + 0.05 * rng.standard_normal(n)
    imu[:, 9] = 9.81 + 0.05 * rng.standard_normal(n)
    tilt = np.asarray(-0.2 * np.sin(2 * np.pi * 0.3 * t), dtype=np.float64)
    return t, imu, imu.copy(), tilt


def bench_online(n: int = 2000, method: str = 'kalman') -> dict[str, float]:
    """Per-sample cost of the node's core step; baselines: the same estimator on the array
    code (:class:`ArrayOnlineEstimator`, the step before the kernel) over the first
    ``n // 10`` samples, and a bare 7 x 7 solve."""
    t, ch, bd, th = _bench_inputs(n)
    cfg = paper_config() if method == 'paper' else EstimatorConfig()
    out = {}
    for key, cls, m in ((f'online_{method}_step_us', OnlineEstimator, n),
                        (f'online_baseline_{method}_array_step_us', ArrayOnlineEstimator,
                         max(n // 10, 2))):
        est = cls(cfg)
        est.step(t[0], ch[0], bd[0], th[0])
        t0 = time.perf_counter()
        for k in range(1, m):
            est.step(t[k], ch[k], bd[k], th[k])
        out[key] = (time.perf_counter() - t0) / (m - 1) * 1e6
    a = np.random.default_rng(1).standard_normal((7, 7)) + 7 * np.eye(7)
    b = np.ones(7)
    t0 = time.perf_counter()
    for _ in range(n):
        np.linalg.solve(a, b)
    out['online_baseline_bare_solve_us'] = (time.perf_counter() - t0) / n * 1e6
    return out


def bench_offline(n: int = 20000, method: str = 'kalman') -> dict[str, float]:
    """Offline samples/s of estimate_bag_arrays, against the per-sample online loop."""
    t, ch, bd, th = _bench_inputs(n)
    estimate_bag_arrays(t[:100], ch[:100], bd[:100], th[:100], method)   # build caches
    t0 = time.perf_counter()
    estimate_bag_arrays(t, ch, bd, th, method)
    vec = n / (time.perf_counter() - t0)
    m = min(n, 2000)
    cfg = paper_config() if method == 'paper' else EstimatorConfig()
    est = OnlineEstimator(cfg)
    t0 = time.perf_counter()
    for k in range(m):
        est.step(t[k], ch[k], bd[k], th[k])
    loop = m / (time.perf_counter() - t0)
    return {f'offline_{method}_samples_per_s': vec,
            'offline_baseline_loop_samples_per_s': loop}
