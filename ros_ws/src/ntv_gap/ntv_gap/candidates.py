r"""Which effect: every library candidate fitted on the fit runs, scored on the held-out.

The data set (:func:`prepare`): per run the nominal prediction, the Monte Carlo residual
whose periodogram is the floor, and the whitened block (:mod:`.residuals`). Per candidate
(parameters scaled by ``Param.typical``):

1. *sensitivity screen*: one simulation per parameter at its typical magnitude gives the
   whitened sensitivity d_i = dz/dp_i on every run (one-sided finite difference);
   the linear least-squares estimate it implies and the chi^2 decrease it promises;
2. *least squares over simulations*: sensor effects (no dynamics) by
   ``scipy.optimize.least_squares`` on the stacked whitened residuals of all fit runs;
   dynamics effects and ``pot_offset`` (which changes the replay's input) by secant
   Gauss-Newton: simulate at the estimate, Broyden-update the sensitivity, re-solve
   (at most ``MAX_ITER`` simulations per run); a candidate whose screen promises less
   than ``SCREEN_MIN_CHI2`` is not iterated;
3. *interval*: Gauss-Newton sandwich covariance A^-1 B A^-1 in the frequency domain,
   B from the smoothed periodogram of the post-fit residual itself (so residual
   colour and whatever the candidate leaves unexplained widen it: the frequency-domain
   form of a HAC interval); ``road_roughness`` (a random road: no waveform to fit) is
   fitted as a spectrum by the Whittle likelihood, its interval by profile likelihood;
4. *scores*: held-out chi^2 decrease Delta and its z-score Delta / (2 |d|) (|d| the norm
   of the candidate's whitened prediction change: the noise sd of Delta), the excess
   shrink, a quasi-AIC with the dispersion of the best fit (coloured residuals), a
   per-run homogeneity test of the parameter (an effect that is real has one value).

A fit's result is a frozen :class:`Fit` (what the verdict, the report and the blind suite
read); what the steps after it need of its working arrays is a :class:`FitState`.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor
import copy
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt
from scipy import optimize, stats

from ntv_ingest import noise
from ntv_sim import effects as fx
from ntv_sim import fanout, replay
from ntv_sim.model import ipm
from ntv_sim.sensors import models as sensors
from ntv_sim.vehicle import Vehicle

from . import null_model as nm
from . import residuals as rs

Array = npt.NDArray[np.float64]
Jacobian = list[list[Array]]        # whitened sensitivities, [parameter][run]
Candidate = Sequence[tuple[str, Mapping[str, Any]]]     # (effect, parameters), as replay takes
SimTask = tuple[replay.MeasuredRun, Candidate, dict[str, float] | None]
SimJob = tuple[Sequence[replay.MeasuredRun], Candidate, dict[str, float] | None]  # runs alike
Progress = Callable[[int], object]  # advanced by the number of simulations done
CHEAP = ('imu_misalignment', 'accel_bias', 'sensor_delay')
# a run takes part in the homogeneity test and the Birge ratio for the parameters of which
# it holds this share of all runs' information (Fitter._homogeneity)
RUN_INFO_SHARE = 0.05
STOCHASTIC = ('road_roughness',)
MAX_ITER = 2
STEP_TOL_SD = 0.1            # secant Gauss-Newton: stop when every step < 0.1 sd
SCREEN_MIN_CHI2 = 8.0
CI_LEVEL = 0.90
CALIBRATION = ('m_b1_scale', 'suspension_k_scale', 'tire_k_scale')
MC_SEED = 12345              # the Monte Carlo residual of run k: seed MC_SEED + k
# An effect's change of the prediction is simulated on the replay driven by the
# potentiometer low-passed at this cutoff, then added to the nominal prediction. At the
# replay's 8 Hz the change holds the effect's response to the pot *noise*, which the truth
# does not have (errors in variables): the driver-lean estimate came out 33-45 % low. At
# 3 Hz the whitened lean sensitivity on noisy runs is 0.98-1.07 x the noise-free one
# (correlation 0.98-0.99), the mass error's 1.00-1.05 x (was 0.86-0.98 x); a tilt law's
# content above 3 Hz is small (notes/gap.md, "Errors in variables").
SENSITIVITY_CUTOFF_HZ = 3.0
GD_DECADES = 10.0            # the road's level is searched over this many decades below its bound


# ----------------------------------------------------------------- simulation tasks

def calibrated_model(cal: Mapping[str, float] | None, v: Vehicle) -> ipm.IpmModel | None:
    """The nominal model of the vehicle ``v`` with calibration factors (relative changes)
    applied (None: no factors, the vehicle's own model)."""
    if not cal:
        return None
    data = copy.deepcopy(v.data)
    for b in data['bodies']:
        if b['name'] == 'm_b1':
            f = 1.0 + cal.get('m_b1_scale', 0.0)
            b['mass_kg'] = float(b['mass_kg']) * f
            b['inertia_kgm2'] = float(b['inertia_kgm2']) * f
    for s in data['suspensions']:
        s['stiffness_npm'] = float(s['stiffness_npm']) * (1.0 + cal.get('suspension_k_scale', 0.0))
    for t in data['tires']:
        t['stiffness_npm'] = float(t['stiffness_npm']) * (1.0 + cal.get('tire_k_scale', 0.0))
    return ipm.build(data)


def simulate_signals(tasks: Sequence[SimTask]) -> list[Array]:
    """Each (run, candidate list, calibration) -> signals of its denoised replay (full
    length); the replays side by side (:func:`ntv_sim.replay.predict_many`: the same
    numbers as one by one, the variants of a run in the batched kernel). Picklable."""
    reqs = [replay.Request(run, candidate, calibrated_model(cal, run.vehicle),
                           input_cutoff_hz=SENSITIVITY_CUTOFF_HZ)
            for run, candidate, cal in tasks]
    return [rs.signals(pred) for pred, _ in replay.predict_many(reqs)]


def simulate_all(tasks: Sequence[SimTask], pool: Executor | None,
                 progress: Progress | None = None) -> list[Array]:
    """:func:`simulate_signals` of ``tasks`` in order, as one chunk per worker of ``pool``
    (in process: one chunk). The tasks are sorted by their run's length before they are
    cut: a batch holds replays of one length (and step and topology)."""
    order = sorted(range(len(tasks)), key=lambda i: tasks[i][0].streams.t.size)
    n = max(1, min(fanout.workers_of(pool), len(tasks)))
    cuts = np.linspace(0, len(tasks), n + 1).round().astype(int)
    chunks = [[tasks[i] for i in order[a:b]] for a, b in zip(cuts, cuts[1:])]
    flat = [s for part in run_tasks(simulate_signals, chunks, pool, progress, len)
            for s in part]
    out: list[Array] = [np.empty(0)] * len(tasks)
    for i, s in zip(order, flat):
        out[i] = s
    return out


T = TypeVar('T')
R = TypeVar('R')


def run_tasks(fn: Callable[[T], R], tasks: Sequence[T], pool: Executor | None,
              progress: Progress | None = None,
              sims_each: int | Callable[[T], int] = 1) -> list[R]:
    """``fn`` over ``tasks`` in order, in ``pool`` (None: in process), advancing
    ``progress`` by ``sims_each`` per task (or ``sims_each(task)``) as each one returns."""
    results = map(fn, tasks) if pool is None else pool.map(fn, tasks)
    out = []
    for task, r in zip(tasks, results):
        out.append(r)
        if progress:
            progress(sims_each(task) if callable(sims_each) else sims_each)
    return out


# --------------------------------------------------------------------- the data set

@dataclass
class DataSet:
    """Fit and held-out runs with their nominal predictions and whitened blocks;
    ``denoised``: the nominal replay on denoised inputs (``SENSITIVITY_CUTOFF_HZ``), the
    base of every candidate's change; ``noise``: the sensors' levels estimated from the
    runs, of which the floor's Monte Carlo is made (``spec``)."""

    fit_runs: list[replay.MeasuredRun]
    hold_runs: list[replay.MeasuredRun]
    fit: list[rs.Block]
    hold: list[rs.Block]
    denoised: dict[str, sensors.SensorStreams]
    noise: noise.NoiseEstimate
    spec: dict[str, Any]

    @property
    def all_runs(self) -> list[replay.MeasuredRun]:
        return self.fit_runs + self.hold_runs

    @property
    def all_blocks(self) -> list[rs.Block]:
        return self.fit + self.hold


def _trim(run: replay.MeasuredRun, sig: Array) -> Array:
    return sig[rs.trim_slice(run.streams.t)]


NOMINAL_SIMS = 3             # per run: nominal, nominal on denoised inputs, the Monte Carlo's


def _nominal_task(task: tuple[replay.MeasuredRun, int, dict[str, Any]]
                  ) -> tuple[sensors.SensorStreams, Array, sensors.SensorStreams]:
    """Nominal prediction, one Monte Carlo residual of the sensor chain and the nominal
    replay on denoised inputs.

    The floor's Monte Carlo is the run's own manoeuvre: the nominal model driven by what
    the run measured, on inputs denoised at ``SENSITIVITY_CUTOFF_HZ`` (a smooth tilt and
    path, as a real run's are: driven by the replay's own 8 Hz inputs, the Monte Carlo
    truth would carry the measured noise, and its replay would filter it twice, which puts
    the difference of the two filters into the floor, up to 4x the IMU noise at 8-25 Hz),
    is measured by the sensor chain with the levels estimated from the runs (``spec``)
    and replayed like the real run; the residual is what a perfect model leaves."""
    run, seed, spec = task
    pred, _ = replay.predict(run)
    denoised, smooth = replay.predict(run, input_cutoff_hz=SENSITIVITY_CUTOFF_HZ)
    mc_streams = sensors.measure(smooth, spec=spec, rng=np.random.default_rng(seed))
    mc_pred, _ = replay.predict(replay.from_streams(run.name + '_mc', mc_streams, run.vehicle))
    return pred, rs.signals(mc_streams) - rs.signals(mc_pred), denoised


def prepare(fit_runs: list[replay.MeasuredRun], hold_runs: list[replay.MeasuredRun],
            pool: Executor | None = None, progress: Progress | None = None) -> DataSet:
    """The data set of a diagnosis: the sensors' noise levels from the runs, per run the
    nominal prediction, the floor from the Monte Carlo residuals (pooled over runs) and
    the whitened block (``NOMINAL_SIMS`` simulations a run). The runs' vehicle gives the
    model and IMU mountings, and its sensors' levels are the noise estimate's prior."""
    runs = fit_runs + hold_runs
    if len({r.vehicle.key for r in runs}) > 1:
        raise ValueError('the runs of a diagnosis are runs of one vehicle: they were read '
                         'with different vehicle files')
    v = runs[0].vehicle
    est = noise.estimate([r.streams for r in runs], v.sensors)
    spec = est.spec(v.sensors)
    tasks = [(r, MC_SEED + k, spec) for k, r in enumerate(runs)]
    outs = run_tasks(_nominal_task, tasks, pool, progress, NOMINAL_SIMS)
    rate = runs[0].rate_hz
    mc = [res[rs.trim_slice(r.streams.t)] for r, (_, res, _) in zip(runs, outs)]
    floor = rs.Floor.from_residuals(mc, rate, spec)
    blocks = [rs.make_block(r, r.streams, p, floor, m) for r, (p, _, _), m in zip(runs, outs, mc)]
    denoised = {r.name: dn for r, (_, _, dn) in zip(runs, outs)}
    nf = len(fit_runs)
    return DataSet(fit_runs, hold_runs, blocks[:nf], blocks[nf:], denoised, est, spec)


def _denoised_task(task: tuple[replay.MeasuredRun, Candidate]) -> sensors.SensorStreams:
    """The replay on denoised inputs with the effects ``task[1]`` (picklable)."""
    run, candidate = task
    pred, _ = replay.predict(run, candidate, input_cutoff_hz=SENSITIVITY_CUTOFF_HZ)
    return pred


def given(data: DataSet, det: Candidate, excess: Sequence[Sequence[Array]] = (),
          pool: Executor | None = None, progress: Progress | None = None
          ) -> tuple[DataSet, int]:
    """The data set on top of fitted effects: each run's prediction is the nominal one
    plus the change of the deterministic effects ``det``, simulated together on the
    denoised replay as a candidate's change is; its floor is raised by the random
    effects' excess PSD (``excess``: per effect, per run, whitened). That is the Whittle
    likelihood of the joint model: to a deterministic effect a fitted road's response is
    noise of known spectrum. ``Fitter(data, base=det)`` then fits a further effect
    jointly with these held at their values. Also returns the number of simulations."""
    det = list(det)
    runs = data.all_runs
    if det:
        dn = run_tasks(_denoised_task, [(r, det) for r in runs], pool, progress)
    else:
        dn = [data.denoised[r.name] for r in runs]
    blocks = []
    for i, (r, b, streams) in enumerate(zip(runs, data.all_blocks, dn)):
        change = _trim(r, rs.signals(streams) - rs.signals(data.denoised[r.name]))
        floor = b.floor_var
        for g in excess:
            floor = floor * (1.0 + g[i])
        blocks.append(replace(b, predicted=b.predicted + change, floor_var=floor))
    nf = len(data.fit)
    out = DataSet(data.fit_runs, data.hold_runs, blocks[:nf], blocks[nf:],
                  {r.name: st for r, st in zip(runs, dn)}, data.noise, data.spec)
    return out, len(runs) if det else 0


# ---------------------------------------------------------------------- the results

def excess_shrink(before: float, after: float, bins: int) -> float:
    """1 - (RMS beyond the floor after) / (RMS beyond the floor before)."""
    eb = max(before / bins - 1.0, 1e-12)
    ea = max(after / bins - 1.0, 0.0)
    return float(1.0 - np.sqrt(ea / eb))


@dataclass(frozen=True)
class Chi2Change:
    """chi^2 of the whitened residual over ``bins`` bins, nominal (``before``) and with the
    candidate (``after``)."""

    before: float
    after: float
    bins: int

    # RMS of the whitened residual (1 = the floor) and the shrink of its excess
    @property
    def rms_before(self) -> float:
        return float(np.sqrt(self.before / self.bins))

    @property
    def rms_after(self) -> float:
        return float(np.sqrt(self.after / self.bins))

    @property
    def shrink(self) -> float:
        return excess_shrink(self.before, self.after, self.bins)


@dataclass(frozen=True)
class Fit:
    """One candidate fitted on the fit runs and scored on the held-out ones: what the
    verdict, the report and the blind suite read (the working arrays are in
    :class:`FitState`)."""

    effect: str
    params: dict[str, float]
    ci90: dict[str, list[float]]
    stochastic: bool
    k: int                              # number of parameters
    fit_chi2: Chi2Change
    hold_chi2: Chi2Change
    delta_hold: float                   # held-out chi^2 decrease
    z_hold: float                       # delta_hold over its noise sd
    hold_d_norm: float                  # |d|: whitened size of the held-out prediction change
    homogeneity_p: float
    # chi^2 that run-specific parameters would add, over the shared fit's (_homogeneity)
    heterogeneity: float
    screened_out: bool
    sims: int
    rms_by_signal: dict[str, dict[str, float]]
    fit_pred: list[Array]               # trimmed signals, per fit run
    hold_pred: list[Array]              # trimmed signals, per held-out run
    qaic: float = float('nan')          # needs every candidate's fit (diagnose)
    # stochastic: the band x phase cell tests against floor + a realisation (diagnose)
    cells_with_it: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class FitState:
    """The working arrays of one fit that the steps after it need: the interval's
    widening (:func:`tolerance_interval`) and the stationarity test of a random effect."""

    jac_fit: Jacobian                   # whitened, [param][fit run], at the estimate
    cov: Array | None                   # sandwich covariance
    birge: Array | None                 # per parameter: fit runs' scatter / stated variance
    # stochastic: one realisation of the fitted effect's response per run (fit + held-out,
    # time domain), and its excess PSD over the floor per run (whitened, (F, S))
    realisation: list[Array]
    excess: list[Array] | None = None


def _inner(a: Sequence[Array], b: Sequence[Array]) -> float:
    return float(sum(np.sum(np.real(np.conj(x) * y)) for x, y in zip(a, b)))


def _stack(jac: Jacobian, b: int) -> Array:
    return np.stack([j[b].ravel() for j in jac])


def _gram(jac: Jacobian) -> Array:
    """A = J'J over blocks (jac[i][b] the whitened sensitivity to parameter i on block b)."""
    k = len(jac)
    a = np.zeros((k, k))
    for b in range(len(jac[0])):
        m = _stack(jac, b)
        a += np.real(np.conj(m) @ m.T)
    return a


def _sandwich(jac: Jacobian, resid: Sequence[Array]) -> Array:
    """Cov = A^-1 B A^-1 (frequency-domain form of a HAC covariance), the meat
    B = J' V J / 2 with V the smoothed periodogram of the residual e itself (coloured or
    unexplained residual widens the interval)."""
    k = len(jac)
    bmat = np.zeros((k, k))
    for b, e in enumerate(resid):
        n = e.shape[0]
        f = np.arange(n, dtype=float)
        edges = np.concatenate([[0.0], np.geomspace(1, n, rs.N_SMOOTH)])
        v = rs.expand(rs.band_mean(np.abs(e) ** 2, f, edges), f, edges)
        v[0] = np.maximum(np.abs(e[0]) ** 2, 1.0)
        v = np.maximum(v, 0.25)
        m = _stack(jac, b)
        bmat += 0.5 * np.real((np.conj(m) * v.ravel()) @ m.T)
    ainv = np.linalg.pinv(_gram(jac))
    return ainv @ bmat @ ainv


def _rms_by_signal(blocks: Sequence[rs.Block], preds: Sequence[Array] | None
                   ) -> dict[str, float]:
    out = {}
    for j, s in enumerate(rs.SIGNALS):
        ss, n = 0.0, 0
        for k, b in enumerate(blocks):
            p = b.predicted if preds is None else preds[k]
            r = b.measured[:, j] - p[:, j]
            ss += float(np.sum(r ** 2))
            n += r.size
        out[s] = float(np.sqrt(ss / max(n, 1)))
    return out


def _solve(jac: Jacobian, z: Sequence[Array], lo: Array, hi: Array) -> Array:
    """Bounded linear least squares min |z - sum x_i J_i| (real stacking)."""
    k = len(jac)
    a = _gram(jac)
    g = np.array([_inner(jac[i], z) for i in range(k)])
    scale = np.sqrt(np.maximum(np.diag(a), 1e-300))
    an = a / np.outer(scale, scale) + 1e-9 * np.eye(k)
    gn = g / scale
    # bounded: small problem, solve with lsq_linear on the Cholesky factor
    try:
        l_ = np.linalg.cholesky(an)
        res = optimize.lsq_linear(l_.T, np.linalg.solve(l_, gn), bounds=(lo * scale, hi * scale))
        return res.x / scale
    except np.linalg.LinAlgError:
        return np.clip(np.linalg.lstsq(a, g, rcond=None)[0], lo, hi)


# --------------------------------------------------------------------------- fitting

class Fitter:
    """Fits every candidate on a :class:`DataSet` (simulations through ``pool``); with
    ``base`` (the deterministic effects of :func:`given`'s data set) every simulation
    holds them too, so a candidate is fitted on top of them."""

    def __init__(self, data: DataSet, pool: Executor | None = None,
                 progress: Progress | None = None, base: Candidate = ()) -> None:
        self.d = data
        self.pool = pool
        self.progress = progress
        self.base = list(base)
        self.sims = 0
        # raw (unwhitened) calibration sensitivities, all runs (calibration_jacobian)
        self.cal_raw: list[list[Array]] | None = None
        self.z_fit = [b.z_residual() for b in data.fit]
        self.z_hold = [b.z_residual() for b in data.hold]
        self.fit_bins = int(sum(z.size for z in self.z_fit))
        self.hold_bins = int(sum(z.size for z in self.z_hold))
        self.chi_fit0 = sum(rs.chi2(z) for z in self.z_fit)
        self.chi_hold0 = sum(rs.chi2(z) for z in self.z_hold)
        self._nominal = {r.name: b.predicted for r, b in zip(data.all_runs, data.all_blocks)}
        self._denoised = {r.name: _trim(r, rs.signals(data.denoised[r.name]))
                          for r in data.all_runs}

    # -- predictions ----------------------------------------------------------------
    def _with_change(self, run: replay.MeasuredRun, sig: Array) -> Array:
        """The nominal prediction plus the change a candidate made to the denoised replay
        (``sig``: its signals, full length)."""
        return self._nominal[run.name] + _trim(run, sig) - self._denoised[run.name]

    def simulate(self, runs: Sequence[replay.MeasuredRun], candidate: Candidate,
                 cal: dict[str, float] | None = None) -> list[Array]:
        tasks: list[SimTask] = [(r, self.base + list(candidate), cal) for r in runs]
        self.sims += len(tasks)
        out = simulate_all(tasks, self.pool, self.progress)
        return [self._with_change(r, s) for r, s in zip(runs, out)]

    def _sim_many(self, jobs: Sequence[SimJob]) -> list[list[Array]]:
        tasks: list[SimTask] = []
        sizes = []
        for runs, cand, cal in jobs:
            tasks += [(r, self.base + list(cand), cal) for r in runs]
            sizes.append(len(runs))
        self.sims += len(tasks)
        flat = simulate_all(tasks, self.pool, self.progress)
        out, i = [], 0
        for (runs, _, _), n in zip(jobs, sizes):
            out.append([self._with_change(r, s) for r, s in zip(runs, flat[i:i + n])])
            i += n
        return out

    def _sensor_pred(self, runs: Sequence[replay.MeasuredRun], effect: str,
                     params: Mapping[str, float]) -> list[Array]:
        e = fx.LIBRARY[effect]
        out = []
        for r in runs:
            st = fx.apply_sensor_effects(self.d.denoised[r.name], [(e, e.check(params))])
            out.append(self._with_change(r, rs.signals(st)))
        return out

    # -- one candidate ----------------------------------------------------------------
    def fit(self, effect: str, intervals: bool = True) -> tuple[Fit, FitState]:
        """``effect`` fitted; ``intervals=False``: a random one without its profile
        intervals (each is ~10^3 deviance evaluations), for a fit inside a search."""
        if effect in STOCHASTIC:
            return self._fit_stochastic(effect, intervals)
        if effect in CHEAP:
            return self._fit_cheap(effect)
        return self._fit_sim(effect)

    def _params(self, effect: str, x: Array) -> dict[str, float]:
        return {p.name: float(v) for p, v in zip(fx.LIBRARY[effect].params, x)}

    def _bounds(self, effect: str) -> tuple[Array, Array, Array]:
        ps = fx.LIBRARY[effect].params
        return (np.array([p.low for p in ps]), np.array([p.high for p in ps]),
                np.array([p.typical for p in ps]))

    def _finish(self, effect: str, x: Array, jac_fit: Jacobian, jac_hold: Jacobian,
                fit_pred: list[Array], hold_pred: list[Array], screened: bool, sims: int
                ) -> tuple[Fit, FitState]:
        d = self.d
        e_fit = [b.z_residual(p) for b, p in zip(d.fit, fit_pred)]
        e_hold = [b.z_residual(p) for b, p in zip(d.hold, hold_pred)]
        chi_fit = sum(rs.chi2(z) for z in e_fit)
        chi_hold = sum(rs.chi2(z) for z in e_hold)
        cov = _sandwich(jac_fit, e_fit)
        sd = np.sqrt(np.maximum(np.diag(cov), 0))
        zq = stats.norm.ppf(0.5 + CI_LEVEL / 2)
        ci = {p.name: [float(max(v - zq * s, p.low)), float(min(v + zq * s, p.high))]
              for p, v, s in zip(fx.LIBRARY[effect].params, x, sd)}
        dz = [b.whiten(p - b.predicted) for b, p in zip(d.hold, hold_pred)]
        dnorm = float(np.sqrt(_inner(dz, dz)))
        delta = self.chi_hold0 - chi_hold
        homo, het, birge = self._homogeneity(x, jac_fit, jac_hold, e_fit, e_hold,
                                             (self.chi_fit0 - chi_fit)
                                             + (self.chi_hold0 - chi_hold))
        rms: dict[str, dict[str, float]] = {}
        before_f, after_f = _rms_by_signal(d.fit, None), _rms_by_signal(d.fit, fit_pred)
        before_h, after_h = _rms_by_signal(d.hold, None), _rms_by_signal(d.hold, hold_pred)
        for s in rs.SIGNALS:
            rms[s] = {'fit_before': before_f[s], 'fit_after': after_f[s],
                      'holdout_before': before_h[s], 'holdout_after': after_h[s]}
        fit = Fit(effect=effect, params=self._params(effect, x), ci90=ci, stochastic=False,
                  k=len(x), fit_chi2=Chi2Change(self.chi_fit0, chi_fit, self.fit_bins),
                  hold_chi2=Chi2Change(self.chi_hold0, chi_hold, self.hold_bins),
                  delta_hold=delta, z_hold=delta / max(2 * dnorm, 1e-9), hold_d_norm=dnorm,
                  homogeneity_p=homo, heterogeneity=het, screened_out=screened, sims=sims,
                  rms_by_signal=rms, fit_pred=fit_pred, hold_pred=hold_pred)
        return fit, FitState(jac_fit=jac_fit, cov=cov, birge=birge, realisation=[])

    def _homogeneity(self, x: Array, jac_fit: Jacobian, jac_hold: Jacobian,
                     e_fit: Sequence[Array], e_hold: Sequence[Array], pooled_gain: float
                     ) -> tuple[float, float, Array]:
        """Does one parameter serve every run?

        Returns the p-value of Cochran's Q over the per-run linearised estimates (sandwich
        covariance per run) and the *material* heterogeneity h: the chi^2 that run-specific
        parameters would remove beyond the shared one (sum over runs of the projection of
        the run's post-fit residual on its sensitivities, less its noise expectation k/2),
        over the chi^2 the shared parameter removes. With strong effects p is tiny from
        the nominal tolerance alone (perturbed masses, per-run latency); h says whether
        the disagreement matters. A constant fitted to a v^2 mechanism on the 4.7-8.0 m/s
        layout gives h ~ CV^2 ~ 0.16.

        A run takes part for the parameters it identifies: those of which it holds at
        least ``RUN_INFO_SHARE`` of all runs' information (diagonal of J'J). A parameter a
        run cannot identify (the potentiometer's gain on a no-tilt run, theta ~ 0) has a
        sensitivity there that is the replay's response to the reading's noise, and a
        per-run value of it fits that response, not the effect: on blind seed 48 a no-tilt
        run's own gain came out 2.1 +- 0.13 (the others' -0.042 to -0.045, truth -0.043)
        and removed 209 chi^2, which made a right potentiometer fit "heterogeneous".

        Third, per parameter, the Birge ratio Q_j / (n_j - 1) of the fit runs' estimates
        (>= 1; the fit runs that identify it): the factor by which the runs' scatter
        exceeds their stated variances, used to widen the interval
        (``tolerance_interval``)."""
        k = len(x)
        n_fit = len(e_fit)
        per_run = []
        for b in range(n_fit + len(e_hold)):
            if b < n_fit:
                jb, eb = [j[b] for j in jac_fit], e_fit[b]
            else:
                jb, eb = [j[b - n_fit] for j in jac_hold], e_hold[b - n_fit]
            a = _gram([[j] for j in jb])
            g = np.array([_inner([jb[i]], [eb]) for i in range(k)])
            per_run.append((jb, eb, a, g))
        total = sum(np.diag(a) for _, _, a, _ in per_run)
        extra = 0.0
        ests: list[Array] = []           # per run, NaN where it does not identify
        var: list[Array] = []            # the estimates' variances (sandwich), NaN alike
        weights: list[Array] = []        # per run, k x k, zero where it does not identify
        fit_run: list[bool] = []
        for b, (jb, eb, a, g) in enumerate(per_run):
            use = np.flatnonzero(np.diag(a) >= RUN_INFO_SHARE * total)
            if use.size == 0:
                continue
            a_u, g_u = a[np.ix_(use, use)], g[use]
            extra += max(0.0, float(g_u @ np.linalg.pinv(a_u, rcond=1e-10) @ g_u)
                         - 0.5 * use.size)
            if np.linalg.cond(a_u) > 1e10:
                continue
            est = np.full(k, np.nan)
            est[use] = x[use] + np.linalg.solve(a_u, g_u)
            cov = _sandwich([[jb[i]] for i in use], [eb])
            w = np.zeros((k, k))
            w[np.ix_(use, use)] = np.linalg.pinv(cov)
            v = np.full(k, np.nan)
            v[use] = np.diag(cov)
            ests.append(est)
            var.append(v)
            weights.append(w)
            fit_run.append(b < n_fit)
        h = extra / max(pooled_gain, 1e-9)
        birge = np.ones(k)
        for j in range(k):
            use_j = [r for r, f in enumerate(fit_run) if f and np.isfinite(ests[r][j])]
            if len(use_j) < 2:
                continue
            e = np.array([ests[r][j] for r in use_j])
            wj = 1.0 / np.array([max(var[r][j], 1e-300) for r in use_j])
            m = float(np.sum(wj * e) / np.sum(wj))
            birge[j] = max(1.0, float(np.sum(wj * (e - m) ** 2)) / (len(use_j) - 1))
        dof = sum(int(np.isfinite(e).sum()) for e in ests) - k
        if len(ests) < 2 or dof <= 0:
            return 1.0, h, birge
        mean = np.linalg.pinv(sum(weights)) @ sum(w @ np.nan_to_num(e)
                                                   for w, e in zip(weights, ests))
        # a run's unidentified components carry zero weight: set them to the mean
        dev = [np.where(np.isfinite(e), e, mean) - mean for e in ests]
        q = float(sum(d @ w @ d for w, d in zip(weights, dev)))
        return float(stats.chi2.sf(q, dof)), h, birge

    def _fit_cheap(self, effect: str) -> tuple[Fit, FitState]:
        d = self.d
        lo, hi, typ = self._bounds(effect)

        def fun(xs: Array) -> Array:
            preds = self._sensor_pred(d.fit_runs, effect, self._params(effect, xs * typ))
            zs = [b.z_residual(p) for b, p in zip(d.fit, preds)]
            return np.concatenate([np.concatenate([z.real.ravel(), z.imag.ravel()]) for z in zs])
        res = optimize.least_squares(fun, np.zeros(len(typ)), bounds=(lo / typ, hi / typ),
                                     x_scale=1.0, diff_step=1e-3, method='trf', max_nfev=60)
        x = res.x * typ
        fit_pred = self._sensor_pred(d.fit_runs, effect, self._params(effect, x))
        hold_pred = self._sensor_pred(d.hold_runs, effect, self._params(effect, x))
        jac_fit, jac_hold = self._fd_jac(effect, x, typ, fit_pred, hold_pred)
        return self._finish(effect, x, jac_fit, jac_hold, fit_pred, hold_pred, False, 0)

    def _fd_jac(self, effect: str, x: Array, typ: Array, base_f: list[Array],
                base_h: list[Array]) -> tuple[Jacobian, Jacobian]:
        """Whitened one-sided differences of a sensor effect at ``x`` (``base_*``: the
        predictions at ``x``)."""
        d = self.d
        jf: Jacobian = []
        jh: Jacobian = []
        _, hi, _ = self._bounds(effect)
        for i in range(len(x)):
            h = 0.05 * typ[i]
            xp = x.copy()
            xp[i] = x[i] + h if x[i] + h <= hi[i] else x[i] - h
            step = xp[i] - x[i]
            pf = self._sensor_pred(d.fit_runs, effect, self._params(effect, xp))
            ph = self._sensor_pred(d.hold_runs, effect, self._params(effect, xp))
            jf.append([b.whiten((p - q) / step) for b, p, q in zip(d.fit, pf, base_f)])
            jh.append([b.whiten((p - q) / step) for b, p, q in zip(d.hold, ph, base_h)])
        return jf, jh

    def _fit_sim(self, effect: str) -> tuple[Fit, FitState]:
        """Secant Gauss-Newton over simulations (dynamics effects, pot_offset)."""
        d = self.d
        lo, hi, typ = self._bounds(effect)
        k = len(typ)
        sims0 = self.sims
        probes: list[SimJob] = []
        for i in range(k):
            xp = np.zeros(k)
            xp[i] = typ[i]
            probes.append((d.all_runs, [(effect, self._params(effect, xp))], None))
        outs = self._sim_many(probes)
        nf = len(d.fit)
        jac_fit = [[b.whiten((p - b.predicted) / typ[i]) for b, p in zip(d.fit, outs[i][:nf])]
                   for i in range(k)]
        jac_hold = [[b.whiten((p - b.predicted) / typ[i]) for b, p in zip(d.hold, outs[i][nf:])]
                    for i in range(k)]
        x = _solve(jac_fit, self.z_fit, lo, hi)
        promise = self.chi_fit0 - sum(rs.chi2(z - sum(x[i] * jac_fit[i][b] for i in range(k)))
                                      for b, z in enumerate(self.z_fit))
        if promise < SCREEN_MIN_CHI2:
            # screened out: the linear prediction stands in for a simulation
            fit_pred = [b.predicted + np.real(np.fft.irfft(
                sum(x[i] * jac_fit[i][j] for i in range(k)) * np.sqrt(b.floor_var)
                * np.sqrt(b.n), n=b.n, axis=0)) for j, b in enumerate(d.fit)]
            hold_pred = [b.predicted + np.real(np.fft.irfft(
                sum(x[i] * jac_hold[i][j] for i in range(k)) * np.sqrt(b.floor_var)
                * np.sqrt(b.n), n=b.n, axis=0)) for j, b in enumerate(d.hold)]
            return self._finish(effect, x, jac_fit, jac_hold, fit_pred, hold_pred, True,
                                self.sims - sims0)
        best: tuple[float, Array, list[Array], list[Array]] | None = None
        for it in range(MAX_ITER):
            out = self.simulate(d.all_runs, [(effect, self._params(effect, x))])
            fp, hp = out[:nf], out[nf:]
            zf = [b.z_residual(p) for b, p in zip(d.fit, fp)]
            chi = sum(rs.chi2(z) for z in zf)
            if best is None or chi < best[0]:
                best = (chi, x.copy(), fp, hp)
            if it == MAX_ITER - 1:
                break
            # Broyden update of the sensitivity from the simulated change
            nx = float(np.sum((x / typ) ** 2))
            if nx < 1e-12:
                break
            for b, blk in enumerate(d.fit):
                s_w = blk.whiten(fp[b] - blk.predicted)
                lin = sum(x[i] * jac_fit[i][b] for i in range(k))
                for i in range(k):
                    jac_fit[i][b] = jac_fit[i][b] + (s_w - lin) * (x[i] / typ[i] ** 2) / nx
            for b, blk in enumerate(d.hold):
                s_w = blk.whiten(hp[b] - blk.predicted)
                lin = sum(x[i] * jac_hold[i][b] for i in range(k))
                for i in range(k):
                    jac_hold[i][b] = jac_hold[i][b] + (s_w - lin) * (x[i] / typ[i] ** 2) / nx
            x_new = _solve(jac_fit, self.z_fit, lo, hi)
            # converged when the step is small against the estimate's own precision (a
            # fixed fraction of the typical magnitude left a tire lag 5 % high, 1 sd)
            sd = np.sqrt(np.maximum(np.diag(np.linalg.pinv(_gram(jac_fit))), 0.0))
            if np.all(np.abs(x_new - x) < STEP_TOL_SD * sd):
                break
            x = x_new
        assert best is not None            # MAX_ITER >= 1
        _, x, fp, hp = best
        return self._finish(effect, x, jac_fit, jac_hold, fp, hp, False, self.sims - sims0)

    def _fit_stochastic(self, effect: str, intervals: bool = True) -> tuple[Fit, FitState]:
        """A random road: its waveform is unknown, its spectrum is not. Whittle fit of the
        excess PSD g(f) = Gd [gamma s_c(f) + (1 - gamma) s_i(f)] (Gd each track's level,
        gamma = c exp(-L n) the tracks' coherence at the spatial frequency n = f / v of
        the bin in a run at speed v), s_c and s_i from one simulated road of each kind at
        Gd = typical: tracks identical (c = 1) and independent (c = 0). Responses to
        independent road components add in power, so the two spectra span every
        coherence, bin by bin. Intervals by profile likelihood, scaled by the residual's
        dispersion."""
        d = self.d
        lo, hi, typ = self._bounds(effect)
        sims0 = self.sims
        names = [p.name for p in fx.LIBRARY[effect].params]     # Gd, c, L
        probe = typ[0]
        outs = self._sim_many([(d.all_runs, [(effect, {names[0]: probe, names[1]: c,
                                                        names[2]: 0.0, 'seed': 7})], None)
                               for c in (1.0, 0.0)])
        spectra = []                                   # per kind, per block: per unit Gd
        for out in outs:
            per = []
            for b, p in zip(d.all_blocks, out):
                dz = b.whiten(p - b.predicted)
                f = rs.freqs(b.n, b.rate_hz)
                edges = rs.smooth_edges(b.rate_hz)
                sp = rs.expand(rs.band_mean(np.abs(dz) ** 2, f, edges), f, edges) / probe
                sp[0] = 0.0
                per.append(sp)
            spectra.append(per)
        # the spatial frequency of each bin (cycles/m): the road at n reaches the
        # sensors at f = n v (constant speed; the median over the run)
        n_of = [rs.freqs(b.n, b.rate_hz)[:, None] / max(float(np.median(np.abs(
            run.speed[rs.trim_slice(run.streams.t)]))), 0.5)
            for b, run in zip(d.all_blocks, d.all_runs)]
        nf = len(d.fit)
        zz = [np.abs(z) ** 2 for z in self.z_fit + self.z_hold]

        def coherence(th: Sequence[float], i: int) -> Array:
            return th[1] * np.exp(-th[2] * n_of[i])

        def g_of(th: Sequence[float], blocks: range) -> list[Array]:
            out = []
            for i in blocks:
                gam = coherence(th, i)
                out.append(th[0] * (gam * spectra[0][i] + (1 - gam) * spectra[1][i]))
            return out

        fit_idx, hold_idx = range(nf), range(nf, nf + len(d.hold))

        def dev(th: Sequence[float]) -> float:
            return float(sum(np.sum(zz[i] / (1 + g) + np.log1p(g))
                             for i, g in zip(fit_idx, g_of(th, fit_idx))))

        log_hi = float(np.log10(hi[0]))
        gd_grid = np.linspace(log_hi - GD_DECADES, log_hi, int(GD_DECADES * 8) + 1)
        l_grid = np.array([0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, hi[2]])

        def at(th: Sequence[float], i: int, v: float) -> list[float]:
            out = list(th)
            out[i] = float(v)
            return out

        def best_along(th: Sequence[float], i: int) -> tuple[list[float], float]:
            """The deviance's minimum over parameter i, the others held."""
            if i == 1:
                r = optimize.minimize_scalar(lambda c: dev(at(th, 1, c)), bounds=(0.0, 1.0),
                                             method='bounded', options={'xatol': 1e-3})
                v, fun = float(r.x), float(r.fun)
            else:
                # on a grid first: in log Gd (a blind road of 1e-8 m^3 is 1e-4 of the
                # typical level, and below its level the deviance is flat, where a
                # search on Gd itself stopped at its first probe); L may have two dips
                grid = 10.0 ** gd_grid if i == 0 else l_grid
                devs = [dev(at(th, i, v)) for v in grid]
                k = int(np.argmin(devs))
                lo_, hi_ = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
                if i == 0:
                    r = optimize.minimize_scalar(lambda lg: dev(at(th, 0, 10.0 ** lg)),
                                                 bounds=(np.log10(lo_), np.log10(hi_)),
                                                 method='bounded', options={'xatol': 1e-3})
                    v, fun = float(10.0 ** r.x), float(r.fun)
                else:
                    r = optimize.minimize_scalar(lambda x: dev(at(th, 2, x)),
                                                 bounds=(lo_, hi_), method='bounded',
                                                 options={'xatol': 1e-2})
                    v, fun = float(r.x), float(r.fun)
            floor_v = 0.0                  # Gd = 0, c = 0 or L = 0 when no better
            if dev(at(th, i, floor_v)) <= fun:
                return at(th, i, floor_v), dev(at(th, i, floor_v))
            return at(th, i, v), fun

        def descend(th: Sequence[float], free: Sequence[int], rounds: int
                    ) -> tuple[list[float], float]:
            """Coordinate descent over ``free`` (the deviance is smooth and nearly
            separable); without a road (Gd = 0) c and L do not matter."""
            cur, fun = list(th), dev(th)
            for _ in range(rounds):
                for i in free:
                    if i != 0 and cur[0] <= 0:
                        continue
                    cur, fun = best_along(cur, i)
            return cur, fun

        # from the best of six starts: tracks independent, half and wholly coherent, with
        # a constant coherence and one that falls (1/e at 3 m)
        starts = [best_along([0.0, c, lam], 0) for c in (0.0, 0.5, 1.0) for lam in (0.0, 3.0)]
        th, d0 = descend(min(starts, key=lambda s: s[1])[0], (0, 1, 2), 4)
        gd, c, lam = th
        # profile likelihood: deviance within chi2_1(0.90) x dispersion (>= 1) of its minimum
        crit = stats.chi2.ppf(CI_LEVEL, 1) * max(1.0, d0 / self.fit_bins)

        def profile(i: int) -> Callable[[float], float]:
            others = [j for j in (0, 1, 2) if j != i]
            return lambda v: descend(at(th, i, v), others, 2)[1]

        def interval(prof: Callable[[float], float], x0: float, lo_: float, hi_: float
                     ) -> list[float]:
            out = []
            for end in (lo_, hi_):
                if prof(end) - d0 <= crit:
                    out.append(end)
                    continue
                out.append(float(optimize.brentq(lambda v: prof(v) - d0 - crit, x0, end,
                                                 xtol=1e-4 * max(abs(x0), 1e-6 * (hi_ - lo_))))
                           if end != x0 else x0)
            return sorted(out)
        ci = {n: [v, v] for n, v in zip(names, th)} if not intervals else {
              names[0]: interval(profile(0), gd, 0.0, float(hi[0])),
              names[1]: interval(profile(1), c, 0.0, 1.0) if gd > 0 else [0.0, 1.0],
              names[2]: (interval(profile(2), lam, 0.0, float(hi[2])) if gd > 0 and c > 0
                         else [0.0, float(hi[2])])}
        g_all = g_of(th, range(nf + len(d.hold)))
        # a realisation of the fitted road: the simulated responses scaled to (Gd, gamma)
        # bin by bin (independent road components add in power)
        real = []
        for i, (b, pc, pi) in enumerate(zip(d.all_blocks, outs[0], outs[1])):
            gam = coherence(th, i)
            real.append(np.fft.irfft(
                np.sqrt(gd * gam / probe) * np.fft.rfft(pc - b.predicted, axis=0)
                + np.sqrt(gd * (1 - gam) / probe) * np.fft.rfft(pi - b.predicted, axis=0),
                n=b.n, axis=0))
        chi_fit = float(sum(np.sum(zz[i] / (1 + g_all[i])) for i in fit_idx))
        chi_hold = float(sum(np.sum(zz[i] / (1 + g_all[i])) for i in hold_idx))
        delta = float(sum(np.sum(zz[i] - zz[i] / (1 + g_all[i]) - np.log1p(g_all[i]))
                          for i in hold_idx))
        sd0 = float(np.sqrt(sum(np.sum((g_all[i] / (1 + g_all[i])) ** 2) for i in hold_idx)))
        rms = {s: {'fit_before': v, 'fit_after': v, 'holdout_before': w, 'holdout_after': w}
               for (s, v), w in zip(_rms_by_signal(d.fit, None).items(),
                                    _rms_by_signal(d.hold, None).values())}
        fit = Fit(effect=effect, params=dict(zip(names, th)), ci90=ci, stochastic=True, k=3,
                  fit_chi2=Chi2Change(self.chi_fit0, chi_fit, self.fit_bins),
                  hold_chi2=Chi2Change(self.chi_hold0, chi_hold, self.hold_bins),
                  delta_hold=delta, z_hold=delta / max(sd0, 1e-9), hold_d_norm=sd0,
                  homogeneity_p=1.0, heterogeneity=0.0, screened_out=gd <= 0,
                  sims=self.sims - sims0, rms_by_signal=rms,
                  fit_pred=[b.predicted for b in d.fit], hold_pred=[b.predicted for b in d.hold])
        return fit, FitState(jac_fit=[], cov=None, birge=None, realisation=real, excess=g_all)

    # -- calibration (the nominal parameters) -------------------------------------------
    def calibration_jacobian(self, step: float = 0.05) -> tuple[Jacobian, Jacobian]:
        """Whitened sensitivities to the calibration scales on the fit and the held-out
        runs (one-sided, ``step``); keeps the raw ones in ``cal_raw``."""
        d = self.d
        jobs: list[SimJob] = [(d.all_runs, [], {c: step}) for c in CALIBRATION]
        outs = self._sim_many(jobs)
        nf = len(d.fit)
        # raw (unwhitened) sensitivities, all runs: the null model's tolerance re-fit
        self.cal_raw = [[(p - b.predicted) / step for b, p in zip(d.all_blocks, o)]
                        for o in outs]
        jf = [[b.whiten((p - b.predicted) / step) for b, p in zip(d.fit, o[:nf])] for o in outs]
        jh = [[b.whiten((p - b.predicted) / step) for b, p in zip(d.hold, o[nf:])] for o in outs]
        return jf, jh


def calibration_fit(fitter: Fitter, jf: Jacobian, jh: Jacobian) -> dict[str, Any]:
    """Calibration only: re-fit the nominal parameters (no new effect), linearised."""
    k = len(jf)
    a = _gram(jf)
    g = np.array([_inner(jf[i], fitter.z_fit) for i in range(k)])
    x = np.linalg.solve(a + 1e-9 * np.eye(k), g)
    x = np.clip(x, -0.3, 0.3)
    chi_f = sum(rs.chi2(z - sum(x[i] * jf[i][b] for i in range(k)))
                for b, z in enumerate(fitter.z_fit))
    chi_h = sum(rs.chi2(z - sum(x[i] * jh[i][b] for i in range(k)))
                for b, z in enumerate(fitter.z_hold))
    return {'params': {c: float(v) for c, v in zip(CALIBRATION, x)},
            'fit_chi2_after': float(chi_f), 'hold_chi2_after': float(chi_h),
            'holdout_shrink': excess_shrink(fitter.chi_hold0, chi_h, fitter.hold_bins),
            'fit_shrink': excess_shrink(fitter.chi_fit0, chi_f, fitter.fit_bins)}


def tolerance_columns(fitter: Fitter, cal_raw: Sequence[Sequence[Array]] | None
                      ) -> tuple[Jacobian, Array]:
    """The null model's nuisances on the fit runs, whitened like a Jacobian
    ([column][fit run]), and their prior variances (the same for every candidate)."""
    d = fitter.d
    nf = len(d.fit)
    cols = nm.columns(d.fit, [c[:nf] for c in cal_raw] if cal_raw else None, d.spec)
    jac = [[blk.whiten(parts[b]) if b in parts else np.zeros(blk.floor_var.shape, complex)
            for b, blk in enumerate(d.fit)] for _, parts in cols]
    return jac, np.array([sd for sd, _ in cols]) ** 2


def tolerance_interval(fit: Fit, state: FitState, nuisance: tuple[Jacobian, Array]
                       ) -> dict[str, list[float]]:
    """``fit.ci90`` widened by the fit runs' scatter and by what the nominal model's stated
    tolerance can do to the estimate.

    Scatter: the sandwich is scaled by the Birge ratio of the per-run estimates
    (``_homogeneity``; the standard treatment of measurements that disagree beyond their
    errors). Tolerance: the nuisances of ``null_model`` (``tolerance_columns``:
    calibration scales, IMU latency, in-run bias drift, each with its prior sd) are not
    fitted, so each one that resembles the effect biases it by G c, G = A^-1 J_e' N
    (linearised); with c drawn from its prior the estimate's covariance gains G S G' (S
    the prior variances). Not a joint fit: a latency is almost collinear with an IMU
    delay, and a linearised joint step exploits the small difference of the two columns
    (it moved a 5.8 ms delay by 9 ms). Without this the interval saw the noise only and
    held the truth in half of the blind cases."""
    if fit.stochastic or not state.jac_fit or state.cov is None:
        return fit.ci90
    cols, prior = nuisance
    k = len(state.jac_fit)
    a = _gram(list(state.jac_fit) + cols)
    g = np.linalg.pinv(a[:k, :k]) @ a[:k, k:]
    scale = np.sqrt(state.birge if state.birge is not None else np.ones(k))
    cov = state.cov * np.outer(scale, scale) + (g * prior) @ g.T
    zq = stats.norm.ppf(0.5 + CI_LEVEL / 2)
    ci = dict(fit.ci90)
    for i, p in enumerate(fx.LIBRARY[fit.effect].params):
        v = fit.params[p.name]
        sd = float(np.sqrt(max(cov[i, i], 0.0)))
        ci[p.name] = [float(max(v - zq * sd, p.low)), float(min(v + zq * sd, p.high))]
    return ci


def nominal_check(fitter: Fitter, fit: Fit, jf_cal: Jacobian) -> dict[str, Any]:
    """Did the nominal parameters have to move to absorb the effect?

    Linearised re-fit of the calibration parameters (3 % prior) on the residual the effect
    leaves on the fit runs: with the effect in, the calibration should stay near zero."""
    if fit.stochastic or not fit.fit_pred:
        return {'checked': False}
    d = fitter.d
    e_res = [b.z_residual(p) for b, p in zip(d.fit, fit.fit_pred)]
    kc = len(jf_cal)
    a = _gram(jf_cal)
    a = a + np.eye(kc) / (2 * nm.PRIOR_CAL_SD ** 2)
    g = np.array([_inner(jf_cal[i], e_res) for i in range(kc)])
    xc = np.linalg.solve(a, g)
    chi_after = sum(rs.chi2(z - sum(xc[i] * jf_cal[i][b] for i in range(kc)))
                    for b, z in enumerate(e_res))
    chi_before = sum(rs.chi2(z) for z in e_res)
    moved = float(np.max(np.abs(xc)) / nm.PRIOR_CAL_SD)
    return {'checked': True, 'calibration_shift': {c: float(v) for c, v in zip(CALIBRATION, xc)},
            'max_shift_in_prior_sd': moved,
            'chi2_gain': float(chi_before - chi_after),
            'nominal_stable': bool(moved < 2.0)}
