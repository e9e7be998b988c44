r"""Planar multibody dynamics in absolute coordinates (Nikravesh 1988; seed 000 III-C).

Each body i has q_i = [x_i, y_i, psi_i] (1); the system q = [q_1 .. q_n] (2). Joints are
scalar constraint rows Phi(q, t) = 0. The augmented DAE (3)

    [ M     Phi_q^T ] [ q'' ]   [ Q     ]
    [ Phi_q    0    ] [ lam ] = [ gamma ]

is solved through its Schur complement: with M diagonal, (Phi_q M^-1 Phi_q^T) lam =
Phi_q M^-1 Q - gamma is a small SPD system (17-18 rows for the IPM) factored by Cholesky,
then q'' = M^-1 (Q - Phi_q^T lam). The force a constraint row k exerts on the bodies is
-Phi_q^T lam_km: (4)-(5) with the sign that (3) as printed implies (the force acting ON
the body, which is what the paper plots in Figs. 23-26).

Drift: every step of the classical RK4 integrator is followed by a mass-weighted
projection of q onto Phi = 0 and of q' onto Phi_q q' + Phi_t = 0. In :func:`integrate`
the position projection is one Newton iteration (the residual after an RK4 step is
~1e-10, so one iteration leaves ~1e-20, below round-off) and the velocity projection
reuses its Schur factor with the Jacobian at the projected q (the factor is off by
O(1e-10) relative, which scales the velocity residual by that much). Projection keeps
the position residual at round-off (< 1e-12 m) over any run length, where Baumgarte
stabilisation would leave an O(h^2) residual that depends on tuning constants; it
perturbs the energy only at the integrator's own order. :func:`project` is the general
form (any number of full Newton iterations, exact velocity projection) for set-up.

Row types (each a scalar equation between body i and body j, points P = r + A s'):
  POINT_X, POINT_Y  revolute joint, two rows: (P_j - P_i) . e_x, e_y = 0
  LINE              P_j lies on the line through P_i along a body-i axis: n_i . (P_j - P_i) = 0
  ANGLE             psi_j - psi_i - offset - [theta(t) if driven] = 0
  DIST              revolute-revolute link: (|P_j - P_i|^2 - L^2) / 2 = 0

Speed: the kernels write into preallocated work arrays (no allocation in the step loop),
take cos/sin of each body once per evaluation, and factor the Schur complement with a
sparse Cholesky whose pattern and fill-reducing (minimum-degree) order are computed
once per call of :func:`integrate` (:func:`_symbolic`): A_km is non-zero only when rows
k and m share a body, and with the order that eliminates the parallel links and the
fork slider first the factor needs ~230 multiply-adds instead of ~970 dense. The
simulator runs :func:`integrate` as :mod:`.schur_code` generates it for its topology:
the same source with that factor and the solves unrolled (the same numbers, the factor
4-5x faster); the loops here are the template, the bench's baseline and the reference.

Arguments: the kernels take named records (NamedTuples, which numba passes as structs):
:class:`ConstraintRows` and :class:`ForceElements` describe the model,
:class:`InputTables` the inputs of a run on its half-step grid and :class:`Inputs` those
at one instant. Each kernel takes its records apart once; the inner functions that run
several times per step (:func:`_constraints_into`, :func:`_forces_into`) get the arrays one
by one, since handing them the records costs 2 % of a step (numba 0.68, measured).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple, TypeVar

from numba import njit
import numpy as np
import numpy.typing as npt

from ntv_sim import fanout

Array = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

POINT_X, POINT_Y, LINE, ANGLE, DIST = 0, 1, 2, 3, 4
FRICTION_V_EPS = 0.01        # m/s: Coulomb friction reaches 76 % of F_c at 1 cm/s
# position residual (m, or m^2 for DIST rows) below which integrate's Newton stops: far
# above round-off (~1e-16), far below anything physical
PROJECTION_TOL_M = 1e-13


class ConstraintRows(NamedTuple):
    """The scalar constraint rows of a model, one entry per row (types: module docstring)."""

    kind: IntArray           # POINT_X, POINT_Y, LINE, ANGLE or DIST
    body_i: IntArray
    body_j: IntArray
    point_i: Array           # (nr, 2) s'_i of P_i in body i's frame, m
    point_j: Array           # (nr, 2) s'_j of P_j in body j's frame, m
    value: Array             # (nr, 2) LINE: normal n'_i; ANGLE: [offset rad, 0]; DIST: [L m, 0]
    driven: BoolArray        # the ANGLE row that theta_d drives (J_r,d)
    minv: Array              # (3n,) diagonal of M^-1: every solve of (3) takes it with the rows


class Springs(NamedTuple):
    """Point-to-point spring-dampers between two bodies (the suspensions, Tables V, VII)."""

    bodies: IntArray         # (ns, 2) bodies i, j
    point_i: Array           # (ns, 2) attachment on body i, its frame, m
    point_j: Array           # (ns, 2) attachment on body j, its frame, m
    length: Array            # (ns,) free length, m
    stiffness: Array         # (ns,) N/m
    damping: Array           # (ns,) N s/m
    friction: Array          # (ns,) Coulomb friction force F_c, N (the joint_friction effect)


class Tires(NamedTuple):
    """Vertical tire spring-dampers between a rim point and the road (D1)-(D3)."""

    body: IntArray           # (nt,) the body each tire sits on
    point: Array             # (nt, 2) rim point P, body frame, m
    section_height: Array    # (nt,) l_o, m
    stiffness: Array         # (nt,) N/m
    damping: Array           # (nt,) N s/m


class ForceElements(NamedTuple):
    """What makes the generalised forces Q of a model, besides its inputs."""

    mass: Array              # (n,) kg
    gravity: float           # m/s^2
    springs: Springs
    tires: Tires
    tilt_bodies: IntArray    # (2,) the bodies J1 joins (m_b1, m_b2): tilt torque, limiters
    tilt_stop: Array         # (3,) limiter angle rad, stiffness N m/rad, damping N m s/rad


class Inputs(NamedTuple):
    """The inputs at one instant (:func:`accelerations`, :func:`forces`)."""

    road_y: Array            # (nt,) road height under each tire, paper y, m
    road_yd: Array           # (nt,) its rate, m/s
    lateral: float           # total lateral ground force (the path's m v^2 kappa), N
    tilt_torque: float       # tilt motor torque at J1, N m
    q_extra: Array           # (3n,) generalised forces added (e.g. on a banked road)


class InputTables(NamedTuple):
    """The time-varying inputs of :func:`integrate` on the half-step grid (row 2k: t0 + k h)."""

    theta: Array             # (2n+1, 3) theta_d, theta_d', theta_d'' of the driven row
    road_y: Array            # (2n+1, nt) m
    road_yd: Array           # (2n+1, nt) m/s
    lateral: Array           # (2n+1,) total lateral ground force, N
    torque: Array            # (2n+1,) tilt motor torque at J1, N m

    def window(self, rows: slice) -> InputTables:
        """The same tables over the rows ``rows`` of the grid."""
        return InputTables(*(table[rows] for table in self))


class Trajectory(NamedTuple):
    """What :func:`integrate` returns: the final state, the samples, the worst residual."""

    q: Array                 # (3n,) final state
    qd: Array
    sample_q: Array          # (ns, 3n) every ``sample_every`` steps, and at the start
    sample_qd: Array
    sample_qdd: Array
    sample_lam: Array        # (ns, nr) multipliers
    sample_fn: Array         # (ns, nt) tire normal forces, N
    sample_fl: Array         # (ns, nt) tire lateral forces, N
    max_violation: float     # largest max|Phi| after a projection


class _Pattern(NamedTuple):
    """Sparsity of the Schur complement and its factor (see :func:`_symbolic`)."""

    inv: IntArray
    con: IntArray
    lptr: IntArray
    lcol: IntArray
    uptr: IntArray
    urow: IntArray
    ucol: IntArray
    ustart: IntArray


class _Work(NamedTuple):
    """Work arrays of one evaluation, allocated once per kernel call."""

    cs: Array                # (n, 2) cos, sin of each body's angle
    phi: Array               # (nr,)
    jac: Array               # (nr, 2, 3) compact Phi_q
    gam: Array               # (nr,)
    phit: Array              # (nr,)
    a: Array                 # (nr, nr) Schur complement and its factor
    y: Array                 # (nr,) solve work, permuted
    z: Array                 # (nr,)
    qf: Array                # (3n,) Q
    fn: Array                # (nt,)
    fl: Array                # (nt,)
    v: Array                 # (3n,)
    dinv: Array              # (nr,) 1 / L_kk


# sin and cos as straight-line arithmetic (no call), so that the batched kernel
# (:mod:`.batch`) vectorises across variants; numba has no vector sin/cos. Cody-Waite
# reduction by pi/2 in three parts (musl's __rem_pio2 to 118 bits: the first two of 33
# bits, so fn * part is exact for |fn| < 2^20) and the minimax kernels of fdlibm / musl
# (__sin, __cos, < 1 ulp on [-pi/4, pi/4]); the quadrant by selects. Against glibc's sin
# and cos: at most 1 ulp (test_sincos_within_an_ulp_of_libm), ~3 % of arguments differ.
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11
_TOINT = 6755399441055744.0                # 1.5 / eps: x + it - it rounds x to an integer
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00       # the first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11       # the next 33
_PIO2_2T = 2.02226624879595063154e-21      # pi/2 - _PIO2_1 - _PIO2_2
TRIG_LIMIT_RAD = 2.0 ** 20                 # beyond it the reduction is no longer exact


@njit(cache=True, error_model='numpy', inline='always')
def _sincos(x):
    """sin(x), cos(x) for |x| <= TRIG_LIMIT_RAD (see the constants above)."""
    fn = (x * _INVPIO2 + _TOINT) - _TOINT
    t = x - fn * _PIO2_1
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)       # musl's second round, always (no branch)
    y0 = r - w                              # x - fn pi/2 = y0 + y1, |y0| <= pi/4
    y1 = (r - y0) - w
    z = y0 * y0
    zz = z * z
    rs = _S2 + z * (_S3 + z * _S4) + z * zz * (_S5 + z * _S6)
    v = z * y0
    s = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * _S1)
    rc = z * (_C1 + z * (_C2 + z * _C3)) + zz * zz * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    c1 = 1.0 - hz
    c = c1 + (((1.0 - c1) - hz) + (z * rc - y0 * y1))
    quadrant = fn - 4.0 * np.floor(fn * 0.25)          # fn mod 4, exactly
    odd = quadrant == 1.0 or quadrant == 3.0
    sn = c if odd else s
    cs = -s if odd else c
    if quadrant >= 2.0:
        sn = -sn
        cs = -cs
    return sn, cs


@njit(cache=True, error_model='numpy')
def _trig(q, cs):
    """cos and sin of every body's angle, once per evaluation (cs is (n, 2))."""
    for b in range(cs.shape[0]):
        x = q[3 * b + 2]
        if abs(x) > TRIG_LIMIT_RAD:
            raise ValueError('a body angle beyond 2^20 rad (outside _sincos)')
        cs[b, 1], cs[b, 0] = _sincos(x)


@njit(cache=True, error_model='numpy')
def _constraints_into(q, qd, cs, drive, gd, row_type, row_bi, row_bj, row_si, row_sj,
                      row_v, row_driven, want_gamma, phi, jac, gam, phit):
    """Phi, compact Jacobian (nr, 2, 3), gamma and Phi_t into the given arrays.

    The rows come as the arrays of a :class:`ConstraintRows` (module docstring: why).
    ``drive`` is the (N, 3) drive table and ``gd`` the row to use: indexing the table
    here, not slicing a row view in the caller, keeps reference counting out of the loop.
    """
    nr = row_type.shape[0]
    for k in range(nr):
        i = row_bi[k]
        j = row_bj[k]
        ci = cs[i, 0]
        si = cs[i, 1]
        cj = cs[j, 0]
        sj = cs[j, 1]
        pi_ = q[3 * i + 2]
        pj = q[3 * j + 2]
        wi = qd[3 * i + 2]
        wj = qd[3 * j + 2]
        six = ci * row_si[k, 0] - si * row_si[k, 1]
        siy = si * row_si[k, 0] + ci * row_si[k, 1]
        sjx = cj * row_sj[k, 0] - sj * row_sj[k, 1]
        sjy = sj * row_sj[k, 0] + cj * row_sj[k, 1]
        # P_j - P_i and its rate
        dx = q[3 * j] + sjx - q[3 * i] - six
        dy = q[3 * j + 1] + sjy - q[3 * i + 1] - siy
        ddx = qd[3 * j] - wj * sjy - qd[3 * i] + wi * siy
        ddy = qd[3 * j + 1] + wj * sjx - qd[3 * i + 1] - wi * six
        t = row_type[k]
        g = 0.0
        pt = 0.0
        if t == POINT_X:
            phi[k] = dx
            jac[k, 0, 0] = -1.0
            jac[k, 0, 1] = 0.0
            jac[k, 0, 2] = siy            # d/dpsi_i of -(A s')_x = +s_y
            jac[k, 1, 0] = 1.0
            jac[k, 1, 1] = 0.0
            jac[k, 1, 2] = -sjy
            if want_gamma:
                g = wj * wj * sjx - wi * wi * six
        elif t == POINT_Y:
            phi[k] = dy
            jac[k, 0, 0] = 0.0
            jac[k, 0, 1] = -1.0
            jac[k, 0, 2] = -six
            jac[k, 1, 0] = 0.0
            jac[k, 1, 1] = 1.0
            jac[k, 1, 2] = sjx
            if want_gamma:
                g = wj * wj * sjy - wi * wi * siy
        elif t == LINE:
            nx = ci * row_v[k, 0] - si * row_v[k, 1]
            ny = si * row_v[k, 0] + ci * row_v[k, 1]
            phi[k] = nx * dx + ny * dy
            # d n / dpsi_i = R90 n = (-ny, nx)
            jac[k, 0, 0] = -nx
            jac[k, 0, 1] = -ny
            jac[k, 0, 2] = (-ny * dx + nx * dy) - (nx * (-siy) + ny * six)
            jac[k, 1, 0] = nx
            jac[k, 1, 1] = ny
            jac[k, 1, 2] = nx * (-sjy) + ny * sjx
            if want_gamma:
                # Phi'' = n''.d + 2 n'.d' + n.d''; keep the terms free of accelerations
                rest = (-wi * wi * (nx * dx + ny * dy)
                        + 2.0 * wi * (-ny * ddx + nx * ddy)
                        + nx * (-wj * wj * sjx + wi * wi * six)
                        + ny * (-wj * wj * sjy + wi * wi * siy))
                g = -rest
        elif t == ANGLE:
            ph = pj - pi_ - row_v[k, 0]
            jac[k, 0, 0] = 0.0
            jac[k, 0, 1] = 0.0
            jac[k, 0, 2] = -1.0
            jac[k, 1, 0] = 0.0
            jac[k, 1, 1] = 0.0
            jac[k, 1, 2] = 1.0
            if row_driven[k]:
                ph -= drive[gd, 0]
                pt = -drive[gd, 1]
                if want_gamma:
                    g = drive[gd, 2]
            phi[k] = ph
        else:  # DIST
            phi[k] = 0.5 * (dx * dx + dy * dy - row_v[k, 0] * row_v[k, 0])
            jac[k, 0, 0] = -dx
            jac[k, 0, 1] = -dy
            jac[k, 0, 2] = -(dx * (-siy) + dy * six)
            jac[k, 1, 0] = dx
            jac[k, 1, 1] = dy
            jac[k, 1, 2] = dx * (-sjy) + dy * sjx
            if want_gamma:
                rest = (ddx * ddx + ddy * ddy
                        + dx * (-wj * wj * sjx + wi * wi * six)
                        + dy * (-wj * wj * sjy + wi * wi * siy))
                g = -rest
        gam[k] = g
        phit[k] = pt


@njit(cache=True, error_model='numpy')
def constraints(q, qd, drive, rows, want_gamma):
    """Phi (nr), compact Jacobian (nr, 2, 3) over bodies (i, j), gamma (nr), Phi_t (nr).

    ``drive`` = [theta_d, theta_d', theta_d''] for the driven ANGLE row (J_r,d).
    """
    nr = rows.kind.shape[0]
    cs = np.empty((q.shape[0] // 3, 2))
    _trig(q, cs)
    phi = np.zeros(nr)
    jac = np.zeros((nr, 2, 3))
    gam = np.zeros(nr)
    phit = np.zeros(nr)
    row_type, row_bi, row_bj, row_si, row_sj, row_v, row_driven, _ = rows
    _constraints_into(q, qd, cs, np.ascontiguousarray(drive).reshape(1, 3), 0, row_type,
                      row_bi, row_bj, row_si, row_sj, row_v, row_driven, want_gamma,
                      phi, jac, gam, phit)
    return phi, jac, gam, phit


# ------------------------------------------------------------------ sparse Schur complement

@njit(cache=True, error_model='numpy')
def _symbolic(rows):
    """Pattern, minimum-degree order and elimination lists of A = Phi_q M^-1 Phi_q^T.

    Returns int arrays: ``inv`` (row -> position in the order), ``con`` (contributions
    [r1, s1, r2, s2, body, p1, p2] with p1 >= p2: A[p1, p2] += J[r1, s1] M_b^-1 J[r2, s2]),
    the row lists of L (``lptr``/``lcol``: columns p < k with L[k, p] != 0, ascending) and
    the update lists (``uptr``/``urow``/``ucol``/``ustart``: for the sub-diagonal L[m, k],
    the columns p < k where both L[m, p] and L[k, p] are non-zero). Each list is filled
    in one pass into a buffer of its largest possible size, then cut to length.
    """
    row_bi = rows.body_i
    row_bj = rows.body_j
    nr = row_bi.shape[0]
    touch = np.zeros((nr, nr), np.bool_)
    for k in range(nr):
        for m in range(nr):
            touch[k, m] = (row_bi[k] == row_bi[m] or row_bi[k] == row_bj[m]
                           or row_bj[k] == row_bi[m] or row_bj[k] == row_bj[m])
    # greedy minimum degree on the elimination graph (ties: lowest row number)
    adj = touch.copy()
    alive = np.ones(nr, np.bool_)
    order = np.empty(nr, np.int64)
    for step in range(nr):
        best = -1
        best_deg = nr + 1
        for i in range(nr):
            if alive[i]:
                deg = 0
                for j in range(nr):
                    if alive[j] and j != i and adj[i, j]:
                        deg += 1
                if deg < best_deg:
                    best_deg = deg
                    best = i
        order[step] = best
        alive[best] = False
        for a in range(nr):
            if alive[a] and adj[best, a]:
                for b in range(nr):
                    if alive[b] and adj[best, b]:
                        adj[a, b] = True
    inv = np.empty(nr, np.int64)
    for p in range(nr):
        inv[order[p]] = p
    # contributions in permuted lower-triangle coordinates: at most 4 body pairs per (k, m)
    con = np.empty((2 * nr * (nr + 1), 7), np.int64)
    c = 0
    for k in range(nr):
        for m in range(k + 1):
            for ak in range(2):
                bk = row_bi[k] if ak == 0 else row_bj[k]
                for am in range(2):
                    bm = row_bi[m] if am == 0 else row_bj[m]
                    if bk == bm:
                        pk = inv[k]
                        pm = inv[m]
                        if pk >= pm:
                            con[c] = (k, ak, m, am, bk, pk, pm)
                        else:
                            con[c] = (m, am, k, ak, bk, pm, pk)
                        c += 1
    # symbolic factorisation in the permuted order (lower triangle, with fill)
    lpat = np.zeros((nr, nr), np.bool_)
    for k in range(nr):
        for m in range(nr):
            if touch[order[k], order[m]] and k >= m:
                lpat[k, m] = True
    for k in range(nr):
        for m in range(k + 1, nr):
            if lpat[m, k]:
                for r in range(m, nr):
                    if lpat[r, k]:
                        lpat[r, m] = True
    lptr = np.zeros(nr + 1, np.int64)
    lcol = np.empty(nr * nr, np.int64)
    n_l = 0
    for k in range(nr):
        for p in range(k):
            if lpat[k, p]:
                lcol[n_l] = p
                n_l += 1
        lptr[k + 1] = n_l
    # per column k: entries (m, k) with m > k, in ascending m; uptr indexes them by k
    uptr = np.zeros(nr + 1, np.int64)
    urow = np.empty(nr * nr, np.int64)
    ustart = np.zeros(nr * nr + 1, np.int64)
    ucol = np.empty(nr * nr * nr, np.int64)
    e = 0
    u = 0
    for k in range(nr):
        for m in range(k + 1, nr):
            if lpat[m, k]:
                urow[e] = m
                for p in range(k):
                    if lpat[m, p] and lpat[k, p]:
                        ucol[u] = p
                        u += 1
                e += 1
                ustart[e] = u
        uptr[k + 1] = e
    return _Pattern(inv, con[:c].copy(), lptr, lcol[:n_l].copy(), uptr, urow[:e].copy(),
                    ucol[:u].copy(), ustart[:e + 1].copy())


@njit(cache=True, error_model='numpy')
def _factor_into(jac, minv, sym, a, dinv):
    """A = Phi_q M^-1 Phi_q^T (permuted, lower), then sparse Cholesky in place.

    ``dinv`` receives 1 / L_kk, so that the solves multiply instead of divide.
    """
    inv, con, lptr, lcol, uptr, urow, ucol, ustart = sym
    nr = a.shape[0]
    for k in range(nr):
        for m in range(k + 1):
            a[k, m] = 0.0
    for c in range(con.shape[0]):
        r1 = con[c, 0]
        s1 = con[c, 1]
        r2 = con[c, 2]
        s2 = con[c, 3]
        b3 = 3 * con[c, 4]
        a[con[c, 5], con[c, 6]] += (jac[r1, s1, 0] * jac[r2, s2, 0] * minv[b3]
                                    + jac[r1, s1, 1] * jac[r2, s2, 1] * minv[b3 + 1]
                                    + jac[r1, s1, 2] * jac[r2, s2, 2] * minv[b3 + 2])
    for k in range(nr):
        s = a[k, k]
        for t in range(lptr[k], lptr[k + 1]):
            p = lcol[t]
            s -= a[k, p] * a[k, p]
        if s <= 0.0:
            raise ValueError('constraint Jacobian lost rank (singular configuration)')
        d = np.sqrt(s)
        di = 1.0 / d
        a[k, k] = d
        dinv[k] = di
        for e in range(uptr[k], uptr[k + 1]):
            m = urow[e]
            s = a[m, k]
            for t in range(ustart[e], ustart[e + 1]):
                p = ucol[t]
                s -= a[m, p] * a[k, p]
            a[m, k] = s * di


@njit(cache=True, error_model='numpy')
def _solve_factored(a, dinv, sym, b, y, out):
    """out = A^-1 b with the factor of :func:`_factor_into` (y: work, permuted)."""
    inv, con, lptr, lcol, uptr, urow, ucol, ustart = sym
    nr = b.shape[0]
    for k in range(nr):
        y[inv[k]] = b[k]
    for k in range(nr):
        s = y[k]
        for t in range(lptr[k], lptr[k + 1]):
            p = lcol[t]
            s -= a[k, p] * y[p]
        y[k] = s * dinv[k]
    for k in range(nr - 1, -1, -1):
        s = y[k]
        for e in range(uptr[k], uptr[k + 1]):
            m = urow[e]
            s -= a[m, k] * y[m]
        y[k] = s * dinv[k]
    for k in range(nr):
        out[k] = y[inv[k]]


@njit(cache=True, error_model='numpy')
def _jt_times_into(jac, row_bi, row_bj, lam, out):
    out[:] = 0.0
    for k in range(jac.shape[0]):
        i3 = 3 * row_bi[k]
        j3 = 3 * row_bj[k]
        for c in range(3):
            out[i3 + c] += jac[k, 0, c] * lam[k]
            out[j3 + c] += jac[k, 1, c] * lam[k]


@njit(cache=True, error_model='numpy')
def _j_times_into(jac, row_bi, row_bj, v, out):
    for k in range(jac.shape[0]):
        i3 = 3 * row_bi[k]
        j3 = 3 * row_bj[k]
        s = 0.0
        for c in range(3):
            s += jac[k, 0, c] * v[i3 + c] + jac[k, 1, c] * v[j3 + c]
        out[k] = s


# ------------------------------------------------------------ dense helpers (kept for callers)

@njit(cache=True, error_model='numpy')
def _jt_times(jac, row_bi, row_bj, lam, n3):
    out = np.zeros(n3)
    _jt_times_into(jac, row_bi, row_bj, lam, out)
    return out


# --------------------------------------------------------------------------------- forces

@njit(cache=True, error_model='numpy')
def _forces_into(q, qd, cs, mass, gravity, sp_b, sp_si, sp_sj, sp_len, sp_k, sp_c,
                 tr_b, tr_s, tr_len, tr_k, tr_c, road_y, road_yd, gr, lateral_total,
                 tilt_b, tilt_torque, q_extra, qf, fn, fl, sp_f, stop):
    """Generalised forces into qf, tire forces into fn/fl (see forces); road row ``gr``.

    The force elements come as the arrays of a :class:`ForceElements` (module docstring:
    why). ``sp_f``: Coulomb friction force of each suspension, N, smoothed as
    F_c tanh(l' / FRICTION_V_EPS) (an effect; zero in the paper's model). ``stop``:
    [limit, stiffness, damping] of the tilt limiters, a one-sided rotational spring-damper
    beyond +/- limit at J1 (acts only when J_r,d is free; stiffness 0 disables it).
    """
    n = mass.shape[0]
    for c in range(qf.shape[0]):
        qf[c] = q_extra[c]
    for b in range(n):
        qf[3 * b + 1] -= mass[b] * gravity
    # point-to-point spring-dampers (Table V/VII), tension positive
    for e in range(sp_b.shape[0]):
        i = sp_b[e, 0]
        j = sp_b[e, 1]
        six = cs[i, 0] * sp_si[e, 0] - cs[i, 1] * sp_si[e, 1]
        siy = cs[i, 1] * sp_si[e, 0] + cs[i, 0] * sp_si[e, 1]
        sjx = cs[j, 0] * sp_sj[e, 0] - cs[j, 1] * sp_sj[e, 1]
        sjy = cs[j, 1] * sp_sj[e, 0] + cs[j, 0] * sp_sj[e, 1]
        dx = q[3 * j] + sjx - q[3 * i] - six
        dy = q[3 * j + 1] + sjy - q[3 * i + 1] - siy
        ddx = qd[3 * j] - qd[3 * j + 2] * sjy - qd[3 * i] + qd[3 * i + 2] * siy
        ddy = qd[3 * j + 1] + qd[3 * j + 2] * sjx - qd[3 * i + 1] - qd[3 * i + 2] * six
        length = np.sqrt(dx * dx + dy * dy)
        ux = dx / length
        uy = dy / length
        rate = ux * ddx + uy * ddy
        f = sp_k[e] * (length - sp_len[e]) + sp_c[e] * rate
        if sp_f[e] != 0.0:
            f += sp_f[e] * np.tanh(rate / FRICTION_V_EPS)
        fx = f * ux
        fy = f * uy
        qf[3 * i] += fx
        qf[3 * i + 1] += fy
        qf[3 * i + 2] += six * fy - siy * fx
        qf[3 * j] -= fx
        qf[3 * j + 1] -= fy
        qf[3 * j + 2] -= sjx * fy - sjy * fx
    # tires: vertical spring-damper between rim point P and its ground projection C
    nt = tr_b.shape[0]
    total = 0.0
    for w in range(nt):
        b = tr_b[w]
        sx = cs[b, 0] * tr_s[w, 0] - cs[b, 1] * tr_s[w, 1]
        sy = cs[b, 1] * tr_s[w, 0] + cs[b, 0] * tr_s[w, 1]
        yp = q[3 * b + 1] + sy
        ypd = qd[3 * b + 1] + qd[3 * b + 2] * sx
        fs = -tr_k[w] * (yp - road_y[gr, w] - tr_len[w])          # (D1)
        fd = -tr_c[w] * (ypd - road_yd[gr, w])                    # (D2)
        f = 0.0
        if fs > 0.0:                                          # (D3): else no force at all
            f = fs + (fd if fd > 0.0 else 0.0)                # damper never pulls
        fn[w] = f
        total += f
    for w in range(nt):
        fl[w] = lateral_total * fn[w] / total if total > 0.0 else 0.0
    for w in range(nt):
        b = tr_b[w]
        cx = cs[b, 0] * tr_s[w, 0] - cs[b, 1] * tr_s[w, 1]   # (D5): s_jc = [s_px, y_c - y_j]
        cy = road_y[gr, w] - q[3 * b + 1]
        qf[3 * b] += fl[w]
        qf[3 * b + 1] += fn[w]
        qf[3 * b + 2] += cx * fn[w] - cy * fl[w]              # (D6)-(D7)
    # tilt motor torque at J1 and the tilt limiters: on m_b2 (+), reaction on m_b1 (-)
    tau = tilt_torque
    if stop[1] > 0.0:
        rel = q[3 * tilt_b[1] + 2] - q[3 * tilt_b[0] + 2]
        rel_d = qd[3 * tilt_b[1] + 2] - qd[3 * tilt_b[0] + 2]
        if rel > stop[0]:
            tau -= stop[1] * (rel - stop[0]) + stop[2] * rel_d
        elif rel < -stop[0]:
            tau -= stop[1] * (rel + stop[0]) + stop[2] * rel_d
    qf[3 * tilt_b[1] + 2] += tau
    qf[3 * tilt_b[0] + 2] -= tau


@njit(cache=True, error_model='numpy')
def forces(q, qd, elements, inputs):
    """Generalised forces Q (gravity, suspensions, tires (D1)-(D7), tilt torque, extra).

    ``inputs``: an :class:`Inputs` (or a plain tuple in its order). Returns Q, tire
    normal forces (N) and tire lateral forces (N). The lateral ground force (the path's
    m v^2 kappa) is shared among the tires in proportion to their normal forces, the
    friction assumption of (F12)-(F19).
    """
    road_y, road_yd, lateral_total, tilt_torque, q_extra = inputs
    cs = np.empty((elements.mass.shape[0], 2))
    _trig(q, cs)
    qf = np.empty(q.shape[0])
    nt = elements.tires.body.shape[0]
    fn = np.zeros(nt)
    fl = np.zeros(nt)
    sp_b, sp_si, sp_sj, sp_len, sp_k, sp_c, sp_f = elements.springs
    tr_b, tr_s, tr_len, tr_k, tr_c = elements.tires
    _forces_into(q, qd, cs, elements.mass, elements.gravity, sp_b, sp_si, sp_sj, sp_len, sp_k,
                 sp_c, tr_b, tr_s, tr_len, tr_k, tr_c,
                 np.ascontiguousarray(road_y).reshape(1, nt),
                 np.ascontiguousarray(road_yd).reshape(1, nt), 0, lateral_total,
                 elements.tilt_bodies, tilt_torque, q_extra, qf, fn, fl, sp_f,
                 elements.tilt_stop)
    return qf, fn, fl


# ------------------------------------------------------------------- solves and stepping

@njit(cache=True, error_model='numpy')
def _workspace(n3, nr, nt):
    return _Work(np.zeros((n3 // 3, 2)), np.zeros(nr), np.zeros((nr, 2, 3)), np.zeros(nr),
                 np.zeros(nr), np.zeros((nr, nr)), np.zeros(nr), np.zeros(nr), np.zeros(n3),
                 np.zeros(nt), np.zeros(nt), np.zeros(n3), np.ones(nr))


@njit(cache=True, error_model='numpy')
def _accel_into(q, qd, g, tables, q_extra, rows, elements, sym, ws, qdd, lam):
    """Solve (3) at one state, inputs from row g of the tables, into qdd and lam.

    Tire forces are left in ws.
    """
    row_type, row_bi, row_bj, row_si, row_sj, row_v, row_driven, minv = rows
    cs, phi, jac, gam, phit, a, y, z, qf, fn, fl, v, dinv = ws
    n3 = q.shape[0]
    _trig(q, cs)
    sp_b, sp_si, sp_sj, sp_len, sp_k, sp_c, sp_f = elements.springs
    tr_b, tr_s, tr_len, tr_k, tr_c = elements.tires
    _forces_into(q, qd, cs, elements.mass, elements.gravity, sp_b, sp_si, sp_sj, sp_len, sp_k,
                 sp_c, tr_b, tr_s, tr_len, tr_k, tr_c, tables.road_y, tables.road_yd, g,
                 tables.lateral[g], elements.tilt_bodies, tables.torque[g], q_extra, qf, fn, fl,
                 sp_f, elements.tilt_stop)
    _constraints_into(q, qd, cs, tables.theta, g, row_type, row_bi, row_bj, row_si, row_sj,
                      row_v, row_driven, True, phi, jac, gam, phit)
    _factor_into(jac, minv, sym, a, dinv)
    # (Phi_q M^-1 Phi_q^T) lam = Phi_q M^-1 Q - gamma
    for c in range(n3):
        v[c] = minv[c] * qf[c]
    _j_times_into(jac, row_bi, row_bj, v, z)
    for k in range(z.shape[0]):
        z[k] -= gam[k]
    _solve_factored(a, dinv, sym, z, y, lam)
    # q'' = M^-1 (Q - Phi_q^T lam)
    _jt_times_into(jac, row_bi, row_bj, lam, v)
    for c in range(n3):
        qdd[c] = minv[c] * (qf[c] - v[c])


@njit(cache=True, error_model='numpy')
def accelerations(q, qd, drive, rows, elements, inputs, pattern=None):
    """Solve (3) for q'' and lambda at one state; ``inputs`` as for :func:`forces`;
    ``pattern``: ``_symbolic(rows)``, made here when not given (a caller that solves at
    every stage makes it once: 17 us a call instead of 20, most of the rest is the
    dispatch of the records).

    Returns q'', lambda and the tire normal and lateral forces.
    """
    road_y, road_yd, lateral_total, tilt_torque, q_extra = inputs
    n3 = q.shape[0]
    nr = rows.kind.shape[0]
    nt = elements.tires.body.shape[0]
    sym = _symbolic(rows) if pattern is None else pattern
    ws = _workspace(n3, nr, nt)
    qdd = np.zeros(n3)
    lam = np.zeros(nr)
    tables = InputTables(np.ascontiguousarray(drive).reshape(1, 3),
                         np.ascontiguousarray(road_y).reshape(1, nt),
                         np.ascontiguousarray(road_yd).reshape(1, nt),
                         np.full(1, lateral_total), np.full(1, tilt_torque))
    _accel_into(q, qd, 0, tables, q_extra, rows, elements, sym, ws, qdd, lam)
    return qdd, lam, ws.fn.copy(), ws.fl.copy()


@njit(cache=True, error_model='numpy')
def _correct(x, b, jac, row_bi, row_bj, minv, sym, a, dinv, y, z, v):
    """x -= M^-1 Phi_q^T A^-1 b with the factor of A (a, dinv); y, z, v are work (b may
    be z)."""
    _solve_factored(a, dinv, sym, b, y, z)
    _jt_times_into(jac, row_bi, row_bj, z, v)
    for c in range(x.shape[0]):
        x[c] -= minv[c] * v[c]


@njit(cache=True, error_model='numpy')
def _project_step(q, qd, drive, gd, rows, sym, ws):
    """Newton onto Phi = 0, then q' onto Phi_q q' + Phi_t = 0 (in place).

    One Newton iteration is enough after a smooth RK4 step (residual ~1e-14 -> round-off);
    where an input jumps inside the step (the path curvature at an arc end) the RK4
    residual reaches ~1e-6 and one iteration leaves ~1e-12, so iterate while max|Phi| >
    PROJECTION_TOL_M (at most 4 times). The velocity projection reuses the last factor
    with the Jacobian at the projected q; the factor is then slightly off, so the
    velocity residual is checked (one product) and the step repeated while it exceeds
    PROJECTION_TOL_M (m/s), at most 3 times. Returns max|Phi| at the projected q.

    The corrections are written out here rather than calling :func:`_correct`: the call
    (twelve arrays) costs a fifth of the step's projection.
    """
    row_type, row_bi, row_bj, row_si, row_sj, row_v, row_driven, minv = rows
    cs, phi, jac, gam, phit, a, y, z, qf, fn, fl, v, dinv = ws
    n3 = q.shape[0]
    nr = row_bi.shape[0]
    _trig(q, cs)
    _constraints_into(q, qd, cs, drive, gd, row_type, row_bi, row_bj, row_si, row_sj, row_v,
                      row_driven, False, phi, jac, gam, phit)
    viol = 0.0
    for _ in range(4):
        _factor_into(jac, minv, sym, a, dinv)
        _solve_factored(a, dinv, sym, phi, y, z)
        _jt_times_into(jac, row_bi, row_bj, z, v)
        for c in range(n3):
            q[c] -= minv[c] * v[c]
        _trig(q, cs)
        _constraints_into(q, qd, cs, drive, gd, row_type, row_bi, row_bj, row_si, row_sj,
                          row_v, row_driven, False, phi, jac, gam, phit)
        viol = 0.0
        for k in range(nr):
            if abs(phi[k]) > viol:
                viol = abs(phi[k])
        if viol <= PROJECTION_TOL_M:
            break
    for it in range(3):
        _j_times_into(jac, row_bi, row_bj, qd, z)
        res = 0.0
        for k in range(nr):
            z[k] += phit[k]
            if abs(z[k]) > res:
                res = abs(z[k])
        if it > 0 and res <= PROJECTION_TOL_M:
            break
        _solve_factored(a, dinv, sym, z, y, z)
        _jt_times_into(jac, row_bi, row_bj, z, v)
        for c in range(n3):
            qd[c] -= minv[c] * v[c]
    return viol


@njit(cache=True, error_model='numpy')
def project(q, qd, drive, rows, iterations, pattern=None):
    """Mass-weighted projection onto Phi(q, t) = 0 and Phi_q q' + Phi_t = 0.

    ``iterations`` full Newton steps on the positions, then the exact velocity
    projection at the final q (for set-up; :func:`integrate` uses :func:`_project_step`).
    ``pattern`` as for :func:`accelerations`. Returns new arrays and max|Phi| at the
    final q.
    """
    row_type, row_bi, row_bj, row_si, row_sj, row_v, row_driven, minv = rows
    n3 = q.shape[0]
    nr = row_bi.shape[0]
    sym = _symbolic(rows) if pattern is None else pattern
    cs, phi, jac, gam, phit, a, y, z, qf, fn, fl, v, dinv = _workspace(n3, nr, 0)
    table = np.ascontiguousarray(drive).reshape(1, 3)
    q = q.copy()
    qd = qd.copy()
    for _ in range(iterations):
        _trig(q, cs)
        _constraints_into(q, qd, cs, table, 0, row_type, row_bi, row_bj, row_si, row_sj,
                          row_v, row_driven, False, phi, jac, gam, phit)
        _factor_into(jac, minv, sym, a, dinv)
        _correct(q, phi, jac, row_bi, row_bj, minv, sym, a, dinv, y, z, v)
    _trig(q, cs)
    _constraints_into(q, qd, cs, table, 0, row_type, row_bi, row_bj, row_si, row_sj, row_v,
                      row_driven, False, phi, jac, gam, phit)
    _factor_into(jac, minv, sym, a, dinv)
    _j_times_into(jac, row_bi, row_bj, qd, z)
    for k in range(nr):
        z[k] += phit[k]
    _correct(qd, z, jac, row_bi, row_bj, minv, sym, a, dinv, y, z, v)
    return q, qd, np.abs(phi).max()


@njit(cache=True, error_model='numpy', nogil=True)
def integrate(q, qd, h, n_steps, sample_every, tables, q_extra, rows, elements):
    """Classical RK4 with projection, n_steps of size h; returns a :class:`Trajectory`.

    ``tables``: the :class:`InputTables` of the steps (2 n_steps + 1 rows); ``q_extra``
    (3n,) constant generalised forces. The trajectory holds the final state and, every
    ``sample_every`` steps (and at the start), the state, accelerations, multipliers and
    tire forces, plus the largest position residual.
    """
    nt = tables.road_y.shape[1]
    n3 = q.shape[0]
    ns = n_steps // sample_every + 1
    nr = rows.kind.shape[0]
    sym = _symbolic(rows)
    ws = _workspace(n3, nr, elements.tires.body.shape[0])
    fn = ws.fn
    fl = ws.fl
    out_q = np.zeros((ns, n3))
    out_qd = np.zeros((ns, n3))
    out_qdd = np.zeros((ns, n3))
    out_lam = np.zeros((ns, nr))
    out_fn = np.zeros((ns, nt))
    out_fl = np.zeros((ns, nt))
    q = q.copy()
    qd = qd.copy()
    q2 = np.empty(n3)
    v2 = np.empty(n3)
    q3 = np.empty(n3)
    v3 = np.empty(n3)
    q4 = np.empty(n3)
    v4 = np.empty(n3)
    a1 = np.empty(n3)
    a2 = np.empty(n3)
    a3 = np.empty(n3)
    a4 = np.empty(n3)
    lam = np.empty(nr)
    hh = 0.5 * h
    h6 = h / 6.0
    worst = 0.0
    for k in range(n_steps + 1):
        g = 2 * k
        # stage 1 is also the sample at the step's start (same state, same inputs)
        _accel_into(q, qd, g, tables, q_extra, rows, elements, sym, ws, a1, lam)
        if k % sample_every == 0:
            s = k // sample_every
            out_q[s] = q
            out_qd[s] = qd
            out_qdd[s] = a1
            out_lam[s] = lam
            out_fn[s] = fn
            out_fl[s] = fl
        if k == n_steps:
            break
        for c in range(n3):
            q2[c] = q[c] + hh * qd[c]
            v2[c] = qd[c] + hh * a1[c]
        _accel_into(q2, v2, g + 1, tables, q_extra, rows, elements, sym, ws, a2, lam)
        for c in range(n3):
            q3[c] = q[c] + hh * v2[c]
            v3[c] = qd[c] + hh * a2[c]
        _accel_into(q3, v3, g + 1, tables, q_extra, rows, elements, sym, ws, a3, lam)
        for c in range(n3):
            q4[c] = q[c] + h * v3[c]
            v4[c] = qd[c] + h * a3[c]
        _accel_into(q4, v4, g + 2, tables, q_extra, rows, elements, sym, ws, a4, lam)
        for c in range(n3):
            q[c] = q[c] + h6 * (qd[c] + 2.0 * v2[c] + 2.0 * v3[c] + v4[c])
            qd[c] = qd[c] + h6 * (a1[c] + 2.0 * a2[c] + 2.0 * a3[c] + a4[c])
        viol = _project_step(q, qd, tables.theta, g + 2, rows, sym, ws)
        if viol > worst:
            worst = viol
    return Trajectory(q, qd, out_q, out_qd, out_qdd, out_lam, out_fn, out_fl, worst)


T = TypeVar('T')


def integrate_many(kernel: Callable[..., T], calls: Sequence[tuple[Any, ...]],
                   threads: int = 0) -> list[T]:
    """``kernel(*args)`` for every ``args`` in ``calls``, in parallel over the cores: the
    variants of one run (the Monte Carlo floor, a candidate's sensitivity columns, a
    sweep's points). ``kernel`` is :func:`integrate` or a generated one (:mod:`.schur_code`):
    it releases the GIL (``nogil``), so threads run the variants side by side without
    copying the input tables into other processes. ``threads``: 0 = one per core."""
    n = threads or fanout.default_workers()
    if n <= 1 or len(calls) <= 1:
        return [kernel(*args) for args in calls]
    with ThreadPoolExecutor(min(n, len(calls))) as pool:
        return list(pool.map(lambda args: kernel(*args), calls))


@njit(cache=True, error_model='numpy')
def joint_reactions(q, lam, rows, joint_rows, body):
    """-Phi_q^T lam of the rows ``joint_rows`` on ``body`` (4)-(5), at every sample.

    ``q`` (N, 3n), ``lam`` (N, >= max(joint_rows) + 1); returns (N, 3) [F_x, F_y, N].
    """
    row_type, row_bi, row_bj, row_si, row_sj, row_v, row_driven, _ = rows
    ns = q.shape[0]
    nr = row_type.shape[0]
    out = np.zeros((ns, 3))
    cs = np.empty((q.shape[1] // 3, 2))
    phi = np.empty(nr)
    jac = np.empty((nr, 2, 3))
    gam = np.empty(nr)
    phit = np.empty(nr)
    zero = np.zeros(q.shape[1])
    drive = np.zeros((1, 3))
    for s in range(ns):
        _trig(q[s], cs)
        _constraints_into(q[s], zero, cs, drive, 0, row_type, row_bi, row_bj, row_si, row_sj,
                          row_v, row_driven, False, phi, jac, gam, phit)
        for t in range(joint_rows.shape[0]):
            r = joint_rows[t]
            for c in range(3):
                if row_bi[r] == body:
                    out[s, c] -= jac[r, 0, c] * lam[s, r]
                if row_bj[r] == body:
                    out[s, c] -= jac[r, 1, c] * lam[s, r]
    return out


@njit(cache=True, error_model='numpy')
def zoh_response(ad, bd, u):
    """States of x[k+1] = Ad x[k] + Bd u[k], x[0] = 0 (scipy.signal.dlsim with C = I)."""
    n = u.shape[0]
    m = ad.shape[0]
    x = np.zeros((n, m))
    for k in range(n - 1):
        for i in range(m):
            s = 0.0
            for j in range(m):
                s += ad[i, j] * x[k, j]
            x[k + 1, i] = s + bd[i] * u[k]
    return x
