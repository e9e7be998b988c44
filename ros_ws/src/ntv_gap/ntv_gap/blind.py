r"""The blind validation suite: hidden truths -> bags -> diagnosis -> score.

Each case draws a truth the diagnosis never sees: one library effect at a low or high
magnitude, nothing (null), or an effect outside the library (force plugin or changed
vehicle data). The truth shares none of the diagnosis's shortcuts (:mod:`.blind_truth`):
its own course (lead-in, radius, offset), per run its own driver (speed varying along
the run, a path that deviates from the course, its own tilt law), its IMU mounting
(given to the diagnosis as a vehicle file gives it), its sensor noise off the data sheet
by factors drawn per case, odometry noise, and sensor readings computed in another form
(numerical differentiation of the body trajectories, checked channel by channel against
the simulator's kinematics). Beyond that (against the inverse crime): integration step
0.5 ms (the replay uses 1 ms), perturbed nominal parameters (masses and inertias +-2 %,
m_b2 +-1 %, spring and tire stiffness +-3 %), an IMU latency of 0-1.5 ms and a random-walk
bias drift that the floor does not model, and the bag round trip (written, read back).
Truth forms differ from the candidates' where it is cheap: joint friction is a Stribeck
law (static peak 1.6 F_c, Stribeck speed 15 mm/s, 5 mm/s smoothing) through the
force-plugin API, not the library's tanh Coulomb law (scored against its breakaway level,
``STRIBECK`` below); the road is a two-track profile from another generator (FFT-shaped
white noise on a 5 cm grid, left/right coherence falling with spatial frequency, another
seed), not the library's sum of cosines with a constant coherence.

Magnitudes: low = 2x, high = 5x the detection threshold measured on the nominal layout
with the data sheet's noise, times the case's noise scale (``SensorDraw.scale``: the
larger of its IMU noise factors' geometric mean and its potentiometer's factor, at least
1; squared for the road, whose parameter scales the power): a threshold is proportional
to the sd of the floor in the effect's band.

Run layout per case: fit runs at 4.7 (driver), 5.5 (none), 6.9 (driver) m/s, held-out
run at 8.0 m/s (driver), the nominal speeds of each run's speed profile.
"""
from __future__ import annotations

from collections.abc import Callable
import copy
from dataclasses import dataclass
import json
import math
from pathlib import Path
import sys
import tempfile
from typing import Any

from numba import njit, types
import numpy as np
import yaml

from ntv_sim import effects as fx
from ntv_sim import fanout, ipm_sim, sim_bag
from ntv_sim.course import Slalom
from ntv_sim.model import ipm
from ntv_sim.run import RunRequest, RunResult, noise_covariance
from ntv_sim.vehicle import load as load_vehicle

from . import blind_truth as bt
from . import diagnose as dg
from .runs import load_run

FIT_LAYOUT = ((4.7, 'driver'), (5.5, 'none'), (6.9, 'driver'))
HOLD_LAYOUT = ((8.0, 'driver'),)
DURATION_S = 12.0             # the slalom ends at 35 m: 7.5 s at 4.7 m/s
# Detection thresholds, in units of Param.typical: the magnitude at which the held-out
# z of the verdict reaches Z_EFFECT = 5 on this layout (held-out run 8.0 m/s driver,
# 12 s), measured by identifiability.signatures() on nominal runs
# (``measure_thresholds()``; notes/gap.md). road_roughness: Whittle z of the spectrum.
THRESHOLDS_TYPICALS = {
    'joint_friction': 0.302, 'road_roughness': 5.3e-05, 'imu_misalignment': 0.310,
    'accel_bias': 3.813, 'pot_offset': 0.323, 'sensor_delay': 0.184,
    'tire_lateral_compliance': 0.089, 'driver_lean': 1.44, 'mass_error': 0.824,
    'road_bank': 0.351}
LOW, HIGH = 2.0, 5.0          # x the detection threshold (clipped to the plausible range)
OUT_OF_LIBRARY = ('aero_roll_moment', 'asymmetric_tire_stiffness', 'chassis_torsion_mode',
                  'gyroscopic_roll_moment')
STRIBECK = (1.6, 0.015, 0.005)          # static / Coulomb, Stribeck speed, smoothing (m/s)
# A Coulomb fit of the Stribeck truth is scored against its static (breakaway) level
# F_s = 1.6 F_c, not its sliding level F_c: on this layout the struts mostly stick (the
# 4.7 m/s run never slides faster than 2 cm/s), a stuck strut moves the vehicle alike
# under any law whose level exceeds its load, and the response changes where the load
# breaks it free, at F_s. Measured on seed 3: Coulomb estimates 1.03 and 1.04 F_s at
# F_c = 31 and 39 N, 0.90 and 0.92 F_s at 96 N (notes/gap.md, "Friction: which level").


def measure_thresholds(seed: int = 100) -> dict[str, Any]:
    """identifiability.signatures() on nominal runs of this layout (held-out z)."""
    from ntv_sim import replay
    from ntv_sim.run import simulate_run

    from . import identifiability
    runs = []
    for k, (v, tilt) in enumerate(FIT_LAYOUT + HOLD_LAYOUT):
        res = simulate_run(RunRequest(speed_mps=v, tilt=tilt, duration_s=DURATION_S,
                                      seed=seed + k, noise=True))
        runs.append(replay.from_streams(f'{k}_{tilt}_{v:g}', res.streams))
    return identifiability.signatures(runs, threshold_runs=[runs[-1].name])


def case_plan(n: int, seed: int, duration_s: float = DURATION_S, compound: int = 0
              ) -> list[dict[str, Any]]:
    """40:10:10 in-library : null : out-of-library for n = 60 (proportional otherwise),
    then ``compound`` cases of two and three library effects at once (alternately), each
    effect low or high at random; ``duration_s``: the length of every run (the thresholds
    hold for DURATION_S). The first n cases of a seed are the same with or without
    compound cases."""
    rng = np.random.default_rng(seed)
    n_null = max(1, round(n / 6)) if n >= 3 else 0
    n_out = max(1, round(n / 6)) if n >= 3 else 0
    n_in = n - n_null - n_out
    names = list(fx.EFFECT_NAMES)
    cases: list[dict[str, Any]] = []
    for k in range(n_in):
        cases.append({'kind': 'in', 'effect': names[k % len(names)],
                      'level': 'low' if (k // len(names)) % 2 == 0 else 'high'})
    cases += [{'kind': 'null', 'effect': 'none', 'level': None} for _ in range(n_null)]
    cases += [{'kind': 'out', 'effect': OUT_OF_LIBRARY[k % len(OUT_OF_LIBRARY)], 'level': None}
              for k in range(n_out)]
    mix = np.random.default_rng([seed, 1])           # apart from the single cases' draws
    for k in range(compound):
        chosen = [str(e) for e in mix.choice(names, 2 + k % 2, replace=False)]
        cases.append({'kind': 'compound', 'effect': '+'.join(chosen), 'effects': chosen,
                      'levels': [str(v) for v in mix.choice(['low', 'high'], len(chosen))],
                      'level': None})
    for k, c in enumerate(cases):
        c['seed'] = int(rng.integers(1 << 30))
        c['id'] = k
        c['duration_s'] = float(duration_s)
    return cases


def truth_effects(case: dict[str, Any]) -> list[tuple[str, dict[str, float]]]:
    """The library effects of a case's truth with their parameters (drawn by run_case)."""
    if case['kind'] == 'in':
        return [(case['effect'], case['truth_params'])]
    if case['kind'] == 'compound':
        return [(t['effect'], t['params']) for t in case['truth']]
    return []


def truth_params(effect: str, level: str, rng: np.random.Generator, noise_scale: float = 1.0
                 ) -> dict[str, float]:
    """The truth's parameters at ``level`` (x the detection threshold x ``noise_scale``,
    squared for the road)."""
    e = fx.LIBRARY[effect]
    m = ((LOW if level == 'low' else HIGH) * THRESHOLDS_TYPICALS[effect]
         * noise_scale ** (2 if effect == 'road_roughness' else 1))
    out = {}
    for p in e.params:
        sign = 1.0 if p.low >= 0 else rng.choice([-1.0, 1.0])
        out[p.name] = float(np.clip(sign * m * p.typical * rng.uniform(0.8, 1.2), p.low, p.high))
    if effect == 'road_roughness':
        # the truth's coherence is another function (two_track_road: 1 / (1 + (n/n_c)^2)),
        # not the candidate's c exp(-n L): only the level Gd is scored
        del out['track_coherence'], out['coherence_decay_m']
        out['seed'] = int(rng.integers(1000, 10 ** 6))
        out['coherence_corner'] = float(rng.uniform(0.1, 0.5))
    return out


def perturbed_model(rng: np.random.Generator, asym_tire: float = 0.0) -> ipm.IpmModel:
    data = copy.deepcopy(load_vehicle().data)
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


def stribeck_plugin(model: ipm.IpmModel, coulomb_n: float) -> ipm_sim.CompiledPlugin:
    """Strut friction of Stribeck form as a force plugin (CONTRACT.md plugin API):
    F(v) = (F_c + (F_s - F_c) exp(-(v / v_s)^2)) tanh(v / v_eps) along each strut.
    Compiled (:func:`_stribeck_force`), so the simulator steps it in compiled code: as a
    Python plugin stepped by a Python RK4 it took ~7 s of each 12 s truth run."""
    ratio, v_s, v_eps = STRIBECK
    bodies = np.ascontiguousarray(model.sp_b, dtype=np.int64)
    mounts = np.ascontiguousarray(np.column_stack([model.sp_si, model.sp_sj]), dtype=float)
    return ipm_sim.CompiledPlugin(_stribeck_force, (bodies, mounts, float(coulomb_n),
                                                    float(ratio * coulomb_n), float(v_s),
                                                    float(v_eps)))


# bodies (ns, 2), mounts (ns, 4), F_c, F_s, v_s, v_eps (ipm_sim.CompiledPlugin's signature)
_STRIBECK_SIGNATURE = types.float64[::1](
    types.float64, types.float64[::1], types.float64[::1],
    types.Tuple((types.int64[:, ::1], types.float64[:, ::1]) + (types.float64,) * 4))


@njit(_STRIBECK_SIGNATURE, cache=True, error_model='numpy')
def _stribeck_force(t, q, qd, params):
    """The generalised forces of :func:`stribeck_plugin`: strut k joins bodies
    ``bodies[k]`` at the body-frame points ``mounts[k, :2]`` (on i) and ``mounts[k, 2:]``
    (on j); it opposes the strut's extension rate, on j, and reacts on i."""
    bodies, mounts, coulomb_n, fs, v_s, v_eps = params
    f = np.zeros(q.size)
    for k in range(bodies.shape[0]):
        i, j = bodies[k, 0], bodies[k, 1]
        sxi, syi, sxj, syj = mounts[k, 0], mounts[k, 1], mounts[k, 2], mounts[k, 3]
        ci, sni = math.cos(q[3 * i + 2]), math.sin(q[3 * i + 2])
        cj, snj = math.cos(q[3 * j + 2]), math.sin(q[3 * j + 2])
        rxi, ryi = ci * sxi - sni * syi, sni * sxi + ci * syi
        rxj, ryj = cj * sxj - snj * syj, snj * sxj + cj * syj
        dx = q[3 * j] + rxj - q[3 * i] - rxi
        dy = q[3 * j + 1] + ryj - q[3 * i + 1] - ryi
        norm = math.hypot(dx, dy)
        ux, uy = dx / norm, dy / norm
        wi, wj = qd[3 * i + 2], qd[3 * j + 2]
        rate = (ux * (qd[3 * j] - wj * ryj - qd[3 * i] + wi * ryi)
                + uy * (qd[3 * j + 1] + wj * rxj - qd[3 * i + 1] - wi * rxi))
        mag = ((coulomb_n + (fs - coulomb_n) * math.exp(-(rate / v_s) ** 2))
               * math.tanh(rate / v_eps))
        fx, fy = -mag * ux, -mag * uy
        f[3 * j] += fx
        f[3 * j + 1] += fy
        f[3 * j + 2] += rxj * fy - ryj * fx
        f[3 * i] -= fx
        f[3 * i + 1] -= fy
        f[3 * i + 2] -= rxi * fy - ryi * fx
    return f


def two_track_road(gd_n0_m3: float, seed: int, wheel_gap_m: float, length_m: float = 200.0,
                   dx: float = 0.01, coherence_corner: float = 0.3):
    """A road from another generator than the library's: white noise shaped in the
    spatial-frequency domain to Gd(n) = Gd(n0) (n / n0)^-2 (0.02-10 cycle/m), two tracks
    whose coherence falls with spatial frequency, gamma(n) = 1 / (1 + (n / n_c)^2)
    (long waves are shared by both tracks, short ones are not: the form of measured
    parallel-track coherence; the library's candidate has a constant coherence), W1 on
    their mean (front and rear wheel). Linear interpolation between the points ``dx``
    apart passes sinc^2(n dx) of the PSD: at 1 cm 0.97 at 10 cycle/m (at 5 cm, before,
    0.86 / 0.63 / 0.31 of it at 2-4 / 4-7 / 7-10 cycle/m, so the truth's road was weaker
    than its stated level)."""
    rng = np.random.default_rng(seed)
    n = int(length_m / dx)
    nf = np.fft.rfftfreq(n, dx)
    psd = np.where((nf >= 0.02) & (nf <= 10.0), gd_n0_m3 * (np.maximum(nf, 1e-6) / 0.1) ** -2,
                   0.0)
    amp = np.sqrt(psd * n / (4 * dx))          # var = sum G dn (one-sided G)
    gamma = 1.0 / (1.0 + (nf / coherence_corner) ** 2)

    def spectrum():
        return amp * (rng.normal(size=nf.size) + 1j * rng.normal(size=nf.size))
    common, a, b = spectrum(), spectrum(), spectrum()
    left = np.fft.irfft(np.sqrt(gamma) * common + np.sqrt(1 - gamma) * a, n=n)
    right = np.fft.irfft(np.sqrt(gamma) * common + np.sqrt(1 - gamma) * b, n=n)
    x = np.arange(n) * dx - 20.0
    centre = 0.5 * (left + right)

    def profile(s, tire):
        s = np.asarray(s, float)
        if tire == 'W1':
            return 0.5 * (np.interp(s, x, centre) + np.interp(s - wheel_gap_m, x, centre))
        return np.interp(s, x, right if tire == 'W2' else left)
    return profile


def _plugins(case: dict, model: ipm.IpmModel, course: Slalom, rng: np.random.Generator
             ) -> Callable[[bt.Path], list]:
    """The truth's force plugins on a run's path (Stribeck friction, out-of-library)."""
    library = dict(truth_effects(case))
    if 'joint_friction' in library:
        friction = stribeck_plugin(model, library['joint_friction']['strut_coulomb_n'])
        return lambda p: [friction]
    sign = float(rng.choice([-1, 1]))
    b1, b2 = model.body('m_b1'), model.body('m_b2')
    if case['effect'] == 'gyroscopic_roll_moment':
        # wheel-spin gyroscopic roll moment on the chassis: M = (I_spin / r_w) a_lat, the
        # run's own lateral acceleration
        def gyro(p: bt.Path):
            return [ipm_sim.CompiledPlugin(_moment_of_path, (
                np.ascontiguousarray(p.t), np.ascontiguousarray(p.speed * p.yaw_rate),
                2.5 * sign, 1.0, 3 * b1 + 2))]                  # N m per m/s^2
        return gyro
    if case['effect'] == 'aero_roll_moment':
        def aero(p: bt.Path):
            return [ipm_sim.CompiledPlugin(_moment_of_path, (
                np.ascontiguousarray(p.t), np.ascontiguousarray(p.speed), 0.6 * sign, 2.0,
                3 * b2 + 2))]                                   # N m per (m/s)^2 on m_b2
        return aero
    if case['effect'] == 'chassis_torsion_mode':
        amp, w, zeta = 60.0, 2 * np.pi * 4.0, 0.08

        def torsion(p: bt.Path):
            # a transient at each arc switch, when the run passes it
            edges = np.interp(np.array(course.phase_edges_m), p.s, p.t)
            return [ipm_sim.CompiledPlugin(_torsion_transients, (
                np.ascontiguousarray(edges), amp, w, zeta, 3 * b1 + 2))]
        return torsion
    return lambda p: []


# (times, signal, gain, power, coordinate): a moment gain * signal(t)^power on one angle
_MOMENT_SIGNATURE = types.float64[::1](
    types.float64, types.float64[::1], types.float64[::1],
    types.Tuple((types.float64[::1], types.float64[::1], types.float64, types.float64,
                 types.int64)))


@njit(_MOMENT_SIGNATURE, cache=True, error_model='numpy')
def _moment_of_path(t, q, qd, params):
    """A roll moment from the run's path: ``gain * interp(t, times, signal) ** power`` on
    coordinate ``i`` (power 1: the gyroscopic moment of the lateral acceleration, 2: the
    aerodynamic moment of the speed)."""
    times, signal, gain, power, i = params
    f = np.zeros(q.size)
    x = np.interp(t, times, signal)
    f[i] = gain * (x if power == 1.0 else x ** 2)
    return f


# (edge times, amplitude, omega, zeta, coordinate)
_TORSION_SIGNATURE = types.float64[::1](
    types.float64, types.float64[::1], types.float64[::1],
    types.Tuple((types.float64[::1], types.float64, types.float64, types.float64,
                 types.int64)))


@njit(_TORSION_SIGNATURE, cache=True, error_model='numpy')
def _torsion_transients(t, q, qd, params):
    """A damped 4 Hz moment on coordinate ``i`` from each arc switch on, alternating in
    sign: (-1)^k amp exp(-zeta w tau) sin(w tau), tau the time since switch k."""
    edges, amp, w, zeta, i = params
    f = np.zeros(q.size)
    for k in range(edges.shape[0]):
        if t >= edges[k]:
            tau = t - edges[k]
            f[i] += (1.0 if k % 2 == 0 else -1.0) * amp * math.exp(-zeta * w * tau) \
                * math.sin(w * tau)
    return f


@dataclass(frozen=True)
class CaseTruth:
    """What a case's runs share: the truth's model (perturbed tables, its IMU mounting),
    its course, mounting and sensor chain."""

    model: ipm.IpmModel
    draw: bt.CaseDraw
    course: Slalom                 # draw.course


def case_truth(case: dict[str, Any]) -> CaseTruth:
    rng = np.random.default_rng(case['seed'])
    model = perturbed_model(rng, 0.25 if case['effect'] == 'asymmetric_tire_stiffness' else 0.0)
    course = bt.draw_course(rng)
    draw = bt.draw_case(rng, model, course)
    return CaseTruth(bt.with_mounts(model, draw.mounts), draw, course)


def simulate_truth(case: dict, truth: CaseTruth, speed: float, tilt: str, run: int
                   ) -> RunResult:
    """One run of the case's truth, measured by its own sensor chain."""
    seed = case['seed'] + 10 + run
    library = truth_effects(case)
    dyn, sen = fx.split([(e, p) for e, p in library
                         if e not in ('joint_friction', 'road_roughness')])
    road = None
    for e, params in library:
        if e == 'road_roughness':
            lay = truth.model.data['layout']
            road = two_track_road(params['gd_n0_m3'], int(params['seed']),
                                  float(lay['wheelbase_m']) + float(lay['l_c_m']),
                                  coherence_corner=params['coherence_corner'])
    plugins = _plugins(case, truth.model, truth.course,
                       np.random.default_rng(case['seed'] + 2))
    driver = bt.draw_driver(np.random.default_rng(case['seed'] + 20 + run))
    motion, p, model, bank = bt.simulate(truth.model, truth.draw, driver, speed, tilt,
                                         case['duration_s'], dyn, road, plugins)
    srng = np.random.default_rng(seed)
    streams = bt.measure(motion, p, model, bank, truth.draw, load_vehicle().sensors, srng)
    streams = bt.sensor_chain_extras(streams, srng)
    streams = fx.apply_sensor_effects(streams, sen)
    req = RunRequest(speed_mps=speed, tilt=tilt, duration_s=case['duration_s'], seed=seed)
    return RunResult(req, motion, streams, 0.0, noise_covariance(bt.SAMPLE_RATE_HZ, True))


def run_case(case: dict[str, Any], out_dir: str) -> dict[str, Any]:
    truth = case_truth(case)
    rng = np.random.default_rng(case['seed'] + 1)
    if case['kind'] == 'in':
        case['truth_params'] = truth_params(case['effect'], case['level'], rng,
                                            truth.draw.sensors.scale)
    if case['kind'] == 'compound':
        case['truth'] = [{'effect': e, 'level': lv,
                          'params': truth_params(e, lv, rng, truth.draw.sensors.scale)}
                         for e, lv in zip(case['effects'], case['levels'])]
    case['truth_draw'] = {'course': {'radius_m': truth.course.radius_m,
                                     'offset_m': truth.course.offset_m,
                                     'lead_in_m': truth.course.lead_in_m},
                          'mounts': truth.draw.mounts,
                          'noise_scale': truth.draw.sensors.scale}
    case_dir = Path(out_dir) / f'case{case["id"]:03d}'
    case_dir.mkdir(parents=True, exist_ok=True)
    # the mounting reaches the diagnosis as a vehicle file does
    vehicle_path = case_dir / 'vehicle.yaml'
    vehicle_path.write_text(yaml.safe_dump(bt.vehicle_file(truth.draw.mounts)))
    paths = []
    for k, (v, tilt) in enumerate(FIT_LAYOUT + HOLD_LAYOUT):
        res = simulate_truth(case, truth, v, tilt, k)
        p = case_dir / f'{k}_{tilt}_{v:g}'
        sim_bag.write_run(p, res, truth=False)
        paths.append(p)
    return score_case(case, case_dir, paths)


def score_case(case: dict[str, Any], case_dir: Path, paths: list[Path]) -> dict[str, Any]:
    """The diagnosis of a case's recorded runs (``paths``: FIT_LAYOUT then HOLD_LAYOUT,
    read with the case's vehicle file) scored against its truth; written to
    ``case_dir/result.json``. Apart from :func:`run_case` so that the same bags can be
    diagnosed again by a changed diagnosis."""
    veh = load_vehicle(case_dir / 'vehicle.yaml')
    loaded = [load_run(p, v=veh) for p in paths]
    nf = len(FIT_LAYOUT)
    d = dg.diagnose([r for r, _ in loaded[:nf]], [r for r, _ in loaded[nf:]],
                    [i for _, i in loaded[:nf]], [i for _, i in loaded[nf:]], pool=None)
    verdict = d.verdict
    out = {**case, 'verdict': verdict.effect, 'set': verdict.set,
           'confidence': verdict.confidence,
           'calibration_holdout_shrink': d.calibration.get('holdout_shrink'),
           'reason': verdict.reason, 'partial_candidate': verdict.partial,
           'cells_beyond': int(d.where['cells']['beyond']),
           'cells_beyond_null_model': int(d.where.get('cells_null_model', {}).get('beyond', -1)),
           'noise_ratio': {k: c['ratio'] for k, c in d.data.noise.to_json().items()}
           if d.data else {}, 'verdict_effects': verdict.effects}
    fit = next((f for f in d.fits if f.effect == case['effect']), None)
    if case['kind'] == 'in' and fit is not None:
        out.update(fit_scores(case, fit.params, fit.ci90), holdout_shrink=fit.hold_chi2.shrink)
    if case['kind'] == 'compound':
        # each true effect named: its joint estimate against its truth
        out['effect_scores'] = {
            t['effect']: fit_scores({'effect': t['effect'], 'truth_params': t['params']},
                                    e['params'], e['ci90'])
            for t in case['truth'] for e in verdict.effects if e['effect'] == t['effect']}
    out['wall_s'] = d.timings.get('total_s')
    (case_dir / 'result.json').write_text(
        json.dumps(out, indent=1, default=float))
    return out


def fit_scores(case: dict[str, Any], params: dict[str, float],
               ci90: dict[str, Any]) -> dict[str, Any]:
    """The true effect's fitted parameters against the case's truth: relative error of
    the parameter vector and whether every 90 % interval holds its true value."""
    tp = {k: x for k, x in case['truth_params'].items()
          if k not in ('seed', 'coherence_corner')}
    out: dict[str, Any] = {}
    if case['effect'] == 'joint_friction':
        tp = {'strut_coulomb_n': STRIBECK[0] * tp['strut_coulomb_n']}
        out['truth_equivalent'] = tp
    est = np.array([params[k] for k in tp])
    tru = np.array(list(tp.values()))
    out['estimate'], out['ci90'] = params, ci90
    out['param_error'] = float(np.linalg.norm(est - tru)
                               / max(float(np.linalg.norm(tru)), 1e-12))
    out['ci_covers'] = bool(all(ci90[k][0] <= x <= ci90[k][1] for k, x in tp.items()))
    return out


def _score(c: dict) -> dict:
    """Hit and wrong effect of one case; a verdict that names no effect of the library
    (``none``, ``unexplained``, or no verdict at all) is never a wrong effect. A compound
    case: hit when every true effect is named (an entry of ``verdict.effects`` or in its
    set of at most two), an extra effect when an entry holds no true effect."""
    truth, v, s = c['effect'], c['verdict'], c['set']
    named = v in fx.LIBRARY
    if c['kind'] == 'compound':
        entries = [[e['effect']] + [m for m in e.get('set', []) if m != e['effect']]
                   for e in c.get('verdict_effects') or []]
        found = {t for t in c['effects'] for ent in entries
                 if t in ent and len(set(ent)) <= 2}
        extra = any(not set(ent) & set(c['effects']) for ent in entries)
        return {'hit': found == set(c['effects']), 'wrong_effect': extra,
                'named_true': sorted(found)}
    if c['kind'] == 'in':
        hit = v == truth if not s else (truth in s and len(s) <= 2)
    else:
        hit = v == ('none' if c['kind'] == 'null' else 'unexplained')
    return {'hit': bool(hit), 'wrong_effect': bool(named and not hit)}


def _run_case_star(a):
    case, out_dir = a
    if out_dir is not None:
        return run_case(case, out_dir)
    # a temp dir on the worker that runs the case: no shared file system needed
    with tempfile.TemporaryDirectory(prefix='ntv_gap_blind_') as tmp:
        return run_case(case, tmp)


def run_suite(n: int, seed: int, workers: int | None = 2, out_dir: str | None = None,
              scheduler: str | None = None, duration_s: float = DURATION_S,
              compound: int = 0) -> dict:
    """``out_dir`` (kept bags and results) must be on a file system every worker sees."""
    from tqdm import tqdm
    cases = _interleaved(case_plan(n, seed, duration_s, compound))
    results = []
    with tqdm(total=len(cases), desc='ntv gap blind', unit='case', disable=None,
              file=sys.stderr) as bar, fanout.executor(workers, scheduler) as pool:
        tasks = [(c, out_dir) for c in cases]
        for r in map(_run_case_star, tasks) if pool is None else pool.map(_run_case_star, tasks):
            results.append(r)
            bar.update(1)
    return summarize(sorted(results, key=lambda r: r['id']))


def _interleaved(cases: list[dict]) -> list[dict]:
    """The plan in an order that spreads each kind (in-library, null, out-of-library)
    evenly over the run, so the cases done at any point, of a suite stopped early or
    watched through its ``--out`` results, hold every kind in proportion."""
    rank: dict[str, int] = {}
    count = {k: sum(c['kind'] == k for c in cases) for k in {c['kind'] for c in cases}}
    keyed = []
    for c in cases:
        r = rank[c['kind']] = rank.get(c['kind'], -1) + 1
        keyed.append(((r + 0.5) / count[c['kind']], c['id'], c))
    return [c for *_, c in sorted(keyed, key=lambda k: k[:2])]


def summarize(results: list[dict]) -> dict:
    for r in results:
        r.update(_score(r))
    ins = [r for r in results if r['kind'] == 'in']
    comp = [r for r in results if r['kind'] == 'compound']
    single = [r for r in results if r['kind'] != 'compound']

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
        'false_attribution_rate': float(np.mean([r['wrong_effect'] for r in single])),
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
        **(_compound_scores(comp) if comp else {}),
        'results': results,
    }


def _compound_scores(comp: list[dict]) -> dict[str, Any]:
    """CONTRACT.md's compound keys, and per effect its recall inside compounds, its
    coverage by the 90 % interval of its joint estimate."""
    recall: dict[str, list[bool]] = {}
    covers: dict[str, list[bool]] = {}
    for r in comp:
        for e in r['effects']:
            recall.setdefault(e, []).append(e in r.get('named_true', []))
            if e in r.get('effect_scores', {}):
                covers.setdefault(e, []).append(bool(r['effect_scores'][e]['ci_covers']))
    return {'compound_cases': len(comp),
            'compound_all_named_rate': float(np.mean([r['hit'] for r in comp])),
            'compound_extra_effect_rate': float(np.mean([r['wrong_effect'] for r in comp])),
            'compound_recall': {e: float(np.mean(v)) for e, v in sorted(recall.items())},
            'compound_ci90_coverage': {e: float(np.mean(v)) for e, v in sorted(covers.items())}}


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
    if 'compound_cases' in res:
        lines[-1:-1] = [f'  compound ({res["compound_cases"]} cases): every true effect named '
                        f'{f(res["compound_all_named_rate"])}; an effect not in the truth '
                        f'{f(res["compound_extra_effect_rate"])}']
    for t, row in res['confusion'].items():
        lines.append(f'    {t:26s} ' + ', '.join(f'{k}: {v}' for k, v in sorted(row.items())))
    return '\n'.join(lines)


def warm() -> float:
    """Compile the truth's compiled plugins (friction, path moments, torsion; each
    stepped by ``ipm_sim._plugin_integrate``) into numba's cache, as
    ``tools/build_ws.sh`` does for the simulator's kernels (otherwise the first case of
    each compiles for ~10 s)."""
    import time
    t0 = time.perf_counter()
    model = load_vehicle().model
    cfg = ipm_sim.RunConfig(8.0, 'driver', duration_s=0.01, dt_s=bt.TRUTH_DT_S,
                            sample_rate_hz=bt.KINEMATICS_RATE_HZ)
    times = np.linspace(0.0, 1.0, 11)
    for plugin in (stribeck_plugin(model, 60.0),
                   ipm_sim.CompiledPlugin(_moment_of_path, (times, times, 1.0, 1.0, 2)),
                   ipm_sim.CompiledPlugin(_torsion_transients, (times, 1.0, 1.0, 0.1, 2))):
        ipm_sim.make_simulator(model, cfg, plugins=[plugin]).run()
    return time.perf_counter() - t0


if __name__ == '__main__':  # pragma: no cover
    print(f'blind truth plugins compiled and cached in {warm():.1f} s')

