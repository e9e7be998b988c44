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
projection of q onto Phi = 0 (Newton, reusing the step's factor) and of q' onto
Phi_q q' + Phi_t = 0. Projection keeps the position residual at round-off (< 1e-12 m)
over any run length, where Baumgarte stabilisation would leave an O(h^2) residual that
depends on tuning constants; it perturbs the energy only at the integrator's own order.

Row types (each a scalar equation between body i and body j, points P = r + A s'):
  POINT_X, POINT_Y  revolute joint, two rows: (P_j - P_i) . e_x, e_y = 0
  LINE              P_j lies on the line through P_i along a body-i axis: n_i . (P_j - P_i) = 0
  ANGLE             psi_j - psi_i - offset - [theta(t) if driven] = 0
  DIST              revolute-revolute link: (|P_j - P_i|^2 - L^2) / 2 = 0
"""
from __future__ import annotations

import numpy as np
from numba import njit

POINT_X, POINT_Y, LINE, ANGLE, DIST = 0, 1, 2, 3, 4


@njit(cache=True, inline='always')
def _rot(psi, v0, v1):
    c = np.cos(psi)
    s = np.sin(psi)
    return c * v0 - s * v1, s * v0 + c * v1


@njit(cache=True)
def constraints(q, qd, drive, row_type, row_bi, row_bj, row_si, row_sj,
                row_v, row_driven, want_gamma):
    """Phi (nr), compact Jacobian (nr, 2, 3) over bodies (i, j), gamma (nr), Phi_t (nr).

    ``drive`` = [theta_d, theta_d', theta_d''] for the driven ANGLE row (J_r,d).
    """
    nr = row_type.shape[0]
    phi = np.zeros(nr)
    jac = np.zeros((nr, 2, 3))
    gam = np.zeros(nr)
    phit = np.zeros(nr)
    for k in range(nr):
        i = row_bi[k]
        j = row_bj[k]
        pi_ = q[3 * i + 2]
        pj = q[3 * j + 2]
        wi = qd[3 * i + 2]
        wj = qd[3 * j + 2]
        six, siy = _rot(pi_, row_si[k, 0], row_si[k, 1])
        sjx, sjy = _rot(pj, row_sj[k, 0], row_sj[k, 1])
        # P_j - P_i and its rate
        dx = q[3 * j] + sjx - q[3 * i] - six
        dy = q[3 * j + 1] + sjy - q[3 * i + 1] - siy
        ddx = qd[3 * j] - wj * sjy - qd[3 * i] + wi * siy
        ddy = qd[3 * j + 1] + wj * sjx - qd[3 * i + 1] - wi * six
        t = row_type[k]
        if t == POINT_X or t == POINT_Y:
            if t == POINT_X:
                phi[k] = dx
                jac[k, 0, 0] = -1.0
                jac[k, 0, 2] = siy            # d/dpsi_i of -(A s')_x = +s_y
                jac[k, 1, 0] = 1.0
                jac[k, 1, 2] = -sjy
                if want_gamma:
                    gam[k] = wj * wj * sjx - wi * wi * six
            else:
                phi[k] = dy
                jac[k, 0, 1] = -1.0
                jac[k, 0, 2] = -six
                jac[k, 1, 1] = 1.0
                jac[k, 1, 2] = sjx
                if want_gamma:
                    gam[k] = wj * wj * sjy - wi * wi * siy
        elif t == LINE:
            nx, ny = _rot(pi_, row_v[k, 0], row_v[k, 1])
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
                gam[k] = -rest
        elif t == ANGLE:
            phi[k] = pj - pi_ - row_v[k, 0]
            jac[k, 0, 2] = -1.0
            jac[k, 1, 2] = 1.0
            if row_driven[k]:
                phi[k] -= drive[0]
                phit[k] = -drive[1]
                if want_gamma:
                    gam[k] = drive[2]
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
                gam[k] = -rest
    return phi, jac, gam, phit


@njit(cache=True)
def _schur(jac, row_bi, row_bj, minv):
    """A = Phi_q M^-1 Phi_q^T from the compact Jacobian, Cholesky-factored (lower)."""
    nr = jac.shape[0]
    a = np.zeros((nr, nr))
    for k in range(nr):
        bk0 = row_bi[k]
        bk1 = row_bj[k]
        for m in range(k + 1):
            bm0 = row_bi[m]
            bm1 = row_bj[m]
            s = 0.0
            for ak in range(2):
                bk = bk0 if ak == 0 else bk1
                for am in range(2):
                    bm = bm0 if am == 0 else bm1
                    if bk == bm:
                        for c in range(3):
                            s += jac[k, ak, c] * jac[m, am, c] * minv[3 * bk + c]
            a[k, m] = s
            a[m, k] = s
    # in-place Cholesky
    for k in range(nr):
        s = a[k, k]
        for p in range(k):
            s -= a[k, p] * a[k, p]
        if s <= 0.0:
            raise ValueError('constraint Jacobian lost rank (singular configuration)')
        d = np.sqrt(s)
        a[k, k] = d
        for m in range(k + 1, nr):
            s = a[m, k]
            for p in range(k):
                s -= a[m, p] * a[k, p]
            a[m, k] = s / d
    return a


@njit(cache=True)
def _chol_solve(lo, b):
    n = b.shape[0]
    y = b.copy()
    for k in range(n):
        s = y[k]
        for p in range(k):
            s -= lo[k, p] * y[p]
        y[k] = s / lo[k, k]
    for k in range(n - 1, -1, -1):
        s = y[k]
        for p in range(k + 1, n):
            s -= lo[p, k] * y[p]
        y[k] = s / lo[k, k]
    return y


@njit(cache=True)
def _jt_times(jac, row_bi, row_bj, lam, n3):
    out = np.zeros(n3)
    for k in range(jac.shape[0]):
        for c in range(3):
            out[3 * row_bi[k] + c] += jac[k, 0, c] * lam[k]
            out[3 * row_bj[k] + c] += jac[k, 1, c] * lam[k]
    return out


@njit(cache=True)
def _j_times(jac, row_bi, row_bj, v):
    nr = jac.shape[0]
    out = np.zeros(nr)
    for k in range(nr):
        s = 0.0
        for c in range(3):
            s += jac[k, 0, c] * v[3 * row_bi[k] + c] + jac[k, 1, c] * v[3 * row_bj[k] + c]
        out[k] = s
    return out


@njit(cache=True)
def forces(q, qd, mass, gravity, sp_b, sp_si, sp_sj, sp_len, sp_k, sp_c,
           tr_b, tr_s, tr_len, tr_k, tr_c, road_y, road_yd, lateral_total,
           tilt_b, tilt_torque, q_extra):
    """Generalised forces Q (gravity, suspensions, tires (D1)-(D7), tilt torque, extra).

    Returns Q, tire normal forces (N) and tire lateral forces (N). The lateral ground
    force ``lateral_total`` (the path's m v^2 kappa) is shared among the tires in
    proportion to their normal forces, the friction assumption of (F12)-(F19).
    """
    n = mass.shape[0]
    qf = q_extra.copy()
    for b in range(n):
        qf[3 * b + 1] -= mass[b] * gravity
    # point-to-point spring-dampers (Table V/VII), tension positive
    for e in range(sp_b.shape[0]):
        i = sp_b[e, 0]
        j = sp_b[e, 1]
        six, siy = _rot(q[3 * i + 2], sp_si[e, 0], sp_si[e, 1])
        sjx, sjy = _rot(q[3 * j + 2], sp_sj[e, 0], sp_sj[e, 1])
        dx = q[3 * j] + sjx - q[3 * i] - six
        dy = q[3 * j + 1] + sjy - q[3 * i + 1] - siy
        ddx = qd[3 * j] - qd[3 * j + 2] * sjy - qd[3 * i] + qd[3 * i + 2] * siy
        ddy = qd[3 * j + 1] + qd[3 * j + 2] * sjx - qd[3 * i + 1] - qd[3 * i + 2] * six
        length = np.sqrt(dx * dx + dy * dy)
        ux = dx / length
        uy = dy / length
        f = sp_k[e] * (length - sp_len[e]) + sp_c[e] * (ux * ddx + uy * ddy)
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
    fn = np.zeros(nt)
    cx = np.zeros(nt)
    cy = np.zeros(nt)
    for w in range(nt):
        b = tr_b[w]
        sx, sy = _rot(q[3 * b + 2], tr_s[w, 0], tr_s[w, 1])
        yp = q[3 * b + 1] + sy
        ypd = qd[3 * b + 1] + qd[3 * b + 2] * sx
        fs = -tr_k[w] * (yp - road_y[w] - tr_len[w])          # (D1)
        fd = -tr_c[w] * (ypd - road_yd[w])                    # (D2)
        if fs > 0.0:                                          # (D3): else no force at all
            fn[w] = fs + (fd if fd > 0.0 else 0.0)            # damper never pulls
        cx[w] = sx                                            # (D5): s_jc = [s_px, y_c - y_j]
        cy[w] = road_y[w] - q[3 * b + 1]
    total = fn.sum()
    fl = np.zeros(nt)
    if total > 0.0:
        for w in range(nt):
            fl[w] = lateral_total * fn[w] / total
    for w in range(nt):
        b = tr_b[w]
        qf[3 * b] += fl[w]
        qf[3 * b + 1] += fn[w]
        qf[3 * b + 2] += cx[w] * fn[w] - cy[w] * fl[w]       # (D6)-(D7)
    # tilt motor torque at J1: on m_b2 (+), reaction on m_b1 (-)
    qf[3 * tilt_b[1] + 2] += tilt_torque
    qf[3 * tilt_b[0] + 2] -= tilt_torque
    return qf, fn, fl


@njit(cache=True)
def accelerations(q, qd, drive, model_rows, model_forces, inputs):
    """Solve (3) for q'' and lambda at one state."""
    (row_type, row_bi, row_bj, row_si, row_sj, row_v, row_driven, minv) = model_rows
    (mass, gravity, sp_b, sp_si, sp_sj, sp_len, sp_k, sp_c,
     tr_b, tr_s, tr_len, tr_k, tr_c, tilt_b) = model_forces
    (road_y, road_yd, lateral_total, tilt_torque, q_extra) = inputs
    qf, fn, fl = forces(q, qd, mass, gravity, sp_b, sp_si, sp_sj, sp_len, sp_k, sp_c,
                        tr_b, tr_s, tr_len, tr_k, tr_c, road_y, road_yd, lateral_total,
                        tilt_b, tilt_torque, q_extra)
    phi, jac, gam, phit = constraints(q, qd, drive, row_type, row_bi, row_bj,
                                      row_si, row_sj, row_v, row_driven, True)
    lo = _schur(jac, row_bi, row_bj, minv)
    rhs = _j_times(jac, row_bi, row_bj, minv * qf) - gam
    lam = _chol_solve(lo, rhs)
    qdd = minv * (qf - _jt_times(jac, row_bi, row_bj, lam, q.shape[0]))
    return qdd, lam, fn, fl


@njit(cache=True)
def project(q, qd, drive, model_rows, iterations):
    """Mass-weighted projection onto Phi(q, t) = 0 and Phi_q q' + Phi_t = 0."""
    (row_type, row_bi, row_bj, row_si, row_sj, row_v, row_driven, minv) = model_rows
    for _ in range(iterations):
        phi, jac, gam, phit = constraints(q, qd, drive, row_type, row_bi, row_bj,
                                          row_si, row_sj, row_v, row_driven, False)
        lo = _schur(jac, row_bi, row_bj, minv)
        q = q - minv * _jt_times(jac, row_bi, row_bj, _chol_solve(lo, phi), q.shape[0])
    phi, jac, gam, phit = constraints(q, qd, drive, row_type, row_bi, row_bj,
                                      row_si, row_sj, row_v, row_driven, False)
    lo = _schur(jac, row_bi, row_bj, minv)
    res = _j_times(jac, row_bi, row_bj, qd) + phit
    qd = qd - minv * _jt_times(jac, row_bi, row_bj, _chol_solve(lo, res), q.shape[0])
    return q, qd, np.abs(phi).max()


@njit(cache=True)
def integrate(q, qd, h, n_steps, sample_every, theta, road_y, road_yd, lateral, torque,
              q_extra, model_rows, model_forces):
    """Classical RK4 with projection, n_steps of size h.

    Time-varying inputs are given on the half-step grid (index 2k is t0 + k h):
    ``theta`` (2n+1, 3) = theta_d, theta_d', theta_d''; ``road_y``/``road_yd`` (2n+1, nt);
    ``lateral`` (2n+1,) total lateral ground force; ``torque`` (2n+1,) tilt torque.
    Returns the final state and, every ``sample_every`` steps (and at the start), the
    state, accelerations, multipliers and tire forces, plus the largest position residual.
    """
    nt = road_y.shape[1]
    n3 = q.shape[0]
    ns = n_steps // sample_every + 1
    nr = model_rows[0].shape[0]
    out_q = np.zeros((ns, n3))
    out_qd = np.zeros((ns, n3))
    out_qdd = np.zeros((ns, n3))
    out_lam = np.zeros((ns, nr))
    out_fn = np.zeros((ns, nt))
    out_fl = np.zeros((ns, nt))
    worst = 0.0
    for k in range(n_steps + 1):
        g = 2 * k
        if k % sample_every == 0:
            s = k // sample_every
            qdd, lam, fn, fl = accelerations(
                q, qd, theta[g], model_rows, model_forces,
                (road_y[g], road_yd[g], lateral[g], torque[g], q_extra))
            out_q[s] = q
            out_qd[s] = qd
            out_qdd[s] = qdd
            out_lam[s] = lam
            out_fn[s] = fn
            out_fl[s] = fl
        if k == n_steps:
            break
        a1, _, _, _ = accelerations(q, qd, theta[g], model_rows,
                                    model_forces, (road_y[g], road_yd[g], lateral[g],
                                                   torque[g], q_extra))
        q2 = q + 0.5 * h * qd
        v2 = qd + 0.5 * h * a1
        a2, _, _, _ = accelerations(q2, v2, theta[g + 1], model_rows, model_forces,
                                    (road_y[g + 1], road_yd[g + 1], lateral[g + 1],
                                     torque[g + 1], q_extra))
        q3 = q + 0.5 * h * v2
        v3 = qd + 0.5 * h * a2
        a3, _, _, _ = accelerations(q3, v3, theta[g + 1], model_rows, model_forces,
                                    (road_y[g + 1], road_yd[g + 1], lateral[g + 1],
                                     torque[g + 1], q_extra))
        q4 = q + h * v3
        v4 = qd + h * a3
        a4, _, _, _ = accelerations(q4, v4, theta[g + 2], model_rows, model_forces,
                                    (road_y[g + 2], road_yd[g + 2], lateral[g + 2],
                                     torque[g + 2], q_extra))
        q = q + h / 6.0 * (qd + 2.0 * v2 + 2.0 * v3 + v4)
        qd = qd + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        q, qd, viol = project(q, qd, theta[g + 2], model_rows, 2)
        if viol > worst:
            worst = viol
    return q, qd, out_q, out_qd, out_qdd, out_lam, out_fn, out_fl, worst
