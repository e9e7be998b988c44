r"""The verdict: ``none``, one effect, a set the data cannot separate, or ``unexplained``.

Explicit thresholds (notes/gap.md says why each has its value):

``Z_EFFECT``      a candidate *explains* something only when its held-out chi^2 decrease
                  Delta is ``Z_EFFECT`` noise sd above zero: z = Delta / (2 |d|), |d| the
                  whitened size of its predicted change (the sd of Delta when the
                  candidate is wrong is 2 |d|; its mean is then -|d|^2 < 0).
``GAP_EXCESS``    the residual is *beyond the floor* when its mean whitened power exceeds
                  1 + GAP_EXCESS (fit and held-out runs together) or a band x phase cell
                  stays beyond it after the nominal model is re-fitted within its stated
                  tolerance (null_model.py); else, without a candidate at ``Z_EFFECT``
                  or with one that removes less than ``SHRINK_MIN`` or a random one, the
                  verdict is ``none``. (Blind seed 45: a null case's bias drift left one
                  cell beyond the exact-nominal floor, none after the re-fit; the road,
                  fitted at z = 5, then removed 0.11 of it and the gap was called
                  unexplained.)
``SHRINK_MIN``    the best candidate must remove this fraction of the held-out RMS beyond
                  the floor, else the gap is ``unexplained`` (a candidate that explains a
                  little of a big gap is not its cause). Calibrated on the blind suite,
                  seed 1 (notes/gap.md): the true in-library effects removed 0.28-0.45
                  where they missed 0.45 (the held-out excess also holds what the truth's
                  perturbed tables, latency and drift add, which no candidate removes),
                  the best deterministic candidate of an out-of-library truth 0.07-0.14;
                  0.25 lies between. Validated on another seed.
``HOMOGENEITY_P`` the effect's parameter fitted run by run must agree across runs (an
                  aerodynamic moment fitted as a driver lean wants a different lean at
                  every speed). The disagreement counts when p is below this, the
                  run-specific parameters would remove more than ``HETEROGENEITY`` of the
                  chi^2 the shared one removes (material), *and* the shared parameter
                  does not transfer to the held-out run (shrink < ``SHRINK_TRANSFER``):
                  the held-out run is at a speed outside the fit runs', so a mechanism
                  with the wrong speed trend mispredicts it (a v^2 moment fitted as a
                  constant on 4.7-6.9 m/s predicts ~55 % of it at 8.0 m/s: shrink ~0.55).
                  An effect that transfers is named, its heterogeneity stated as a form
                  warning (a Stribeck friction fitted as Coulomb: the level that fits
                  depends on the strut speed).
(stochastic)      a random candidate (the road) fits a spectrum; it explains the gap only
                  where it is: of the band x phase cells beyond the floor (after the
                  tolerance re-fit), at most half may stay beyond the floor plus a
                  realisation of it (``diagnose.stationarity_cells``; one realisation
                  makes a stray cell likely), else ``unexplained``. And only where
                  there is a gap: with the excess power below ``GAP_EXCESS`` and no cell
                  beyond the floor, its spectral z alone is ``none``. Its z sums a
                  power excess over every bin of every signal, so a floor whose spectral
                  shape is a few per cent off (what the truth's own kinematics,
                  orientation error and tables leave) reaches z = 5 on runs with no
                  effect at all (blind suite seed 41: 2 of 5 null and out-of-library
                  cases named the road at z = 5.0-7.2 with no cell beyond the floor; the
                  true roads at 2x their threshold had 1-2 cells beyond).
``Z_SET``         a runner-up whose chi^2 (all runs) is within Z_SET sd of the best's, the
                  sd being 2 |d_ab| with d_ab the whitened difference of their
                  predictions, cannot be told apart: both go in ``set``.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import stats

from . import identifiability
from . import residuals as rs
from .candidates import Fit, _inner

Z_EFFECT = 5.0
GAP_EXCESS = 0.10
SHRINK_MIN = 0.25
HOMOGENEITY_P = 1e-4
Z_SET = 2.0
HETEROGENEITY = 0.1           # run-specific parameters add > 10 % (candidates._homogeneity)
SHRINK_TRANSFER = 0.8
MAX_SET = 3


@dataclass
class Verdict:
    effect: str                       # effect name | 'none' | 'unexplained'
    set: list[str]
    confidence: float
    reason: str
    separating_run: list[dict[str, Any]] = field(default_factory=list)
    partial: str | None = None        # the best candidate when the gap is unexplained
    # the effects that together explain the gap, largest first (CONTRACT.md,
    # ``verdict.effects``); empty for ``none`` and ``unexplained``
    effects: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {'effect': self.effect, 'set': list(self.set),
                'confidence': round(float(self.confidence), 4), 'reason': self.reason,
                'separating_run': self.separating_run, 'partial_candidate': self.partial,
                'effects': self.effects}


def named(f: Fit, members: Sequence[str], added_shrink: float) -> dict[str, Any]:
    """One entry of ``verdict.effects``: the effect's parameters, their 90 % intervals,
    the held-out shrink it adds to the effects before it, the set it cannot be told
    from."""
    return {'effect': f.effect, 'params': {k: float(v) for k, v in f.params.items()},
            'ci90': {k: [float(a), float(b)] for k, (a, b) in f.ci90.items()},
            'added_holdout_shrink': round(float(added_shrink), 4), 'set': list(members)}


def with_members(v: Verdict, members: Sequence[Any], notes: Sequence[str],
                 joint_shrink: float) -> Verdict:
    """The verdict with the joint model of :func:`.compound.select` (``members``: the
    effects in the order they joined, each fitted on top of the others; ``joint_shrink``:
    the held-out shrink of them all): its ``effects`` list, and the steps of the
    selection appended to its reason. Its ``effect`` and ``set`` stay the first
    effect's. An ``unexplained`` verdict whose best candidate fell short of
    ``SHRINK_MIN`` alone (:func:`joint_start`) names the joint model when it has more
    than one member and together they remove ``SHRINK_MIN``; else it stays
    ``unexplained``, with what the joint model removed in its reason."""
    reason = '; '.join([v.reason, *notes])
    if v.effect == 'unexplained':
        if len(members) < 2 or joint_shrink < SHRINK_MIN:
            return replace(v, reason=f'{reason}; the joint model removes {joint_shrink:.2f} '
                                     f'(< {SHRINK_MIN})')
        z_min = min(m.fit.z_hold for m in members)
        return replace(v, effect=members[0].fit.effect, set=list(members[0].set),
                       confidence=float(stats.norm.cdf(z_min - Z_EFFECT)), partial=None,
                       effects=[named(m.fit, m.set, m.added_shrink) for m in members],
                       reason=f'{reason}; together they remove {joint_shrink:.2f} of it '
                              f'(>= {SHRINK_MIN})')
    effects = [named(m.fit, m.set if k else v.set, m.added_shrink)
               for k, m in enumerate(members)]
    return replace(v, effects=effects, reason=reason)


def joint_start(v: Verdict, fits: Sequence[Fit]) -> Fit | None:
    """The fit the joint model (:func:`.compound.select`) starts from: the named effect's,
    or, for a gap ``unexplained`` only because its best candidate removes less than
    ``SHRINK_MIN``, that candidate's when it explains something on its own (z, one
    parameter for every run, deterministic). Several effects at once each remove a part
    of the gap: on blind seed 48 a compound case of a mass error, a tire lag and an IMU
    misalignment had each remove 0.15-0.24 at z = 11-15 with its parameters right, and
    the verdict was ``unexplained``. Such a gap is named only if the effects together
    remove ``SHRINK_MIN`` (:func:`with_members`)."""
    if v.effect == 'none':
        return None
    name = v.partial if v.effect == 'unexplained' else v.effect
    f = next((f for f in fits if f.effect == name), None)
    if f is None or v.effect != 'unexplained':
        return f
    short = (qualifies(f) and not f.stochastic and f.hold_chi2.shrink < SHRINK_MIN
             and not (f.homogeneity_p < HOMOGENEITY_P and f.heterogeneity > HETEROGENEITY))
    return f if short else None


def qualifies(f: Fit) -> bool:
    return f.z_hold >= Z_EFFECT and f.delta_hold > 0


def distance_sd(a: Fit, b: Fit, blocks_fit: Sequence[rs.Block],
                blocks_hold: Sequence[rs.Block]) -> float:
    """The noise sd of chi^2_a - chi^2_b over all runs: 2 |z_pred_a - z_pred_b|."""
    if a.stochastic or b.stochastic:
        return float(np.hypot(a.hold_d_norm, b.hold_d_norm))
    da = [blk.whiten(pa - pb) for blk, pa, pb in zip(blocks_fit, a.fit_pred, b.fit_pred)]
    dh = [blk.whiten(pa - pb) for blk, pa, pb in zip(blocks_hold, a.hold_pred, b.hold_pred)]
    return 2.0 * float(np.sqrt(_inner(da, da) + _inner(dh, dh)))


def decide(fits: Sequence[Fit], gap_excess: float, blocks_fit: Sequence[rs.Block],
           blocks_hold: Sequence[rs.Block], run_kinds: Sequence[dict[str, Any]] | None = None,
           gap_cells: dict[str, Any] | None = None, null_cells: dict[str, Any] | None = None
           ) -> Verdict:
    """The verdict from the ranked fits (best first), the nominal excess power and the
    band x phase tests (``residuals.cell_tests``: a gap in any cell after Holm's
    correction is a gap, even when the average over the run is within the floor)."""
    ranked = sorted(fits, key=lambda f: -f.delta_hold)
    good = [f for f in ranked if qualifies(f)]
    n_cells = int(gap_cells['beyond']) if gap_cells else 0
    # A gap: excess power, or cells beyond the floor that the nominal model re-fitted
    # within its stated tolerance (null_model.py) does not remove.
    n_null = int(null_cells['beyond']) if null_cells is not None else n_cells
    gap = gap_excess >= GAP_EXCESS or n_null > 0
    where_txt = (f'; {n_cells} band x phase cells beyond the floor (Holm, family-wise '
                 f'{gap_cells["alpha_familywise"]:g})' if gap_cells and n_cells else '')
    within_txt = (f'; {n_cells} band x phase cells beyond the exact-nominal floor, none '
                  f'after re-fitting the nominal model within its stated tolerance (tables, '
                  f'IMU latency, in-run bias drift: null_model.py)' if n_cells else '')
    floor_txt = f'residual within the floor (excess power {gap_excess:.3f} < {GAP_EXCESS}'
    if not good:
        if not gap:
            best_z = max((f.z_hold for f in ranked), default=0.0)
            conf = float(stats.norm.cdf(Z_EFFECT - best_z))
            return Verdict('none', [], conf,
                           f'{floor_txt}{within_txt}) and no candidate reaches z = {Z_EFFECT} '
                           f'on the held-out runs (best z = {best_z:.1f})',
                           partial=ranked[0].effect if n_cells and ranked else None)
        return Verdict('unexplained', [], 0.5 + 0.5 * min(1.0, max(gap_excess, GAP_EXCESS)
                                                          / (4 * GAP_EXCESS)),
                       f'residual beyond the floor (excess power {gap_excess:.3f}'
                       f'{where_txt}) and no candidate explains it on the held-out runs',
                       partial=ranked[0].effect if ranked else None)
    best = good[0]
    shrink = best.hold_chi2.shrink
    if shrink < SHRINK_MIN and not gap:
        return Verdict('none', [], 0.5 + 0.5 * (1 - shrink / SHRINK_MIN),
                       f'{floor_txt}{within_txt}); the best candidate, {best.effect}, fits a '
                       f'systematic detail (z = {best.z_hold:.1f}) but removes only '
                       f'{shrink:.2f} of it', partial=best.effect)
    if best.stochastic and not gap:
        return Verdict('none', [], 0.5 + 0.5 * min(1.0, 1 - gap_excess / GAP_EXCESS),
                       f'{floor_txt}{within_txt or ", no band x phase cell beyond it"}); the '
                       f'random candidate {best.effect} matches its spectrum (z = '
                       f"{best.z_hold:.1f}), but a spectrum this close to the floor's is "
                       f'no gap', partial=best.effect)
    if shrink < SHRINK_MIN:
        return Verdict('unexplained', [], 0.5 + 0.5 * (1 - shrink / SHRINK_MIN),
                       f'the best candidate, {best.effect}, removes only '
                       f'{shrink:.2f} of the held-out residual beyond the '
                       f'floor (< {SHRINK_MIN})', partial=best.effect)
    n_it = int(best.cells_with_it.get('beyond', 0)) if best.stochastic else 0
    if n_it > 0 and n_it > 0.5 * n_null:
        top = best.cells_with_it['cells_beyond'][0]
        return Verdict('unexplained', [], 0.5 + 0.5 * min(1.0, n_it / max(n_null, 1)),
                       f'the best candidate, {best.effect}, matches the spectrum but not where '
                       f'the gap is: {n_it} of the {n_null} band x phase cells beyond the floor '
                       f'stay beyond it plus a realisation of the fitted {best.effect} (first: '
                       f'{top["band"]} {top["phase"]} {top["signal"]} x{top["ratio"]:.2f}); a '
                       f'random excitation is stationary over the run, this gap is localised',
                       partial=best.effect)
    heterogeneous = best.homogeneity_p < HOMOGENEITY_P and best.heterogeneity > HETEROGENEITY
    form_txt = (f'; form warning: run-specific parameters would remove '
                f'{best.heterogeneity:.2f} more (homogeneity p = {best.homogeneity_p:.1e}): '
                "the mechanism transfers, its law may differ from the library's"
                if heterogeneous else '')
    if heterogeneous and shrink < SHRINK_TRANSFER:
        return Verdict('unexplained', [], 0.5 + 0.5 * min(1.0, -np.log10(
            max(best.homogeneity_p, 1e-300)) / 10),
            f'the best candidate, {best.effect}, needs a different parameter on every run '
            f'(homogeneity p = {best.homogeneity_p:.1e} < {HOMOGENEITY_P}; run-specific '
            f'parameters would remove {best.heterogeneity:.2f} more than the shared one, '
            f'> {HETEROGENEITY}) and transfers only {shrink:.2f} to the '
            f'held-out run (< {SHRINK_TRANSFER})', partial=best.effect)
    chi_best = best.fit_chi2.after + best.hold_chi2.after
    members = [best]
    zs = []
    for f in good[1:]:
        sd = distance_sd(best, f, blocks_fit, blocks_hold)
        z = ((f.fit_chi2.after + f.hold_chi2.after) - chi_best) / max(sd, 1e-9)
        zs.append(z)
        if z < Z_SET and f.hold_chi2.shrink >= SHRINK_MIN and len(members) < MAX_SET:
            members.append(f)
    z_runner = min(zs) if zs else np.inf
    if len(members) == 1:
        conf = float(stats.norm.cdf(min(z_runner, 8.0) - 0.0)) * min(1.0, shrink / SHRINK_MIN)
        return Verdict(best.effect, [], min(conf, 1.0),
                       f'{best.effect} removes {shrink:.2f} of the held-out '
                       f'residual beyond the floor (z = {best.z_hold:.1f}); the runner-up is '
                       f'{z_runner:.1f} sd worse{form_txt}', effects=[named(best, [], shrink)])
    names = [m.effect for m in members]
    sep = identifiability.separating_runs(names, run_kinds or [])
    return Verdict(best.effect, names, float(stats.norm.cdf(z_runner)) if zs else 0.5,
                   f'{", ".join(names)} explain the runs equally well (within {Z_SET} sd): '
                   f'these data cannot tell them apart{form_txt}', separating_run=sep,
                   effects=[named(best, names, shrink)])
