"""The paper's 3 Hz low-pass on the accelerations and theta_d (seed 000 section VI).

The paper names neither the type nor the order. Choice: a 2nd-order Butterworth,
second-order sections. Reasons (notes/estimation.md): maximally flat pass band, so the
0.2-1 Hz manoeuvre content passes unscaled; 2nd order is the lowest that still takes
the wheel-hop band (~20 Hz, the side wheel on its tire) down by 33 dB; its group delay
at low frequency, sqrt(2) / (2 pi f_c) = 75 ms at 3 Hz, is the smallest of the flat
designs of that attenuation (a 4th order doubles it).

``LowPass`` is causal and carries its state sample by sample (the node runs the same
recursion in :mod:`.online_kernel`): each second-order section through scipy's
``lfilter`` with its ``zi`` state.
``filter_offline`` runs the same recursion over whole arrays (``sosfilt``; the two agree
to rounding), or forward and backward (``zero_phase=True``: sosfiltfilt, no lag, squared
magnitude). Both start in the steady state of the first input (scipy's sosfilt_zi
scaled), so no start-up transient.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import signal

from ntv_estimation.errors import ConfigError

Array = npt.NDArray[np.float64]


def design(cutoff_hz: float = 3.0, rate_hz: float = 100.0, order: int = 2) -> Array:
    """Butterworth low-pass as second-order sections."""
    if not (np.isfinite(cutoff_hz) and np.isfinite(rate_hz) and 0 < cutoff_hz < rate_hz / 2):
        raise ConfigError(f'cutoff must be in (0, rate/2) = (0, {rate_hz / 2}) Hz, '
                          f'got {cutoff_hz}')
    if not 1 <= int(order) <= 8:
        raise ConfigError(f'order must be 1..8, got {order}')
    return np.asarray(signal.butter(int(order), cutoff_hz, fs=rate_hz, output='sos'))


class LowPass:
    """Causal, state-carrying filter of a vector of channels, one sample per call."""

    def __init__(self, channels: int, cutoff_hz: float = 3.0, rate_hz: float = 100.0,
                 order: int = 2) -> None:
        self.sos = design(cutoff_hz, rate_hz, order)
        self.channels = int(channels)
        self._zi_unit = signal.sosfilt_zi(self.sos)             # (sections, 2)
        self._z: Array | None = None

    def step(self, x: Array) -> Array:
        """Filter one sample (channels,) and return the filtered sample."""
        y = np.asarray(x, dtype=float).reshape(1, self.channels)
        if self._z is None:
            self._z = self._zi_unit[:, :, None] * y
        # each section through lfilter with its zi: sosfilt's recursion, without its
        # per-call validation (the node calls this 100 times a second)
        for s, section in enumerate(self.sos):
            y, self._z[s] = signal.lfilter(section[:3], section[3:], y, axis=0, zi=self._z[s])
        return np.asarray(y[0])


def filter_offline(x: Array, cutoff_hz: float = 3.0, rate_hz: float = 100.0,
                   order: int = 2, zero_phase: bool = False) -> Array:
    """Filter (N, channels) along axis 0; causal from the first sample's steady state."""
    x = np.asarray(x, dtype=float)
    sos = design(cutoff_hz, rate_hz, order)
    if zero_phase:
        return np.asarray(signal.sosfiltfilt(sos, x, axis=0))
    zi = signal.sosfilt_zi(sos)
    z0 = zi[:, :, None] * x[0][None, None, :] if x.ndim == 2 else zi * x[0]
    y, _ = signal.sosfilt(sos, x, axis=0, zi=z0)
    return np.asarray(y)
