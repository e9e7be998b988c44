r"""The kernel of :mod:`.multibody` for many variants of one model at once, SIMD across them.

A batch (the Monte Carlo floor, a sweep, ``ntv bench``'s 256 variants) runs N copies of
one constraint topology at one step: the same rows between the same bodies, the same
springs and tires on the same bodies, only the numbers differ. Here every quantity is an
array with the variant index last (structure of arrays: q is (3n, N), each row's Phi,
Jacobian, gamma and Phi_t (nr, 9, N), the Schur factor (nr, nr, N)), and every loop of the scalar
kernel gets an innermost loop over the variants. That loop has no calls and no branches
LLVM cannot turn into selects (sin and cos are :func:`.multibody._sincos`, the tire
contact and the limiters selects, friction's tanh a separate loop taken only where a
friction is set), so it vectorises (AVX2 / AVX-512: 4 doubles a vector, LLVM's preferred
width here); the loops over rows, bodies and the sparse pattern of the factor run once
per evaluation for all N, not once per variant. Each such loop writes one array (or
rows of one), and runs to that array's inner size (``range(out.shape[-1])``, the range
of variants it is asked for a condition inside): bounded by a number LLVM cannot relate
to the rows it writes, the loop compiled to vector code that did not run (measured: sin
and cos 15 ns a pair against 2.5, the whole step 1.7x slower).

The arithmetic is the scalar kernel's, operation for operation and in its order (no
fused multiply-adds: numba does not contract), so each variant's trajectory equals its
own :func:`.multibody.integrate` to the bit (``test_batch_kernel_equals_scalar_kernel``).
The projection's iterations (:func:`.multibody._project_step`: Newton while |Phi| >
PROJECTION_TOL_M, at most 4; the velocity correction at most 3) are per variant: all
take the first, and the few still above the tolerance iterate alone (the same loops over
the range [v, v + 1)).

A variant whose constraints lose rank (the scalar kernel raises) or whose body angle
leaves the range of :func:`.multibody._sincos` is flagged, not raised: the others go on,
and :func:`integrate_many` returns None for it (its caller runs it by itself, which says
where). The inputs are taken in windows of WINDOW_STEPS steps (the tables of 256
variants of a 20 s run at 2.5 ms would be 360 MB).
"""
from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import llvmlite.binding as llvm
from numba import njit
import numpy as np

from ntv_sim import fanout
from ntv_sim.model import multibody as mb
from ntv_sim.model.multibody import (
    ANGLE,
    FRICTION_V_EPS,
    LINE,
    POINT_X,
    POINT_Y,
    PROJECTION_TOL_M,
    TRIG_LIMIT_RAD,
    _sincos,
)

Array = mb.Array

# A loop over the variants reads many rows of several arrays and writes rows of others;
# LLVM checks at run time that what it writes does not overlap what it reads, and by
# default gives up vectorising a loop that needs more than 128 such comparisons (most of
# the constraint and force loops here: "too many memory checks needed"). The checks cost
# a few cycles each per loop entry, against a loop of BLOCK_VARIANTS iterations. The
# option is process-wide; it changes which loops vectorise, not what they compute
# (without fast-math LLVM vectorises no reduction, so the numbers stay the same).
llvm.set_option('ntv_sim', '-vectorize-memory-check-threshold=100000')

WINDOW_STEPS = 400            # steps per kernel call (the tables copied for each window)
BLOCK_VARIANTS = 64           # variants per kernel call: of 32-256, 64-128 fastest (notes)


class Topology(NamedTuple):
    """What the variants of a batch share: which rows, springs and tires join which bodies."""

    kind: mb.IntArray
    body_i: mb.IntArray
    body_j: mb.IntArray
    driven: mb.BoolArray
    spring_bodies: mb.IntArray   # (ns, 2)
    tire_body: mb.IntArray       # (nt,)
    tilt_bodies: mb.IntArray     # (2,)


class Params(NamedTuple):
    """The numbers of :class:`.multibody.ConstraintRows` and :class:`.multibody.ForceElements`
    per variant (variant index last). The arrays a loop reads are packed into few (rows,
    springs, tires): LLVM checks every pair of arrays a loop writes and reads for overlap
    at run time, and gives up vectorising beyond 8 such checks."""

    rows: Array                  # (nr, 6, N) point_i x, y, point_j x, y, value 0, 1
    minv: Array                  # (3n, N)
    mass: Array                  # (n, N)
    gravity: Array               # (N,)
    springs: Array               # (ns, 7, N) point_i x, y, point_j x, y, length, k, c
    friction: Array              # (ns, N)
    tires: Array                 # (nt, 5, N) point x, y, section height, k, c
    stop: Array                  # (3, N)
    q_extra: Array               # (3n, N)


# the slots of Work.con: Phi, the compact Jacobian (JAC + 3 side + coordinate), gamma, Phi_t
PHI, JAC, GAM, PHIT = 0, 1, 7, 8


class Work(NamedTuple):
    """The scalar kernel's work arrays (:class:`.multibody._Work`), variants last; a row's
    Phi, Jacobian, gamma and Phi_t in one array (Params: why)."""

    cs: Array                    # (n, 2, N)
    con: Array                   # (nr, 9, N)
    a: Array                     # (nr, nr, N)
    y: Array                     # (nr, N)
    z: Array
    qf: Array                    # (3n, N)
    fn: Array                    # (nt, N)
    fl: Array
    v: Array                     # (3n, N)
    dinv: Array                  # (nr, N)
    total: Array                 # (N,) tire normal forces summed
    viol: Array                  # (N,) max|Phi| after the projection
    res: Array                   # (N,) max|Phi_q q' + Phi_t|
    bad: mb.BoolArray            # (N,) lost rank or an angle beyond TRIG_LIMIT_RAD


@njit(cache=True, error_model='numpy')
def _workspace(n3, nr, nt, nv):
    return Work(np.zeros((n3 // 3, 2, nv)), np.zeros((nr, 9, nv)), np.zeros((nr, nr, nv)),
                np.zeros((nr, nv)), np.zeros((nr, nv)), np.zeros((n3, nv)),
                np.zeros((nt, nv)), np.zeros((nt, nv)), np.zeros((n3, nv)),
                np.ones((nr, nv)), np.zeros(nv), np.zeros(nv), np.zeros(nv),
                np.zeros(nv, np.bool_))


@njit(cache=True, error_model='numpy')
def _trig(q, cs, bad, lo, hi):
    for b in range(cs.shape[0]):
        for v in range(cs.shape[-1]):
            if lo <= v < hi:
                x = q[3 * b + 2, v]
                bad[v] |= abs(x) > TRIG_LIMIT_RAD
                cs[b, 1, v], cs[b, 0, v] = _sincos(x)


@njit(cache=True, error_model='numpy', inline='always')
def _points(q, qd, cs, i, j, rows, k, v):
    """The scalar kernel's common terms of row k (:func:`.multibody._constraints_into`)."""
    ci = cs[i, 0, v]
    si = cs[i, 1, v]
    cj = cs[j, 0, v]
    sj = cs[j, 1, v]
    wi = qd[3 * i + 2, v]
    wj = qd[3 * j + 2, v]
    six = ci * rows[k, 0, v] - si * rows[k, 1, v]
    siy = si * rows[k, 0, v] + ci * rows[k, 1, v]
    sjx = cj * rows[k, 2, v] - sj * rows[k, 3, v]
    sjy = sj * rows[k, 2, v] + cj * rows[k, 3, v]
    dx = q[3 * j, v] + sjx - q[3 * i, v] - six
    dy = q[3 * j + 1, v] + sjy - q[3 * i + 1, v] - siy
    ddx = qd[3 * j, v] - wj * sjy - qd[3 * i, v] + wi * siy
    ddy = qd[3 * j + 1, v] + wj * sjx - qd[3 * i + 1, v] - wi * six
    return wi, wj, six, siy, sjx, sjy, dx, dy, ddx, ddy


@njit(cache=True, error_model='numpy', inline='always')
def _row_out(con, k, v, phi, j00, j01, j02, j10, j11, j12, gam, phit):
    con[k, PHI, v] = phi
    con[k, JAC, v] = j00
    con[k, JAC + 1, v] = j01
    con[k, JAC + 2, v] = j02
    con[k, JAC + 3, v] = j10
    con[k, JAC + 4, v] = j11
    con[k, JAC + 5, v] = j12
    con[k, GAM, v] = gam
    con[k, PHIT, v] = phit


@njit(cache=True, error_model='numpy')
def _constraints(q, qd, cs, theta, gd, top, p, want_gamma, con, lo, hi):
    """:func:`.multibody._constraints_into` for the variants lo..hi-1 into ``con`` (the
    row type's branch outside the loop over variants)."""
    row_type, row_bi, row_bj, row_driven = top.kind, top.body_i, top.body_j, top.driven
    rows = p.rows
    for k in range(row_type.shape[0]):
        i = row_bi[k]
        j = row_bj[k]
        t = row_type[k]
        if t == POINT_X:
            for v in range(con.shape[-1]):
                if lo <= v < hi:
                    wi, wj, six, siy, sjx, sjy, dx, dy, ddx, ddy = _points(
                        q, qd, cs, i, j, rows, k, v)
                    g = wj * wj * sjx - wi * wi * six if want_gamma else 0.0
                    _row_out(con, k, v, dx, -1.0, 0.0, siy, 1.0, 0.0, -sjy, g, 0.0)
        elif t == POINT_Y:
            for v in range(con.shape[-1]):
                if lo <= v < hi:
                    wi, wj, six, siy, sjx, sjy, dx, dy, ddx, ddy = _points(
                        q, qd, cs, i, j, rows, k, v)
                    g = wj * wj * sjy - wi * wi * siy if want_gamma else 0.0
                    _row_out(con, k, v, dy, 0.0, -1.0, -six, 0.0, 1.0, sjx, g, 0.0)
        elif t == LINE:
            for v in range(con.shape[-1]):
                if lo <= v < hi:
                    wi, wj, six, siy, sjx, sjy, dx, dy, ddx, ddy = _points(
                        q, qd, cs, i, j, rows, k, v)
                    ci = cs[i, 0, v]
                    si = cs[i, 1, v]
                    nx = ci * rows[k, 4, v] - si * rows[k, 5, v]
                    ny = si * rows[k, 4, v] + ci * rows[k, 5, v]
                    g = 0.0
                    if want_gamma:
                        rest = (-wi * wi * (nx * dx + ny * dy)
                                + 2.0 * wi * (-ny * ddx + nx * ddy)
                                + nx * (-wj * wj * sjx + wi * wi * six)
                                + ny * (-wj * wj * sjy + wi * wi * siy))
                        g = -rest
                    _row_out(con, k, v, nx * dx + ny * dy, -nx, -ny,
                             (-ny * dx + nx * dy) - (nx * (-siy) + ny * six), nx, ny,
                             nx * (-sjy) + ny * sjx, g, 0.0)
        elif t == ANGLE:
            if row_driven[k]:
                for v in range(con.shape[-1]):
                    if lo <= v < hi:
                        ph = q[3 * j + 2, v] - q[3 * i + 2, v] - rows[k, 4, v]
                        ph -= theta[gd, 0, v]
                        g = theta[gd, 2, v] if want_gamma else 0.0
                        _row_out(con, k, v, ph, 0.0, 0.0, -1.0, 0.0, 0.0, 1.0, g,
                                 -theta[gd, 1, v])
            else:
                for v in range(con.shape[-1]):
                    if lo <= v < hi:
                        ph = q[3 * j + 2, v] - q[3 * i + 2, v] - rows[k, 4, v]
                        _row_out(con, k, v, ph, 0.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0)
        else:  # DIST
            for v in range(con.shape[-1]):
                if lo <= v < hi:
                    wi, wj, six, siy, sjx, sjy, dx, dy, ddx, ddy = _points(
                        q, qd, cs, i, j, rows, k, v)
                    g = 0.0
                    if want_gamma:
                        rest = (ddx * ddx + ddy * ddy
                                + dx * (-wj * wj * sjx + wi * wi * six)
                                + dy * (-wj * wj * sjy + wi * wi * siy))
                        g = -rest
                    _row_out(con, k, v, 0.5 * (dx * dx + dy * dy - rows[k, 4, v] * rows[k, 4, v]),
                             -dx, -dy, -(dx * (-siy) + dy * six), dx, dy,
                             dx * (-sjy) + dy * sjx, g, 0.0)


@njit(cache=True, error_model='numpy', inline='always')
def _spring(qf, q, qd, cs, i, j, p, e, v, friction):
    """One suspension of :func:`.multibody._forces_into` into qf; ``friction`` False
    leaves out the tanh (a call: the loop would not vectorise)."""
    sp = p.springs
    six = cs[i, 0, v] * sp[e, 0, v] - cs[i, 1, v] * sp[e, 1, v]
    siy = cs[i, 1, v] * sp[e, 0, v] + cs[i, 0, v] * sp[e, 1, v]
    sjx = cs[j, 0, v] * sp[e, 2, v] - cs[j, 1, v] * sp[e, 3, v]
    sjy = cs[j, 1, v] * sp[e, 2, v] + cs[j, 0, v] * sp[e, 3, v]
    dx = q[3 * j, v] + sjx - q[3 * i, v] - six
    dy = q[3 * j + 1, v] + sjy - q[3 * i + 1, v] - siy
    ddx = qd[3 * j, v] - qd[3 * j + 2, v] * sjy - qd[3 * i, v] + qd[3 * i + 2, v] * siy
    ddy = qd[3 * j + 1, v] + qd[3 * j + 2, v] * sjx - qd[3 * i + 1, v] - qd[3 * i + 2, v] * six
    length = np.sqrt(dx * dx + dy * dy)
    ux = dx / length
    uy = dy / length
    rate = ux * ddx + uy * ddy
    f = sp[e, 5, v] * (length - sp[e, 4, v]) + sp[e, 6, v] * rate
    if friction and p.friction[e, v] != 0.0:
        f += p.friction[e, v] * np.tanh(rate / FRICTION_V_EPS)
    fx = f * ux
    fy = f * uy
    qf[3 * i, v] += fx
    qf[3 * i + 1, v] += fy
    qf[3 * i + 2, v] += six * fy - siy * fx
    qf[3 * j, v] -= fx
    qf[3 * j + 1, v] -= fy
    qf[3 * j + 2, v] -= sjx * fy - sjy * fx


@njit(cache=True, error_model='numpy')
def _forces(q, qd, cs, road_y, road_yd, lateral, torque, gr, top, p, ws, lo, hi):
    """:func:`.multibody._forces_into` for the variants lo..hi-1, in its order."""
    qf, fn, fl, total = ws.qf, ws.fn, ws.fl, ws.total
    for c in range(qf.shape[0]):
        for v in range(qf.shape[-1]):
            if lo <= v < hi:
                qf[c, v] = p.q_extra[c, v]
    for b in range(p.mass.shape[0]):
        for v in range(qf.shape[-1]):
            if lo <= v < hi:
                qf[3 * b + 1, v] -= p.mass[b, v] * p.gravity[v]
    sp_b = top.spring_bodies
    for e in range(sp_b.shape[0]):
        i = sp_b[e, 0]
        j = sp_b[e, 1]
        friction = False
        for v in range(p.friction.shape[-1]):
            if lo <= v < hi:
                friction |= p.friction[e, v] != 0.0
        if friction:
            for v in range(qf.shape[-1]):
                if lo <= v < hi:
                    _spring(qf, q, qd, cs, i, j, p, e, v, True)
        else:
            for v in range(qf.shape[-1]):
                if lo <= v < hi:
                    _spring(qf, q, qd, cs, i, j, p, e, v, False)
    tr_b, tr = top.tire_body, p.tires
    nt = tr_b.shape[0]
    for w in range(nt):
        b = tr_b[w]
        for v in range(fn.shape[-1]):
            if lo <= v < hi:
                sx = cs[b, 0, v] * tr[w, 0, v] - cs[b, 1, v] * tr[w, 1, v]
                sy = cs[b, 1, v] * tr[w, 0, v] + cs[b, 0, v] * tr[w, 1, v]
                yp = q[3 * b + 1, v] + sy
                ypd = qd[3 * b + 1, v] + qd[3 * b + 2, v] * sx
                fs = -tr[w, 3, v] * (yp - road_y[gr, w, v] - tr[w, 2, v])        # (D1)
                fd = -tr[w, 4, v] * (ypd - road_yd[gr, w, v])                    # (D2)
                fn[w, v] = fs + (fd if fd > 0.0 else 0.0) if fs > 0.0 else 0.0   # (D3)
    for v in range(total.shape[-1]):
        if lo <= v < hi:
            total[v] = 0.0
    for w in range(nt):
        for v in range(total.shape[-1]):
            if lo <= v < hi:
                total[v] += fn[w, v]
    for w in range(nt):
        for v in range(fl.shape[-1]):
            if lo <= v < hi:
                fl[w, v] = lateral[gr, v] * fn[w, v] / total[v] if total[v] > 0.0 else 0.0
    for w in range(nt):
        b = tr_b[w]
        for v in range(qf.shape[-1]):
            if lo <= v < hi:
                cx = cs[b, 0, v] * tr[w, 0, v] - cs[b, 1, v] * tr[w, 1, v]      # (D5)
                cy = road_y[gr, w, v] - q[3 * b + 1, v]
                qf[3 * b, v] += fl[w, v]
                qf[3 * b + 1, v] += fn[w, v]
                qf[3 * b + 2, v] += cx * fn[w, v] - cy * fl[w, v]               # (D6)-(D7)
    b0 = top.tilt_bodies[0]
    b1 = top.tilt_bodies[1]
    stop = p.stop
    for v in range(qf.shape[-1]):
        if lo <= v < hi:
            tau = torque[gr, v]
            rel = q[3 * b1 + 2, v] - q[3 * b0 + 2, v]
            rel_d = qd[3 * b1 + 2, v] - qd[3 * b0 + 2, v]
            on = stop[1, v] > 0.0
            above = tau - (stop[1, v] * (rel - stop[0, v]) + stop[2, v] * rel_d)
            below = tau - (stop[1, v] * (rel + stop[0, v]) + stop[2, v] * rel_d)
            tau = above if on and rel > stop[0, v] else (below if on and rel < -stop[0, v]
                                                         else tau)
            qf[3 * b1 + 2, v] += tau
            qf[3 * b0 + 2, v] -= tau


@njit(cache=True, error_model='numpy')
def _factor(con, minv, sym, a, dinv, bad, lo, hi):
    """:func:`.multibody._factor_into`; a variant whose pivot is not positive is flagged."""
    inv, pairs, lptr, lcol, uptr, urow, ucol, ustart = sym
    nr = a.shape[0]
    for k in range(nr):
        for m in range(k + 1):
            for v in range(a.shape[-1]):
                if lo <= v < hi:
                    a[k, m, v] = 0.0
    for c in range(pairs.shape[0]):
        r1 = pairs[c, 0]
        c1 = JAC + 3 * pairs[c, 1]
        r2 = pairs[c, 2]
        c2 = JAC + 3 * pairs[c, 3]
        b3 = 3 * pairs[c, 4]
        p1 = pairs[c, 5]
        p2 = pairs[c, 6]
        for v in range(a.shape[-1]):
            if lo <= v < hi:
                a[p1, p2, v] += (con[r1, c1, v] * con[r2, c2, v] * minv[b3, v]
                                 + con[r1, c1 + 1, v] * con[r2, c2 + 1, v] * minv[b3 + 1, v]
                                 + con[r1, c1 + 2, v] * con[r2, c2 + 2, v] * minv[b3 + 2, v])
    for k in range(nr):
        for t in range(lptr[k], lptr[k + 1]):
            p = lcol[t]
            for v in range(a.shape[-1]):
                if lo <= v < hi:
                    a[k, k, v] -= a[k, p, v] * a[k, p, v]
        for v in range(a.shape[-1]):
            if lo <= v < hi:
                s = a[k, k, v]
                bad[v] |= s <= 0.0
                d = np.sqrt(s)
                a[k, k, v] = d
                dinv[k, v] = 1.0 / d
        for e in range(uptr[k], uptr[k + 1]):
            m = urow[e]
            for t in range(ustart[e], ustart[e + 1]):
                p = ucol[t]
                for v in range(a.shape[-1]):
                    if lo <= v < hi:
                        a[m, k, v] -= a[m, p, v] * a[k, p, v]
            for v in range(a.shape[-1]):
                if lo <= v < hi:
                    a[m, k, v] *= dinv[k, v]


@njit(cache=True, error_model='numpy')
def _solve(a, dinv, sym, b, y, out, lo, hi):
    """:func:`.multibody._solve_factored` (out may be b)."""
    inv, con, lptr, lcol, uptr, urow, ucol, ustart = sym
    nr = b.shape[0]
    for k in range(nr):
        for v in range(y.shape[-1]):
            if lo <= v < hi:
                y[inv[k], v] = b[k, v]
    for k in range(nr):
        for t in range(lptr[k], lptr[k + 1]):
            p = lcol[t]
            for v in range(y.shape[-1]):
                if lo <= v < hi:
                    y[k, v] -= a[k, p, v] * y[p, v]
        for v in range(y.shape[-1]):
            if lo <= v < hi:
                y[k, v] *= dinv[k, v]
    for k in range(nr - 1, -1, -1):
        for e in range(uptr[k], uptr[k + 1]):
            m = urow[e]
            for v in range(y.shape[-1]):
                if lo <= v < hi:
                    y[k, v] -= a[m, k, v] * y[m, v]
        for v in range(y.shape[-1]):
            if lo <= v < hi:
                y[k, v] *= dinv[k, v]
    for k in range(nr):
        for v in range(out.shape[-1]):
            if lo <= v < hi:
                out[k, v] = y[inv[k], v]


@njit(cache=True, error_model='numpy')
def _jt_times(con, row_bi, row_bj, lam, out, lo, hi):
    for c in range(out.shape[0]):
        for v in range(out.shape[-1]):
            if lo <= v < hi:
                out[c, v] = 0.0
    for k in range(con.shape[0]):
        i3 = 3 * row_bi[k]
        j3 = 3 * row_bj[k]
        for c in range(3):
            for v in range(out.shape[-1]):
                if lo <= v < hi:
                    out[i3 + c, v] += con[k, JAC + c, v] * lam[k, v]
                    out[j3 + c, v] += con[k, JAC + 3 + c, v] * lam[k, v]


@njit(cache=True, error_model='numpy')
def _j_times(con, row_bi, row_bj, x, out, lo, hi):
    for k in range(con.shape[0]):
        i3 = 3 * row_bi[k]
        j3 = 3 * row_bj[k]
        for v in range(out.shape[-1]):
            if lo <= v < hi:
                s = 0.0
                for c in range(3):
                    s += con[k, JAC + c, v] * x[i3 + c, v] + con[k, JAC + 3 + c, v] * x[j3 + c, v]
                out[k, v] = s


@njit(cache=True, error_model='numpy')
def _accel(q, qd, g, tables, top, p, sym, ws, qdd, lam):
    """:func:`.multibody._accel_into` for all variants: (3) at one state, row g."""
    nv = q.shape[1]
    theta, road_y, road_yd, lateral, torque = tables
    lo = 0
    hi = nv
    minv = p.minv
    _trig(q, ws.cs, ws.bad, lo, hi)
    _forces(q, qd, ws.cs, road_y, road_yd, lateral, torque, g, top, p, ws, lo, hi)
    _constraints(q, qd, ws.cs, theta, g, top, p, True, ws.con, lo, hi)
    _factor(ws.con, minv, sym, ws.a, ws.dinv, ws.bad, lo, hi)
    qf, vv, z = ws.qf, ws.v, ws.z
    for c in range(qf.shape[0]):
        for v in range(vv.shape[-1]):
            vv[c, v] = minv[c, v] * qf[c, v]
    _j_times(ws.con, top.body_i, top.body_j, vv, z, lo, hi)
    for k in range(z.shape[0]):
        for v in range(z.shape[-1]):
            z[k, v] -= ws.con[k, GAM, v]
    _solve(ws.a, ws.dinv, sym, z, ws.y, lam, lo, hi)
    _jt_times(ws.con, top.body_i, top.body_j, lam, vv, lo, hi)
    for c in range(qf.shape[0]):
        for v in range(qdd.shape[-1]):
            qdd[c, v] = minv[c, v] * (qf[c, v] - vv[c, v])


@njit(cache=True, error_model='numpy')
def _newton(q, qd, theta, gd, top, p, sym, ws, lo, hi):
    """One Newton iteration of :func:`.multibody._project_step` onto Phi = 0, then Phi
    and max|Phi| (ws.viol) at the new q."""
    _factor(ws.con, p.minv, sym, ws.a, ws.dinv, ws.bad, lo, hi)
    z, con = ws.z, ws.con
    for k in range(z.shape[0]):
        for v in range(z.shape[-1]):
            if lo <= v < hi:
                z[k, v] = con[k, PHI, v]
    _solve(ws.a, ws.dinv, sym, z, ws.y, z, lo, hi)
    _jt_times(ws.con, top.body_i, top.body_j, ws.z, ws.v, lo, hi)
    for c in range(q.shape[0]):
        for v in range(q.shape[-1]):
            if lo <= v < hi:
                q[c, v] -= p.minv[c, v] * ws.v[c, v]
    _trig(q, ws.cs, ws.bad, lo, hi)
    _constraints(q, qd, ws.cs, theta, gd, top, p, False, ws.con, lo, hi)
    viol = ws.viol
    for v in range(viol.shape[-1]):
        if lo <= v < hi:
            viol[v] = 0.0
    for k in range(con.shape[0]):
        for v in range(viol.shape[-1]):
            if lo <= v < hi:
                x = abs(con[k, PHI, v])
                viol[v] = x if x > viol[v] else viol[v]


@njit(cache=True, error_model='numpy')
def _velocity_residual(qd, top, ws, lo, hi):
    """z = Phi_q q' + Phi_t and its max|.| (ws.res)."""
    z, res = ws.z, ws.res
    _j_times(ws.con, top.body_i, top.body_j, qd, z, lo, hi)
    for v in range(res.shape[-1]):
        if lo <= v < hi:
            res[v] = 0.0
    for k in range(z.shape[0]):
        for v in range(z.shape[-1]):
            if lo <= v < hi:
                z[k, v] += ws.con[k, PHIT, v]
                x = abs(z[k, v])
                res[v] = x if x > res[v] else res[v]


@njit(cache=True, error_model='numpy')
def _velocity_correct(qd, top, p, sym, ws, lo, hi):
    """q' -= M^-1 Phi_q^T A^-1 z with the last factor."""
    _solve(ws.a, ws.dinv, sym, ws.z, ws.y, ws.z, lo, hi)
    _jt_times(ws.con, top.body_i, top.body_j, ws.z, ws.v, lo, hi)
    for c in range(qd.shape[0]):
        for v in range(qd.shape[-1]):
            if lo <= v < hi:
                qd[c, v] -= p.minv[c, v] * ws.v[c, v]


@njit(cache=True, error_model='numpy')
def _project(q, qd, theta, gd, top, p, sym, ws):
    """:func:`.multibody._project_step` per variant (module docstring); max|Phi| in ws.viol."""
    nv = q.shape[1]
    _trig(q, ws.cs, ws.bad, 0, nv)
    _constraints(q, qd, ws.cs, theta, gd, top, p, False, ws.con, 0, nv)
    _newton(q, qd, theta, gd, top, p, sym, ws, 0, nv)
    for v in range(nv):
        it = 1
        while it < 4 and not ws.viol[v] <= PROJECTION_TOL_M:
            _newton(q, qd, theta, gd, top, p, sym, ws, v, v + 1)
            it += 1
    _velocity_residual(qd, top, ws, 0, nv)
    _velocity_correct(qd, top, p, sym, ws, 0, nv)
    _velocity_residual(qd, top, ws, 0, nv)
    for v in range(nv):
        it = 1
        while it < 3 and not ws.res[v] <= PROJECTION_TOL_M:
            _velocity_correct(qd, top, p, sym, ws, v, v + 1)
            it += 1
            if it < 3:
                _velocity_residual(qd, top, ws, v, v + 1)


@njit(cache=True, error_model='numpy', nogil=True)
def integrate(q, qd, h, n_steps, sample_every, tables, top, p, sym):
    """:func:`.multibody.integrate` for N variants: q, qd (3n, N), ``tables`` the
    :class:`.multibody.InputTables` with the variants last ((2 n_steps + 1, ..., N)).

    Returns the final q and qd, the samples (ns, ..., N) as the scalar kernel's, the
    largest position residual (N,) and the flags (N,) of the variants that failed.
    """
    n3, nv = q.shape
    nr = top.kind.shape[0]
    nt = top.tire_body.shape[0]
    ns = n_steps // sample_every + 1
    ws = _workspace(n3, nr, nt, nv)
    out_q = np.zeros((ns, n3, nv))
    out_qd = np.zeros((ns, n3, nv))
    out_qdd = np.zeros((ns, n3, nv))
    out_lam = np.zeros((ns, nr, nv))
    out_fn = np.zeros((ns, nt, nv))
    out_fl = np.zeros((ns, nt, nv))
    q = q.copy()
    qd = qd.copy()
    q2 = np.empty_like(q)
    v2 = np.empty_like(q)
    q3 = np.empty_like(q)
    v3 = np.empty_like(q)
    q4 = np.empty_like(q)
    v4 = np.empty_like(q)
    a1 = np.empty_like(q)
    a2 = np.empty_like(q)
    a3 = np.empty_like(q)
    a4 = np.empty_like(q)
    lam = np.empty((nr, nv))
    worst = np.zeros(nv)
    # the flat views: the stage sums are element by element
    fq, fqd, f2, fv2, f3, fv3 = (q.reshape(-1), qd.reshape(-1), q2.reshape(-1),
                                 v2.reshape(-1), q3.reshape(-1), v3.reshape(-1))
    f4, fv4, fa1, fa2, fa3, fa4 = (q4.reshape(-1), v4.reshape(-1), a1.reshape(-1),
                                   a2.reshape(-1), a3.reshape(-1), a4.reshape(-1))
    hh = 0.5 * h
    h6 = h / 6.0
    for k in range(n_steps + 1):
        g = 2 * k
        _accel(q, qd, g, tables, top, p, sym, ws, a1, lam)
        if k % sample_every == 0:
            s = k // sample_every
            out_q[s] = q
            out_qd[s] = qd
            out_qdd[s] = a1
            out_lam[s] = lam
            out_fn[s] = ws.fn
            out_fl[s] = ws.fl
        if k == n_steps:
            break
        # one array written per loop, bounded by its size (module docstring)
        for c in range(f2.shape[0]):
            f2[c] = fq[c] + hh * fqd[c]
        for c in range(fv2.shape[0]):
            fv2[c] = fqd[c] + hh * fa1[c]
        _accel(q2, v2, g + 1, tables, top, p, sym, ws, a2, lam)
        for c in range(f3.shape[0]):
            f3[c] = fq[c] + hh * fv2[c]
        for c in range(fv3.shape[0]):
            fv3[c] = fqd[c] + hh * fa2[c]
        _accel(q3, v3, g + 1, tables, top, p, sym, ws, a3, lam)
        for c in range(f4.shape[0]):
            f4[c] = fq[c] + h * fv3[c]
        for c in range(fv4.shape[0]):
            fv4[c] = fqd[c] + h * fa3[c]
        _accel(q4, v4, g + 2, tables, top, p, sym, ws, a4, lam)
        for c in range(fq.shape[0]):
            fq[c] = fq[c] + h6 * (fqd[c] + 2.0 * fv2[c] + 2.0 * fv3[c] + fv4[c])
        for c in range(fqd.shape[0]):
            fqd[c] = fqd[c] + h6 * (fa1[c] + 2.0 * fa2[c] + 2.0 * fa3[c] + fa4[c])
        _project(q, qd, tables.theta, g + 2, top, p, sym, ws)
        for v in range(worst.shape[-1]):
            worst[v] = ws.viol[v] if ws.viol[v] > worst[v] else worst[v]
    return q, qd, out_q, out_qd, out_qdd, out_lam, out_fn, out_fl, worst, ws.bad


def topology(rows: mb.ConstraintRows, forces: mb.ForceElements) -> Topology:
    """The shared part of a variant's model (its integer arrays)."""
    return Topology(rows.kind, rows.body_i, rows.body_j, rows.driven, forces.springs.bodies,
                    forces.tires.body, forces.tilt_bodies)


def batch_key(args: Sequence[Any]) -> tuple[Any, ...]:
    """What the calls of one :func:`integrate_many` batch must share: the step, the steps,
    the sampling, the topology and the sizes (``args``: :func:`.multibody.integrate`'s)."""
    q, qd, h, n_steps, every, tables, q_extra, rows, forces = args
    top = topology(rows, forces)
    return (float(h), int(n_steps), int(every), q.shape, tables.road_y.shape[1:],
            forces.mass.shape, *(np.ascontiguousarray(a).tobytes() + bytes(str(a.shape), 'ascii')
                                 for a in top))


def _stack(arrays: Sequence[Any]) -> Array:
    """The variants' arrays side by side, the variant index last."""
    return np.ascontiguousarray(np.stack([np.asarray(a, np.float64) for a in arrays], -1))


def _params(calls: Sequence[Sequence[Any]]) -> Params:
    rows = [c[7] for c in calls]
    forces = [c[8] for c in calls]
    sp = [f.springs for f in forces]
    tr = [f.tires for f in forces]
    return Params(
        _stack([np.column_stack([r.point_i, r.point_j, r.value]) for r in rows]),
        _stack([r.minv for r in rows]), _stack([f.mass for f in forces]),
        _stack([f.gravity for f in forces]),
        _stack([np.column_stack([s.point_i, s.point_j, s.length, s.stiffness, s.damping])
                for s in sp]),
        _stack([s.friction for s in sp]),
        _stack([np.column_stack([t.point, t.section_height, t.stiffness, t.damping])
                for t in tr]),
        _stack([f.tilt_stop for f in forces]), _stack([c[6] for c in calls]))


def _integrate_block(calls: Sequence[Sequence[Any]]) -> list[mb.Trajectory | None]:
    """The calls of one block (one :func:`batch_key`) through :func:`integrate`, window by
    window (a multiple of the sampling, so the samples fall where the scalar kernel's
    do; each window's first sample is the previous window's last)."""
    _, _, h, n_steps, every, _, _, rows, forces = calls[0]
    top = topology(rows, forces)
    sym = mb._symbolic(rows)
    p = _params(calls)
    q, qd = _stack([c[0] for c in calls]), _stack([c[1] for c in calls])
    window = max(1, WINDOW_STEPS // every) * every
    pieces: list[tuple[Array, ...]] = []
    worst = np.zeros(len(calls))
    bad = np.zeros(len(calls), bool)
    k = 0
    while True:
        m = min(window, n_steps - k)
        rows_k = slice(2 * k, 2 * (k + m) + 1)
        tables = mb.InputTables(*(_stack([c[5][t][rows_k] for c in calls]) for t in range(5)))
        q, qd, *samples, viol, failed = integrate(q, qd, h, m, every, tables, top, p, sym)
        pieces.append(tuple(s if k == 0 else s[1:] for s in samples))
        np.maximum(worst, viol, out=worst)
        bad |= failed
        k += m
        if k >= n_steps:
            break
    joined = [np.concatenate(s) for s in zip(*pieces)]
    out: list[mb.Trajectory | None] = []
    for v in range(len(calls)):
        if bad[v]:
            out.append(None)
            continue
        s_q, s_qd, s_qdd, s_lam, s_fn, s_fl = (np.ascontiguousarray(s[..., v]) for s in joined)
        out.append(mb.Trajectory(q[:, v].copy(), qd[:, v].copy(), s_q, s_qd, s_qdd, s_lam,
                                 s_fn, s_fl, float(worst[v])))
    return out


def integrate_many(calls: Sequence[Sequence[Any]], threads: int = 0,
                   block: int = BLOCK_VARIANTS) -> list[mb.Trajectory | None]:
    """:func:`.multibody.integrate` of every call (all of one :func:`batch_key`), ``block``
    variants to a kernel call, the blocks in threads (0: one per core; the kernel
    releases the GIL). A variant that failed (lost rank, an angle out of range) is None."""
    keys = {batch_key(c) for c in calls}
    if len(keys) > 1:
        raise ValueError('a batch holds calls of one step, length and topology')
    blocks = [calls[i:i + block] for i in range(0, len(calls), block)]
    n = min(threads or fanout.default_workers(), len(blocks))
    if n <= 1:
        done = [_integrate_block(b) for b in blocks]
    else:
        with ThreadPoolExecutor(n) as pool:
            done = list(pool.map(_integrate_block, blocks))
    return [t for b in done for t in b]
