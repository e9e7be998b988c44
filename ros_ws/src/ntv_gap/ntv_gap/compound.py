r"""Several unmodelled effects at once: forward selection with a joint re-fit.

The verdict (:mod:`.verdict`) names the effect that best explains the gap. If a gap is
left after it, every other candidate is fitted again *on top of* the named effects
(:func:`.candidates.given`: their deterministic change is in the prediction, a named
road's spectrum is in the floor, so the likelihood is the joint model's). The best one
joins when its held-out deviance decrease beyond the named effects passes the test that
named the first: z = Delta / (2 |d|) >= ``verdict.Z_EFFECT``, with |d| the whitened size
of what it adds to the held-out prediction. Then every member is fitted again on top of
all the others. That is one round of block coordinate descent towards the joint fit, so
the first effect gives back what it had absorbed of the second: on the test set a
friction's power had gone into the road's level.

Rules, each with its reason:

* A further effect joins by the rules that name the first (:func:`may_join`), on what
  the named effects leave: while a gap is left (cells beyond the floor after them, a
  random one's beyond the floor plus a realisation of it, or mean excess power >=
  ``GAP_EXCESS``), any candidate at z >= ``Z_EFFECT``; where none is left, a
  deterministic one that removes ``SHRINK_MIN`` of the held-out residual beyond the
  floor they leave.
* One random effect at most: the library has one, the road. It joins only where a gap
  is left and where the gap is (:func:`where_it_is`), as the verdict names one first.
* A dissipative effect under a named road is fitted jointly with it through the road's
  response spectrum (:func:`under_road`): it has little waveform of its own.
* An added effect that needs another parameter on every run and does not transfer to
  the held-out runs is not added (``HOMOGENEITY_P``, ``HETEROGENEITY``,
  ``SHRINK_TRANSFER``, as for the first).
* Runners-up within ``Z_SET`` sd of the added effect cannot be told from it. They form
  its ``set``.
* At most ``MAX_EFFECTS``.

Error rate per added effect: under a correct floor the added z of an absent effect is
about N(-|d|/2, 1). P(z >= 5) is then below 3e-7 per candidate, and below 3e-6 over the
library's ten. What the floor gets wrong dominates in practice. ``ntv gap blind
--compound`` measures the rate (``compound_extra_effect_rate``).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
from scipy import interpolate, optimize, stats

from ntv_sim import effects as fx

from . import candidates as cd
from . import verdict as vd

MAX_EFFECTS = 3


@dataclass
class Member:
    """One named effect of the joint model, fitted on top of the other members."""

    fit: cd.Fit
    state: cd.FitState
    data: cd.DataSet            # the data set it was fitted on (the others in it)
    added_shrink: float         # of the held-out residual beyond the floor, over those before
    set: list[str] = field(default_factory=list)


def gap_left(fit: cd.Fit, cells: dict[str, Any]) -> bool:
    """A gap after ``fit``: cells beyond the floor (``cells``, after the null model's
    tolerance re-fit: :func:`.diagnose.remaining_cells`) or excess power >= GAP_EXCESS."""
    bins = fit.fit_chi2.bins + fit.hold_chi2.bins
    excess = (fit.fit_chi2.after + fit.hold_chi2.after) / bins - 1.0
    return int(cells.get('beyond', 0)) > 0 or excess >= vd.GAP_EXCESS


def heterogeneous(f: cd.Fit) -> bool:
    return (f.homogeneity_p < vd.HOMOGENEITY_P and f.heterogeneity > vd.HETEROGENEITY
            and f.hold_chi2.shrink < vd.SHRINK_TRANSFER)


def may_join(f: cd.Fit, gap: bool, where: Callable[[], bool]) -> bool:
    """Whether ``f``, fitted on top of the named effects, may join them: the rules that
    name the first effect (:func:`.verdict.decide`), applied to what they leave (``gap``:
    :func:`gap_left`). It explains something (z >= ``Z_EFFECT``) with one parameter for
    every run. A random one only where a gap is left and where it is (``where``:
    :func:`where_it_is`). A deterministic one also where no gap is left, if it removes
    ``SHRINK_MIN`` of the held-out residual beyond the floor that the named ones leave,
    as the first is named without a gap: a low effect under a larger one leaves no cell
    beyond the floor (blind seed 49: a mass error at 2x its threshold under a bank
    removed 0.26 of what the bank left, at z = 6.9)."""
    if not vd.qualifies(f) or heterogeneous(f):
        return False
    if f.stochastic:
        return gap and where()
    return gap or f.hold_chi2.shrink >= vd.SHRINK_MIN


def joint_shrink(chi_hold0: float, f: cd.Fit) -> float:
    """The held-out shrink of the whole joint model ``f`` belongs to, against the nominal
    model's held-out chi^2 ``chi_hold0`` (a road's in its Whittle form)."""
    return cd.excess_shrink(chi_hold0, f.hold_chi2.after, f.hold_chi2.bins)


def deterministic(others: Sequence[Member]) -> list[tuple[str, dict[str, float]]]:
    return [(m.fit.effect, dict(m.fit.params)) for m in others if not m.fit.stochastic]


def base(data: cd.DataSet, others: Sequence[Member], pool: Executor | None,
         progress: cd.Progress | None) -> tuple[cd.DataSet, int]:
    """The data set with ``others`` in it (:func:`.candidates.given`) and its simulations."""
    excess = [m.state.excess for m in others if m.fit.stochastic and m.state.excess]
    return cd.given(data, deterministic(others), excess, pool, progress)


# A road fitted with a dynamics effect in its response: the road's fit, its state, the
# data set it was fitted on, its fit and held-out Whittle deviance; by the deterministic
# effects simulated (under_road's profile points, kept across a selection's steps)
RoadFits = dict[tuple[Any, ...], tuple[cd.Fit, cd.FitState, cd.DataSet, float, float]]


def on_top(data: cd.DataSet, others: Sequence[Member], effect: str, pool: Executor | None,
           progress: cd.Progress | None, intervals: bool = True,
           cond: tuple[cd.DataSet, int] | None = None, road_fits: RoadFits | None = None
           ) -> tuple[cd.Fit, cd.FitState, cd.DataSet, int]:
    """``effect`` fitted on top of ``others`` at their values; the simulations it took
    (``intervals``: :meth:`.candidates.Fitter.fit`'s). ``cond``: :func:`base` of
    ``others`` if already made (a round of the forward step tries every candidate on the
    same one). A dissipative effect under a named road: :func:`under_road`."""
    if effect in UNDER_ROAD and any(m.fit.stochastic for m in others):
        return under_road(data, others, effect, pool, progress, intervals,
                          {} if road_fits is None else road_fits)
    given, sims = cond or base(data, others, pool, progress)
    fitter = cd.Fitter(given, pool, progress, deterministic(others))
    f, st = fitter.fit(effect, intervals)
    return f, st, given, sims + fitter.sims


# Effects that act on every motion of the suspension or tires (dissipation, lag): under a
# rough road their evidence is mostly in how they change the road's response spectrum,
# not in a waveform of their own (a strut friction on a flat road barely moves; on the
# test set's road it is stuck and slips all the time). One parameter each, >= 0.
UNDER_ROAD = ('joint_friction', 'tire_lateral_compliance')
GRID_TYPICALS = (1.0, 2.0, 4.0)     # the search's first values (and 0), x Param.typical
REFINE_STEPS = 4


def deviance(f: cd.Fit, st: cd.FitState, n_fit: int) -> tuple[float, float]:
    """A road fit's Whittle deviance sum |z|^2 / (1 + g) + log(1 + g) on the fit runs
    and on the held-out runs."""
    g = st.excess or []
    logs = [float(sum(np.sum(np.log1p(x)) for x in part)) for part in (g[:n_fit], g[n_fit:])]
    return f.fit_chi2.after + logs[0], f.hold_chi2.after + logs[1]


def birge_ratio(evaluated: dict[float, tuple[cd.DataSet, cd.FitState]], n_fit: int
                ) -> float:
    """The fit runs' scatter about the shared value over their stated precision (>= 1):
    per run, the parabola through its own Whittle deviance at the three evaluated values
    nearest its minimum gives its x_r and variance 1 / curvature; the Birge ratio
    Q / (n - 1) of the x_r. A profile of the pooled deviance alone trusts the road's
    approximation (responses to independent road components add in power, which a
    friction's stick and slip does not quite do); runs that disagree widen it."""
    xs = sorted(evaluated)
    est, var = [], []
    for r in range(n_fit):
        dev = []
        for x in xs:
            cond, st = evaluated[x]
            g = (st.excess or [])[r]
            z = cond.fit[r].z_residual()
            dev.append(float(np.sum(np.abs(z) ** 2 / (1 + g) + np.log1p(g))))
        k = int(np.clip(np.argmin(dev), 1, len(xs) - 2))
        a, b, _ = np.polyfit(xs[k - 1:k + 2], dev[k - 1:k + 2], 2)
        if a > 0:
            est.append(-b / (2 * a))
            var.append(1.0 / a)
    if len(est) < 2:
        return 1.0
    w = 1.0 / np.array(var)
    e = np.array(est)
    mean = float(np.sum(w * e) / np.sum(w))
    return max(1.0, float(np.sum(w * (e - mean) ** 2)) / (len(est) - 1))


def under_road(data: cd.DataSet, others: Sequence[Member], effect: str,
               pool: Executor | None, progress: cd.Progress | None, intervals: bool,
               road_fits: RoadFits) -> tuple[cd.Fit, cd.FitState, cd.DataSet, int]:
    """A one-parameter dynamics effect X jointly with the named road: the profile of the
    Whittle deviance over X's value x, the road re-fitted at each x with X in the
    simulation of its response (and the other deterministic members). x from a grid of
    ``GRID_TYPICALS`` refined by a parabola in log x; its 90 % interval where the fit
    runs' profile is within chi2_1(0.90) x dispersion of its minimum (interpolated); its
    held-out z the held-out deviance decrease against x = 0 over its sd under the model
    (Whittle: Var of sum |z|^2 (1/(1+g0) - 1/(1+g1)) is sum ((g1 - g0)/(1 + g0))^2, plus
    4 |d|^2 for the deterministic change d X makes). Without ``intervals`` (screening)
    the interval is the point. ``road_fits`` keeps the road fits for the next call: the
    same point under another effect (x = 0) or the joint re-fit costs none."""
    par = fx.LIBRARY[effect].params[0]
    det = deterministic(others)
    nf = len(data.fit)
    sims = 0
    cache: dict[float, tuple[cd.Fit, cd.FitState, cd.DataSet, float, float]] = {}

    def at(x: float) -> tuple[cd.Fit, cd.FitState, cd.DataSet, float, float]:
        nonlocal sims
        x = float(np.clip(x, par.low, par.high))
        if x not in cache:
            base = det + ([(effect, {par.name: x})] if x > 0 else [])
            key = tuple((name, tuple(sorted(p.items()))) for name, p in base)
            if key not in road_fits:
                cond, n = cd.given(data, base, (), pool, progress)
                fitter = cd.Fitter(cond, pool, progress, base)
                f, st = fitter.fit('road_roughness', intervals=False)
                sims += n + fitter.sims
                road_fits[key] = (f, st, cond, *deviance(f, st, nf))
            cache[x] = road_fits[key]
        return cache[x]

    for x in [0.0] + [min(k * par.typical, par.high) for k in GRID_TYPICALS]:
        at(x)
    for _ in range(REFINE_STEPS):
        # successive parabolic interpolation in log x through the best value and its
        # evaluated neighbours
        xs = sorted(cache)
        k = min(range(len(xs)), key=lambda i: cache[xs[i]][3])
        if k == 0 or k == len(xs) - 1:
            break
        trio = xs[k - 1:k + 2]
        u = np.log(np.maximum(trio, 1e-3 * par.typical))
        a, b, _ = np.polyfit(u, [cache[x][3] for x in trio], 2)
        if a <= 0:
            break
        x_new = float(np.exp(np.clip(-b / (2 * a), u[0], u[2])))
        if min(abs(x_new / x - 1) for x in trio if x > 0) < 0.02:
            break
        at(x_new)
    x_hat = min(cache, key=lambda x: cache[x][3])
    f_hat, st_hat, cond, dev_fit, dev_hold = at(x_hat)
    f0, st0, _, _, dev_hold0 = at(0.0)
    dispersion = max(1.0, dev_fit / max(f_hat.fit_chi2.bins, 1))
    crit = stats.chi2.ppf(cd.CI_LEVEL, 1) * dispersion * birge_ratio(
        {x: (c[2], c[1]) for x, c in cache.items()}, nf)

    def inside(x: float) -> bool:
        return at(x)[3] - dev_fit <= crit

    def crossing(inner: float, outer: float) -> float:
        # where the profile, interpolated through the values evaluated between a value
        # inside the interval and one outside (monotone cubic: the profile is monotone
        # on each side of its minimum), reaches the interval's level
        lo, hi = sorted((inner, outer))
        xs = sorted(x for x in cache if lo <= x <= hi)
        curve = interpolate.PchipInterpolator(xs, [cache[x][3] - dev_fit - crit for x in xs])
        return float(optimize.brentq(curve, lo, hi))

    def edge(inner: float, outer: float) -> float:
        # the interpolated crossing, evaluated once, then interpolated again within the
        # bracket it leaves: one road fit an edge (bisection took three for a bracket an
        # eighth as wide)
        x = crossing(inner, outer)
        inner, outer = (x, outer) if inside(x) else (inner, x)
        return crossing(inner, outer)
    lower, upper = x_hat, x_hat
    if intervals:
        lower = 0.0 if inside(0.0) else edge(x_hat, 0.0)
        top = min(2 * max(x_hat, par.typical), par.high)
        while inside(top) and top < par.high:
            top = min(2 * top, par.high)
        upper = top if inside(top) else edge(x_hat, top)
    g0, g1 = st0.excess or [], st_hat.excess or []
    spectral_var = float(sum(np.sum(((b - a) / (1 + a)) ** 2)
                             for a, b in zip(g0[nf:], g1[nf:])))
    # the deterministic change d that X makes, against the floor with the road in it
    d_var = float(sum(np.sum(np.abs(blk.whiten(blk.predicted - b0.predicted)) ** 2 / (1 + g))
                      for blk, b0, g in zip(cond.hold, data.hold, g1[nf:])))
    sd = float(np.sqrt(spectral_var + 4 * d_var))
    delta = dev_hold0 - dev_hold
    fit = cd.Fit(effect=effect, params={par.name: x_hat},
                 ci90={par.name: sorted([lower, upper])}, stochastic=False, k=1,
                 fit_chi2=cd.Chi2Change(f0.fit_chi2.after, f_hat.fit_chi2.after,
                                        f_hat.fit_chi2.bins),
                 hold_chi2=cd.Chi2Change(f0.hold_chi2.after, f_hat.hold_chi2.after,
                                         f_hat.hold_chi2.bins),
                 delta_hold=delta, z_hold=delta / max(sd, 1e-9), hold_d_norm=sd / 2,
                 homogeneity_p=1.0, heterogeneity=0.0, screened_out=False, sims=sims,
                 rms_by_signal={}, fit_pred=[b.predicted for b in cond.fit],
                 hold_pred=[b.predicted for b in cond.hold])
    state = cd.FitState(jac_fit=[], cov=None, birge=None, realisation=[])
    return fit, state, cond, sims


CellsOf = Callable[[cd.DataSet, cd.Fit, cd.FitState], dict[str, Any]]


def where_it_is(tried: tuple[cd.Fit, cd.FitState, cd.DataSet], remaining: dict[str, Any],
                cells_of: CellsOf) -> bool:
    """A random effect is added only where the gap is, as the verdict names one first
    (``verdict``, "stochastic"): cells beyond the floor are left, and at most half of them
    stay beyond the floor plus a realisation of it. Its z alone sums a power excess over
    every bin, which a floor a few per cent off in spectral shape reaches with no road at
    all: on the first blind cases with compound selection, a road was added on top of a
    friction and of a potentiometer offset that had no road."""
    f, st, cond = tried
    n_before = int(remaining.get('beyond', 0))
    return n_before > 0 and int(cells_of(cond, f, st).get('beyond', 0)) <= 0.5 * n_before


def select(data: cd.DataSet, first: Member, names: Sequence[str], cells_of: CellsOf,
           remaining_of: CellsOf, pool: Executor | None = None,
           progress: cd.Progress | None = None
           ) -> tuple[list[Member], list[dict[str, Any]], list[str], int]:
    """The joint model from the verdict's first effect.

    Returns the members in the order they joined; per member, the cell tests after the
    members up to it, fitted jointly (``cells_of(data, fit, state)``: after a fit on the
    data set it was fitted on; ``remaining_of``: the same after the null model's
    tolerance re-fit, which decides whether a gap is left); one line per step (the
    reason); and the number of simulations."""
    members = [first]
    cells = [cells_of(first.data, first.fit, first.state)]
    chi_hold0 = first.fit.hold_chi2.before
    sims = 0
    notes: list[str] = []
    road_fits: RoadFits = {}
    while len(members) < MAX_EFFECTS:
        joined = ' + '.join(m.fit.effect for m in members)
        last = members[-1]
        remaining = remaining_of(last.data, last.fit, last.state)
        gap = gap_left(last.fit, remaining)
        have = {m.fit.effect for m in members}
        random_named = any(m.fit.stochastic for m in members)
        tried = []
        given, sims_given = base(data, members, pool, progress)
        sims += sims_given
        for effect in names:
            if effect in have or (effect in cd.STOCHASTIC and (random_named or not gap)):
                continue
            # screened without a random candidate's profile intervals (the re-fit below
            # gives the named ones theirs)
            f, st, cond, n = on_top(data, members, effect, pool, progress, intervals=False,
                                    cond=(given, 0), road_fits=road_fits)
            sims += n
            tried.append((f, st, cond))
        ok = sorted((t for t in tried
                     if may_join(t[0], gap, partial(where_it_is, t, remaining, cells_of))),
                    key=lambda t: -t[0].delta_hold)
        if not ok and not gap:
            notes.append(f'no gap beyond the floor is left after {joined}, and no candidate '
                         f'removes {vd.SHRINK_MIN} of what is left at z >= {vd.Z_EFFECT}')
            break
        if not ok:
            best_z = max((t[0].z_hold for t in tried), default=0.0)
            notes.append(f'no further candidate reaches z = {vd.Z_EFFECT} on top of '
                         f'{joined} (best z = {best_z:.1f})')
            break
        f, st, cond = ok[0]
        alike = [f.effect]
        chi_best = f.fit_chi2.after + f.hold_chi2.after
        for g, _, _ in ok[1:]:
            sd = vd.distance_sd(f, g, cond.fit, cond.hold)
            if ((g.fit_chi2.after + g.hold_chi2.after) - chi_best) / max(sd, 1e-9) < vd.Z_SET:
                alike.append(g.effect)
        before = joint_shrink(chi_hold0, members[-1].fit)
        members.append(Member(f, st, cond, joint_shrink(chi_hold0, f) - before,
                              alike if len(alike) > 1 else []))
        # the joint re-fit: every member again on top of all the others (Gauss-Seidel;
        # an effect under the road was fitted jointly with it already: its profile's
        # points are kept, its interval is new)
        for i, m in enumerate(members):
            others = members[:i] + members[i + 1:]
            fi, sti, condi, n = on_top(data, others, m.fit.effect, pool, progress,
                                       road_fits=road_fits)
            sims += n
            members[i] = Member(fi, sti, condi, m.added_shrink, m.set)
        last = members[-1]
        cells.append(cells_of(last.data, last.fit, last.state))
        where_txt = ('' if gap else f' where no gap beyond the floor was left (it removes '
                     f'{f.hold_chi2.shrink:.2f} of what was)')
        notes.append(f'{f.effect} added on top of {joined}{where_txt}: z = {f.z_hold:.1f}, '
                     f'held-out shrink +{last.added_shrink:.2f} (joint model '
                     f'{joint_shrink(chi_hold0, last.fit):.2f})')
    return members, cells, notes, sims
