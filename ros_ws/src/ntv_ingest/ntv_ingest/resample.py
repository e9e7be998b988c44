"""A stream on its de-jittered sensor clock -> samples on the uniform grid of the model.

1. Bridge: the holes (lost or rejected samples, at most ``max_bridge_s`` each) are filled
   by linear interpolation in sample index, so the stream is uniform on its own clock.
2. Anti-alias: when the sensor samples faster than the grid by more than
   ``DECIMATE_ABOVE`` (350 Hz onto 100 Hz), a zero-phase Butterworth low-pass (order
   ``AA_ORDER``, forward and backward) at ``AA_FRACTION`` of the grid rate, run at the
   sensor rate: the content between the grid's Nyquist frequency and the sensor's would
   fold into the band the estimator and the diagnosis read. Zero phase: no delay added.
   A sensor within 5 % of the grid rate (100.3 Hz, 102 Hz) is not filtered: only its
   content above 47.5 Hz folds, and onto 47.5-50 Hz.
3. Interpolate: a cubic spline (not-a-knot) through the samples at their de-jittered
   times, evaluated at the grid times. A sensor at the grid rate without holes whose
   samples fall on the grid (within 1 ns) is not resampled: its samples are the output.

Quaternions are made sign-continuous (q and -q are one rotation) before and normalised
after, which for the small rotation between samples is a close approximation of slerp.

Measured (RMS error against the truth at the grid times, relative to the signal's RMS):
- a 10 Hz tone, the top of the band the estimator and the diagnosis read
  (test/test_ingest_resample.py): from 76 Hz 9.4e-4, 100.3 Hz 3.0e-4, 102 Hz 2.7e-4,
  350 Hz 2.0e-6; a 2 Hz tone below 2e-6 from each; from 102 Hz with 1.2 ms RMS stamp
  jitter (p99 3 ms) 2.8e-3, where the stamps taken as sample times give 7.5e-2; a 130 Hz
  tone at 350 Hz, which would fold to 30 Hz, comes out at -190 dB;
- the whole chain from a bag (test/test_ingest_conditions.py: 40 tones 0.1-10 Hz falling
  as 1/f like the slalom's spectrum, every IMU channel, potentiometer and steering; 10 s,
  2023 epoch stamps): 100.0001 Hz 4e-9, 98 and 102 Hz 3e-6, 100.3 Hz 3e-6, 76 Hz 1e-5,
  350 Hz 9e-6; with 1.2 ms RMS stamp jitter 3.3e-4 (the stamps as times: 3.2e-3), at
  350 Hz 2.5e-3; a 50 ms dropout bridged 1.3e-3 over the run (below 5 % in the hole).
A one-sided stamp delay (host stamping) cannot be told from the sensor's time: its mean
stays in the de-jittered times, as a constant offset of that stream.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import signal
from scipy.interpolate import CubicSpline

from ntv_ingest.timing import SampleClock

Array = npt.NDArray[np.float64]

DECIMATE_ABOVE = 1.05
AA_FRACTION = 0.4
AA_ORDER = 6


def continuous_quaternions(q: Array) -> Array:
    """Flip signs so that consecutive quaternions are in the same hemisphere."""
    dots = np.einsum('ij,ij->i', q[1:], q[:-1])
    flips = np.concatenate([[0], np.cumsum(dots < 0)])
    return q * np.where(flips % 2, -1.0, 1.0)[:, None]


def bridge(clock: SampleClock, values: Array) -> Array:
    """Values at every sample index 0..index[-1], holes filled linearly."""
    full = np.arange(int(clock.index[-1]) + 1)
    if full.size == clock.index.size:
        return values
    return np.column_stack([np.interp(full, clock.index, values[:, j])
                            for j in range(values.shape[1])])


def antialias(x: Array, rate_hz: float, grid_rate_hz: float) -> Array:
    """The zero-phase anti-alias low-pass when decimating (else ``x`` unchanged)."""
    if rate_hz <= DECIMATE_ABOVE * grid_rate_hz:
        return x
    sos = signal.butter(AA_ORDER, AA_FRACTION * grid_rate_hz, fs=rate_hz, output='sos')
    return signal.sosfiltfilt(sos, x, axis=0)


def on_grid_from(clock: SampleClock, grid_ns: Array) -> int | None:
    """The sample that is the grid's first point when the samples are the grid (same
    period, no hole, times within 1 ns of grid times, covering it); else None."""
    period = float(grid_ns[1] - grid_ns[0])
    if abs(clock.period_ns / period - 1) > 1e-9 or clock.holes():
        return None
    first = int(round((grid_ns[0] - clock.origin_ns) / period))
    if first < 0 or first + grid_ns.size > clock.index.size:
        return None
    times = clock.times_ns(np.arange(first, first + grid_ns.size))
    return first if np.abs(times - grid_ns).max() < 1.0 else None


def to_grid(clock: SampleClock, values: Array, grid_ns: Array, grid_rate_hz: float,
            quaternion: slice | None = None) -> Array:
    """``values`` (M, c) of the kept samples -> (G, c) at ``grid_ns`` (same time base as
    the clock); ``quaternion``: the columns holding a quaternion x, y, z, w."""
    on_grid = on_grid_from(clock, grid_ns)
    if on_grid is not None:
        return values[on_grid:on_grid + grid_ns.size]
    x = values.copy()
    if quaternion is not None:
        x[:, quaternion] = continuous_quaternions(x[:, quaternion])
    x = antialias(bridge(clock, x), clock.rate_hz, grid_rate_hz)
    times = clock.times_ns(np.arange(x.shape[0]))
    origin = float(grid_ns[0])
    y = CubicSpline((times - origin) * 1e-9, x, axis=0)((grid_ns - origin) * 1e-9)
    if quaternion is not None:
        q = y[:, quaternion]
        y[:, quaternion] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return y
