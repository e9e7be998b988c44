r"""The online estimator's sample step as one compiled kernel (numba, cached on disk).

:meth:`ntv_estimation.pipeline.OnlineEstimator.step` ran the array code of the offline
path on arrays of one row: ~0.7-3 ms a sample, almost all of it numpy and scipy call
overhead on 1-, 3- and 7-element arrays (notes/speed.md). :func:`step` is that same
arithmetic written for one sample, in the same order of operations, in one call:

1. each IMU row into its body's axes and to its reference point (:mod:`.mounting`),
2. its specific force into the road frame, the mass-centre mean, the roll-gyro
   difference (:func:`.pipeline.mass_centre_signals`), the potentiometer's calibration,
3. the paper's low-pass, lfilter's direct form II transposed per section
   (:class:`.lowpass.LowPass`), or the Kalman filter's predict and update as filterpy
   writes them (:class:`.kalman.SignalKalman`),
4. (6)-(13) from the table (numpy's ``interp`` formula, :mod:`.kinematics`) and
   (F1)-(F19) with the lifting of negative tires (:func:`.ground_forces.solve`).

Equal to the array path within 1e-12 relative, not to the bit: numpy's tan and arctan2
are its own SIMD routines (SVML on AVX-512), the kernel's libm's (1 ulp apart); the
3 x 3 and 9 x 9 matrix products sum in another order than BLAS (which also fuses
multiply-adds), S^-1 is Gauss-Jordan's and the 7 x 7 solve LAPACK's through scipy.
``tests/test_estimator_kernel.py`` holds the two paths together sample by sample over
whole bags (notes/speed.md: the differences measured).

Everything the step needs is in three arrays built once (:func:`layout`): ``par``
(constants), ``tab`` (the six-link table, grid first) and ``st`` (the filters' state),
so a call unboxes few arguments. ``error_model='numpy'``: a division by zero gives inf or
NaN as in numpy, no exception. :func:`warm` compiles the kernel into numba's on-disk
cache (``tools/build_ws.sh`` runs ``python -m ntv_estimation.online_kernel``).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

import numba
import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from ntv_estimation.ground_forces import VehicleParams
    from ntv_estimation.kalman import KalmanConfig
    from ntv_estimation.kinematics import SixLinkTable
    from ntv_estimation.mounting import ImuFrame
    from ntv_sim.vehicle import Vehicle

Array = npt.NDArray[np.float64]

K_REF = 1.0e4            # as ground_forces._K_REF
COND_MAX = 1.0e10        # as ground_forces._COND_MAX
MAX_DEFLECTION = 0.3     # as ground_forces._MAX_DEFLECTION

# flags (int64)
F_METHOD, F_GEOMETRY, F_MASS_CENTRE, F_SECTIONS = 0, 1, 2, 3
F_ROTATE, F_LEVER = 4, 6            # two each: chassis, body
# par (float64): scalars, then the blocks below
P_WC, P_POT_OFFSET, P_POT_GAIN, P_DT0, P_AY_MIN, P_MASS = 0, 1, 2, 3, 4, 5
P_KF, P_KR, P_KSL, P_KSR, P_KTF, P_KTR, P_KTSL, P_KTSR = 6, 7, 8, 9, 10, 11, 12, 13
P_LA, P_LOB, P_LC, P_W, P_HO, P_PSIF, P_PSIR, P_ARM = 14, 15, 16, 17, 18, 19, 20, 21
P_TOTAL, P_CHASSIS, P_LB, P_LCH = 22, 23, 24, 25
P_QA, P_QT, P_QB = 26, 27, 28                  # Kalman: accel q, tilt q, bias walk^2
P_MOUNT = 29                                    # 2 x (3 x 3) sensor -> body
P_QINV = P_MOUNT + 18                           # 2 x 4 inverse mounting quaternion
P_LEVER = P_QINV + 8                            # 2 x 3
P_H = P_LEVER + 6                               # 5 x 9
P_R = P_H + 45                                  # 5 x 5
P_P0 = P_R + 25                                 # 9 Kalman start variances
P_SOS = P_P0 + 9                                # sections x 6, then sections x 2 zi
# st (float64)
S_T_LAST, S_HAVE_T = 0, 1
S_GYRO = 2                      # 2 x [have, t, wx, wy, wz]
S_LP_STARTED, S_KF_STARTED, S_DT_LAST = 12, 13, 14
S_X = 15                        # 9
S_P = S_X + 9                   # 9 x 9
S_F = S_P + 81
S_Q = S_F + 81
S_LPZ = S_Q + 81                # sections x 2 x 4
# out (float64)
O_FORCE, O_SPRING, O_ACC, O_CONTACT = 0, 12, 16, 19     # REP 103 (4 x 3), 4, 3, 4
O_HEAVE, O_PITCH, O_ROLL, O_STATUS, O_THETA_D, O_THETA_M, O_L_MO, O_VALID = (
    23, 24, 25, 26, 27, 28, 29, 30)
N_OUT = 31
TABLE_COLUMNS = ('theta_b', 'phi', 'theta_sl', 'theta_sr', 'l_cj_x', 'l_cj_y', 'h_j1',
                 'x_j1', 'x_front', 'x_left', 'x_right')


class Config(Protocol):
    """What the kernel reads of pipeline.EstimatorConfig (pipeline imports this module)."""

    @property
    def method(self) -> str: ...
    @property
    def geometry(self) -> str: ...
    @property
    def mass_centre(self) -> str: ...
    @property
    def cutoff_hz(self) -> float: ...
    @property
    def filter_order(self) -> int: ...
    @property
    def rate_hz(self) -> float: ...
    @property
    def a_y_min_mps2(self) -> float: ...
    @property
    def kalman(self) -> KalmanConfig: ...


def layout(config: Config, vehicle: Vehicle, table: SixLinkTable,
           params: VehicleParams, frames: dict[str, ImuFrame]
           ) -> tuple[npt.NDArray[np.int64], Array, Array, Array]:
    """``flags``, ``par``, ``tab`` and a fresh ``st`` of an estimator (pipeline.Estimator's
    parts); the filters are designed here as LowPass and SignalKalman design them."""
    from scipy import signal

    from ntv_estimation.kalman import SignalKalman
    from ntv_estimation.lowpass import design

    sos = design(config.cutoff_hz, config.rate_hz, config.filter_order)
    zi = signal.sosfilt_zi(sos)
    sections = sos.shape[0]
    kf = SignalKalman(config.kalman, config.rate_hz)
    kc = config.kalman
    flags = np.zeros(8, np.int64)
    flags[F_METHOD] = 0 if config.method == 'paper' else 1
    flags[F_GEOMETRY] = 0 if config.geometry == 'paper' else 1
    flags[F_MASS_CENTRE] = 0 if config.mass_centre == 'paper' else 1
    flags[F_SECTIONS] = sections
    par = np.zeros(P_SOS + 8 * sections)
    p = params
    par[P_WC] = table.chassis_mass_kg / table.total_mass_kg
    par[P_POT_OFFSET] = vehicle.potentiometer.offset_rad
    par[P_POT_GAIN] = vehicle.potentiometer.gain
    par[P_DT0] = 1.0 / config.rate_hz
    par[P_AY_MIN] = config.a_y_min_mps2
    par[P_MASS] = p.mass_kg
    par[P_KF:P_ARM + 1] = (p.k_f, p.k_r, p.k_sl, p.k_sr, p.k_tf, p.k_tr, p.k_tsl, p.k_tsr,
                           p.l_a, p.l_ob, p.l_c, p.w, p.h_o, p.psi_f, p.psi_r, p.side_arm)
    par[P_TOTAL:P_LCH + 1] = (table.total_mass_kg, table.chassis_mass_kg, table.l_b_m,
                              table.l_ch_m)
    par[P_QA], par[P_QT] = kc.accel_q, kc.tilt_accel_radps2 ** 2
    par[P_QB] = kc.gyro_bias_walk_radps ** 2
    for k, name in enumerate(('chassis', 'body')):
        f = frames[name]
        flags[F_ROTATE + k] = f.mount.magnitude() != 0.0
        flags[F_LEVER + k] = bool(np.any(f.lever_m))
        par[P_MOUNT + 9 * k:P_MOUNT + 9 * k + 9] = f.mount.as_matrix().ravel()
        par[P_QINV + 4 * k:P_QINV + 4 * k + 4] = f.mount.inv().as_quat()
        par[P_LEVER + 3 * k:P_LEVER + 3 * k + 3] = f.lever_m
    par[P_H:P_H + 45] = kf.kf.H.ravel()
    par[P_R:P_R + 25] = kf.kf.R.ravel()
    par[P_P0:P_P0 + 9] = (0.1, 1.0, 0.1, 1.0, 0.1, 1.0, 1e-4, 0.01, 0.02 ** 2)  # kalman._start
    par[P_SOS:P_SOS + 6 * sections] = sos.ravel()
    par[P_SOS + 6 * sections:] = zi.ravel()
    tab = np.vstack([table.grid] + [table.columns[c] for c in TABLE_COLUMNS])
    return flags, par, np.ascontiguousarray(tab, dtype=np.float64), new_state(sections)


def new_state(sections: int) -> Array:
    """The filters' state before the first sample."""
    st = np.zeros(S_LPZ + 8 * sections)
    st[S_DT_LAST] = -1.0
    return st


# ----------------------------------------------------------------------------- parts

@numba.njit(cache=True, error_model='numpy')
def _interp(x: float, xp: Array, fp: Array) -> float:
    """numpy.interp at one x within [xp[0], xp[-1]] (or NaN): numpy's own formula."""
    n = xp.size
    if math.isnan(x):
        return x
    if x > xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    lo, hi = 0, n                      # numpy's bisection: the last j with xp[j] <= x
    while lo < hi:
        mid = lo + ((hi - lo) >> 1)
        if x >= xp[mid]:
            lo = mid + 1
        else:
            hi = mid
    j = lo - 1
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j]
    if math.isnan(r):
        r = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(r) and fp[j] == fp[j + 1]:
            r = fp[j]
    return r


@numba.njit(cache=True, error_model='numpy')
def _reference_row(k: int, t: float, row: Array, flags: npt.NDArray[np.int64], par: Array,
                   st: Array, out: Array) -> None:
    """mounting.ImuFrame.body_rows, the backward-difference alpha, at_reference."""
    for i in range(10):
        out[i] = row[i]
    if flags[F_ROTATE + k]:
        m = par[P_MOUNT + 9 * k:P_MOUNT + 9 * k + 9]
        for off in (4, 7):                                  # v @ m.T
            v0, v1, v2 = out[off], out[off + 1], out[off + 2]
            for i in range(3):
                out[off + i] = v0 * m[3 * i] + v1 * m[3 * i + 1] + v2 * m[3 * i + 2]
        ax, ay, az, aw = out[0], out[1], out[2], out[3]    # quaternion_product(q, qinv)
        b = par[P_QINV + 4 * k:P_QINV + 4 * k + 4]
        bx, by, bz, bw = b[0], b[1], b[2], b[3]
        out[0] = aw * bx + ax * bw + ay * bz - az * by
        out[1] = aw * by - ax * bz + ay * bw + az * bx
        out[2] = aw * bz + ax * by - ay * bx + az * bw
        out[3] = aw * bw - ax * bx - ay * by - az * bz
    g = S_GYRO + 5 * k
    w0, w1, w2 = out[4], out[5], out[6]
    if st[g] == 0.0 or not t > st[g + 1]:
        al0 = al1 = al2 = 0.0
    else:
        h = t - st[g + 1]
        al0, al1, al2 = (w0 - st[g + 2]) / h, (w1 - st[g + 3]) / h, (w2 - st[g + 4]) / h
    if math.isfinite(w0) and math.isfinite(w1) and math.isfinite(w2):
        st[g], st[g + 1], st[g + 2], st[g + 3], st[g + 4] = 1.0, t, w0, w1, w2
    if flags[F_LEVER + k]:
        d = par[P_LEVER + 3 * k:P_LEVER + 3 * k + 3]
        c0 = al1 * d[2] - al2 * d[1]                        # alpha x d
        c1 = al2 * d[0] - al0 * d[2]
        c2 = al0 * d[1] - al1 * d[0]
        e0 = w1 * d[2] - w2 * d[1]                          # w x d
        e1 = w2 * d[0] - w0 * d[2]
        e2 = w0 * d[1] - w1 * d[0]
        out[7] -= c0 + (w1 * e2 - w2 * e1)                  # - (alpha x d + w x (w x d))
        out[8] -= c1 + (w2 * e0 - w0 * e2)
        out[9] -= c2 + (w0 * e1 - w1 * e0)


@numba.njit(cache=True, error_model='numpy')
def _road_force(row: Array, f: Array) -> None:
    """pipeline.road_rotation of the row's quaternion applied to its specific force:
    scipy's from_quat (normalised) and as_matrix, the yaw taken out by from_euler('z')."""
    x, y, z, w = row[0], row[1], row[2], row[3]
    finite = math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(w)
    if not finite or (x == 0.0 and y == 0.0 and z == 0.0 and w == 0.0):
        x, y, z, w = 0.0, 0.0, 0.0, 1.0
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    r = np.empty((3, 3))
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    r[0, 0] = x2 - y2 - z2 + w2
    r[0, 1] = 2 * (xy - zw)
    r[0, 2] = 2 * (xz + yw)
    r[1, 0] = 2 * (xy + zw)
    r[1, 1] = -x2 + y2 - z2 + w2
    r[1, 2] = 2 * (yz - xw)
    r[2, 0] = 2 * (xz - yw)
    r[2, 1] = 2 * (yz + xw)
    r[2, 2] = -x2 - y2 + z2 + w2
    if not finite:
        r[:, :] = np.nan
    half = -math.atan2(r[1, 0], r[0, 0]) / 2                # from_euler('z', -yaw)
    qz, qw = math.sin(half), math.cos(half)
    z2, w2, zw = qz * qz, qw * qw, qz * qw
    a00, a01, a10, a11, a22 = -z2 + w2, 2 * (-zw), 2 * zw, -z2 + w2, z2 + w2
    for i in range(3):
        if i < 2:
            m0, m1 = (a00, a01) if i == 0 else (a10, a11)
            ri0 = m0 * r[0, 0] + m1 * r[1, 0]
            ri1 = m0 * r[0, 1] + m1 * r[1, 1]
            ri2 = m0 * r[0, 2] + m1 * r[1, 2]
        else:
            ri0, ri1, ri2 = a22 * r[2, 0], a22 * r[2, 1], a22 * r[2, 2]
        f[i] = ri0 * row[7] + ri1 * row[8] + ri2 * row[9]


@numba.njit(cache=True, error_model='numpy')
def _mm(a: Array, b: Array, out: Array) -> None:
    """out = a b (dense, summed in index order)."""
    n, m, p = a.shape[0], a.shape[1], b.shape[1]
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(m):
                s += a[i, k] * b[k, j]
            out[i, j] = s


@numba.njit(cache=True, error_model='numpy')
def _mm_t(a: Array, b: Array, out: Array) -> None:
    """out = a b^T."""
    n, m, p = a.shape[0], a.shape[1], b.shape[0]
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(m):
                s += a[i, k] * b[j, k]
            out[i, j] = s


@numba.njit(cache=True, error_model='numpy')
def _kalman(z: Array, dt: float, par: Array, st: Array, y: Array) -> None:
    """SignalKalman.step: filterpy's predict (x = Fx, P = FPF' + Q) and update
    (K = PH'(HPH' + R)^-1, Joseph form), the gyro row left out when its rate is NaN."""
    x = st[S_X:S_X + 9]
    p = st[S_P:S_P + 81].reshape(9, 9)
    if st[S_KF_STARTED] == 0.0:
        x[:] = 0.0
        x[0], x[2], x[4], x[6] = z[0], z[1], z[2], z[3]
        x[7] = z[4] if math.isfinite(z[4]) else 0.0
        p[:, :] = 0.0
        for i in range(9):
            p[i, i] = par[P_P0 + i]
        st[S_KF_STARTED] = 1.0
        y[0], y[1], y[2], y[3] = x[0], x[2], x[4], x[6]
        return
    f = st[S_F:S_F + 81].reshape(9, 9)
    q = st[S_Q:S_Q + 81].reshape(9, 9)
    if dt != st[S_DT_LAST]:                                  # kalman._blocks
        f[:, :] = 0.0
        q[:, :] = 0.0
        for i in range(9):
            f[i, i] = 1.0
        c00, c01, c11 = math.pow(dt, 3.0) / 3, math.pow(dt, 2.0) / 2, dt
        for c in range(3):
            i = 2 * c
            f[i, i + 1] = dt
            qa = par[P_QA]
            q[i, i], q[i, i + 1], q[i + 1, i], q[i + 1, i + 1] = (
                qa * c00, qa * c01, qa * c01, qa * c11)
        f[6, 7] = dt
        qt = par[P_QT]
        q[6, 6], q[6, 7], q[7, 6], q[7, 7] = qt * c00, qt * c01, qt * c01, qt * c11
        q[8, 8] = par[P_QB] * dt
        st[S_DT_LAST] = dt
    xn = np.empty(9)                                          # x = F x
    for i in range(9):
        s = 0.0
        for k in range(9):
            s += f[i, k] * x[k]
        xn[i] = s
    fp = np.empty((9, 9))
    _mm(f, p, fp)
    _mm_t(fp, f, p)                                           # P = F P F' + Q
    for i in range(9):
        for j in range(9):
            p[i, j] = 1.0 * p[i, j] + q[i, j]
    nz = 5 if math.isfinite(z[4]) else 4
    h = par[P_H:P_H + 45].reshape(5, 9)[:nz]
    r = par[P_R:P_R + 25].reshape(5, 5)[:nz, :nz]
    innov = np.empty(nz)                                      # y = z - H x
    for i in range(nz):
        s = 0.0
        for k in range(9):
            s += h[i, k] * xn[k]
        innov[i] = z[i] - s
    pht = np.empty((9, nz))
    _mm_t(p, h, pht)
    s_m = np.empty((nz, nz))
    _mm(h, pht, s_m)
    for i in range(nz):
        for j in range(nz):
            s_m[i, j] += r[i, j]
    si = np.empty((nz, nz))
    if not _inverse(s_m, si):                                 # np.linalg.inv would raise
        si[:, :] = np.nan
    kg = np.empty((9, nz))
    _mm(pht, si, kg)
    for i in range(9):                                        # x = x + K y
        s = 0.0
        for k in range(nz):
            s += kg[i, k] * innov[k]
        x[i] = xn[i] + s
    ikh = np.empty((9, 9))
    _mm(kg, h, ikh)
    for i in range(9):
        for j in range(9):
            ikh[i, j] = (1.0 if i == j else 0.0) - ikh[i, j]
    a = np.empty((9, 9))
    _mm(ikh, p, a)
    _mm_t(a, ikh, p)
    kr = np.empty((9, nz))
    _mm(kg, r, kr)
    krk = np.empty((9, 9))
    _mm_t(kr, kg, krk)
    for i in range(9):
        for j in range(9):
            p[i, j] += krk[i, j]
    y[0], y[1], y[2], y[3] = x[0], x[2], x[4], x[6]


@numba.njit(cache=True, error_model='numpy')
def _lowpass(v: Array, flags: npt.NDArray[np.int64], par: Array, st: Array, y: Array) -> None:
    """LowPass.step: each section as lfilter's direct form II transposed, from the
    steady state of the first sample."""
    ns = flags[F_SECTIONS]
    sos = par[P_SOS:P_SOS + 6 * ns].reshape(ns, 6)
    zi = par[P_SOS + 6 * ns:P_SOS + 8 * ns].reshape(ns, 2)
    z = st[S_LPZ:S_LPZ + 8 * ns].reshape(ns, 2, 4)
    if st[S_LP_STARTED] == 0.0:
        for s in range(ns):
            for k in range(2):
                for c in range(4):
                    z[s, k, c] = zi[s, k] * v[c]
        st[S_LP_STARTED] = 1.0
    for c in range(4):
        y[c] = v[c]
    for s in range(ns):
        b0, b1, b2 = sos[s, 0] / sos[s, 3], sos[s, 1] / sos[s, 3], sos[s, 2] / sos[s, 3]
        a1, a2 = sos[s, 4] / sos[s, 3], sos[s, 5] / sos[s, 3]
        for c in range(4):
            xn = y[c]
            yn = z[s, 0, c] + b0 * xn
            z[s, 0, c] = z[s, 1, c] + xn * b1 - yn * a1
            z[s, 1, c] = xn * b2 - yn * a2
            y[c] = yn


@numba.njit(cache=True, error_model='numpy')
def _inverse(a: Array, inv: Array) -> bool:
    """inv = a^-1 by Gauss-Jordan with partial pivoting; False when a pivot is zero."""
    n = a.shape[0]
    w = a.copy()
    inv[:, :] = 0.0
    for i in range(n):
        inv[i, i] = 1.0
    for k in range(n):
        piv, big = k, abs(w[k, k])
        for i in range(k + 1, n):
            if abs(w[i, k]) > big:
                piv, big = i, abs(w[i, k])
        if big == 0.0:
            return False
        if piv != k:
            for j in range(n):
                w[k, j], w[piv, j] = w[piv, j], w[k, j]
                inv[k, j], inv[piv, j] = inv[piv, j], inv[k, j]
        d = w[k, k]
        for j in range(n):
            w[k, j] /= d
            inv[k, j] /= d
        for i in range(n):
            if i != k and w[i, k] != 0.0:
                f = w[i, k]
                for j in range(n):
                    w[i, j] -= f * w[k, j]
                    inv[i, j] -= f * inv[k, j]
    return True


@numba.njit(cache=True, error_model='numpy')
def _frobenius_cond(a: Array) -> float:
    """||a||_F ||a^-1||_F, inf when a is singular: cond_2 <= this <= n cond_2."""
    n = a.shape[0]
    inv = np.empty((n, n))
    if not _inverse(a, inv):
        return np.inf
    na = ni = 0.0
    for i in range(n):
        for j in range(n):
            na += a[i, j] * a[i, j]
            ni += inv[i, j] * inv[i, j]
    return math.sqrt(na) * math.sqrt(ni)


@numba.njit(cache=True, error_model='numpy')
def _cond_solve(a: Array, b: Array, u: Array) -> bool:
    """ground_forces.solve's test and solve of one (row-scaled) system: False when
    cond(a) (2-norm, numpy's) is not below COND_MAX, else u = a^-1 b.

    The SVD that numpy's cond takes costs ~12 us here; the Frobenius condition number
    brackets it (cond_2 <= cond_F <= 7 cond_2), so the SVD runs only when the bracket
    straddles COND_MAX (margins of 1e-3 for the inverse's rounding): near a rollover."""
    for i in range(7):
        for j in range(7):
            if not math.isfinite(a[i, j]):
                return False
    cf = _frobenius_cond(a)
    if not cf < COND_MAX * (1 - 1e-3):
        if math.isfinite(cf) and cf < 7 * COND_MAX * (1 + 1e-3):
            cond = np.linalg.cond(a)
            if not (math.isfinite(cond) and cond < COND_MAX):
                return False
        else:
            return False
    u[:] = np.linalg.solve(a, b)
    return True


@numba.njit(cache=True, error_model='numpy')
def _forces(acc: Array, kin: Array, flags: npt.NDArray[np.int64], par: Array,
            out: Array) -> None:
    """ground_forces.solve for one sample; ``kin`` = theta_b, phi, theta_sl, theta_sr,
    l_cj_x, l_cj_y, theta_m, l_mo, h_j1, x_j1, x_front, x_left, x_right."""
    m = par[P_MASS]
    ax, ay, az = acc[0], acc[1], acc[2]
    tb, phi, tsl, tsr, lx, ly, tm, lmo = (kin[0], kin[1], kin[2], kin[3], kin[4], kin[5],
                                          kin[6], kin[7])
    finite = (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)
              and math.isfinite(tb))
    no_load = finite and ay < par[P_AY_MIN]
    ok = finite and not no_load
    ay_s, ax_s, az_s = (ay, ax, az) if ok else (1.0, 0.0, 0.0)
    rx, rz = ax_s / ay_s, az_s / ay_s                          # (F12)-(F19) ratios
    cb, sb = math.cos(tb), math.sin(tb)
    kv = np.empty(4)                                           # (F1)-(F4)
    kv[0] = par[P_KF] * par[P_KTF] / (par[P_KTF] + par[P_KF] * cb)
    kv[1] = par[P_KR] * par[P_KTR] / (par[P_KTR] + par[P_KR] * cb)
    kv[2] = par[P_KSL] * par[P_KTSL] / (par[P_KTSL] + par[P_KSL] * math.cos(tsl))
    kv[3] = par[P_KSR] * par[P_KTSR] / (par[P_KTSR] + par[P_KSR] * math.cos(tsr))
    xi = np.empty(4)
    if flags[F_GEOMETRY] == 0:                                # _lever_terms, 'paper'
        half = 0.5 * par[P_W]
        leg = tb
        x_m = -(par[P_HO] * math.sin(leg) + lmo * math.sin(tm))
        y_m = par[P_HO] * math.cos(leg) + lmo * math.cos(tm)
        xi[0], xi[1], xi[2], xi[3] = 0.0, 0.0, half, -half
    else:
        x_m = kin[9] + lx
        y_m = kin[8] + ly
        xi[0], xi[1], xi[2], xi[3] = kin[10], kin[10], kin[11], kin[12]
        leg = phi
    psf, psr = par[P_PSIF], par[P_PSIR]
    c = np.empty(4)                                            # (F5)-(F8) left sides
    c[0] = rz * math.sin(psf) - rx * math.cos(psf) * sb + math.cos(psf) * cb
    c[1] = rz * math.sin(psr) - rx * math.cos(psr) * sb + math.cos(psr) * cb
    c[2] = -rx * math.sin(tsl) + math.cos(tsl)
    c[3] = -rx * math.sin(tsr) + math.cos(tsr)
    d0, d1, d2, d3 = math.cos(psf) * cb, math.cos(psr) * cb, math.cos(tsl), math.cos(tsr)
    arm = par[P_ARM]
    lam = np.empty(4)
    lam[0], lam[1], lam[2], lam[3] = par[P_LA], -(par[P_LOB] + par[P_LC]), -arm, -arm
    a = np.zeros((7, 7))
    b = np.zeros(7)
    for i in range(4):
        di = d0 if i == 0 else d1 if i == 1 else d2 if i == 2 else d3
        a[i, i] = c[i] * di
        a[i, 4] = -kv[i] / K_REF
        a[i, 5] = -kv[i] * lam[i] / K_REF
        a[i, 6] = -kv[i] * -xi[i] / K_REF
        a[4, i] = 1.0                                          # (F9)
        a[5, i] = xi[i]                                        # (F10)
        a[6, i] = -lam[i]                                      # (F11)
    b[4] = m * ay_s
    a[5, 4] = -(m * ay_s * math.tan(leg) + m * ax_s) / K_REF
    a[5, 6] = m * (ay_s * ly + ax_s * lx) / K_REF
    b[5] = m * ay_s * x_m - m * ax_s * y_m
    a[6, 4] = m * az_s / K_REF
    a[6, 5] = m * ay_s * lmo / K_REF
    a[6, 6] = -m * az_s * lx / K_REF
    b[6] = m * az_s * y_m
    active = np.ones(4, np.bool_)
    u = np.full(7, np.nan)
    singular = not finite
    todo = ok
    a_s = np.empty((7, 7))
    b_s = np.empty(7)
    for _ in range(4):                                         # lift the most negative tire
        if not todo:
            break
        a_s[:, :] = a
        b_s[:] = b
        for i in range(4):
            if not active[i]:
                a_s[i, :] = 0.0
                a_s[i, i] = 1.0
                b_s[i] = 0.0
        for i in range(7):
            sc = 0.0
            for j in range(7):
                sc = max(sc, abs(a_s[i, j]))
            for j in range(7):
                a_s[i, j] = a_s[i, j] / sc
            b_s[i] = b_s[i] / sc
        todo = False
        if not _cond_solve(a_s, b_s, u):
            singular = True
            continue
        worst, fmin = -1, np.inf
        for i in range(4):
            if u[i] < 0 and active[i] and u[i] < fmin:
                worst, fmin = i, u[i]
        if worst >= 0:
            active[worst] = False
            todo = active[0] or active[1] or active[2] or active[3]
            if not todo:
                singular = True
    bad = singular
    for k in range(3):
        dk = u[4 + k] / K_REF
        if abs(dk) > MAX_DEFLECTION:
            bad = True
    for k in range(7):
        if not math.isfinite(u[k]):
            bad = True
    bad = bad and not no_load
    lifted = not (active[0] and active[1] and active[2] and active[3])
    status = 1 if lifted else 0                                # STATUS_TIRE_LIFTED, _OK
    for i in range(4):
        fy = u[i]
        if active[i]:
            fy = fy if (fy >= 0.0 or math.isnan(fy)) else 0.0  # np.clip(fy, 0, None)
        else:
            fy = 0.0
        fx, fz, sp = fy * rx, fy * rz, c[i] * fy
        if no_load:
            fx = fy = fz = sp = 0.0
        if bad:
            fx = fy = fz = sp = np.nan
        out[O_FORCE + 3 * i] = fz                               # paper (x, y, z) -> REP
        out[O_FORCE + 3 * i + 1] = fx
        out[O_FORCE + 3 * i + 2] = fy
        out[O_SPRING + i] = sp
        out[O_CONTACT + i] = 1.0 if (active[i] and not no_load and not bad) else 0.0
    defl = np.empty(3)
    for k in range(3):
        defl[k] = u[4 + k] / K_REF
        if no_load:
            defl[k] = 0.0
        if bad:
            defl[k] = np.nan
    if no_load:
        status = 2                                             # STATUS_NO_LOAD
    if bad:
        status = 3                                             # STATUS_SINGULAR
    out[O_HEAVE], out[O_PITCH], out[O_ROLL] = -defl[0], defl[1], defl[2]
    out[O_STATUS] = status


# ----------------------------------------------------------------------------- step

@numba.njit(cache=True, error_model='numpy')
def step(t: float, chassis: Array, body: Array, reading: float,
         flags: npt.NDArray[np.int64], par: Array, tab: Array, st: Array,
         out: Array) -> None:
    """One sample (OnlineEstimator.step before its hold of the last valid estimate):
    the estimate into ``out`` (``O_*``), the filters' state in ``st`` carried."""
    ch = np.empty(10)
    bd = np.empty(10)
    _reference_row(0, t, chassis, flags, par, st, ch)
    _reference_row(1, t, body, flags, par, st, bd)
    fc = np.empty(3)
    fb = np.empty(3)
    _road_force(ch, fc)
    _road_force(bd, fb)
    wc = par[P_WC]
    z = np.empty(5)                                            # paper (a_x, a_y, a_z)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        z[i] = wc * fc[j] + (1 - wc) * fb[j]
    z[3] = (reading - par[P_POT_OFFSET]) / par[P_POT_GAIN]
    z[4] = bd[4] - ch[4]                                       # roll-gyro difference
    if st[S_HAVE_T] == 0.0:
        dt = par[P_DT0]
    else:
        dt = max(t - st[S_T_LAST], 1e-6)
    st[S_T_LAST], st[S_HAVE_T] = t, 1.0
    y = np.empty(4)
    if flags[F_METHOD] == 0:
        _lowpass(z, flags, par, st, y)
    else:
        _kalman(z, dt, par, st, y)
    grid = tab[0]                                              # kinematics.evaluate
    th = y[3]
    if not math.isnan(th):
        th = min(max(th, grid[0]), grid[grid.size - 1])
    kin = np.empty(13)
    for i in range(4):
        kin[i] = _interp(th, grid, tab[1 + i])
    if flags[F_MASS_CENTRE] == 0:                              # (10), (11)
        mt, mc = par[P_TOTAL], par[P_CHASSIS]
        mb = mt - mc
        lx = (-mb * par[P_LB] * math.sin(kin[0]) - mc * par[P_LCH] * math.sin(kin[1])) / mt
        ly = (mb * par[P_LB] * math.cos(kin[0]) + mc * par[P_LCH] * math.cos(kin[1])) / mt
    else:
        lx, ly = _interp(th, grid, tab[5]), _interp(th, grid, tab[6])
    kin[4], kin[5] = lx, ly
    kin[6] = -math.atan2(lx, ly)                               # (12)
    kin[7] = math.hypot(lx, ly)                                # (13)
    for i in range(5):
        kin[8 + i] = _interp(th, grid, tab[7 + i])
    _forces(y, kin, flags, par, out)
    out[O_ACC], out[O_ACC + 1], out[O_ACC + 2] = y[2], y[0], y[1]
    out[O_THETA_D], out[O_THETA_M], out[O_L_MO] = y[3], kin[6], kin[7]
    valid = True
    for i in range(16):
        if not math.isfinite(out[i]):
            valid = False
    out[O_VALID] = 1.0 if valid else 0.0


def warm() -> float:
    """Compile :func:`step` (one signature serves every configuration) into numba's cache;
    returns the seconds it took."""
    import time
    t0 = time.perf_counter()
    flags = np.zeros(8, np.int64)
    flags[F_SECTIONS] = 1
    row = np.zeros(10)
    row[3] = 1.0
    tab = np.tile(np.linspace(-0.5, 0.5, 5), (1 + len(TABLE_COLUMNS), 1))
    step(0.0, row, row, 0.0, flags, np.ones(P_SOS + 8), tab, new_state(1), np.empty(N_OUT))
    return time.perf_counter() - t0


if __name__ == '__main__':  # pragma: no cover
    print(f'estimator kernel compiled and cached in {warm():.1f} s')
