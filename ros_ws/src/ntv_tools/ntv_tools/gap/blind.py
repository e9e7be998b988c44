r"""The blind validation suite: hidden truths -> bags -> diagnosis -> score.

Each case draws a truth the diagnosis never sees: one library effect at a low or high
magnitude, nothing (null), or an effect outside the library (force plugin or changed
vehicle data). The truth runs differ from the diagnosis model beyond the effect (against
the inverse crime): integration step 0.5 ms (the replay uses 1 ms), perturbed nominal
parameters (masses and inertias +-2 %, m_b2 +-1 %, spring and tire stiffness +-3 %), the
full sensor chain with a per-case seed, and the bag round trip (written, read back).
Not yet done (notes/gap.md): truth forms that differ from the candidates' (Stribeck
friction, another ISO 8608 generator), bias drift, latency and clock skew.

Run layout per case: fit runs at 4.7 (driver), 5.5 (none), 6.9 (driver) m/s, held-out
run at 8.0 m/s (driver).
"""
from __future__ import annotations

import copy
from concurrent.futures import ProcessPoolExecutor
import multiprocessing as mp
from pathlib import Path
import sys
import tempfile
from typing import Any

import numpy as np

from ntv_sim import effects as fx
from ntv_sim import ipm_sim
from ntv_sim.model import ipm
from ntv_sim.run import RunRequest, RunResult, _noise_covariance
from ntv_sim.sensors import models as sensors
from ntv_tools import sim_bag

from . import diagnose as dg
from .runs import load_run

FIT_LAYOUT = ((4.7, 'driver'), (5.5, 'none'), (6.9, 'driver'))
HOLD_LAYOUT = ((8.0, 'driver'),)
# magnitudes in units of Param.typical (see notes/gap.md: not yet tied to the measured
# detection thresholds of identifiability.signatures)
LOW, HIGH = 1.0, 2.5
OUT_OF_LIBRARY = ('aero_roll_moment', 'asymmetric_tire_stiffness', 'chassis_torsion_mode')
TRUTH_DT_S = 5e-4


def case_plan(n: int, seed: int) -> list[dict]:
    """40:10:10 in-library : null : out-of-library for n = 60 (proportional otherwise)."""
    rng = np.random.default_rng(seed)
    n_null = max(1, round(n / 6)) if n >= 3 else 0
    n_out = max(1, round(n / 6)) if n >= 3 else 0
    n_in = n - n_null - n_out
    names = list(fx.EFFECT_NAMES)
    cases = []
    for k in range(n_in):
        cases.append({'kind': 'in', 'effect': names[k % len(names)],
                      'level': 'low' if (k // len(names)) % 2 == 0 else 'high'})
    cases += [{'kind': 'null', 'effect': 'none', 'level': None} for _ in range(n_null)]
    cases += [{'kind': 'out', 'effect': OUT_OF_LIBRARY[k % 3], 'level': None}
              for k in range(n_out)]
    for k, c in enumerate(cases):
        c['seed'] = int(rng.integers(1 << 30))
        c['id'] = k
    return cases


def truth_params(effect: str, level: str, rng: np.random.Generator) -> dict[str, float]:
    e = fx.LIBRARY[effect]
    m = LOW if level == 'low' else HIGH
    out = {}
    for p in e.params:
        sign = 1.0 if p.low >= 0 else rng.choice([-1.0, 1.0])
        out[p.name] = float(np.clip(sign * m * p.typical * rng.uniform(0.8, 1.2), p.low, p.high))
    if effect == 'road_roughness':
        out['seed'] = int(rng.integers(1000, 10 ** 6))
    return out


def perturbed_model(rng: np.random.Generator, asym_tire: float = 0.0) -> ipm.IpmModel:
    data = copy.deepcopy(ipm.load().data)
    for b in data['bodies']:
        s = 0.01 if b['name'] == 'm_b2' else 0.02
        b['mass_kg'] = float(b['mass_kg']) * (1 + rng.uniform(-s, s))
        b['inertia_kgm2'] = float(b['inertia_kgm2']) * (1 + rng.uniform(-s, s))
    for s in data['suspensions']:
        s['stiffness_npm'] = float(s['stiffness_npm']) * (1 + rng.uniform(-0.03, 0.03))
    for t in data['tires']:
        t['stiffness_npm'] = float(t['stiffness_npm']) * (1 + rng.uniform(-0.03, 0.03))
        if t['name'] == 'W2':
            t['stiffness_npm'] *= 1 - asym_tire
    return ipm.build(data)


def _plugins(case: dict, model: ipm.IpmModel, speed: float, rng: np.random.Generator) -> list:
    if case['effect'] == 'aero_roll_moment':
        k = 0.6 * rng.choice([-1, 1])                   # N m per (m/s)^2 on m_b2
        b2 = model.body('m_b2')

        def aero(t, q, qd, _k=k * speed ** 2, _i=3 * b2 + 2):
            f = np.zeros(q.size)
            f[_i] = _k
            return f
        return [aero]
    if case['effect'] == 'chassis_torsion_mode':
        b1 = model.body('m_b1')
        c = model.data['course']
        from ntv_sim.course import Slalom
        edges = np.array(Slalom(float(c['radius_m']), float(c['offset_m']),
                                float(c['lead_in_m'])).phase_edges_m) / speed
        amp, w, zeta = 60.0, 2 * np.pi * 4.0, 0.08

        def torsion(t, q, qd, _e=edges, _i=3 * b1 + 2):
            f = np.zeros(q.size)
            for k, te in enumerate(_e):
                if t >= te:
                    tau = t - te
                    f[_i] += (-1) ** k * amp * np.exp(-zeta * w * tau) * np.sin(w * tau)
            return f
        return [torsion]
    return []


def simulate_truth(case: dict, speed: float, tilt: str, seed: int) -> RunResult:
    rng = np.random.default_rng(case['seed'])
    model = perturbed_model(rng, 0.25 if case['effect'] == 'asymmetric_tire_stiffness' else 0.0)
    effects = []
    if case['kind'] == 'in':
        effects = [(case['effect'], case['truth_params'])]
    dyn, sen = fx.split(effects)
    cfg = ipm_sim.RunConfig(speed, tilt, duration_s=20.0, dt_s=TRUTH_DT_S)
    sim = ipm_sim.IpmSimulator(model, cfg, dynamics=dyn,
                               plugins=_plugins(case, model, speed, rng))
    motion = sim.run()
    streams = sensors.measure(motion, rng=np.random.default_rng(seed), noise=True)
    streams = fx.apply_sensor_effects(streams, sen)
    req = RunRequest(speed_mps=speed, tilt=tilt, duration_s=20.0, seed=seed)
    return RunResult(req, motion, streams, 0.0, _noise_covariance(100.0, True))


def run_case(case: dict, out_dir: str) -> dict:
    rng = np.random.default_rng(case['seed'] + 1)
    if case['kind'] == 'in':
        case['truth_params'] = truth_params(case['effect'], case['level'], rng)
    paths = []
    for k, (v, tilt) in enumerate(FIT_LAYOUT + HOLD_LAYOUT):
        res = simulate_truth(case, v, tilt, case['seed'] + 10 + k)
        p = Path(out_dir) / f'case{case["id"]:03d}' / f'{k}_{tilt}_{v:g}'
        p.parent.mkdir(parents=True, exist_ok=True)
        sim_bag.write_run(p, res, truth=False)
        paths.append(p)
    loaded = [load_run(p) for p in paths]
    nf = len(FIT_LAYOUT)
    d = dg.diagnose([r for r, _ in loaded[:nf]], [r for r, _ in loaded[nf:]],
                    [i for _, i in loaded[:nf]], [i for _, i in loaded[nf:]], pool=None)
    v = d.verdict
    out = {**case, 'verdict': v.effect, 'set': v.set, 'confidence': v.confidence,
           'calibration_holdout_shrink': d.calibration.get('holdout_shrink')}
    fit = next((f for f in d.fits if f.effect == case['effect']), None)
    if case['kind'] == 'in' and fit is not None:
        tp = {k: x for k, x in case['truth_params'].items() if k != 'seed'}
        est = np.array([fit.params[k] for k in tp])
        tru = np.array(list(tp.values()))
        out['param_error'] = float(np.linalg.norm(est - tru) / max(np.linalg.norm(tru), 1e-12))
        out['ci_covers'] = bool(all(fit.ci90[k][0] <= x <= fit.ci90[k][1] for k, x in tp.items()))
        out['holdout_shrink'] = fit.holdout_shrink
    out['wall_s'] = d.timings.get('total_s')
    return out


def _score(c: dict) -> dict:
    truth, v, s = c['effect'], c['verdict'], c['set']
    if c['kind'] == 'in':
        hit = v == truth if not s else (truth in s and len(s) <= 2)
        wrong = v not in ('none', 'unexplained') and not hit
    elif c['kind'] == 'null':
        hit = v == 'none'
        wrong = v not in ('none', 'unexplained')
    else:
        hit = v == 'unexplained'
        wrong = v not in ('none', 'unexplained')
    return {'hit': bool(hit), 'wrong_effect': bool(wrong)}


def _run_case_star(a):
    return run_case(*a)


def run_suite(n: int, seed: int, workers: int = 2, out_dir: str | None = None) -> dict:
    from tqdm import tqdm
    cases = case_plan(n, seed)
    tmp = None
    if out_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix='ntv_gap_blind_')
        out_dir = tmp.name
    results = []
    try:
        with tqdm(total=len(cases), desc='ntv gap blind', unit='case', disable=None,
                  file=sys.stderr) as bar:
            if workers > 1:
                with ProcessPoolExecutor(workers, mp_context=mp.get_context('fork')) as pool:
                    for r in pool.map(_run_case_star, [(c, out_dir) for c in cases]):
                        results.append(r)
                        bar.update(1)
            else:
                for c in cases:
                    results.append(run_case(c, out_dir))
                    bar.update(1)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return summarize(results)


def summarize(results: list[dict]) -> dict:
    for r in results:
        r.update(_score(r))
    ins = [r for r in results if r['kind'] == 'in']

    def acc(rs_):
        return float(np.mean([r['hit'] for r in rs_])) if rs_ else None
    names = list(fx.EFFECT_NAMES) + ['none', 'unexplained']
    conf: dict[str, dict[str, int]] = {}
    for r in results:
        row = conf.setdefault(r['effect'], {})
        row[r['verdict']] = row.get(r['verdict'], 0) + 1
    pe = [r['param_error'] for r in ins if 'param_error' in r and r['hit']]
    sh = [r['holdout_shrink'] for r in ins if 'holdout_shrink' in r and r['hit']]
    cov = [r['ci_covers'] for r in ins if 'ci_covers' in r and r['hit']]
    base = [r['calibration_holdout_shrink'] for r in ins
            if r.get('calibration_holdout_shrink') is not None]
    return {
        'cases': len(results),
        'top1_accuracy': acc(ins),
        'top1_accuracy_high': acc([r for r in ins if r['level'] == 'high']),
        'top1_accuracy_low': acc([r for r in ins if r['level'] == 'low']),
        'false_attribution_rate': float(np.mean([r['wrong_effect'] for r in results])),
        'null_false_alarm_rate': (float(np.mean([not r['hit'] for r in results
                                                 if r['kind'] == 'null']))
                                  if any(r['kind'] == 'null' for r in results) else None),
        'out_of_library_wrong_effect_rate': (
            float(np.mean([r['wrong_effect'] for r in results if r['kind'] == 'out']))
            if any(r['kind'] == 'out' for r in results) else None),
        'median_param_error': float(np.median(pe)) if pe else None,
        'median_holdout_shrink': float(np.median(sh)) if sh else None,
        'median_holdout_shrink_high': _med([r for r in ins if r['level'] == 'high' and r['hit']]),
        'median_holdout_shrink_low': _med([r for r in ins if r['level'] == 'low' and r['hit']]),
        'ci90_coverage': float(np.mean(cov)) if cov else None,
        'baseline_calibration_only': {
            'top1_accuracy': 0.0,
            'median_holdout_shrink': float(np.median(base)) if base else None},
        'confusion': conf, 'labels': names,
        'results': results,
    }


def _med(rs_: list[dict]) -> float | None:
    v = [r['holdout_shrink'] for r in rs_ if 'holdout_shrink' in r]
    return float(np.median(v)) if v else None


def summary(res: dict) -> str:
    def f(x: Any) -> str:
        return 'n/a' if x is None else f'{x:.3f}'
    lines = [f'blind suite: {res["cases"]} cases',
             f'  top-1 accuracy {f(res["top1_accuracy"])} (high {f(res["top1_accuracy_high"])}, '
             f'low {f(res["top1_accuracy_low"])})',
             f'  false attribution rate {f(res["false_attribution_rate"])}; null false alarms '
             f'{f(res["null_false_alarm_rate"])}; out-of-library wrong effect '
             f'{f(res["out_of_library_wrong_effect_rate"])}',
             f'  median parameter error {f(res["median_param_error"])}; median held-out shrink '
             f'{f(res["median_holdout_shrink"])}; 90 % CI coverage {f(res["ci90_coverage"])}',
             f'  baseline (calibration only): median held-out shrink '
             f'{f(res["baseline_calibration_only"]["median_holdout_shrink"])}',
             '  confusion (truth -> verdicts):']
    for t, row in res['confusion'].items():
        lines.append(f'    {t:26s} ' + ', '.join(f'{k}: {v}' for k, v in sorted(row.items())))
    return '\n'.join(lines)
