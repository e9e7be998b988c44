r"""Identifiability of the effect library for the data at hand.

* :func:`signatures`: every effect at its typical magnitude, simulated on a set of
  nominal runs; where its whitened sensitivity lives (signals, phases, bands), how it
  scales with speed, and the *detection threshold*: the magnitude whose held-out chi^2
  decrease reaches the verdict's ``Z_EFFECT`` (Delta ~ p^2 |d|^2, z ~ p |d| / 2).
* :func:`confusion`: the cosine between effects' whitened sensitivities; 1 - cos^2 is
  what is left of one after the other is fitted to it. Pairs above ``CONFUSABLE_COS``
  cannot be separated by these runs.
* :data:`SEPARATORS`: for each pair the physics of which extra run tells them apart
  (checked by :func:`confusion` on the designed run set, notes/gap.md).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ntv_sim import effects as fx
from ntv_sim import replay
from ntv_sim.run import RunRequest, simulate_run

from . import residuals as rs

CONFUSABLE_COS = 0.9

# (a, b) -> the run that separates them and why (symmetric lookup)
SEPARATORS: dict[frozenset, dict] = {
    frozenset({'accel_bias', 'imu_misalignment'}): {
        'run': 'a run with larger yaw rate (higher speed) or a standstill with the vehicle '
               'rolled on a tilt table',
        'why': 'both tilt the measured gravity; a misalignment also rotates the yaw rate '
               'into gyro y and scales the lateral acceleration, a bias does not'},
    frozenset({'accel_bias', 'road_bank'}): {
        'run': 'the mirrored course (right arc first) or the same course driven in the '
               'opposite direction',
        'why': 'a road bank flips sign relative to the vehicle when it drives the other way; '
               'a sensor bias does not'},
    frozenset({'imu_misalignment', 'road_bank'}): {
        'run': 'the course driven in the opposite direction',
        'why': 'the bank flips relative to the vehicle, the mounting error does not'},
    frozenset({'driver_lean', 'road_bank'}): {
        'run': 'the course driven in the opposite direction',
        'why': 'the bank flips relative to the vehicle, the driver\'s offset does not'},
    frozenset({'driver_lean', 'imu_misalignment'}): {
        'run': 'a no-tilt run at another speed',
        'why': 'a lean moves the mass centre (roll of both bodies, tire loads), a mounting '
               'error only one sensor\'s reading'},
    frozenset({'driver_lean', 'accel_bias'}): {
        'run': 'a standstill run',
        'why': 'a lean rolls the vehicle (gyro-consistent), a bias only the readings'},
    frozenset({'pot_offset', 'driver_lean'}): {
        'run': 'a no-tilt run (theta_d = 0)',
        'why': 'a potentiometer gain error vanishes with theta_d, a driver lean does not'},
    frozenset({'pot_offset', 'imu_misalignment'}): {
        'run': 'a no-tilt run',
        'why': 'a potentiometer error moves the predicted m_b2 roll only through theta_d'},
    frozenset({'tire_lateral_compliance', 'sensor_delay'}): {
        'run': 'a run at another speed',
        'why': 'the relaxation lag sigma / v scales with 1 / v, a clock offset does not'},
    frozenset({'mass_error', 'driver_lean'}): {
        'run': 'the mirrored course',
        'why': 'a lean is asymmetric (flips relative to the turn), a mass error symmetric'},
    frozenset({'mass_error', 'pot_offset'}): {
        'run': 'a no-tilt run',
        'why': 'the gain error vanishes with theta_d = 0, a mass error does not'},
    frozenset({'joint_friction', 'road_roughness'}): {
        'run': 'a run at another speed on the same road',
        'why': 'roughness excites the wheel-hop band in proportion to speed; friction '
               'locks the struts at low excitation'},
}
GENERIC = {'run': 'a run at a speed outside the fit runs\' range, the mirrored course, and '
                  'a no-tilt run',
           'why': 'speed, turn direction and theta_d are the three inputs that change the '
                  'effects\' signatures differently'}


def separating_runs(names: Sequence[str], runs: Sequence[dict]) -> list[dict]:
    """The extra run(s) that would separate every pair of ``names`` (static physics table),
    skipping those the data already holds (``runs``: dicts with tilt/mirrored/speed)."""
    have_mirror = any(r.get('mirrored') for r in runs)
    have_notilt = any(r.get('tilt') == 'none' for r in runs)
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            s = dict(SEPARATORS.get(frozenset({a, b}), GENERIC))
            if ('opposite direction' in s['run'] or 'mirrored' in s['run']) and have_mirror:
                s['note'] = 'a mirrored run is already in the data: drive it on the same road'
            if 'no-tilt' in s['run'] and have_notilt:
                s['note'] = 'a no-tilt run is already in the data: add one at another speed'
            out.append({'pair': [a, b], **s})
    return out


def nominal_runs(speeds: Sequence[float] = (4.7, 6.9), tilts: Sequence[str] = ('driver', 'none'),
                 duration_s: float = 20.0, seed: int = 0) -> list[replay.MeasuredRun]:
    out = []
    for v in speeds:
        for tilt in tilts:
            res = simulate_run(RunRequest(speed_mps=v, tilt=tilt, duration_s=duration_s,
                                          seed=seed, noise=True))
            out.append(replay.from_streams(f'{tilt}_{v:g}', res.streams))
    return out


def signatures(runs: Sequence[replay.MeasuredRun], z_effect: float = 5.0,
               effects: Sequence[str] | None = None,
               threshold_runs: Sequence[str] | None = None) -> dict:
    """Signature and detection threshold of every effect on ``runs`` (simulated).

    ``threshold_runs``: names of the runs that play the held-out role (the verdict's z is
    a held-out z); default all of ``runs``."""
    from .candidates import Fitter
    from .diagnose import prepare
    data, _ = prepare(list(runs), [], pool=None)
    fitter = Fitter(data)
    names = list(effects or fx.EFFECT_NAMES)
    sens: dict[str, list] = {}
    table = {}
    for name in names:
        e = fx.LIBRARY[name]
        # the first parameter's direction (multi-parameter effects: all at typical)
        params = {p.name: p.typical for p in e.params}
        if name == 'road_roughness':
            params['seed'] = 3
        zs = [blk.whiten(p - blk.predicted) for blk, p in
              zip(data.fit, fitter.simulate(data.fit_runs, [(name, params)]))]
        sens[name] = zs
        norm2 = sum(float(np.sum(np.abs(z) ** 2)) for z in zs)
        by_signal = {s: sum(float(np.sum(np.abs(z[:, j]) ** 2)) for z in zs) / max(norm2, 1e-30)
                     for j, s in enumerate(rs.SIGNALS)}
        by_band = {}
        for bi, (lo, hi) in enumerate(rs.BANDS_HZ):
            acc = 0.0
            for z, blk in zip(zs, data.fit):
                m = rs.band_of(rs.freqs(blk.n, blk.rate_hz)) == bi
                acc += float(np.sum(np.abs(z[m]) ** 2))
            by_band[f'{lo:g}-{hi:g}_hz'] = acc / max(norm2, 1e-30)
        per_run = {r.name: float(np.sum(np.abs(z) ** 2)) for r, z in zip(data.fit_runs, zs)}
        # detection threshold: z = p |d| / 2 reaches z_effect for a held-out set as big
        # as this one (|d| per unit magnitude = sqrt(norm2) at typical)
        if threshold_runs:
            typical_norm = float(np.sqrt(sum(per_run[n] for n in threshold_runs)))
        else:
            typical_norm = float(np.sqrt(norm2))
        thr = float(2 * z_effect / max(typical_norm, 1e-12))     # in units of typical
        if name == 'road_roughness':
            thr = thr ** 2            # Gd scales the power, not the amplitude
        table[name] = {'signals': dict(sorted(by_signal.items(), key=lambda kv: -kv[1])[:4]),
                       'bands': by_band, 'per_run_chi2_at_typical': per_run,
                       'detection_threshold': {p.name: thr * p.typical for p in e.params},
                       'threshold_in_typicals': thr}
    cos = {}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            num = sum(float(np.sum(np.real(np.conj(x) * y))) for x, y in zip(sens[a], sens[b]))
            na = np.sqrt(sum(float(np.sum(np.abs(x) ** 2)) for x in sens[a]))
            nb = np.sqrt(sum(float(np.sum(np.abs(y) ** 2)) for y in sens[b]))
            c = num / max(na * nb, 1e-30)
            if abs(c) >= 0.5:
                cos[f'{a}|{b}'] = round(float(c), 3)
    return {'effects': table, 'cosine': cos,
            'confusable': [k for k, v in cos.items() if abs(v) >= CONFUSABLE_COS]}
