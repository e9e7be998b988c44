r"""Identifiability of the effect library for the data at hand.

* :func:`signatures`: every effect at its typical magnitude, simulated on a set of
  nominal runs; where its whitened sensitivity lives (signals, phases, bands), how it
  scales with speed, and the *detection threshold*: the magnitude whose held-out chi^2
  decrease reaches the verdict's ``Z_EFFECT`` (Delta ~ p^2 |d|^2, z ~ p |d| / 2).
* the confusion (``signatures()['cosine']``): the cosine between effects' whitened
  sensitivities; 1 - cos^2 is what is left of one after the other is fitted to it. Pairs
  above ``CONFUSABLE_COS`` cannot be separated by these runs.
* :data:`SEPARATORS`: for each pair the physics of which extra run tells them apart
  (checked by the confusion on the designed run set, notes/gap.md).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ntv_sim import effects as fx
from ntv_sim import replay

from . import candidates as cd
from . import residuals as rs

CONFUSABLE_COS = 0.9

# {a, b} -> the run that separates them and why (symmetric lookup)
SEPARATORS: dict[frozenset[str], dict[str, str]] = {
    frozenset((a, b)): {'run': run, 'why': why} for a, b, run, why in (
        ('accel_bias', 'imu_misalignment',
         'a run with larger yaw rate (higher speed) or a standstill with the vehicle rolled '
         'on a tilt table',
         'both tilt the measured gravity; a misalignment also rotates the yaw rate into '
         'gyro y and scales the lateral acceleration, a bias does not'),
        ('accel_bias', 'road_bank',
         'the mirrored course (right arc first) or the same course driven in the opposite '
         'direction',
         'a road bank flips sign relative to the vehicle when it drives the other way; a '
         'sensor bias does not'),
        ('imu_misalignment', 'road_bank', 'the course driven in the opposite direction',
         'the bank flips relative to the vehicle, the mounting error does not'),
        ('driver_lean', 'road_bank', 'the course driven in the opposite direction',
         "the bank flips relative to the vehicle, the driver's offset does not"),
        ('driver_lean', 'imu_misalignment', 'a no-tilt run at another speed',
         'a lean moves the mass centre (roll of both bodies, tire loads), a mounting error '
         "only one sensor's reading"),
        ('driver_lean', 'accel_bias', 'a standstill run',
         'a lean rolls the vehicle (gyro-consistent), a bias only the readings'),
        ('pot_offset', 'driver_lean', 'a no-tilt run (theta_d = 0)',
         'a potentiometer gain error vanishes with theta_d, a driver lean does not'),
        ('pot_offset', 'imu_misalignment', 'a no-tilt run',
         'a potentiometer error moves the predicted m_b2 roll only through theta_d'),
        ('tire_lateral_compliance', 'sensor_delay', 'a run at another speed',
         'the relaxation lag sigma / v scales with 1 / v, a clock offset does not'),
        ('mass_error', 'driver_lean', 'the mirrored course',
         'a lean is asymmetric (flips relative to the turn), a mass error symmetric'),
        ('mass_error', 'pot_offset', 'a no-tilt run',
         'the gain error vanishes with theta_d = 0, a mass error does not'),
        ('joint_friction', 'road_roughness', 'a run at another speed on the same road',
         'roughness excites the wheel-hop band in proportion to speed; friction locks the '
         'struts at low excitation'),
    )}
GENERIC = {'run': "a run at a speed outside the fit runs' range, the mirrored course, and "
                  'a no-tilt run',
           'why': 'speed, turn direction and theta_d are the three inputs that change the '
                  "effects' signatures differently"}


def separating_runs(names: Sequence[str], runs: Sequence[dict[str, Any]]
                    ) -> list[dict[str, Any]]:
    """The extra run(s) that would separate every pair of ``names`` (static physics table),
    skipping those the data already holds (``runs``: dicts with tilt/mirrored/speed)."""
    have_mirror = any(r.get('mirrored') for r in runs)
    have_notilt = any(r.get('tilt') == 'none' for r in runs)
    out: list[dict[str, Any]] = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            s = dict(SEPARATORS.get(frozenset({a, b}), GENERIC))
            if ('opposite direction' in s['run'] or 'mirrored' in s['run']) and have_mirror:
                s['note'] = 'a mirrored run is already in the data: drive it on the same road'
            if 'no-tilt' in s['run'] and have_notilt:
                s['note'] = 'a no-tilt run is already in the data: add one at another speed'
            out.append({'pair': [a, b], **s})
    return out


def signatures(runs: Sequence[replay.MeasuredRun], z_effect: float = 5.0,
               effects: Sequence[str] | None = None,
               threshold_runs: Sequence[str] | None = None) -> dict[str, Any]:
    """Signature and detection threshold of every effect on ``runs`` (simulated).

    ``threshold_runs``: names of the runs that play the held-out role (the verdict's z is
    a held-out z); default all of ``runs``."""
    data = cd.prepare(list(runs), [], pool=None)
    fitter = cd.Fitter(data)
    names = list(effects or fx.EFFECT_NAMES)
    sens: dict[str, list[cd.Array]] = {}
    table: dict[str, dict[str, Any]] = {}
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
        by_band: dict[str, float] = {}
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
    cos: dict[str, float] = {}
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
