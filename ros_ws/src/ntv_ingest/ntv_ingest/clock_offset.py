r"""The constant clock offset between the two IMUs, from signals both see.

Two signals are common to the IMUs whatever their mounting, each taken in the
gravity-aligned frame of the IMU's own orientation q (z of R(q) v):
- the yaw rate (z of R(q) omega): the bodies yaw together (the tilt and the suspension
  rotate about horizontal axes); slow, it locates the offset only roughly;
- the vertical specific force (z of R(q) f): the road's heave reaches both bodies
  through the suspension; broadband on a real road, it locates it sharply.
For each signal, with x (chassis) and y (body) on a common grid, means removed, the
normalised cross-correlation

    rho(L) = sum_i x_i y_(i+L) / sqrt(sum x_i^2 sum y_(i+L)^2)      (over the overlap)

peaks at the lag L (grid samples, |L| <= max lag) by which the body IMU's stamps trail
the chassis IMU's; a parabola through rho(L-1), rho(L), rho(L+1) refines it to a
fraction of a sample. Its standard error is that of the mean of the estimates on
``BLOCKS`` equal blocks of the run. A signal counts when its peak correlation is at
least ``MIN_PEAK_CORRELATION`` and its peak lies inside the search range; the offset is
the inverse-variance mean of the signals that count.

The offset is *identifiable* when at least one signal counts and the standard error is
at most ``MAX_STDERR_S`` (on the slalom bags, 10 s each: 0.004 to 0.09 ms; the yaw
rate alone gives about 20 ms); it is *corrected* (the body IMU's times shifted by it) when
it is identifiable and larger than both 3 standard errors and ``MIN_CORRECTED_S`` (a
tenth of a 100 Hz period: shifting by less would mostly add the estimate's own noise).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ntv_sim.sensors.models import rotation_rpy, rpy_quaternion

Array = npt.NDArray[np.float64]

MAX_LAG_S = 0.1
BLOCKS = 4
MIN_PEAK_CORRELATION = 0.7
MAX_STDERR_S = 1e-3
MIN_CORRECTED_S = 1e-3


@dataclass(frozen=True)
class ClockOffset:
    """Body IMU stamps minus chassis IMU stamps for one event, s (None: not estimated)."""

    offset_s: float | None
    stderr_s: float | None
    peak_correlation: float | None
    identifiable: bool
    corrected: bool
    note: str                     # why it is not identifiable or not corrected

    def to_json(self) -> dict[str, object]:
        return {'offset_s': self.offset_s, 'stderr_s': self.stderr_s,
                'peak_correlation': self.peak_correlation,
                'identifiable': self.identifiable, 'corrected': self.corrected,
                'note': self.note}


NOT_ESTIMATED = ClockOffset(None, None, None, False, False, 'needs both IMUs')


def common_signals(quaternion: Array, angular_velocity: Array,
                   specific_force: Array) -> Array:
    """(N, 2): yaw rate (rad/s) and vertical specific force (m/s^2), gravity-aligned."""
    up = rotation_rpy(rpy_quaternion(quaternion))[:, 2, :]
    return np.column_stack([np.einsum('nj,nj->n', up, angular_velocity),
                            np.einsum('nj,nj->n', up, specific_force)])


def _peak(x: Array, y: Array, max_lag: int) -> tuple[float, float, bool]:
    """(lag in samples, refined; peak correlation; peak inside the search range)."""
    x = x - x.mean()
    y = y - y.mean()
    n = x.size
    lags = np.arange(-max_lag, max_lag + 1)
    rho = np.zeros(lags.size)
    for j, lag in enumerate(lags):
        a, b = (x[:n - lag], y[lag:]) if lag >= 0 else (x[-lag:], y[:n + lag])
        den = np.sqrt(np.dot(a, a) * np.dot(b, b))
        if den > 0:
            rho[j] = np.dot(a, b) / den
    j = int(np.argmax(rho))
    if j == 0 or j == lags.size - 1:
        return float(lags[j]), float(rho[j]), False
    lo, mid, hi = rho[j - 1], rho[j], rho[j + 1]
    curv = lo - 2 * mid + hi
    frac = 0.5 * (lo - hi) / curv if curv < 0 else 0.0
    return float(lags[j] + frac), float(mid), True


def _one_signal(x: Array, y: Array, max_lag: int) -> tuple[float, float, float, bool]:
    """(lag, standard error, both in samples; peak correlation; counts)."""
    lag, rho, inside = _peak(x, y, max_lag)
    edges = np.linspace(0, x.size, BLOCKS + 1).astype(int)
    per_block = [_peak(x[a:b], y[a:b], max_lag)[0] for a, b in zip(edges[:-1], edges[1:])]
    stderr = float(np.std(per_block, ddof=1) / np.sqrt(BLOCKS))
    return lag, stderr, rho, inside and rho >= MIN_PEAK_CORRELATION


def estimate(x: Array, y: Array, rate_hz: float, max_lag_s: float = MAX_LAG_S
             ) -> ClockOffset:
    """The offset of ``y`` (body) behind ``x`` (chassis), (N, signals) on one grid at
    ``rate_hz``."""
    max_lag = max(1, int(round(max_lag_s * rate_hz)))
    if x.shape[0] < BLOCKS * 4 * max_lag:
        return ClockOffset(None, None, None, False, False,
                           f'too short to estimate (needs {BLOCKS * 4 * max_lag} samples)')
    found = [_one_signal(x[:, c], y[:, c], max_lag) for c in range(x.shape[1])]
    counting = [f for f in found if f[3]]
    if not counting:
        lag, stderr, rho, _ = max(found, key=lambda f: f[2])
        return ClockOffset(lag / rate_hz, stderr / rate_hz, rho, False, False,
                           f'no common signal (peak correlation {rho:.2f} < '
                           f'{MIN_PEAK_CORRELATION}, or no peak within +-{max_lag_s} s)')
    w = np.array([1.0 / max(f[1], 1e-6) ** 2 for f in counting])
    offset = float(np.dot(w, [f[0] for f in counting]) / w.sum()) / rate_hz
    stderr = float(1.0 / np.sqrt(w.sum())) / rate_hz
    rho = counting[int(np.argmax(w))][2]
    identifiable = stderr <= MAX_STDERR_S
    corrected = identifiable and abs(offset) > max(3 * stderr, MIN_CORRECTED_S)
    if not identifiable:
        note = f'standard error {stderr * 1e3:.2f} ms > {MAX_STDERR_S * 1e3:.1f} ms'
    elif not corrected:
        note = f'not corrected: below max(3 standard errors, {MIN_CORRECTED_S * 1e3:.0f} ms)'
    else:
        note = ''
    return ClockOffset(offset, stderr, rho, identifiable, corrected, note)
