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

* A further effect is tried only while a gap is left: cells beyond the floor after the
  named effects (a random one: beyond the floor plus a realisation of it), or mean
  excess power >= ``GAP_EXCESS``. Without a gap there is nothing to add, and the search
  would only meet the floor's own misfit.
* One random effect at most: the library has one, the road.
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
from typing import Any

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
    z_added: float              # its held-out deviance decrease over the members before it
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


def joint_shrink(chi_hold0: float, f: cd.Fit) -> float:
    """The held-out shrink of the whole joint model ``f`` belongs to, against the nominal
    model's held-out chi^2 ``chi_hold0`` (a road's in its Whittle form)."""
    return cd.excess_shrink(chi_hold0, f.hold_chi2.after, f.hold_chi2.bins)


def on_top(data: cd.DataSet, others: Sequence[Member], effect: str, pool: Executor | None,
           progress: cd.Progress | None) -> tuple[cd.Fit, cd.FitState, cd.DataSet, int]:
    """``effect`` fitted on top of ``others`` at their values; the simulations it took."""
    cond, base, sims = cd.given(data, [(m.fit, m.state) for m in others], pool, progress)
    fitter = cd.Fitter(cond, pool, progress, base)
    f, st = fitter.fit(effect)
    return f, st, cond, sims + fitter.sims


CellsOf = Callable[[cd.DataSet, cd.Fit, cd.FitState], dict[str, Any]]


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
    while len(members) < MAX_EFFECTS:
        joined = ' + '.join(m.fit.effect for m in members)
        last = members[-1]
        if not gap_left(last.fit, remaining_of(last.data, last.fit, last.state)):
            notes.append(f'no gap beyond the floor is left after {joined}')
            break
        have = {m.fit.effect for m in members}
        random_named = any(m.fit.stochastic for m in members)
        tried = []
        for effect in names:
            if effect in have or (effect in cd.STOCHASTIC and random_named):
                continue
            f, st, cond, n = on_top(data, members, effect, pool, progress)
            sims += n
            tried.append((f, st, cond))
        ok = sorted((t for t in tried if vd.qualifies(t[0]) and not heterogeneous(t[0])),
                    key=lambda t: -t[0].delta_hold)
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
        members.append(Member(f, st, cond, joint_shrink(chi_hold0, f) - before, f.z_hold,
                              alike if len(alike) > 1 else []))
        # the joint re-fit: every member again on top of all the others (Gauss-Seidel)
        for i, m in enumerate(members):
            others = members[:i] + members[i + 1:]
            fi, sti, condi, n = on_top(data, others, m.fit.effect, pool, progress)
            sims += n
            members[i] = Member(fi, sti, condi, m.added_shrink, m.z_added, m.set)
        last = members[-1]
        cells.append(cells_of(last.data, last.fit, last.state))
        notes.append(f'{f.effect} added on top of {joined}: z = {f.z_hold:.1f}, held-out '
                     f'shrink +{last.added_shrink:.2f} (joint model '
                     f'{joint_shrink(chi_hold0, last.fit):.2f})')
    return members, cells, notes, sims
