"""A stream on its de-jittered sensor clock -> samples on the uniform grid of the model.

1. Bridge: the holes (lost or rejected samples, at most ``max_bridge_s`` each) are filled
   by linear interpolation in sample index, so the stream is uniform on its own clock.
2. Resample: a Kaiser-windowed sinc evaluated at the grid times (band-limited
   interpolation; for a sensor faster than the grid, also the anti-alias filter): flat
   (ripple ~1e-7) up to ``PASS_FRACTION`` (90 %) of the lower of the two Nyquist
   frequencies, ``STOP_DB`` (140 dB) down from that Nyquist frequency on, linear phase
   about each output time (no delay). Content between 90 % and 100 % of Nyquist
   (45-50 Hz on the 100 Hz grid) is attenuated; above it nothing folds into the band.
   The weights of each output sum to one (a constant passes exactly); the stream is
   extended by its odd reflection at both ends for the kernel's half-width. A sensor at
   the grid rate without holes whose samples fall on the grid (within 1 ns) is not
   resampled: its samples are the output.

Why not a cubic spline (the first version): its response falls off well below Nyquist
(a tone from 99.5 Hz onto the 100 Hz grid: 2.0 % off at 25 Hz, 12 % at 35 Hz, 42 % at
44 Hz; this kernel: 2e-8, 1e-8, 7e-8), and the gap diagnosis reads the vertical specific
force up to 50 Hz (a rough road's power). On the logger-form slalom (bags/logger, sensors
at 99.5 Hz) the spline made the road 7.5 % smoother than this kernel (Gd 7.95e-5 [7.5,
8.5] against 8.6e-5 [8.1, 9.2] m^3); on a first version of that set, against clean bags
on the grid, the spline's Gd (7.9e-5 [7.4, 8.5]) and the clean one (8.9e-5 [8.4, 9.5])
lay outside each other's intervals, this kernel's (8.57e-5 [8.0, 9.2]) inside.

Quaternions are made sign-continuous (q and -q are one rotation) before and normalised
after, which for the small rotation between samples is a close approximation of slerp.

Measured (RMS error against the truth at the grid times, relative to the signal's RMS):
- a 10 Hz tone, the top of the band the estimator and the diagnosis read
  (test/test_ingest_resample.py): from 76 Hz 8e-9, 100.3 Hz 2e-8, 102 Hz 2e-8, 350 Hz 3e-9
  (the cubic spline: 9.4e-4, 3.0e-4, 2.7e-4, 2.0e-6); a 2 Hz tone below 2e-8 from each;
  from 102 Hz with 1.2 ms RMS stamp jitter 2.8e-3 (the de-jittered clock's own error),
  where the stamps taken as sample times give 7.5e-2; a 130 Hz tone at 350 Hz, which
  would fold to 30 Hz, comes out at -166 dB;
- the whole chain from a bag (test/test_ingest_conditions.py: 40 tones 0.1-10 Hz falling
  as 1/f like the slalom's spectrum, every IMU channel, potentiometer and steering; 10 s,
  2023 epoch stamps, the run's ends included): 100.0001 Hz 7e-7, 98 Hz 1.5e-6, 102 Hz
  9e-7, 100.3 Hz 7e-7, 76 Hz 1.6e-5, 350 Hz 7e-6; with 1.2 ms RMS stamp jitter 3.3e-4 (at
  350 Hz 4.6e-4); a 50 ms dropout bridged 1.3e-3 over the run (2.9e-3 in the hole), and
  1.7e-5 more than 0.1 s from it (the kernel's tails; the spline's were below 1e-6).
A one-sided stamp delay (host stamping) cannot be told from the sensor's time: its mean
stays in the de-jittered times, as a constant offset of that stream.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import signal

from ntv_ingest.timing import SampleClock

Array = npt.NDArray[np.float64]

PASS_FRACTION = 0.9           # flat to 90 % of the lower Nyquist frequency
STOP_DB = 140.0               # from that Nyquist frequency on
CHUNK = 4096                  # grid samples per kernel evaluation (memory)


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


def kernel(rate_hz: float, grid_rate_hz: float) -> tuple[float, float, float]:
    """Cutoff (Hz), half-width (s) and Kaiser beta of the resampling kernel."""
    nyquist = 0.5 * min(rate_hz, grid_rate_hz)
    numtaps, beta = signal.kaiserord(STOP_DB, (1 - PASS_FRACTION) * nyquist / (0.5 * rate_hz))
    return 0.5 * (1 + PASS_FRACTION) * nyquist, 0.5 * numtaps / rate_hz, float(beta)


def sinc_resample(x: Array, rate_hz: float, at_s: Array, grid_rate_hz: float) -> Array:
    """Uniform samples ``x`` (K, c) at k / ``rate_hz`` s -> values at ``at_s`` (G,) s."""
    fc, half, beta = kernel(rate_hz, grid_rate_hz)
    m = int(np.ceil(half * rate_hz)) + 1
    xp = np.pad(x, ((m, m), (0, 0)), mode='reflect', reflect_type='odd')
    taps = np.arange(-m + 1, m + 1)
    out = np.empty((at_s.size, x.shape[1]))
    for a in range(0, at_s.size, CHUNK):
        u = at_s[a:a + CHUNK] * rate_hz                       # in source samples
        idx = np.floor(u).astype(np.int64)[:, None] + taps
        dt = (u[:, None] - idx) / rate_hz
        r = np.clip(1 - (dt / half) ** 2, 0.0, None)
        w = np.sinc(2 * fc * dt) * np.i0(beta * np.sqrt(r)) * (np.abs(dt) < half)
        w /= w.sum(axis=1, keepdims=True)
        out[a:a + CHUNK] = np.einsum('gk,gkc->gc', w, xp[idx + m])
    return out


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
    x = bridge(clock, x)
    y = sinc_resample(x, clock.rate_hz, (grid_ns - clock.origin_ns) * 1e-9, grid_rate_hz)
    if quaternion is not None:
        q = y[:, quaternion]
        y[:, quaternion] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return y
