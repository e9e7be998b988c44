r"""Where the gap lies: the residual of the measurement against the nominal replay.

Residual r = measured - predicted (:func:`ntv_sim.replay.predict`, the nominal roll-plane
model driven by the measured theta_d and odometry). It is judged against a *floor*, the
power spectral density of what the residual would be with a perfect model:

* the sensor chain, by Monte Carlo: the nominal prediction (the model driven by what the
  run measured) is measured again with the sensor error model whose white-noise levels
  were estimated from the recordings themselves (:mod:`ntv_ingest.noise`: IMU densities
  per axis, orientation, potentiometer and odometry noise; the data sheet or the vehicle
  file is the prior), replayed, and differenced; its periodogram, smoothed over
  log-spaced frequency bands and pooled over runs, is the floor of every bin except DC;
* DC (a constant over the run): the per-run accelerometer and gyro bias and the
  orientation error's low-frequency level of the sensor spec (a single run cannot tell a
  bias from the truth), analytically;
* the nominal model's own uncertainty: ``MODEL_UNCERTAINTY`` (2 %) of the predicted
  signal's smoothed spectrum, i.e. the calibration-level error of Table III-VI numbers
  (masses known to about 2 %), which no effect should be blamed for.

Dividing the residual's DFT by the floor's square root *whitens* it: |z|^2 has mean 1 per
bin when nothing is missing, and chi^2 = sum |z|^2 is the statistic of every test here
(the Whittle approximation of the Gaussian likelihood of a coloured residual).

Conventions: signals (N, S) on the IMU grid; the first and last ``TRIM_S`` seconds are
left out (replay filter edges); DFTs are ``rfft(x) / sqrt(N)``.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats

from ntv_sim.replay import MeasuredRun, zero_phase_lowpass
from ntv_sim.sensors import models as sensors

Array = npt.NDArray[np.float64]
SIGNALS = ('roll_m_b1', 'roll_m_b2', 'gyro_x_m_b1', 'gyro_x_m_b2', 'gyro_y_m_b1',
           'gyro_y_m_b2', 'accel_y_m_b1', 'accel_y_m_b2', 'accel_z_m_b1', 'accel_z_m_b2')
SIGNAL_UNITS = {'roll': 'rad', 'gyro': 'rad/s', 'accel': 'm/s^2'}
PHASES = ('lead_in', 'turn_left', 'turn_right', 'transition', 'straight', 'lead_out')
BANDS_HZ = ((0.0, 0.5), (0.5, 2.0), (2.0, 8.0), (8.0, np.inf))
TRIM_S = 1.0
# Phases from the measured path (phase_labels): turning where the lateral acceleration
# v r, low-passed at PHASE_CUTOFF_HZ, exceeds TURN_MPS2 (assumed: a driver tilts for
# 0.3 m/s^2, 1.7 deg of balance lean; the slalom's arcs are 0.9-2.6 m/s^2) for at least
# MIN_TURN_S; a reversal (a turn followed within MAX_REVERSAL_S by one the other way) is
# the transition, +- TRANSITION_M of path around its zero crossing (the paper's arc switch).
TURN_MPS2 = 0.3
PHASE_CUTOFF_HZ = 2.0
MIN_TURN_S = 0.5
MAX_REVERSAL_S = 1.0
TRANSITION_M = 2.0
MODEL_UNCERTAINTY = 0.02
N_SMOOTH = 28                 # log-spaced smoothing bands of the floor
LJUNG_BOX_LAGS = 20
XCORR_LAGS = 25


def signals(streams: sensors.SensorStreams) -> Array:
    """The compared signals, (N, len(SIGNALS)): m_b1 = chassis IMU, m_b2 = body IMU."""
    by = {imu.name: imu for imu in streams.imus}
    cols = {}
    for imu_name, body in (('chassis', 'm_b1'), ('body', 'm_b2')):
        imu = by[imu_name]
        cols[f'roll_{body}'] = sensors.rpy_quaternion(imu.orientation)[:, 0]
        cols[f'gyro_x_{body}'] = imu.angular_velocity[:, 0]
        cols[f'gyro_y_{body}'] = imu.angular_velocity[:, 1]
        cols[f'accel_y_{body}'] = imu.linear_acceleration[:, 1]
        cols[f'accel_z_{body}'] = imu.linear_acceleration[:, 2]
    return np.column_stack([cols[s] for s in SIGNALS])


def trim_slice(t: Array) -> slice:
    rate = 1.0 / float(t[1] - t[0])
    k = int(round(TRIM_S * rate))
    return slice(k, t.size - k)


def _runs(x: Array) -> list[tuple[int, int, int]]:
    """(value, start, stop) of each run of equal values of an integer array."""
    edges = np.flatnonzero(np.diff(x)) + 1
    starts = np.concatenate([[0], edges])
    stops = np.concatenate([edges, [x.size]])
    return [(int(x[a]), int(a), int(b)) for a, b in zip(starts, stops)]


def phase_labels(run: MeasuredRun) -> Array:
    """Phase index (into PHASES) of every sample, from the measured path alone: the
    odometry's speed and yaw rate (any course: a slalom, a lane change, a steady turn,
    free driving; see the constants above). Before the first turn ``lead_in``, after the
    last ``lead_out``; turns by direction; a straight between turns ``straight``."""
    lat = zero_phase_lowpass(run.speed * run.yaw_rate, run.rate_hz, PHASE_CUTOFF_HZ)
    turn = (np.sign(lat) * (np.abs(lat) > TURN_MPS2)).astype(int)
    min_len = int(round(MIN_TURN_S * run.rate_hz))
    for v, a, b in _runs(turn):
        if v and b - a < min_len:
            turn[a:b] = 0
    turning = np.flatnonzero(turn)
    out = np.full(turn.size, PHASES.index('straight'))
    out[turn > 0] = PHASES.index('turn_left')
    out[turn < 0] = PHASES.index('turn_right')
    if turning.size == 0:
        return out
    out[:turning[0]] = PHASES.index('lead_in')
    out[turning[-1] + 1:] = PHASES.index('lead_out')
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (run.speed[1:] + run.speed[:-1])
                                            / run.rate_hz)])
    segs = [(v, a, b) for v, a, b in _runs(turn) if v]
    for (v1, _, b1), (v2, a2, _) in zip(segs, segs[1:]):
        if v1 != v2 and (a2 - b1) / run.rate_hz <= MAX_REVERSAL_S:
            cross = b1 + int(np.argmin(np.abs(lat[b1:a2 + 1])))
            out[np.abs(dist - dist[cross]) < TRANSITION_M] = PHASES.index('transition')
    return out


def dft(x: Array) -> Array:
    return np.fft.rfft(x, axis=0) / np.sqrt(x.shape[0])


def idft(z: Array, n: int) -> Array:
    return np.fft.irfft(z * np.sqrt(n), n=n, axis=0)


def freqs(n: int, rate_hz: float) -> Array:
    return np.asarray(np.fft.rfftfreq(n, 1.0 / rate_hz), dtype=np.float64)


def smooth_edges(rate_hz: float) -> Array:
    return np.concatenate([[0.0], np.geomspace(0.04, rate_hz / 2 * 1.0001, N_SMOOTH)])


def band_mean(power: Array, f: Array, edges: Array) -> Array:
    """Mean of power (F, S) over the bands of ``edges`` (DC excluded); NaN where empty."""
    idx = np.clip(np.searchsorted(edges, f, side='right') - 1, 0, len(edges) - 2)
    out = np.full((len(edges) - 1, power.shape[1]), np.nan)
    for b in range(len(edges) - 1):
        m = (idx == b) & (f > 0)
        if m.any():
            out[b] = power[m].mean(0)
    return out


def expand(bands: Array, f: Array, edges: Array) -> Array:
    """Per-bin values from band values (empty bands filled from their neighbours)."""
    centres = np.sqrt(np.maximum(edges[:-1], 1e-3) * edges[1:])
    out = np.empty((f.size, bands.shape[1]))
    for j in range(bands.shape[1]):
        ok = np.isfinite(bands[:, j])
        out[:, j] = np.exp(np.interp(np.log(np.maximum(f, 1e-3)), np.log(centres[ok]),
                                     np.log(np.maximum(bands[ok, j], 1e-30))))
    return out


SIGNAL_IMU = {'m_b1': 'chassis', 'm_b2': 'body'}


def dc_variance(n: int, rate_hz: float, spec: dict[str, Any]) -> Array:
    """Variance of the normalised DC bin from the per-run sensor errors of ``spec`` (the
    per-run bias and the orientation error's slow level)."""
    out = []
    for name in SIGNALS:
        si = sensors.imu_spec(spec, SIGNAL_IMU[name[-4:]])
        if name.startswith('roll'):
            a = np.exp(-1.0 / (rate_hz * float(si['orientation_error_tau_s'])))
            s_or = float(si['orientation_accuracy_rad']) ** 2 * (1 + a) / (1 - a)
            out.append(min(s_or, n * float(si['orientation_accuracy_rad']) ** 2))
        elif name.startswith('gyro'):
            out.append(n * float(si['gyro_bias_radps']) ** 2)
        else:
            out.append(n * float(si['accel_bias_mps2']) ** 2)
    return np.array(out)


@dataclass(frozen=True)
class Floor:
    """The residual floor: smoothed PSD of the sensor-chain residual (per band, signal),
    and the sensor spec of its DC bin."""

    edges: Array           # smoothing band edges, Hz
    psd: Array             # (bands, S): mean |z|^2 per bin of the Monte Carlo residual
    rate_hz: float
    spec: dict[str, Any]

    @classmethod
    def from_residuals(cls, residuals: Sequence[Array], rate_hz: float,
                       spec: dict[str, Any]) -> Floor:
        edges = smooth_edges(rate_hz)
        acc = []
        for r in residuals:
            r = r - r.mean(0)
            acc.append(band_mean(np.abs(dft(r)) ** 2, freqs(r.shape[0], rate_hz), edges))
        arr = np.array(acc)
        ok = np.isfinite(arr).any(0)
        psd = np.full(arr.shape[1:], np.nan)
        psd[ok] = np.nanmean(arr[:, ok], 0)
        return cls(edges, psd, rate_hz, spec)

    def per_bin(self, n: int, predicted: Array | None = None) -> Array:
        """Variance of every DFT bin of an n-sample residual, (F, S)."""
        f = freqs(n, self.rate_hz)
        s = expand(self.psd, f, self.edges)
        s[0] = dc_variance(n, self.rate_hz, self.spec)
        if predicted is not None:
            p = predicted - predicted.mean(0)
            model = band_mean(np.abs(dft(p)) ** 2, f, self.edges)
            mb = expand(np.where(np.isfinite(model), model, np.nan), f, self.edges)
            s = s + MODEL_UNCERTAINTY ** 2 * mb
            mean = predicted.mean(0) * np.sqrt(n)
            dc_model = (MODEL_UNCERTAINTY * mean) ** 2
            dc_model[[SIGNALS.index('accel_z_m_b1'), SIGNALS.index('accel_z_m_b2')]] = 0.0
            s[0] = s[0] + dc_model
        return s


@dataclass
class Block:
    """One run's residual, its floor and its whitened DFT (the unit of every fit)."""

    name: str
    measured: Array        # (N, S) trimmed
    predicted: Array       # (N, S) nominal, trimmed
    floor_var: Array       # (F, S)
    phase: Array           # (N,) phase index
    lateral_mps2: Array    # (N,) odometry speed x yaw rate (the model's input)
    theta: Array           # (N,) potentiometer
    rate_hz: float
    mc: Array | None = None   # (N, S) the Monte Carlo residual of this run (the floor's draw)

    @property
    def n(self) -> int:
        return self.measured.shape[0]

    def whiten(self, x: Array) -> Array:
        return dft(x) / np.sqrt(self.floor_var)

    def z_residual(self, predicted: Array | None = None) -> Array:
        return self.whiten(self.measured - (self.predicted if predicted is None else predicted))


def make_block(run: MeasuredRun, measured_streams: sensors.SensorStreams,
               predicted_streams: sensors.SensorStreams, floor: Floor,
               mc: Array | None = None) -> Block:
    sl = trim_slice(run.streams.t)
    y = signals(measured_streams)[sl]
    p = signals(predicted_streams)[sl]
    lat = (run.speed * run.yaw_rate)[sl]
    rate = 1.0 / float(run.streams.t[1] - run.streams.t[0])
    return Block(run.name, y, p, floor.per_bin(y.shape[0], p), phase_labels(run)[sl],
                 lat, run.theta_d[sl], rate, mc)


# ----------------------------------------------------------------------- statistics

def chi2(z: Array) -> float:
    return float(np.sum(np.abs(z) ** 2))


def ljung_box(x: Array, lags: int = LJUNG_BOX_LAGS) -> tuple[float, float]:
    """Ljung-Box Q of a (whitened) residual and its p-value (H0: white)."""
    x = x - x.mean()
    n = x.size
    d = float(np.dot(x, x))
    if d <= 0:
        return 0.0, 1.0
    r = np.array([np.dot(x[:-k], x[k:]) / d for k in range(1, lags + 1)])
    q = n * (n + 2) * np.sum(r ** 2 / (n - np.arange(1, lags + 1)))
    return float(q), float(stats.chi2.sf(q, lags))


def xcorr_fraction(e: Array, u: Array, lags: int = XCORR_LAGS, level: float = 2.58
                   ) -> float:
    """Fraction of lags 0..lags where the cross-correlation of e with the input u is
    outside the 99 % bound level / sqrt(N) (MATLAB ``resid``, both prewhitened)."""
    u = np.diff(u)          # first difference: a cheap prewhitening of a smooth input
    e = e[1:] - e[1:].mean()
    u = u - u.mean()
    n = e.size
    den = np.sqrt(np.dot(e, e) * np.dot(u, u))
    if den <= 0:
        return 0.0
    c = np.array([np.dot(e[k:], u[:n - k]) for k in range(lags + 1)]) / den
    return float(np.mean(np.abs(c) > level / np.sqrt(n)))


def band_of(f: Array) -> npt.NDArray[np.intp]:
    edges = np.array([b[0] for b in BANDS_HZ[1:]])
    return np.searchsorted(edges, f, side='right')


def where(blocks: Sequence[Block], infos: Sequence[Any]) -> dict[str, Any]:
    """The gap located: by signal, phase, band and run, each against the floor.

    ``ratio`` is (residual power) / (floor power): 1 when nothing is missing; ``beyond``
    says whether chi^2 exceeds its 99.9 % point under the floor (dof = 2 x bins).
    """
    out_sig: dict[str, dict] = {}
    out_band: dict[str, dict] = {}
    out_phase: dict[str, dict] = {}
    runs = []
    tot = {s: [0.0, 0.0, 0.0, 0.0] for s in SIGNALS}       # chi2, dof, sumsq, n
    band_acc = {b: [0.0, 0.0] for b in range(len(BANDS_HZ))}
    phase_acc = {p: [0.0, 0.0] for p in range(len(PHASES))}
    lb_acc: dict[str, list[float]] = {s: [] for s in SIGNALS}
    xc_acc: dict[str, list[float]] = {s: [] for s in SIGNALS}
    for k, b in enumerate(blocks):
        r = b.measured - b.predicted
        z = b.whiten(r)
        f = freqs(b.n, b.rate_hz)
        bands = band_of(f)
        zz = np.abs(z) ** 2
        w_time = idft(z, b.n)                 # whitened residual in time
        # noise level in time per signal: the floor's mean variance per bin
        floor_rms = np.sqrt(b.floor_var[1:].mean(0))
        run_chi = {}
        for j, s in enumerate(SIGNALS):
            tot[s][0] += zz[:, j].sum()
            tot[s][1] += zz.shape[0]
            tot[s][2] += float(np.sum((r[:, j] - r[:, j].mean()) ** 2))
            tot[s][3] += b.n
            _, p = ljung_box(w_time[:, j])
            lb_acc[s].append(p)
            xc_acc[s].append(xcorr_fraction(w_time[:, j], b.lateral_mps2))
            run_chi[s] = float(zz[:, j].sum() / zz.shape[0])
        for bi in range(len(BANDS_HZ)):
            m = bands == bi
            band_acc[bi][0] += zz[m].sum()
            band_acc[bi][1] += zz[m].size
        # phases: residual power relative to the floor's time-domain variance
        for pi in range(len(PHASES)):
            m = b.phase == pi
            if m.sum() < 10:
                continue
            rr = r[m] - r.mean(0)
            phase_acc[pi][0] += float(np.sum(rr ** 2 / floor_rms ** 2))
            phase_acc[pi][1] += rr.size
        info = infos[k]
        runs.append({'run': b.name, 'speed_mps': round(float(info.speed_mps), 3),
                     'tilt': info.tilt, 'mirrored': info.mirrored,
                     'ratio': float(zz.sum() / zz.size),
                     'beyond_noise': bool(_beyond(zz.sum(), zz.size)),
                     'ratio_by_signal': run_chi})
    for s in SIGNALS:
        c, d, ss, n = tot[s]
        out_sig[s] = {'ratio': float(c / d), 'beyond_noise': bool(_beyond(c, d)),
                      'rms': float(np.sqrt(ss / n)),
                      'unit': SIGNAL_UNITS[s.split('_')[0]],
                      'whiteness_p_min': float(min(lb_acc[s])),
                      'white': bool(min(lb_acc[s]) > 0.01 / len(blocks)),
                      'input_xcorr_fraction': float(np.mean(xc_acc[s]))}
    for bi, (lo, hi) in enumerate(BANDS_HZ):
        c, d = band_acc[bi]
        name = f'{lo:g}-{hi:g}_hz' if np.isfinite(hi) else f'>{lo:g}_hz'
        out_band[name] = {'ratio': float(c / max(d, 1)), 'beyond_noise': bool(_beyond(c, d))}
    for pi, phase in enumerate(PHASES):
        c, d = phase_acc[pi]
        out_phase[phase] = {'ratio': float(c / max(d, 1)),
                        'beyond_noise': bool(d > 0 and _beyond(c, d))}
    total_c = sum(v[0] for v in tot.values())
    total_d = sum(v[1] for v in tot.values())
    return {'by_signal': out_sig, 'by_phase': out_phase, 'by_band': out_band, 'by_run': runs,
            'ratio': float(total_c / total_d), 'beyond_noise': bool(_beyond(total_c, total_d))}


CELL_ALPHA = 1e-3            # family-wise level of the band x phase tests (Holm)


def _window_trace(win: Array, band_mask_full: Array) -> tuple[float, float]:
    """Mean and variance of Q = sum_{t in win} (F_b x)_t^2 for white unit x (F_b the
    projector on a band): tr(F_b W) and 2 tr(F_b W F_b W) via the lag sums."""
    n = win.size
    k = np.real(np.fft.ifft(band_mask_full.astype(float)))        # kernel of F_b
    c = np.real(np.fft.ifft(np.abs(np.fft.fft(win.astype(float))) ** 2))   # window pairs
    mean = float(win.sum() * band_mask_full.sum() / n)
    var = 2.0 * float(np.sum(c * k ** 2))
    return mean, var


def cell_tests(blocks: Sequence[Block], alpha: float = CELL_ALPHA,
               predicted: Sequence[Array] | None = None) -> dict:
    """The gap tested band by band and phase by phase (and per signal in each cell).

    In each cell the statistic is Q = sum over the phase's samples of the band-passed
    whitened residual squared, summed over runs (and signals); under the floor it is a
    quadratic form of white noise whose mean and variance are exact (window and band
    projector traces); its tail is taken from the Satterthwaite scaled chi^2
    (g chi^2_nu, g nu = mean, 2 g^2 nu = var). The variance is the Gaussian one times
    (kappa - 1) / 2, kappa the sample kurtosis (>= 3) of the cell's band-passed residual
    under the null, i.e. of the Monte Carlo residual (of the measured one without it): a
    quantised orientation in a static phase is a staircase whose high band is a handful
    of step edges, not chi^2 with hundreds of dof (exact for independent samples; a
    Gaussian kappa = 3 changes nothing). The measured kurtosis is not used: a gap in one
    run would raise it and hide itself. The cell pooled over signals adds their variances
    with the squared correlations of the signals in the cell (Var sum_j Q_j =
    sum_jk rho_jk^2 sqrt(var_j var_k), rho from the null's residual, less the 1 / nu a
    sample correlation of independent signals has): one noise source reaches several
    signals (the potentiometer's, through the replay's theta_d'', every acceleration and
    roll rate), and counted as independent it took a left turn's 1.5x for p = 1e-7.
    All cells are one family: Holm's step-down
    correction at family-wise level ``alpha``. A gap confined to one phase and band (a
    transient at the arc switch, a resonance) is found although the average over the
    whole run is within the floor.
    """
    nb, npz, ns = len(BANDS_HZ), len(PHASES), len(SIGNALS)
    q = np.zeros((nb, npz, ns))
    mu = np.zeros((nb, npz, ns))
    var = np.zeros((nb, npz, ns))
    qmc = np.zeros((nb, npz, ns))
    # sums of w^4 and sample counts of the null's residual (Monte Carlo, else measured):
    # with the sums of w^2 (qmc, q) they give the kurtosis
    m4, cnt = np.zeros((nb, npz, ns)), np.zeros((nb, npz))
    cross = np.zeros((nb, npz, ns, ns))          # sums of w_j w_k of the null's residual
    use_mc = all(b.mc is not None for b in blocks)
    for k, b in enumerate(blocks):
        pred = b.predicted if predicted is None else predicted[k]
        z = b.whiten(b.measured - pred)
        f = freqs(b.n, b.rate_hz)
        bands = band_of(f)
        f_full = np.abs(np.fft.fftfreq(b.n, 1.0 / b.rate_hz))
        bands_full = band_of(f_full)
        zm = b.whiten(b.mc) if use_mc and b.mc is not None else None
        for bi in range(nb):
            zb = np.where((bands == bi)[:, None], z, 0.0)
            wb = idft(zb, b.n)                               # (N, S) band-passed, white
            wm = idft(np.where((bands == bi)[:, None], zm, 0.0), b.n) if zm is not None else None
            mfull = bands_full == bi
            for pi in range(npz):
                win = b.phase == pi
                if win.sum() < 5:
                    continue
                m_, v_ = _window_trace(win, mfull)
                q[bi, pi] += np.sum(wb[win] ** 2, axis=0)
                cnt[bi, pi] += win.sum()
                if wm is not None:
                    qmc[bi, pi] += np.sum(wm[win] ** 2, axis=0)
                w0 = (wb if wm is None else wm)[win]
                m4[bi, pi] += np.sum(w0 ** 4, axis=0)
                cross[bi, pi] += w0.T @ w0
                mu[bi, pi] += m_
                var[bi, pi] += v_
    with np.errstate(invalid='ignore', divide='ignore'):
        kappa = np.nan_to_num(cnt[:, :, None] * m4 / (qmc if use_mc else q) ** 2, nan=3.0)
    var = var * (np.maximum(3.0, kappa) - 1.0) / 2.0
    with np.errstate(invalid='ignore', divide='ignore'):
        nu_sig = np.nan_to_num(2 * mu ** 2 / var)
        diag = np.einsum('bpjj->bpj', cross)
        rho2 = np.nan_to_num(cross ** 2 / (diag[..., :, None] * diag[..., None, :]))
        pair_nu = np.sqrt(nu_sig[..., :, None] * nu_sig[..., None, :])
        rho2 = np.where(pair_nu > 0, np.maximum(rho2 - 1.0 / np.maximum(pair_nu, 1e-12), 0.0),
                        0.0)
    idx = np.arange(ns)
    rho2[..., idx, idx] = 1.0
    sd = np.sqrt(var)
    var_all = np.einsum('bpjk,bpj,bpk->bp', rho2, sd, sd)
    cells = []

    def add(bi, pi, sig, qq, mm, vv, qm):
        if mm <= 0 or vv <= 0:
            return
        g = vv / (2 * mm)
        nu = 2 * mm ** 2 / vv
        lo, hi = BANDS_HZ[bi]
        if use_mc:
            # time-localised floor: the same cell of the Monte Carlo residual (same
            # manoeuvre, same sensor chain, same replay); Q / Q_mc ~ F(nu, nu)
            ratio = float(qq / max(qm, 1e-300))
            p = float(stats.f.sf(ratio, nu, nu))
        else:
            ratio = float(qq / mm)
            p = float(stats.chi2.sf(qq / g, nu))
        cells.append({'band': f'{lo:g}-{hi:g}_hz' if np.isfinite(hi) else f'>{lo:g}_hz',
                      'phase': PHASES[pi], 'signal': sig, 'ratio': ratio,
                      'dof': float(nu), 'p': p})
    for bi in range(nb):
        for pi in range(npz):
            add(bi, pi, 'all', q[bi, pi].sum(), mu[bi, pi].sum(), var_all[bi, pi],
                qmc[bi, pi].sum())
            for j, s in enumerate(SIGNALS):
                add(bi, pi, s, q[bi, pi, j], mu[bi, pi, j], var[bi, pi, j], qmc[bi, pi, j])
    # Holm step-down
    order = sorted(range(len(cells)), key=lambda i: cells[i]['p'])
    m = len(cells)
    rejecting = True
    for rank, i in enumerate(order):
        thr = alpha / (m - rank)
        if rejecting and cells[i]['p'] <= thr:
            cells[i]['beyond_noise'] = True
        else:
            rejecting = False
            cells[i]['beyond_noise'] = False
        cells[i]['p_holm'] = float(min(1.0, max(cells[i]['p'] * (m - rank), 0.0)))
    beyond = [c for c in cells if c['beyond_noise']]
    beyond.sort(key=lambda c: c['p'])
    return {'tests': m, 'alpha_familywise': alpha, 'correction': 'holm',
            'reference': 'monte_carlo_cell' if use_mc else 'stationary_floor',
            'beyond': len(beyond), 'gap': bool(beyond),
            'cells_beyond': beyond[:20],
            'cells': [c for c in cells if c['signal'] == 'all'],
            'cells_per_signal': [c for c in cells if c['signal'] != 'all']}


def _beyond(c: float, bins: float, p: float = 1e-3) -> bool:
    """chi^2 of ``bins`` complex bins (2 real dof each, mean 1 per bin) beyond p."""
    if bins <= 0:
        return False
    return bool(stats.chi2.sf(2 * c, 2 * bins) < p)
