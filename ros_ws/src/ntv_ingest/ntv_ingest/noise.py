r"""The sensors' noise from the recording itself: ``estimate(streams)``.

A data sheet says what an IMU of the type does on a bench; on a vehicle (engine and road
vibration, another reading of the sheet, another unit) the level differs, by a factor
1.7 between two implementations of the same sheet already. So every white-noise level
of the sensor model is estimated from the data, and the sheet (or a vehicle file's
measured densities) is only the prior:

* **where**: in standstill segments when the runs have them (odometry speed below
  ``STANDSTILL_SPEED_MPS`` for at least ``STANDSTILL_MIN_S``: the vehicle does nothing,
  every reading is noise) from ``STANDSTILL_BAND_LOW_HZ``; otherwise in the band above
  the manoeuvre, ``NOISE_BAND_LOW_HZ`` up to ``NOISE_BAND_TOP`` of Nyquist: a driven
  vehicle's path and tilt hold little there (the driver tilts below ~1.5 Hz, the path's
  lateral acceleration changes over clothoids of >= 0.25 s, and the replay's inputs are
  low-passed at 8 Hz).
* **the vehicle's vibration is not noise**: a rough road's wheel-hop response (10-20 Hz)
  fills that band too (on the shipped test set the vertical accelerations hold 20x the
  sheet's level there), and read as noise it raises the floor in every band and hides
  the effects (notes/gap.md). The two are told apart by coherence: one sensor's noise
  is independent of every other unit's, while the vehicle's motion reaches all of them.
  So, run by run and in each frequency bin of ``SEGMENT_S`` segments, a channel's
  Fourier coefficients are regressed on those of the other units' channels
  (:func:`reference_channels`), and the level is what the regression leaves (the
  *conditioned spectrum*, Bendat & Piersol, Random Data, ch. 7). In a band of noise only
  the regression explains nothing and this is the plain level. Where the vibration
  dominates, what is left also holds the references' own noise that the regression
  carries in, |h|^2 N_ref for one reference (two sensors cannot tell whose noise it is):
  the level is an upper bound, which keeps the floor from being too low. The regression
  spends q degrees of freedom per run, so it is used only where more than
  ``COHERENT_SHARE_USED`` of the band is coherent (the plain level > 1.15x the sensor's);
  elsewhere (every null run measured) the plain level of the whole run is kept. Shipped test
  set: vertical accelerations 2.0x the sheet (12.8x from the whole band), lateral 3.4x
  and 1.9x (4.5x, 2.7x), roll rates 1.2x and 1.1x (1.5x); out-of-plane channels 1.0x.
* **how**: per bin the residual power over its degrees of freedom (per run K segments
  less q references, summed over runs; a Gamma variate of that shape), the median over
  the band's bins over the Gamma's median (the median ignores a resonance peak or a spur
  that covers less than half the band), i.e. the per-sample variance of the white part.
  A run too short for a channel's references (K - q < ``MIN_RESIDUAL_DOF``): no
  regression. The plain level (standstill segments, the odometry, a band of noise): the
  median of the Hann-windowed periodogram of the whole run or segment over ln 2 (shape 1).
* **prior**: the log level is the precision-weighted mean of the data's (the variance of
  the log of a median of n variates is 1 / (4 n (m f(m))^2), m the median, f the density;
  a quarter of it for the log of the sd, doubled for the Hann window's correlation of
  neighbouring bins) and the prior's (``PRIOR_LOG_SD``, a factor 3 at 1 sd: assumed);
  with hundreds of bins the data decide.

* **the orientation's error** is not white: an IMU's own attitude filter leaves a slow
  error (the sheet's static accuracy; a Gauss-Markov process of ``orientation_error_tau_s``
  in the sensor model) whose spectrum falls as 1/f^2 and, at 2-8 Hz, holds several times
  the quantisation's level; a recording's filter may leave 5x the sheet's there (a
  blind null case was called unexplained on the roll channels at 2-8 Hz for that). So
  per IMU the roll less its own integrated gyros (Euler rates of the sensor frame,
  trapezoidal), where the vehicle's motion cancels, is fitted from ``ORIENTATION_BAND_LOW_HZ``
  up by a white level plus a random walk's drive (Whittle likelihood, the prior as a
  log-normal penalty), the gyros' own integrated noise known from their level: the white
  level is ``<imu>.roll`` and the drive, at the sheet's correlation time, the slow error's
  level ``<imu>.roll_drift`` (only its drive shows above 1 Hz in runs of seconds).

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
from scipy import optimize, stats

from ntv_sim.sensors.models import SensorStreams, imu_spec, rpy_quaternion

Array = npt.NDArray[np.float64]
NOISE_BAND_LOW_HZ = 12.0
NOISE_BAND_TOP = 0.8             # of the Nyquist frequency (above: anti-alias filters)
STANDSTILL_SPEED_MPS = 0.05
STANDSTILL_MIN_S = 2.0
STANDSTILL_AVERAGE_S = 0.5
STANDSTILL_BAND_LOW_HZ = 1.0
PRIOR_LOG_SD = float(np.log(3.0))
MIN_BINS = 16                    # less information (bins x Gamma shape): the prior alone
SEGMENT_S = 0.64                 # 64 samples at 100 Hz: 18 bins of 1.6 Hz from 12 to 40 Hz
COHERENT_SHARE_USED = 0.25       # above: the plain level would be > 1.15x the sensor's
MIN_RESIDUAL_DOF = 4             # a run's segments less references: fewer, no regression
# The orientation's error from here up: above the slow error's corner (1 / (2 pi tau),
# < 0.1 Hz) so that it is a random walk, and where the integration's residue of the roll
# motion is < 1e-3 of it (trapezoid, 100 Hz).
ORIENTATION_BAND_LOW_HZ = 1.0
ORIENTATION_METHOD = 'roll less its integrated gyros'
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
    coherent_share: float = 0.0   # of the band's power: the vehicle's motion, not noise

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
                'bins': self.bins, 'coherent_share': self.coherent_share}


@dataclass(frozen=True)
class NoiseEstimate:
    """Every channel's level: ``channels['chassis.accel_y']``, ``'body.gyro_x'``,
    ``'chassis.roll'``, ``'potentiometer'``, ``'odometry.yaw_rate'``, ..."""

    channels: dict[str, ChannelNoise]
    imus: tuple[str, ...]

    def spec(self, prior: dict[str, Any]) -> dict[str, Any]:
        """The sensor spec ``prior`` with the estimated levels in place of its noise terms:
        per IMU and axis densities; the orientation's white noise (its level less the
        quantisation's) and its slow error's level; the potentiometer's and the odometry's
        white noise."""
        c = self.channels
        out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in prior.items()}
        overrides: dict[str, dict[str, Any]] = {}
        for name in self.imus:
            si = imu_spec(prior, name)
            o: dict[str, Any] = {
                'accel_noise_density_mps2_rthz': [c[f'{name}.accel_{a}'].density for a in AXES],
                'gyro_noise_density_radps_rthz': [c[f'{name}.gyro_{a}'].density for a in AXES]}
            quant = float(si['orientation_resolution_rad']) ** 2 / 12
            o['orientation_noise_rad'] = float(np.sqrt(max(c[f'{name}.roll'].sd ** 2 - quant,
                                                           0.0)))
            o['orientation_accuracy_rad'] = c[f'{name}.roll_drift'].sd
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


def _median_factor(shape: float) -> float:
    """Median of a Gamma variate of this shape and mean 1 (shape 1: ln 2)."""
    return float(stats.gamma.median(shape) / shape)


def _posterior(var: float, bins: int, prior_sd: float, shape: float = 1.0) -> float:
    """The level's sd per sample: data (a median over ``bins`` Gamma variates of this
    shape) and prior combined in log."""
    if bins * shape < MIN_BINS or var <= 0:
        return prior_sd
    if prior_sd <= 0:
        return float(np.sqrt(var))
    m = _median_factor(shape)
    mf = m * stats.gamma.pdf(m, shape, scale=1.0 / shape)
    w_data = 8.0 * bins * mf ** 2               # 1 / var(log sd) (module docstring)
    w_prior = 1.0 / PRIOR_LOG_SD ** 2
    log_sd = (w_data * 0.5 * np.log(var) + w_prior * np.log(prior_sd)) / (w_data + w_prior)
    return float(np.exp(log_sd))


def segment_spectra(x: Array, rate_hz: float, band_hz: tuple[float, float]) -> npt.NDArray:
    """Fourier coefficients (segments x bins in ``band_hz``) of ``x`` cut into
    non-overlapping ``SEGMENT_S`` segments (independent: no overlap), each with its linear
    trend removed and a Hann window, scaled so that white noise of variance s^2 per sample
    has mean power s^2 in every bin."""
    n = max(8, int(round(SEGMENT_S * rate_hz)))
    segs = np.asarray(x, float)[: x.size // n * n].reshape(-1, n)
    k = np.arange(n, dtype=float)
    if segs.shape[0]:
        slope, icpt = np.polyfit(k, segs.T, 1)
        segs = segs - np.outer(slope, k) - icpt[:, None]
    w = np.hanning(n)
    f = np.fft.rfftfreq(n, 1.0 / rate_hz)
    spec = np.fft.rfft(segs * w, axis=1) / np.sqrt(float(np.sum(w * w)))
    return spec[:, (f >= band_hz[0]) & (f <= band_hz[1])]


def incoherent_levels(spectra: dict[str, list[npt.NDArray]], refs: dict[str, list[str]]
                      ) -> dict[str, tuple[float, int, float]]:
    """Per channel of ``refs``: (the per-sample variance of the part of its band that is
    incoherent with its references, the bins, the Gamma shape of each bin's estimate);
    see the module docstring. ``spectra``: every channel's :func:`segment_spectra` per
    run (segments x bins). The regression is made run by run: a run's speed changes the
    vehicle's response and a recording's clock offset its phases, so one transfer per
    bin holds within a run, not across runs; each run's residual power keeps its K - q
    degrees of freedom and the runs' are summed."""
    out = {}
    for key, rk in refs.items():
        total = np.zeros(spectra[key][0].shape[1])
        dof = 0
        for r, y in enumerate(spectra[key]):
            y = y.T                                                   # bins x K
            if rk:
                a = np.stack([spectra[ref][r].T for ref in rk], axis=-1)   # bins x K x q
                aha = np.einsum('bkq,bkr->bqr', a.conj(), a)
                h = np.linalg.solve(aha, np.einsum('bkq,bk->bq', a.conj(), y)[..., None])
                y = y - np.einsum('bkq,bq->bk', a, h[..., 0])
            total += np.sum(np.abs(y) ** 2, axis=1)
            dof += y.shape[1] - len(rk)
        power = total / dof
        out[key] = (float(np.median(power) / _median_factor(dof)), power.size, float(dof))
    return out


def gauss_markov_drive(sigma: float, tau_s: float, rate_hz: float) -> float:
    """Per-sample drive variance of a Gauss-Markov process of level ``sigma`` and
    correlation time ``tau_s`` at ``rate_hz``: sigma^2 (1 - a^2), a = exp(-1 / (rate tau))."""
    a = np.exp(-1.0 / (rate_hz * tau_s))
    return float(sigma ** 2 * (1 - a * a))


def prior_levels(prior: dict[str, Any], imus: tuple[str, ...], rate_hz: float
                 ) -> dict[str, tuple[float, str]]:
    """Per-sample white level of every channel by the sensor spec ``prior``, and its unit."""
    out: dict[str, tuple[float, str]] = {}
    for name in imus:
        si = imu_spec(prior, name)
        acc = np.broadcast_to(np.asarray(si['accel_noise_density_mps2_rthz'], float), 3)
        gyr = np.broadcast_to(np.asarray(si['gyro_noise_density_radps_rthz'], float), 3)
        for j, a in enumerate(AXES):
            out[f'{name}.accel_{a}'] = (float(acc[j]) * np.sqrt(rate_hz / 2), 'm/s^2')
            out[f'{name}.gyro_{a}'] = (float(gyr[j]) * np.sqrt(rate_hz / 2), 'rad/s')
        out[f'{name}.roll'] = (float(np.hypot(float(si['orientation_noise_rad']),
                                              float(si['orientation_resolution_rad'])
                                              / np.sqrt(12))), 'rad')
        out[f'{name}.roll_drift'] = (float(si['orientation_accuracy_rad']), 'rad')
    pot = prior['potentiometer']
    out['potentiometer'] = (float(np.hypot(float(pot['noise_rad']),
                                           float(pot['resolution_rad']) / np.sqrt(12))), 'rad')
    od = prior['odom']
    out['odometry.speed'] = (float(od['speed_noise_mps']), 'm/s')
    out['odometry.yaw_rate'] = (float(od['yaw_rate_noise_radps']), 'rad/s')
    return out


def _imu_channel(i: int, what: str, j: int) -> Callable[[SensorStreams], Array]:
    """A reader of IMU ``i``'s channel: ``what`` 'linear_acceleration' or
    'angular_velocity', axis ``j``."""
    def read(s: SensorStreams) -> Array:
        return np.asarray(getattr(s.imus[i], what)[:, j], float)
    return read


def reference_channels(imus: tuple[str, ...]) -> dict[str, list[str]]:
    """Per grid-rate channel, the channels its band is regressed on: those of every
    other unit (the other IMUs' accelerometers and gyros, the potentiometer), whose
    noise is independent of its own. (An IMU's orientation is read against its own
    gyros instead: :func:`orientation_levels`.)"""
    unit = {f'{n}.{q}_{a}': n for n in imus for q in ('accel', 'gyro') for a in AXES}
    unit['potentiometer'] = 'potentiometer'
    return {key: [r for r, u in unit.items() if u != own] for key, own in unit.items()}


def orientation_error(imu: Any, rate_hz: float) -> Array:
    """The IMU's roll less the integral of its sensor frame's roll rate from its own
    gyros (ZYX Euler: phi' = w_x + tan(theta) (w_y sin(phi) + w_z cos(phi)), trapezoidal):
    the vehicle's motion cancels and the orientation's error is left, with the gyros'
    integrated noise (and a ramp of their bias)."""
    rpy = rpy_quaternion(imu.orientation)
    roll, pitch = np.unwrap(rpy[:, 0]), rpy[:, 1]
    w = np.asarray(imu.angular_velocity, float)
    rate = w[:, 0] + np.tan(pitch) * (w[:, 1] * np.sin(roll) + w[:, 2] * np.cos(roll))
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]))]) / rate_hz
    return np.asarray(roll - integral, float)


def orientation_levels(runs: Sequence[SensorStreams], i: int, rate_hz: float,
                       gyro_x_sd: float, prior: tuple[float, float], tau_s: float
                       ) -> tuple[float, float, int]:
    """(white variance per sample, the slow error's level sigma, bins) of IMU ``i``'s
    orientation from :func:`orientation_error` of ``runs``. Per bin the periodogram's
    mean is W + (D + G cos^2(w / 2)) / (2 sin(w / 2))^2: white W, the slow error's drive
    D (a random walk above its corner), the gyros' drive G = gyro_x_sd^2 / rate^2 through
    the trapezoid. W and D maximise the Whittle likelihood (halved: the Hann window's
    neighbouring bins are correlated) with log-normal priors at ``prior`` (white
    variance, sigma), ``PRIOR_LOG_SD`` on the sd; sigma = sqrt(D / (1 - a^2)) at the
    sheet's correlation time."""
    top = NOISE_BAND_TOP * rate_hz / 2
    ords, ws = [], []
    for s in runs:
        e = orientation_error(s.imus[i], rate_hz)
        ords.append(band_periodogram(e, rate_hz, (ORIENTATION_BAND_LOW_HZ, top)))
        f = np.fft.rfftfreq(e.size, 1.0 / rate_hz)
        ws.append(2 * np.pi * f[(f >= ORIENTATION_BAND_LOW_HZ) & (f <= top)] / rate_hz)
    p, w = np.concatenate(ords), np.concatenate(ws)
    if p.size < MIN_BINS:
        return prior[0], prior[1], int(p.size)
    walk = 1.0 / (2 * np.sin(w / 2)) ** 2
    gyro = (gyro_x_sd / rate_hz) ** 2 * np.cos(w / 2) ** 2 * walk
    drive0 = max(gauss_markov_drive(prior[1], tau_s, rate_hz), 1e-30)
    u0 = np.log([max(prior[0], 1e-30), drive0])
    prior_var = (2 * PRIOR_LOG_SD) ** 2               # of the log of a variance

    def cost(u: Array) -> tuple[float, Array]:
        white, drive = np.exp(u)
        m = white + drive * walk + gyro
        r = p / m
        grad_log_m = np.stack([white / m, drive * walk / m])
        nll = 0.5 * float(np.sum(np.log(m) + r))
        g = 0.5 * grad_log_m @ (1.0 - r)
        return nll + float(np.sum((u - u0) ** 2)) / (2 * prior_var), g + (u - u0) / prior_var
    res = optimize.minimize(cost, u0, jac=True, method='L-BFGS-B')
    white, drive = np.exp(res.x)
    return (float(white), float(np.sqrt(drive / gauss_markov_drive(1.0, tau_s, rate_hz))),
            int(p.size))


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
    grid: dict[str, Callable[[SensorStreams], Array]] = {}
    for i, name in enumerate(imus):
        for j, a in enumerate(AXES):
            grid[f'{name}.accel_{a}'] = _imu_channel(i, 'linear_acceleration', j)
            grid[f'{name}.gyro_{a}'] = _imu_channel(i, 'angular_velocity', j)
    grid['potentiometer'] = lambda s: s.tilt
    odometry: dict[str, Callable[[SensorStreams], Array]] = {
        'odometry.speed': lambda s: s.odom_speed, 'odometry.yaw_rate': lambda s: s.odom_yaw_rate}
    channels: dict[str, ChannelNoise] = {}

    def add(key: str, r: float, var: float, bins: int, shape: float, method: str,
            coherent: float = 0.0) -> None:
        p_sd, unit = priors[key]
        sd = _posterior(var, bins, p_sd, shape)
        used = bins * shape >= MIN_BINS and var > 0
        channels[key] = ChannelNoise(sd, p_sd, r, unit, method if used else 'prior', bins,
                                     coherent if used else 0.0)

    def periodogram_level(key: str, read: Callable[[SensorStreams], Array], r: float,
                          parts: list[list[Any]], low_hz: float, method: str,
                          coherent: float = 0.0) -> None:
        top = NOISE_BAND_TOP * r / 2
        ords = [band_periodogram(np.asarray(read(s), float)[part], r, (low_hz, top))
                for s, ps in zip(runs, parts) for part in ps]
        p = np.concatenate(ords) if ords else np.zeros(0)
        add(key, r, float(np.median(p) / np.log(2.0)) if p.size else 0.0, int(p.size), 1.0,
            method, coherent)

    def orientation() -> None:
        """Each IMU's orientation, against its gyro_x's level (estimated first)."""
        for i, name in enumerate(imus):
            si = imu_spec(prior, name)
            white, sigma, bins = orientation_levels(
                runs, i, rate, channels[f'{name}.gyro_x'].sd,
                (priors[f'{name}.roll'][0] ** 2, priors[f'{name}.roll_drift'][0]),
                float(si['orientation_error_tau_s']))
            method = ORIENTATION_METHOD if bins >= MIN_BINS else 'prior'
            for key, sd in ((f'{name}.roll', np.sqrt(white)), (f'{name}.roll_drift', sigma)):
                channels[key] = ChannelNoise(float(sd), priors[key][0], rate, 'rad', method,
                                             bins)

    still = [standstill_segments(s) for s in runs]
    if any(still):
        # at standstill every reading is noise: the runs' standstill segments, all bands
        masks = [[(s.odom_t >= s.t[sl.start]) & (s.odom_t <= s.t[sl.stop - 1]) for sl in segs]
                 for s, segs in zip(runs, still)]
        for key, read in grid.items():
            periodogram_level(key, read, rate, [list(x) for x in still],
                              STANDSTILL_BAND_LOW_HZ, 'standstill')
        for key, read in odometry.items():
            periodogram_level(key, read, odom_rate, masks, STANDSTILL_BAND_LOW_HZ, 'standstill')
        orientation()
        return NoiseEstimate(channels, imus)
    band = (NOISE_BAND_LOW_HZ, NOISE_BAND_TOP * rate / 2)
    spectra = {key: [segment_spectra(np.asarray(read(s), float), rate, band) for s in runs]
               for key, read in grid.items()}
    refs = reference_channels(imus)
    segments = min(x.shape[0] for x in next(iter(spectra.values())))
    # too short a run to regress on that many: the plain level
    refs = {key: r if segments - len(r) >= MIN_RESIDUAL_DOF else [] for key, r in refs.items()}
    plain = incoherent_levels(spectra, {key: [] for key in refs})
    levels = incoherent_levels(spectra, refs)
    whole = [[slice(None)] for _ in runs]
    for key, (var, bins, shape) in levels.items():
        share = float(np.clip(1.0 - var / plain[key][0], 0.0, 1.0)) if plain[key][0] > 0 else 0.0
        if share > COHERENT_SHARE_USED:
            add(key, rate, var, bins, shape, 'band above the manoeuvre, vibration removed',
                share)
        else:
            periodogram_level(key, grid[key], rate, whole, NOISE_BAND_LOW_HZ,
                              'band above the manoeuvre', share)
    for key, read in odometry.items():
        periodogram_level(key, read, odom_rate, whole, NOISE_BAND_LOW_HZ,
                          'band above the manoeuvre')
    orientation()
    return NoiseEstimate(channels, imus)
