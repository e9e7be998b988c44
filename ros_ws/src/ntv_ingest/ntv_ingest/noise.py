r"""The sensors' noise from the recording itself: ``estimate(streams)``.

A data sheet says what an IMU of the type does on a bench; on a vehicle (engine and road
vibration, another reading of the sheet, another unit) the level differs, by a factor
1.7 between two implementations of the same sheet already. So every white-noise level
of the sensor model is estimated from the data, and the sheet (or a vehicle file's
measured densities) is only the prior:

* **where**: in standstill segments when the run has them (odometry speed below
  ``STANDSTILL_SPEED_MPS`` for at least ``STANDSTILL_MIN_S``: the vehicle does nothing,
  every reading is noise) from ``STANDSTILL_BAND_LOW_HZ``; otherwise in the band above
  the manoeuvre, ``NOISE_BAND_LOW_HZ`` up to ``NOISE_BAND_TOP`` of Nyquist: a driven
  vehicle's path and tilt hold nothing there (the driver tilts below ~1.5 Hz, the path's
  lateral acceleration changes over clothoids of >= 0.25 s, and the replay's inputs are
  low-passed at 8 Hz), so what a sensor reads there is its noise. What a real effect puts
  there is read as noise too: a road's wheel-hop response (10-20 Hz) raises the estimated
  level (notes/gap.md, "What a run must hold").
* **how**: the median of the Hann-windowed periodogram over the band, over ln 2 (the
  periodogram of white noise of variance s^2 per sample is s^2 times an exponential
  variate; the median ignores a resonance peak or a spur that covers less than half the
  band), i.e. the per-sample variance of the white part.
* **prior**: the log level is the precision-weighted mean of the data's (variance of the
  log of a median of n exponential variates is 1 / (n ln^2 2); a quarter of it for the
  log of the sd, doubled for the Hann window's correlation of neighbouring bins) and the prior's
  (``PRIOR_LOG_SD``, a factor 3 at 1 sd: assumed); with hundreds of bins the data decide.

Levels are reported per sample (the grid's rate) and, for the accelerometers and gyros,
as densities (per sqrt(Hz): s / sqrt(rate / 2)), beside the prior's. :meth:`NoiseEstimate.spec`
turns them into a sensor spec (``ntv_sim.sensors.models``) for a Monte Carlo of the run.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_sim.sensors.models import SensorStreams, imu_spec, rpy_quaternion

Array = npt.NDArray[np.float64]
NOISE_BAND_LOW_HZ = 12.0
NOISE_BAND_TOP = 0.8             # of the Nyquist frequency (above: anti-alias filters)
STANDSTILL_SPEED_MPS = 0.05
STANDSTILL_MIN_S = 2.0
STANDSTILL_AVERAGE_S = 0.5
STANDSTILL_BAND_LOW_HZ = 1.0
PRIOR_LOG_SD = float(np.log(3.0))
MIN_BINS = 16                    # fewer bins in the band: the prior alone
AXES = ('x', 'y', 'z')


@dataclass(frozen=True)
class ChannelNoise:
    """The white-noise level of one channel: per sample (``sd``) and as a density."""

    sd: float                 # per sample at the stream's rate, in the channel's unit
    prior_sd: float           # the prior's (data sheet or vehicle file), same unit
    rate_hz: float
    unit: str
    method: str               # 'standstill' | 'band above the manoeuvre' | 'prior'
    bins: int

    @property
    def density(self) -> float:
        """unit / sqrt(Hz) (white noise of this sd per sample at this rate)."""
        return self.sd / np.sqrt(self.rate_hz / 2)

    @property
    def prior_density(self) -> float:
        return self.prior_sd / np.sqrt(self.rate_hz / 2)

    @property
    def ratio(self) -> float:
        """Estimated over prior level."""
        return self.sd / self.prior_sd if self.prior_sd > 0 else float('inf')

    def to_json(self) -> dict[str, Any]:
        return {'sd': self.sd, 'prior_sd': self.prior_sd, 'density': self.density,
                'prior_density': self.prior_density,
                'ratio': self.ratio if self.prior_sd > 0 else None,   # JSON has no inf
                'unit': self.unit, 'rate_hz': self.rate_hz, 'method': self.method,
                'bins': self.bins}


@dataclass(frozen=True)
class NoiseEstimate:
    """Every channel's level: ``channels['chassis.accel_y']``, ``'body.gyro_x'``,
    ``'chassis.roll'``, ``'potentiometer'``, ``'odometry.yaw_rate'``, ..."""

    channels: dict[str, ChannelNoise]
    imus: tuple[str, ...]

    def spec(self, prior: dict[str, Any]) -> dict[str, Any]:
        """The sensor spec ``prior`` with the estimated levels in place of its white-noise
        terms: per IMU and axis densities; the orientation's excess over the prior's level
        as white noise (or its Gauss-Markov level scaled down when below it); the
        potentiometer's and the odometry's white noise."""
        c = self.channels
        out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in prior.items()}
        overrides: dict[str, dict[str, Any]] = {}
        for name in self.imus:
            si = imu_spec(prior, name)
            o: dict[str, Any] = {
                'accel_noise_density_mps2_rthz': [c[f'{name}.accel_{a}'].density for a in AXES],
                'gyro_noise_density_radps_rthz': [c[f'{name}.gyro_{a}'].density for a in AXES]}
            roll = c[f'{name}.roll']
            quant = float(si['orientation_resolution_rad']) ** 2 / 12
            gm = max(roll.prior_sd ** 2 - quant - float(si['orientation_noise_rad']) ** 2,
                     1e-30)
            excess = roll.sd ** 2 - roll.prior_sd ** 2
            if excess >= 0:
                o['orientation_noise_rad'] = float(np.sqrt(
                    float(si['orientation_noise_rad']) ** 2 + excess))
            else:
                scale = np.sqrt(max(roll.sd ** 2 - quant, 0.1 * gm) / gm)
                o['orientation_accuracy_rad'] = float(si['orientation_accuracy_rad']) * scale
            overrides[name] = o
        out['imu_overrides'] = overrides
        pot = prior['potentiometer']
        out['potentiometer'] = {**pot, 'noise_rad': float(np.sqrt(max(
            c['potentiometer'].sd ** 2 - float(pot['resolution_rad']) ** 2 / 12, 0.0)))}
        out['odom'] = {**prior['odom'], 'speed_noise_mps': c['odometry.speed'].sd,
                       'yaw_rate_noise_radps': c['odometry.yaw_rate'].sd}
        return out

    def to_json(self) -> dict[str, Any]:
        return {k: v.to_json() for k, v in self.channels.items()}


def band_periodogram(x: Array, rate_hz: float, band_hz: tuple[float, float]) -> Array:
    """The Hann-windowed periodogram of ``x`` (1-D, a linear trend removed) over
    ``band_hz``, scaled so that white noise of variance s^2 per sample has mean s^2."""
    n = x.size
    if n < 8:
        return np.zeros(0)
    k = np.arange(n, dtype=float)
    x = x - np.polyval(np.polyfit(k, x, 1), k)
    w = np.hanning(n)
    p = np.abs(np.fft.rfft(x * w)) ** 2 / float(np.sum(w * w))
    f = np.fft.rfftfreq(n, 1.0 / rate_hz)
    return np.asarray(p[(f >= band_hz[0]) & (f <= band_hz[1])], dtype=np.float64)


def standstill_segments(streams: SensorStreams) -> list[slice]:
    """Runs of grid samples at standstill (odometry speed, averaged over
    ``STANDSTILL_AVERAGE_S`` so that its noise does not break a segment, below
    STANDSTILL_SPEED_MPS) that last at least STANDSTILL_MIN_S."""
    t = streams.t
    if streams.odom_t.size < 2:
        return []
    rate = 1.0 / float(t[1] - t[0])
    speed = np.interp(t, streams.odom_t, streams.odom_speed)
    width = max(1, int(round(STANDSTILL_AVERAGE_S * rate)))
    still = np.abs(np.convolve(speed, np.ones(width) / width, 'same')) < STANDSTILL_SPEED_MPS
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]])))
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2])
            if (b - a) / rate >= STANDSTILL_MIN_S]


def _posterior(var: float, bins: int, prior_sd: float) -> float:
    """The level's sd per sample: data and prior combined in log."""
    if bins < MIN_BINS or var <= 0:
        return prior_sd
    if prior_sd <= 0:
        return float(np.sqrt(var))
    w_data = 2.0 * bins * np.log(2.0) ** 2      # 1 / var(log sd) (module docstring)
    w_prior = 1.0 / PRIOR_LOG_SD ** 2
    log_sd = (w_data * 0.5 * np.log(var) + w_prior * np.log(prior_sd)) / (w_data + w_prior)
    return float(np.exp(log_sd))


def _gm_high_band(sigma: float, tau_s: float, rate_hz: float, f_hz: float) -> float:
    """Per-bin variance of the sheet's Gauss-Markov orientation error at f: its drive
    sigma^2 (1 - a^2) over |1 - a exp(-i w)|^2."""
    a = np.exp(-1.0 / (rate_hz * tau_s))
    w = 2 * np.pi * f_hz / rate_hz
    return float(sigma ** 2 * (1 - a * a) / abs(1 - a * np.exp(-1j * w)) ** 2)


def prior_levels(prior: dict[str, Any], imus: tuple[str, ...], rate_hz: float
                 ) -> dict[str, tuple[float, str]]:
    """Per-sample white level of every channel by the sensor spec ``prior``, and its unit."""
    out: dict[str, tuple[float, str]] = {}
    band_mid = 0.5 * (NOISE_BAND_LOW_HZ + NOISE_BAND_TOP * rate_hz / 2)
    for name in imus:
        si = imu_spec(prior, name)
        acc = np.broadcast_to(np.asarray(si['accel_noise_density_mps2_rthz'], float), 3)
        gyr = np.broadcast_to(np.asarray(si['gyro_noise_density_radps_rthz'], float), 3)
        for j, a in enumerate(AXES):
            out[f'{name}.accel_{a}'] = (float(acc[j]) * np.sqrt(rate_hz / 2), 'm/s^2')
            out[f'{name}.gyro_{a}'] = (float(gyr[j]) * np.sqrt(rate_hz / 2), 'rad/s')
        roll = (float(si['orientation_resolution_rad']) ** 2 / 12
                + float(si['orientation_noise_rad']) ** 2
                + _gm_high_band(float(si['orientation_accuracy_rad']),
                                float(si['orientation_error_tau_s']), rate_hz, band_mid))
        out[f'{name}.roll'] = (float(np.sqrt(roll)), 'rad')
    pot = prior['potentiometer']
    out['potentiometer'] = (float(np.hypot(float(pot['noise_rad']),
                                           float(pot['resolution_rad']) / np.sqrt(12))), 'rad')
    od = prior['odom']
    out['odometry.speed'] = (float(od['speed_noise_mps']), 'm/s')
    out['odometry.yaw_rate'] = (float(od['yaw_rate_noise_radps']), 'rad/s')
    return out


def _imu_channel(i: int, what: str, j: int) -> Callable[[SensorStreams], Array]:
    """A reader of IMU ``i``'s channel: ``what`` 'linear_acceleration' or
    'angular_velocity' axis ``j``, or 'roll' (of its orientation)."""
    def read(s: SensorStreams) -> Array:
        imu = s.imus[i]
        if what == 'roll':
            return np.asarray(np.unwrap(rpy_quaternion(imu.orientation)[:, 0]), float)
        return np.asarray(getattr(imu, what)[:, j], float)
    return read


def estimate(runs: Sequence[SensorStreams], prior: dict[str, Any]) -> NoiseEstimate:
    """The noise level of every channel, pooled over ``runs`` (the same sensors; see the
    module docstring); ``prior``: the sensor spec whose levels are the prior (data sheet
    or vehicle file). The runs share their grid rate and IMUs."""
    if not runs:
        raise ValueError('a noise estimate needs at least one run')
    first = runs[0]
    rate = 1.0 / float(first.t[1] - first.t[0])
    odom = [s for s in runs if s.odom_t.size > 1]
    odom_rate = 1.0 / float(np.median(np.diff(odom[0].odom_t))) if odom else rate
    imus = tuple(i.name for i in first.imus)
    priors = prior_levels(prior, imus, rate)
    # per run, the pieces of it the levels are read from, and how
    pieces = []
    for s in runs:
        segs = standstill_segments(s)
        if segs:
            t0, t1 = s.t[[sl.start for sl in segs]], s.t[[sl.stop - 1 for sl in segs]]
            pieces.append((segs, [(s.odom_t >= a) & (s.odom_t <= b) for a, b in zip(t0, t1)],
                           (STANDSTILL_BAND_LOW_HZ, 'standstill')))
        else:
            pieces.append(([slice(None)], [np.ones(s.odom_t.size, bool)],
                           (NOISE_BAND_LOW_HZ, 'band above the manoeuvre')))
    channels: dict[str, ChannelNoise] = {}

    def add(key: str, read: Callable[[SensorStreams], Array], r: float, on_odom: bool) -> None:
        p_sd, unit = priors[key]
        ords, methods = [], set()
        for s, (segs, masks, (low, method)) in zip(runs, pieces):
            x = np.asarray(read(s), float)
            for part in (masks if on_odom else segs):
                ords.append(band_periodogram(x[part], r, (low, NOISE_BAND_TOP * r / 2)))
            methods.add(method)
        p = np.concatenate(ords) if ords else np.zeros(0)
        var = float(np.median(p) / np.log(2.0)) if p.size else 0.0
        sd = _posterior(var, p.size, p_sd)
        method = ' and '.join(sorted(methods)) if p.size >= MIN_BINS and var > 0 else 'prior'
        channels[key] = ChannelNoise(sd, p_sd, r, unit, method, int(p.size))
    for i, name in enumerate(imus):
        for j, a in enumerate(AXES):
            add(f'{name}.accel_{a}', _imu_channel(i, 'linear_acceleration', j), rate, False)
            add(f'{name}.gyro_{a}', _imu_channel(i, 'angular_velocity', j), rate, False)
        add(f'{name}.roll', _imu_channel(i, 'roll', 0), rate, False)
    add('potentiometer', lambda s: s.tilt, rate, False)
    add('odometry.speed', lambda s: s.odom_speed, odom_rate, True)
    add('odometry.yaw_rate', lambda s: s.odom_yaw_rate, odom_rate, True)
    return NoiseEstimate(channels, imus)
