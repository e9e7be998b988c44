"""The estimator node's core, without ROS: parameters, input checks, pairing, counting.

``estimator_node`` feeds it from DDS and the offline closed loop (ntv_control.offline)
from the simulator's messages, so both estimate the same samples.

Pairing: the two IMU streams are matched by header stamp; a stamp is estimated as soon
as both IMUs have it, or, when one stream skipped it (its next stamp is already newer),
with that stream's latest earlier sample. theta_d is the latest potentiometer sample at
or before the stamp. One estimate per estimated stamp, carrying that stamp.

Rejected inputs are counted by reason: non-finite values, absurd magnitudes, stamps that
go backwards or repeat (per stream), a partner stream that is stale (its newest sample
older than ``stale_timeout_s`` before the stamp), and samples that arrive after their
stamp was already estimated. The sample checks (:func:`imu_reasons` and the limits at
their defaults) are also those of a recording read offline (``ntv_ingest.samples``).
"""
from __future__ import annotations

from collections import Counter, deque
from collections.abc import Mapping
from dataclasses import dataclass
import math
import operator
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_bag.stamps import seconds_ns
from ntv_estimation.errors import ConfigError
from ntv_estimation.params import check_ranges, param
from ntv_estimation.pipeline import EstimatorConfig, OnlineEstimator, OnlineSample
from ntv_sim.vehicle import Vehicle
from ntv_sim.vehicle import load as load_vehicle

Array = npt.NDArray[np.float64]
Ready = list[tuple[int, OnlineSample]]      # (stamp ns, estimate) of the stamps now done

# Input limits (the parameters' defaults; offline input is checked against the same).
MAX_ACCEL_MPS2 = 150.0       # the 3DM-GX1 range is 49 m/s^2
MAX_RATE_RADPS = 20.0        # the 3DM-GX1 range is 5.2 rad/s
MAX_TILT_RAD = 1.0           # the tilt limiters stop at 0.35 rad
# |q| outside this range is no orientation (a zero quaternion: REP 145's "none"); within
# it the orientation is used normalised (rounding, a fusion filter's drift).
QUATERNION_NORM = (0.5, 1.5)


@dataclass(frozen=True)
class NodeParams:
    """The estimator's parameters, one ROS parameter each (validated on construction)."""

    method: str = param('kalman', "estimator: 'kalman' (default) or 'paper' (3 Hz low-pass)")
    geometry: str = param(
        'exact', "lever arms: 'exact' (simulator geometry) or 'paper' (as printed)")
    mass_centre: str = param('exact', "(10)-(11): 'exact' or 'paper' two-mass approximation")
    side_lever: str = param(
        'l_ob', "side-wheel pitch lever in (F7), (F8), (F11): 'l_ob' or 'l_c'")
    frame_id: str = param('base_link', 'frame_id of the published GroundForces')
    vehicle_file: str = param('', "vehicle file (geometry, IMU mounting, potentiometer "
                                  "calibration, IMU rate); empty: the paper's IPM tables")
    cutoff_hz: float = param(
        3.0, 'Hz, low-pass cutoff of the paper method (seed 000: 3 Hz)', 0.1, 20.0)
    a_y_min_mps2: float = param(
        0.5, 'm/s^2, vertical specific force below which all forces are zero', 0.01, 9.0)
    stale_timeout_s: float = param(
        0.2, 's, a partner stream older than this rejects the sample', 0.01, 10.0)
    max_accel_mps2: float = param(
        MAX_ACCEL_MPS2, 'm/s^2, larger specific-force magnitudes are rejected', 10.0, 1000.0)
    max_rate_radps: float = param(
        MAX_RATE_RADPS, 'rad/s, larger angular rates are rejected', 1.0, 100.0)
    max_tilt_rad: float = param(
        MAX_TILT_RAD, 'rad, larger |theta_d| readings are rejected', 0.1, 1.5)

    def __post_init__(self) -> None:
        check_ranges(self, ConfigError)
        if not self.frame_id:
            raise ConfigError('frame_id must not be empty')
        self.estimator_config(self.load_vehicle())    # validates method, geometry, the file

    def load_vehicle(self) -> Vehicle:
        try:
            return load_vehicle(self.vehicle_file or None)
        except ValueError as exc:
            raise ConfigError(f'vehicle_file: {exc}') from None

    def estimator_config(self, vehicle: Vehicle) -> EstimatorConfig:
        """The estimator's configuration; its filters are designed for the IMU rate of
        the vehicle file."""
        return EstimatorConfig(method=self.method, geometry=self.geometry,
                               mass_centre=self.mass_centre, side_lever=self.side_lever,
                               cutoff_hz=self.cutoff_hz, rate_hz=vehicle.rate_hz,
                               a_y_min_mps2=self.a_y_min_mps2)


_IMU_FIELDS = (('orientation', 'xyzw'), ('angular_velocity', 'xyz'),
               ('linear_acceleration', 'xyz'))


def imu_row(msg: Any) -> Array:
    """A sensor_msgs/Imu (the message, or its fields as a mapping) as the estimator's
    (10,) row [qx, qy, qz, qw, wx, wy, wz, fx, fy, fz]."""
    get: Any = operator.getitem if isinstance(msg, Mapping) else getattr
    return np.array([get(get(msg, name), c) for name, axes in _IMU_FIELDS for c in axes],
                    dtype=float)


def first_reasons(n: int, tests: list[tuple[str, npt.NDArray[np.bool_]]]) -> list[str]:
    """Per sample the name of the first test that fails it ('' when none does)."""
    reasons = [''] * n
    for name, bad in tests:
        for i in np.flatnonzero(bad):
            reasons[i] = reasons[i] or name
    return reasons


def non_finite(rows: Array) -> npt.NDArray[np.bool_]:
    """Rows with a NaN or an Inf."""
    return np.asarray(~np.isfinite(rows).all(axis=1), bool)


def bad_quaternion(q: Array) -> npt.NDArray[np.bool_]:
    """(N, 4) quaternions that are no orientation (``QUATERNION_NORM``)."""
    with np.errstate(invalid='ignore'):
        qn = np.linalg.norm(q, axis=1)
        return np.asarray(~((qn > QUATERNION_NORM[0]) & (qn < QUATERNION_NORM[1])), bool)


def imu_reasons(rows: Array, max_rate_radps: float = MAX_RATE_RADPS,
                max_accel_mps2: float = MAX_ACCEL_MPS2) -> list[str]:
    """The reason to reject each (N, 10) IMU row, the first that applies ('' to keep):
    ``non_finite``, ``bad_quaternion``, ``absurd_rate``, ``absurd_accel``."""
    rows = np.asarray(rows, dtype=float).reshape(-1, 10)
    with np.errstate(invalid='ignore'):
        return first_reasons(rows.shape[0], [
            ('non_finite', non_finite(rows)),
            ('bad_quaternion', bad_quaternion(rows[:, :4])),
            ('absurd_rate', np.linalg.norm(rows[:, 4:7], axis=1) > max_rate_radps),
            ('absurd_accel', np.linalg.norm(rows[:, 7:10], axis=1) > max_accel_mps2)])


def check_imu(row: Array, p: NodeParams) -> str | None:
    """Reason to reject an IMU sample, or None."""
    return imu_reasons(row, p.max_rate_radps, p.max_accel_mps2)[0] or None


class EstimatorCore:
    """Pairing, validation and counting of the input streams (stamps in ns)."""

    def __init__(self, params: NodeParams) -> None:
        self.params = params
        vehicle = params.load_vehicle()
        self.estimator = OnlineEstimator(params.estimator_config(vehicle), vehicle)
        self.rejected: Counter[str] = Counter()
        self.status_counts: Counter[int] = Counter()
        self.published = 0
        self._stale_ns = seconds_ns(params.stale_timeout_s)
        self._last_stamp = {'chassis': -1, 'body': -1, 'tilt': -1}
        self._hist: dict[str, deque[tuple[int, Array]]] = {
            'chassis': deque(maxlen=64), 'body': deque(maxlen=64)}
        self._tilt: deque[tuple[int, float]] = deque(maxlen=64)
        self._pending: dict[int, dict[str, Array]] = {}
        self._done = -1

    def _stamp_ok(self, stream: str, stamp: int) -> bool:
        if stamp <= self._last_stamp[stream]:
            self.rejected[f'{stream}_stamp_not_increasing'] += 1
            return False
        return True

    def add_tilt(self, stamp: int, names: list[str], positions: list[float]) -> Ready:
        """Store one potentiometer sample; returns the estimates now ready (IMU samples
        that were waiting for the theta_d of their own stamp)."""
        if len(positions) < 1:
            self.rejected['tilt_empty'] += 1
            return []
        k = names.index('tilt_joint') if 'tilt_joint' in names else 0
        if k >= len(positions):
            self.rejected['tilt_empty'] += 1
            return []
        v = float(positions[k])
        if not math.isfinite(v):
            self.rejected['tilt_non_finite'] += 1
            return []
        if abs(v) > self.params.max_tilt_rad:
            self.rejected['tilt_absurd'] += 1
            return []
        if not self._stamp_ok('tilt', stamp):
            return []
        self._last_stamp['tilt'] = stamp
        self._tilt.append((stamp, v))
        return self._flush()

    def add_imu(self, stream: str, stamp: int, row: Array) -> Ready:
        """Store one IMU sample; returns the estimates now ready."""
        reason = check_imu(row, self.params)
        if reason is not None:
            self.rejected[f'{stream}_{reason}'] += 1
            return []
        if not self._stamp_ok(stream, stamp):
            return []
        self._last_stamp[stream] = stamp
        if stamp <= self._done:
            self.rejected[f'{stream}_late'] += 1
            return []
        self._hist[stream].append((stamp, row))
        self._pending.setdefault(stamp, {})[stream] = row
        return self._flush()

    def _latest_before(self, stream: str, stamp: int) -> tuple[int, Array] | None:
        best = None
        for s, r in self._hist[stream]:
            if s <= stamp:
                best = (s, r)
        return best

    def _flush(self) -> Ready:
        out = []
        for stamp in sorted(self._pending):
            have = self._pending[stamp]
            if len(have) < 2:
                other = 'body' if 'chassis' in have else 'chassis'
                if self._last_stamp[other] < stamp:
                    # the partner may still bring this stamp: wait, until this stream is
                    # stale_timeout_s ahead of it (then the partner is stale, or dead)
                    mine = 'chassis' if other == 'body' else 'body'
                    if self._last_stamp[mine] - stamp <= self._stale_ns:
                        break
                held = self._latest_before(other, stamp)
                if held is None or stamp - held[0] > self._stale_ns:
                    del self._pending[stamp]
                    self._done = max(self._done, stamp)
                    self.rejected[f'stale_{other}'] += 1
                    continue
                have = dict(have)
                have[other] = held[1]
            if self._last_stamp['tilt'] < stamp:
                # pair by stamp: theta_d of this very sample may still be on its way; wait
                # for it until the IMUs are stale_timeout_s ahead (then use the latest)
                newest = max(self._last_stamp['chassis'], self._last_stamp['body'])
                if newest - stamp <= self._stale_ns:
                    break
            del self._pending[stamp]
            self._done = max(self._done, stamp)
            tilt = None
            for s, v in self._tilt:
                if s <= stamp:
                    tilt = (s, v)
            if tilt is None and self._tilt:
                tilt = self._tilt[0]
            if tilt is None or abs(stamp - tilt[0]) > self._stale_ns:
                self.rejected['stale_tilt'] += 1
                continue
            sample = self.estimator.step(stamp * 1e-9, have['chassis'], have['body'], tilt[1])
            out.append((stamp, sample))
        return out
