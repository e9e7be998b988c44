r"""The diagnosis pipeline: runs -> where -> candidate fits -> verdict (data only).

``diagnose(fit_runs, holdout_runs)`` returns a :class:`Diagnosis`; :mod:`.report` turns it
into JSON, text and HTML. Simulations go through ``pool`` (a process pool, 2 workers by
default from the CLI) and advance ``progress`` by one per simulation.
"""
from __future__ import annotations

from concurrent.futures import Executor
from dataclasses import dataclass, field
import time
from typing import Any, Callable, Sequence

import numpy as np

from ntv_sim import effects as fx
from ntv_sim import replay
from ntv_sim.run import RunRequest, simulate_run
from ntv_sim.sensors import models as sensors

from . import candidates as cd
from . import residuals as rs
from . import null_model as nm
from . import verdict as vd
from .runs import RunInfo, info as run_info

MC_SEED = 12345


def _nominal_task(task: tuple) -> tuple[sensors.SensorStreams, Any, sensors.SensorStreams]:
    """Nominal prediction, one Monte Carlo residual of the sensor chain and the nominal
    replay on denoised inputs."""
    run, seed = task
    pred, _ = replay.predict(run)
    denoised, _ = replay.predict(run, input_cutoff_hz=cd.SENSITIVITY_CUTOFF_HZ)
    # the floor of the method: a nominal simulation of the same manoeuvre (speed, tilt
    # mode, length), measured by the sensor chain and replayed like the real run
    rate = 1.0 / float(run.streams.t[1] - run.streams.t[0])
    req = RunRequest(speed_mps=float(run.speed_mps), tilt='driver' if run.tilted else 'none',
                     duration_s=float(run.streams.t[-1] + 1.0 / rate), seed=seed, noise=True,
                     sample_rate_hz=rate)
    sim = simulate_run(req)
    mc_run = replay.from_streams(run.name + '_mc', sim.streams)
    mc_pred, _ = replay.predict(mc_run)
    return pred, rs.signals(sim.streams) - rs.signals(mc_pred), denoised


def prepare(fit_runs: list[replay.MeasuredRun], hold_runs: list[replay.MeasuredRun],
            pool: Executor | None = None, progress: Callable | None = None
            ) -> tuple[cd.DataSet, rs.Floor]:
    runs = fit_runs + hold_runs
    tasks = [(r, MC_SEED + k) for k, r in enumerate(runs)]
    if pool is None:
        outs = [_nominal_task(t) for t in tasks]
    else:
        outs = list(pool.map(_nominal_task, tasks))
    if progress:
        progress(4 * len(runs))
    rate = 1.0 / float(runs[0].streams.t[1] - runs[0].streams.t[0])
    mc = [res[rs.trim_slice(r.streams.t)] for r, (_, res, _) in zip(runs, outs)]
    floor = rs.Floor.from_residuals(mc, rate)
    blocks = [rs.make_block(r, r.streams, p, floor, m) for r, (p, _, _), m in zip(runs, outs, mc)]
    denoised = {r.name: dn for r, (_, _, dn) in zip(runs, outs)}
    nf = len(fit_runs)
    return cd.DataSet(fit_runs, hold_runs, blocks[:nf], blocks[nf:], denoised), floor


@dataclass
class Diagnosis:
    fit_info: list[RunInfo]
    hold_info: list[RunInfo]
    where: dict
    fits: list[cd.Fit]                   # ranked, best first
    verdict: vd.Verdict
    calibration: dict
    nominal_check: dict
    gap_excess: float
    timings: dict = field(default_factory=dict)
    data: cd.DataSet | None = None
    sims: int = 0


def expected_sims(n_runs: int, n_fit: int) -> int:
    dyn = [n for n, e in fx.LIBRARY.items() if n not in cd.CHEAP]
    per = sum(len(fx.LIBRARY[n].params) * n_runs + cd.MAX_ITER * n_runs for n in dyn)
    return 4 * n_runs + per + len(cd.CALIBRATION) * n_runs


def diagnose(fit_runs: Sequence[replay.MeasuredRun], hold_runs: Sequence[replay.MeasuredRun],
             fit_info: Sequence[RunInfo] | None = None,
             hold_info: Sequence[RunInfo] | None = None,
             pool: Executor | None = None, progress: Callable | None = None,
             effects: Sequence[str] | None = None, baseline: bool = True) -> Diagnosis:
    """Where, which and how far, for measured runs against the nominal model."""
    if not fit_runs:
        raise ValueError('the diagnosis needs at least one fit run')
    if not hold_runs:
        raise ValueError('the diagnosis needs at least one held-out run (--holdout)')
    names = [r.name for r in list(fit_runs) + list(hold_runs)]
    if len(set(names)) != len(names):
        # names key the nominal predictions: make them unique
        fit_runs = [replay.MeasuredRun(f'{r.name}#{k}', r.streams, r.speed_mps, r.yaw_rate)
                    for k, r in enumerate(fit_runs)]
        hold_runs = [replay.MeasuredRun(f'{r.name}#h{k}', r.streams, r.speed_mps, r.yaw_rate)
                     for k, r in enumerate(hold_runs)]
    fit_info = list(fit_info or [run_info(r.name, r.name, r) for r in fit_runs])
    hold_info = list(hold_info or [run_info(r.name, r.name, r) for r in hold_runs])
    t0 = time.perf_counter()
    data, floor = prepare(list(fit_runs), list(hold_runs), pool, progress)
    t1 = time.perf_counter()
    where = rs.where(data.all_blocks, fit_info + hold_info)
    where['cells'] = rs.cell_tests(data.all_blocks)
    fitter = cd.Fitter(data, pool, progress)
    fitter.sims = 4 * len(names)
    fits = [fitter.fit(name) for name in (effects or fx.EFFECT_NAMES)]
    t2 = time.perf_counter()
    bins = fitter.fit_bins + fitter.hold_bins
    gap_excess = float((fitter.chi_fit0 + fitter.chi_hold0) / bins - 1.0)
    # quasi-AIC with the dispersion of the best fit: coloured, unexplained residual
    # inflates chi^2 and must not buy parameters
    c_hat = max(1.0, min(f.fit_chi2_after for f in fits) / fitter.fit_bins)
    for f in fits:
        f.qaic = float(f.fit_chi2_after / c_hat + 2 * f.k)
    fits.sort(key=lambda f: -f.delta_hold)
    kinds = [{'tilt': i.tilt, 'mirrored': i.mirrored, 'speed_mps': i.speed_mps}
             for i in fit_info + hold_info]
    calibration: dict = {}
    check: dict = {'checked': False}
    jf = jh = None
    if baseline:
        jf, jh = fitter.calibration_jacobian()
        calibration = cd.calibration_fit(fitter, jf, jh)
    cal_raw = getattr(fitter, 'cal_raw', None)
    nuisance = cd.tolerance_columns(fitter, cal_raw)
    for f in fits:
        cd.tolerance_interval(f, nuisance)
    # the null model: nominal within its stated tolerance (gap/null_model.py)
    refitted = nm.refit(data.all_blocks, cal_raw)
    where['cells_null_model'] = nm.null_cells(data.all_blocks, refitted)
    for f in fits:
        if f.stochastic and f.realisation:
            f.cells_with_it = stationarity_cells(data.all_blocks, f, refitted[0])
    verdict = vd.decide(fits, gap_excess, data.fit, data.hold, kinds, where['cells'],
                        null_cells=where['cells_null_model'])
    if baseline:
        if verdict.effect not in ('none', 'unexplained'):
            best = next(f for f in fits if f.effect == verdict.effect)
            check = cd.nominal_check(fitter, best, jf)
    t3 = time.perf_counter()
    return Diagnosis(fit_info, hold_info, where, fits, verdict, calibration, check, gap_excess,
                     {'prepare_s': t1 - t0, 'fit_s': t2 - t1, 'calibration_s': t3 - t2,
                      'total_s': t3 - t0}, data, fitter.sims)


def stationarity_cells(blocks: Sequence[rs.Block], fit: cd.Fit,
                       refitted: Sequence[np.ndarray]) -> dict:
    """A random effect explains a gap only where it is: the band x phase cell tests
    against the floor's Monte Carlo residual *plus a realisation of the fitted effect*
    (same manoeuvre), of the residual after the tolerance re-fit of the null model
    (``refitted``: its predictions). A road excites every phase alike at constant speed;
    a transient at the arc switches (a torsion mode) fitted as a road leaves its cells
    beyond this reference."""
    from dataclasses import replace
    with_it = [replace(b, mc=b.mc + r) for b, r in zip(blocks, fit.realisation)
               if b.mc is not None]
    if len(with_it) != len(blocks):
        return {'beyond': 0, 'cells_beyond': []}
    return rs.cell_tests(with_it, predicted=refitted)


def bench_diagnosis(workers: int = 2, duration_s: float = 20.0,
                    effect: tuple[str, dict] = ('driver_lean', {'offset_m': 0.02})) -> dict:
    """Wall time of one diagnosis of 3 fit + 1 held-out runs (``ntv bench``).

    The runs are made in a temp dir: nominal model plus one effect (default a 2 cm
    driver lean), full sensor chain, written as bags and read back like real ones.
    Keys carry their units."""
    import tempfile
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing as mp
    from pathlib import Path
    from ntv_sim import sim_bag
    from .runs import load_run
    layout = ((4.7, 'driver'), (5.5, 'none'), (6.9, 'driver'), (8.0, 'driver'))
    with tempfile.TemporaryDirectory(prefix='ntv_gap_bench_') as tmp:
        eff = Path(tmp) / 'effects.yaml'
        eff.write_text(f'effects: [{{name: {effect[0]}, params: '
                       f'{{{", ".join(f"{k}: {v}" for k, v in effect[1].items())}}}}}]\n')
        t0 = time.perf_counter()
        paths = []
        for k, (v, tilt) in enumerate(layout):
            res = simulate_run(RunRequest(speed_mps=v, tilt=tilt, duration_s=duration_s,
                                          seed=500 + k, noise=True, effects_path=str(eff)))
            p = Path(tmp) / f'{k}_{tilt}_{v:g}'
            sim_bag.write_run(p, res, truth=False)
            paths.append(p)
        t1 = time.perf_counter()
        loaded = [load_run(p) for p in paths]
        pool = (ProcessPoolExecutor(workers, mp_context=mp.get_context('fork'))
                if workers > 1 else None)
        try:
            t2 = time.perf_counter()
            d = diagnose([r for r, _ in loaded[:3]], [r for r, _ in loaded[3:]],
                         [i for _, i in loaded[:3]], [i for _, i in loaded[3:]], pool=pool)
            t3 = time.perf_counter()
        finally:
            if pool is not None:
                pool.shutdown()
    return {'gap_diagnosis_3fit_1holdout_wall_s': t3 - t2,
            'gap_diagnosis_load_bags_wall_s': t2 - t1,
            'gap_diagnosis_make_bags_wall_s': t1 - t0,
            'gap_diagnosis_run_duration_s': float(duration_s),
            'gap_diagnosis_workers': int(workers),
            'gap_diagnosis_simulations': int(d.sims),
            'gap_diagnosis_verdict': d.verdict.effect}
