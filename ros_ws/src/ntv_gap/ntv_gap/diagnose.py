r"""The diagnosis pipeline: runs -> where -> candidate fits -> verdict (data only).

``diagnose(fit_runs, holdout_runs)`` returns a :class:`Diagnosis`; :mod:`.report` turns it
into JSON, text and HTML. Simulations go through ``pool`` (an Executor of
:mod:`ntv_sim.fanout`, or None: in process) and advance ``progress`` by one per simulation.
"""
from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from pathlib import Path
import tempfile
import time
from typing import Any

from ntv_sim import effects as fx
from ntv_sim import fanout, replay, sim_bag
from ntv_sim.run import RunRequest, simulate_run

from . import candidates as cd
from . import compound as cp
from . import null_model as nm
from . import residuals as rs
from . import verdict as vd
from .runs import RunInfo, load_run
from .runs import info as run_info


@dataclass
class Diagnosis:
    fit_info: list[RunInfo]
    hold_info: list[RunInfo]
    where: dict[str, Any]
    fits: list[cd.Fit]                   # ranked, best first
    verdict: vd.Verdict
    calibration: dict[str, Any]
    nominal_check: dict[str, Any]
    gap_excess: float
    timings: dict[str, float] = field(default_factory=dict)
    data: cd.DataSet | None = None
    sims: int = 0
    # per entry of the verdict's effects: the band x phase cell tests after it and the ones
    # before it, fitted jointly (member_cells)
    cells_after: list[dict[str, Any]] | None = None
    # a random named effect: one realisation of its fitted response per run (fit, then
    # held-out; trimmed signals), the picture in time of what it predicts (a spectrum)
    realisation: list[cd.Array] | None = None


def expected_sims(n_runs: int) -> int:
    """The simulations of a diagnosis of ``n_runs`` runs (the progress bar's total)."""
    dyn = [n for n in fx.LIBRARY if n not in cd.CHEAP]
    per = sum(len(fx.LIBRARY[n].params) * n_runs + cd.MAX_ITER * n_runs for n in dyn)
    return cd.NOMINAL_SIMS * n_runs + per + len(cd.CALIBRATION) * n_runs


def diagnose(fit_runs: Sequence[replay.MeasuredRun], hold_runs: Sequence[replay.MeasuredRun],
             fit_info: Sequence[RunInfo] | None = None,
             hold_info: Sequence[RunInfo] | None = None,
             pool: Executor | None = None, progress: cd.Progress | None = None,
             effects: Sequence[str] | None = None, baseline: bool = True) -> Diagnosis:
    """Where, which and how far, for measured runs against the nominal model of the
    runs' vehicle file (its tables, IMU mountings and sensor levels)."""
    if not fit_runs:
        raise ValueError('the diagnosis needs at least one fit run')
    if not hold_runs:
        raise ValueError('the diagnosis needs at least one held-out run (--holdout)')
    names = [r.name for r in list(fit_runs) + list(hold_runs)]
    if len(set(names)) != len(names):
        # names key the nominal predictions: make them unique
        fit_runs = [replace(r, name=f'{r.name}#{k}') for k, r in enumerate(fit_runs)]
        hold_runs = [replace(r, name=f'{r.name}#h{k}') for k, r in enumerate(hold_runs)]
    fit_info = list(fit_info or [run_info(r.name, r.name, r) for r in fit_runs])
    hold_info = list(hold_info or [run_info(r.name, r.name, r) for r in hold_runs])
    t0 = time.perf_counter()
    data = cd.prepare(list(fit_runs), list(hold_runs), pool, progress)
    t1 = time.perf_counter()
    where = rs.where(data.all_blocks, fit_info + hold_info)
    where['cells'] = rs.cell_tests(data.all_blocks)
    fitter = cd.Fitter(data, pool, progress)
    fitter.sims = cd.NOMINAL_SIMS * len(names)
    fitted = [fitter.fit(name) for name in (effects or fx.EFFECT_NAMES)]
    t2 = time.perf_counter()
    bins = fitter.fit_bins + fitter.hold_bins
    gap_excess = float((fitter.chi_fit0 + fitter.chi_hold0) / bins - 1.0)
    # quasi-AIC with the dispersion of the best fit: coloured, unexplained residual
    # inflates chi^2 and must not buy parameters
    c_hat = max(1.0, min(f.fit_chi2.after for f, _ in fitted) / fitter.fit_bins)
    fitted.sort(key=lambda fs: -fs[0].delta_hold)
    kinds = [{'tilt': i.tilt, 'mirrored': i.mirrored, 'speed_mps': i.speed_mps}
             for i in fit_info + hold_info]
    calibration: dict[str, Any] = {}
    check: dict[str, Any] = {'checked': False}
    jf: cd.Jacobian | None = None
    if baseline:
        jf, jh = fitter.calibration_jacobian()
        calibration = cd.calibration_fit(fitter, jf, jh)
    nuisance = cd.tolerance_columns(fitter, fitter.cal_raw)
    # the null model: nominal within its stated tolerance (null_model.py)
    refitted = nm.refit(data.all_blocks, fitter.cal_raw, data.spec)
    where['cells_null_model'] = nm.null_cells(data.all_blocks, refitted)
    # the results: intervals widened by the tolerance; a random candidate's cell tests
    fits = []
    for f, state in fitted:
        cells = (stationarity_cells(data.all_blocks, state.realisation, refitted[0])
                 if f.stochastic and state.realisation else {})
        fits.append(replace(f, qaic=float(f.fit_chi2.after / c_hat + 2 * f.k),
                            ci90=cd.tolerance_interval(f, state, nuisance),
                            cells_with_it=cells))
    verdict = vd.decide(fits, gap_excess, data.fit, data.hold, kinds, where['cells'],
                        null_cells=where['cells_null_model'])
    after: list[dict[str, Any]] = []
    realisation = None
    start = vd.joint_start(verdict, fits)
    if start is not None:
        k = next(i for i, f in enumerate(fits) if f is start)
        first = cp.Member(start, fitted[k][1], data, start.hold_chi2.shrink,
                          list(verdict.set))
        members, after, notes, n = cp.select(
            data, first, effects or fx.EFFECT_NAMES, member_cells,
            lambda dm, f, st: remaining_cells(dm, f, st, fitter.cal_raw), pool, progress)
        fitter.sims += n
        if len(members) > 1:
            # re-fitted on top of each other: intervals widened by the tolerance again
            members = [replace(m, fit=replace(m.fit, ci90=cd.tolerance_interval(
                m.fit, m.state, cd.tolerance_columns(cd.Fitter(m.data), fitter.cal_raw))))
                for m in members]
        verdict = vd.with_members(verdict, members, notes,
                                  cp.joint_shrink(start.hold_chi2.before, members[-1].fit))
        if verdict.effect == 'unexplained':
            after = []                  # the joint model was not named
        else:
            if jf is not None:
                check = cd.nominal_check(fitter, start, jf)
            realisation = next((list(m.state.realisation) for m in members
                                if m.fit.stochastic), None)
    t3 = time.perf_counter()
    return Diagnosis(fit_info, hold_info, where, fits, verdict, calibration, check, gap_excess,
                     {'prepare_s': t1 - t0, 'fit_s': t2 - t1, 'calibration_s': t3 - t2,
                      'total_s': t3 - t0}, data, fitter.sims, after, realisation)


def member_cells(data: cd.DataSet, fit: cd.Fit, state: cd.FitState | None = None
                 ) -> dict[str, Any]:
    """The band x phase cell tests of ``where['cells']`` after a fitted candidate, on the
    data set it was fitted on (the nominal, or the effects it was fitted on top of): the
    residual against its predictions (fit runs: in sample; held-out runs: its held-out
    predictions), the same Holm family as the nominal's. A random candidate predicts no
    waveform: its cells are those against the floor plus a realisation of it
    (:func:`stationarity_cells`; of the nominal fit, after the null model's tolerance
    re-fit: ``Fit.cells_with_it``)."""
    if fit.stochastic:
        if fit.cells_with_it or state is None:
            return fit.cells_with_it
        return stationarity_cells(data.all_blocks, state.realisation,
                                  [b.predicted for b in data.all_blocks])
    return rs.cell_tests(data.all_blocks, predicted=list(fit.fit_pred) + list(fit.hold_pred))


def remaining_cells(data: cd.DataSet, fit: cd.Fit, state: cd.FitState,
                    cal_raw: Sequence[Sequence[cd.Array]] | None) -> dict[str, Any]:
    """:func:`member_cells` after the null model's tolerance re-fit on top of the fit's
    predictions (a random candidate: against the floor plus a realisation of it): what
    is left that neither the fitted effects nor the nominal model's stated tolerance
    explain."""
    if fit.stochastic:
        return member_cells(data, fit, state)
    blocks = [replace(b, predicted=p) for b, p in
              zip(data.all_blocks, list(fit.fit_pred) + list(fit.hold_pred))]
    return nm.null_cells(blocks, nm.refit(blocks, cal_raw, data.spec))


def stationarity_cells(blocks: Sequence[rs.Block], realisation: Sequence[cd.Array],
                       refitted: Sequence[cd.Array]) -> dict[str, Any]:
    """A random effect explains a gap only where it is: the band x phase cell tests
    against the floor's Monte Carlo residual *plus a realisation of the fitted effect*
    (``realisation``: per run, same manoeuvre), of the residual after the tolerance re-fit
    of the null model (``refitted``: its predictions). A road excites every phase alike at
    constant speed; a transient at the arc switches (a torsion mode) fitted as a road
    leaves its cells beyond this reference."""
    with_it = [replace(b, mc=b.mc + r) for b, r in zip(blocks, realisation)
               if b.mc is not None]
    if len(with_it) != len(blocks):
        return {'beyond': 0, 'cells_beyond': []}
    return rs.cell_tests(with_it, predicted=refitted)


def bench_diagnosis(workers: int = 2, duration_s: float = 20.0,
                    effect: tuple[str, dict[str, float]] = ('driver_lean', {'offset_m': 0.09})
                    ) -> dict[str, Any]:
    """Wall time of one diagnosis of 3 fit + 1 held-out runs (``ntv bench``).

    The runs are made in a temp dir: nominal model plus one effect (default a 9 cm driver
    lean, 3x its detection threshold: named, so the compound selection runs on top of
    it), full sensor chain, written as bags and read back like real ones. Keys carry
    their units."""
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
        with fanout.executor(workers) as pool:
            t2 = time.perf_counter()
            d = diagnose([r for r, _ in loaded[:3]], [r for r, _ in loaded[3:]],
                         [i for _, i in loaded[:3]], [i for _, i in loaded[3:]], pool=pool)
            t3 = time.perf_counter()
    return {'gap_diagnosis_3fit_1holdout_wall_s': t3 - t2,
            'gap_diagnosis_load_bags_wall_s': t2 - t1,
            'gap_diagnosis_make_bags_wall_s': t1 - t0,
            'gap_diagnosis_run_duration_s': float(duration_s),
            'gap_diagnosis_workers': int(workers),
            'gap_diagnosis_simulations': int(d.sims),
            'gap_diagnosis_verdict': d.verdict.effect,
            'gap_diagnosis_effects': [m['effect'] for m in d.verdict.effects]}
