"""Three-wheeled tilting NTV as a switching model (seed 001, Furuichi et al. 2012).

One front wheel, two rear wheels, all wheels tilt with the body. The model switches
between the states of Fig. 9::

    T1  left rear wheel lifted   (vehicle pivots about the edge front - rear-right,
                                  it tips to its RIGHT, roll > 0)
    T2  all wheels on the ground (beta = 0)
    T3  right rear wheel lifted  (pivots about the edge front - rear-left, tips LEFT)
    T4  fallen                   (|beta| reached ``fall_angle_rad``; the run freezes)

Rear view in T3 (right rear wheel lifted, beta about the axis F-RL)::

             body (tilt theta about the ground x axis)
               \\   G
                \\ /
          RL ____\\/____ RR (lifted by beta)
            ^ pivot edge F-RL

Coordinates and frames
----------------------
World frame REP 103 (x forward at t = 0, y left, z up). Frame {1} of the paper is the
yaw frame at the ground point below the COG of the upright vehicle; the paper's lateral
coordinate ``y`` and yaw ``psi`` are carried here by the world position (X, Y) of that
point and the heading psi. ``beta`` is the paper's rotation of the support plane pi_1
about the line through the two grounded contacts (Fig. 6, 8); ``theta`` the body tilt
about {2}'s x axis (i_2), + leaning right as in CONTRACT.md. ``gamma`` (the angle of the
pivot edge to the longitudinal axis) is ``atan((b/2)/(l_f+l_r))``.

How equations (3)-(5) are implemented (reading of the seed)
------------------------------------------------------------
Eqs. (3)-(5) are the three Newton-Euler equations (1)-(2) of the whole vehicle, projected
on the lateral direction, the pivot edge (roll beta) and the vertical (yaw psi), with
theta'' entering as a known input (the tilt is position controlled). Only (3) survived
the OCR; (4), (5) are given through their appendix terms. We do not transcribe the
closed-form appendix terms; we generate the same three equations numerically from the
same principle, which makes every term (n_beta, n_psi, n_theta, e_psi, e_theta, e_beta,
(.)_1-(.)_6, the H-vectors) exact by construction:

* the body is represented by a six-point mass cluster with the body's mass, COG and
  principal inertias I_b^xx, I_b^yy, I_b^zz (assumption 2 of the seed: wheel masses
  neglected), so a_G, H_G and dH_G/dt of (1)-(2) follow from the point accelerations;
* the accelerations are p'' = J q'' + (J' q') with q = (X, Y, psi, beta, theta) and the
  rotation chain Rz(psi) R_edge(beta) Rx(theta) of frames {1} -> {2} -> {3};
* projecting Newton's law on the virtual displacements of q (d'Alembert) removes the
  unknown normal forces at the grounded contacts, which is why the paper's equations
  contain only the lateral tire forces F_f, F_r and gravity;
* the paper's constant speed v (assumption 3) is a constraint u = v whose multiplier is
  the drive force.

The readable appendix terms were checked against this construction (test
``test_appendix_coefficients``): n_theta = (0, h C_theta, -h S_theta) is the COG
acceleration per unit theta'' in frame {2}, and n_beta = (h S_gamma C_theta,
h C_gamma C_theta, -h C_gamma S_theta - l_r S_gamma + (b/2) C_gamma) the one per unit
beta'' at beta = 0 in the paper's frame {2} (x along the pivot edge), up to the sign
conventions of the missing Fig. 6. Readings of the garbled terms (used only in that
check and in notes/trike_flue.md): ``b/s`` in n_beta3 is b/2; ``(1 C_beta)`` in n_psi1,
n_psi2 is (1 - C_beta); ``I_c^zz`` in E_1^y is I_b^zz; ``H_1^2`` in (.)_3 is H_1^z.

Switching (Fig. 9, 10)
----------------------
P2 is where the resultant of gravity and the inertial (centrifugal) force through the
COG meets the ground. We compute it as the zero-moment point of the full ground
reaction (including dH_G/dt; with I_b -> 0 it is the paper's P2 of Fig. 10 and eq. (6)).
P2 outside the support triangle <=> a barycentric weight, i.e. a rear normal force,
is negative: T2 -> T3 when N_rear_right < 0 (P2 left of edge F-RL), T2 -> T1 when
N_rear_left < 0. In T1/T3 the lifted wheel returns (-> T2) when beta comes back to 0;
the touchdown is plastic (beta' = 0). T4 when beta reaches ``fall_angle_rad``.

Tilt actuator (eq. (7), Fig. 11)
--------------------------------
theta* = asin(v^2 tan(delta) / (g l)) (7), with the sign flipped to CONTRACT's roll
convention (a left turn, delta > 0, leans the body left, theta < 0) and its argument
clipped to the tilt range. A PI controller drives an identified-style second-order motor
model theta(s)/u(s) = 1 / (s (tau_m s + 1)) (u: commanded tilt rate, rad/s) whose command
saturates smoothly at ``tilt_rate_max`` (tanh, so the right-hand side stays smooth).

Tires: lateral forces from slip angles with cornering stiffness, saturated at mu times
the static axle load (tanh). The paper gives no tire model; see data/trike.yaml.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
import math
from pathlib import Path
from typing import Any, cast

import numba
import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from ntv_sim.model import lumped
from ntv_sim.model.motion import BodyMotion, VehicleMotion

Array = npt.NDArray[np.float64]

SCENARIOS = ('elk', 'turn')
STATE_NAMES = ('T1', 'T2', 'T3', 'T4')
DEFAULT_PATH = Path(__file__).parents[1] / 'data' / 'trike.yaml'
_MAX_EVENTS = 4096


@dataclass(frozen=True)
class TrikeParams:
    """Trike parameters (SI units); see data/trike.yaml for each value's provenance."""

    mass_kg: float
    ixx_kgm2: float
    iyy_kgm2: float
    izz_kgm2: float
    cog_height_m: float
    l_f_m: float
    l_r_m: float
    track_m: float
    cornering_stiffness_front_n_per_rad: float
    cornering_stiffness_rear_n_per_rad: float
    friction_coefficient: float
    gravity_mps2: float
    tilt_max_rad: float
    tilt_motor_tau_s: float
    tilt_rate_max_radps: float
    tilt_kp_per_s: float
    tilt_ki_per_s2: float
    fall_angle_rad: float
    elk_lane_offset_m: float
    elk_change1_center_m: float
    elk_change1_width_m: float
    elk_change2_center_m: float
    elk_change2_width_m: float
    elk_course_length_m: float
    elk_settle_s: float
    turn_start_s: float
    turn_rise_s: float
    turn_steer_rad: float
    turn_duration_s: float

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f'trike parameter {f.name!r} must be a finite number, '
                                 f'got {value!r}')
            if f.name not in ('elk_change1_center_m', 'elk_change2_center_m',
                              'turn_start_s') and value <= 0.0:
                raise ValueError(f'trike parameter {f.name!r} must be > 0, got {value!r}')
        if self.tilt_max_rad >= math.pi / 2:
            raise ValueError(f"trike parameter 'tilt_max_rad' must be < pi/2, "
                             f'got {self.tilt_max_rad}')
        if self.fall_angle_rad >= math.pi / 2:
            raise ValueError(f"trike parameter 'fall_angle_rad' must be < pi/2, "
                             f'got {self.fall_angle_rad}')
        lumped.check_inertias('trike', ('ixx_kgm2', 'iyy_kgm2', 'izz_kgm2'),
                              (self.ixx_kgm2, self.iyy_kgm2, self.izz_kgm2))

    @property
    def wheelbase_m(self) -> float:
        """Wheelbase l = l_f + l_r (m)."""
        return self.l_f_m + self.l_r_m


def load_params(path: str | Path | None = None) -> TrikeParams:
    """Read trike parameters from YAML (each entry ``{value: x, provenance: '...'}``).

    Parameters
    ----------
    path : str or Path, optional
        YAML file; default ``ntv_sim/data/trike.yaml``.

    Returns
    -------
    TrikeParams
    """
    p = Path(path) if path is not None else DEFAULT_PATH
    names = [f.name for f in fields(TrikeParams)]
    return TrikeParams(**lumped.read_parameters(p, names, 'trike', float))


# ---------------------------------------------------------------- packed parameters
_I_M, _I_H, _I_LF, _I_LR, _I_B, _I_CF, _I_CR, _I_MU, _I_G, _I_TMAX, _I_TAU, _I_RMAX, \
    _I_KP, _I_KI, _I_FALL, _I_V, _I_SCN, _I_MIR, _I_Y, _I_X1, _I_W1, _I_X2, _I_W2, \
    _I_TS, _I_TR, _I_TD, _I_DX, _I_DY, _I_DZ = range(29)


def _pack(p: TrikeParams, scenario: str, speed: float, mirror: bool) -> Array:
    dx, dy, dz = lumped.cluster_offsets(p.mass_kg, p.ixx_kgm2, p.iyy_kgm2, p.izz_kgm2)
    return np.array([
        p.mass_kg, p.cog_height_m, p.l_f_m, p.l_r_m, p.track_m,
        p.cornering_stiffness_front_n_per_rad, p.cornering_stiffness_rear_n_per_rad,
        p.friction_coefficient, p.gravity_mps2, p.tilt_max_rad, p.tilt_motor_tau_s,
        p.tilt_rate_max_radps, p.tilt_kp_per_s, p.tilt_ki_per_s2, p.fall_angle_rad,
        speed, float(SCENARIOS.index(scenario)), 1.0 if mirror else 0.0,
        p.elk_lane_offset_m, p.elk_change1_center_m, p.elk_change1_width_m,
        p.elk_change2_center_m, p.elk_change2_width_m,
        p.turn_start_s, p.turn_rise_s, p.turn_steer_rad, dx, dy, dz,
    ])


@numba.njit(cache=True)
def _steer(t: float, P: Array) -> float:
    """Steering angle delta(t) (rad, + left) of the scenario."""
    v = P[_I_V]
    if P[_I_SCN] == 0.0:
        # ELK: kinematic steering of a double lane change path
        # y(x) = Y [s((x - x1)/w1) - s((x - x2)/w2)], s = (1 + tanh)/2, delta = atan(l y'').
        x = v * t
        s1 = (x - P[_I_X1]) / P[_I_W1]
        s2 = (x - P[_I_X2]) / P[_I_W2]
        t1 = math.tanh(s1)
        t2 = math.tanh(s2)
        # s''(u) = -(1 - tanh^2) tanh
        k = P[_I_Y] * (-(1.0 - t1 * t1) * t1 / P[_I_W1] ** 2
                       + (1.0 - t2 * t2) * t2 / P[_I_W2] ** 2)
        d = math.atan((P[_I_LF] + P[_I_LR]) * k)
    else:
        # straight run, then a sharp left turn: smooth step of width turn_rise_s
        d = P[_I_TD] * 0.5 * (1.0 + math.tanh((t - P[_I_TS]) / P[_I_TR]))
    if P[_I_MIR] != 0.0:
        d = -d
    return d


@numba.njit(cache=True)
def _rodrigues(e: Array, a: float) -> Array:
    c = math.cos(a)
    s = math.sin(a)
    R = np.empty((3, 3))
    x, y, z = e[0], e[1], e[2]
    C = 1.0 - c
    R[0, 0] = c + x * x * C
    R[0, 1] = x * y * C - z * s
    R[0, 2] = x * z * C + y * s
    R[1, 0] = y * x * C + z * s
    R[1, 1] = c + y * y * C
    R[1, 2] = y * z * C - x * s
    R[2, 0] = z * x * C - y * s
    R[2, 1] = z * y * C + x * s
    R[2, 2] = c + z * z * C
    return R


@numba.njit(cache=True)
def _cross(a: Array, b: Array) -> Array:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@numba.njit(cache=True, inline='always')
def _cr(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float
        ) -> tuple[float, float, float]:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True, inline='always')
def _mv(R: Array, v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    return (R[0, 0] * v0 + R[0, 1] * v1 + R[0, 2] * v2, R[1, 0] * v0 + R[1, 1] * v1 + R[1, 2] * v2,
            R[2, 0] * v0 + R[2, 1] * v1 + R[2, 2] * v2)


@numba.njit(cache=True)
def _edge(mode: int, P: Array) -> Array:
    """Unit pivot-edge axis in frame {1}: positive beta lifts the free rear wheel."""
    lf, lr, hb = P[_I_LF], P[_I_LR], 0.5 * P[_I_B]
    if mode == 3:       # right rear lifted: axis F -> RL, RL = (-l_r, +b/2)
        e = np.array([-lr - lf, hb, 0.0])
    elif mode == 1:     # left rear lifted: axis RR -> F, RR = (-l_r, -b/2)
        e = np.array([lf + lr, hb, 0.0])
    else:
        e = np.array([1.0, 0.0, 0.0])
    return e / math.sqrt(e[0] ** 2 + e[1] ** 2)


@numba.njit(cache=True)
def _eval(s: Array, t: float, ds: Array, out: Array, P: Array, mode: int) -> None:
    """Right-hand side of the switching model in state ``mode`` (1..3).

    State s = (X, Y, psi, beta, theta, X', Y', psi', beta', theta', int e).
    ``out`` receives the diagnostics: 0 tilt torque, 1-3 normal forces (F, RL, RR),
    4 front lateral force (wheel frame), 5 rear lateral force, 6 delta, 7 theta*,
    8-10 COG acceleration (world), 11 moment residual (constraint violation, N m),
    12 path lateral acceleration, 13 drive force.
    """
    m = P[_I_M]
    h = P[_I_H]
    lf = P[_I_LF]
    lr = P[_I_LR]
    g = P[_I_G]
    v = P[_I_V]
    psi, beta, th = s[2], s[3], s[4]
    Xd, Yd, psid, betad, thd = s[5], s[6], s[7], s[8], s[9]

    # ---- tilt actuator: eq. (7) reference, PI, second-order motor (Fig. 11)
    delta = _steer(t, P)
    arg = v * v * math.tan(delta) / (g * (lf + lr))
    smax = math.sin(P[_I_TMAX])
    arg = min(max(arg, -smax), smax)
    th_ref = -math.asin(arg)          # (7), sign: a left turn leans left (theta < 0)
    err = th_ref - th
    u_raw = P[_I_KP] * err + P[_I_KI] * s[10]
    u_cmd = P[_I_RMAX] * math.tanh(u_raw / P[_I_RMAX])
    thdd = (u_cmd - thd) / P[_I_TAU]

    # ---- kinematics of the six-point body cluster (frames {1} -> {2} -> {3})
    cp = math.cos(psi)
    sp = math.sin(psi)
    Rz = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    ea = _edge(mode, P)
    Ra = _rodrigues(ea, beta)
    M = np.zeros((5, 5))
    bias_q = np.zeros(5)
    Qg = np.zeros(5)
    mk = m / 6.0
    Jall = np.zeros((6, 3, 5))
    ball = np.zeros((6, 3))
    rall = np.zeros((6, 3))
    e0, e1, e2 = ea[0], ea[1], ea[2]
    cth, sth = math.cos(th), math.sin(th)
    for k in range(6):
        # scalar arithmetic: this loop runs 6 x 5 times per step
        c0, c1, c2 = 0.0, 0.0, h
        sg = 1.0 if k % 2 == 0 else -1.0
        if k // 2 == 0:
            c0 += sg * P[_I_DX]
        elif k // 2 == 1:
            c1 += sg * P[_I_DY]
        else:
            c2 += sg * P[_I_DZ]
        kt0, kt1, kt2 = c0, cth * c1 - sth * c2, sth * c1 + cth * c2       # Rx(theta) c
        r0, r1, r2 = kt0 - lf, kt1, kt2                                   # from the pivot F
        ar = _cr(e0, e1, e2, r0, r1, r2)                                  # e_a x r
        xk = (0.0, -kt2, kt1)                                             # e_x x kt
        aar = _cr(e0, e1, e2, ar[0], ar[1], ar[2])
        axk = _cr(e0, e1, e2, xk[0], xk[1], xk[2])
        xxk = (0.0, -kt1, -kt2)
        gq = _mv(Ra, r0, r1, r2)
        gq = (gq[0] + lf, gq[1], gq[2])
        dgb = _mv(Ra, ar[0], ar[1], ar[2])
        dgt = _mv(Ra, xk[0], xk[1], xk[2])
        bb2 = betad * betad
        bt2 = 2.0 * betad * thd
        tt2 = thd * thd
        gb = _mv(Ra, bb2 * aar[0] + bt2 * axk[0] + tt2 * xxk[0],
                 bb2 * aar[1] + bt2 * axk[1] + tt2 * xxk[1],
                 bb2 * aar[2] + bt2 * axk[2] + tt2 * xxk[2])
        gd0 = dgb[0] * betad + dgt[0] * thd
        gd1 = dgb[1] * betad + dgt[1] * thd
        J = Jall[k]
        J[0, 0] = 1.0
        J[1, 1] = 1.0
        J[0, 2], J[1, 2] = -sp * gq[0] - cp * gq[1], cp * gq[0] - sp * gq[1]   # Rz (e_z x g)
        J[0, 3], J[1, 3], J[2, 3] = cp * dgb[0] - sp * dgb[1], sp * dgb[0] + cp * dgb[1], dgb[2]
        J[0, 4], J[1, 4], J[2, 4] = cp * dgt[0] - sp * dgt[1], sp * dgt[0] + cp * dgt[1], dgt[2]
        # b = Rz (psi'^2 e_z x (e_z x g) + 2 psi' e_z x g' + g_b)
        l0 = -psid * psid * gq[0] - 2.0 * psid * gd1 + gb[0]
        l1 = -psid * psid * gq[1] + 2.0 * psid * gd0 + gb[1]
        ball[k, 0] = cp * l0 - sp * l1
        ball[k, 1] = sp * l0 + cp * l1
        ball[k, 2] = gb[2]
        rall[k, 0] = cp * gq[0] - sp * gq[1]
        rall[k, 1] = sp * gq[0] + cp * gq[1]
        rall[k, 2] = gq[2]
        for a in range(5):
            bias_q[a] += mk * (J[0, a] * ball[k, 0] + J[1, a] * ball[k, 1] + J[2, a] * ball[k, 2])
            Qg[a] -= mk * g * J[2, a]
            for b_ in range(a, 5):
                M[a, b_] += mk * (J[0, a] * J[0, b_] + J[1, a] * J[1, b_] + J[2, a] * J[2, b_])
    for a in range(5):
        for b_ in range(a):
            M[a, b_] = M[b_, a]
    Fc = np.zeros(3)                 # ground reaction needed, world
    Mc = np.zeros(3)                 # its moment about (X, Y, 0), world

    # ---- tires (lateral forces in the ground plane), generalized forces on X, Y, psi
    u = cp * Xd + sp * Yd
    vy = -sp * Xd + cp * Yd
    cd = math.cos(delta)
    sd = math.sin(delta)
    vf_lat = -sd * u + cd * (vy + lf * psid)
    vf_lon = cd * u + sd * (vy + lf * psid)
    alpha_f = math.atan2(vf_lat, max(vf_lon, 1e-3))
    alpha_r = math.atan2(vy - lr * psid, max(u, 1e-3))
    nf0 = m * g * lr / (lf + lr)
    nr0 = m * g * lf / (lf + lr)
    mu = P[_I_MU]
    Ff = -mu * nf0 * math.tanh(P[_I_CF] * alpha_f / (mu * nf0))
    Fr = -mu * nr0 * math.tanh(P[_I_CR] * alpha_r / (mu * nr0))
    fbx = -sd * Ff
    fby = cd * Ff + Fr
    Qt = np.zeros(5)
    Qt[0] = cp * fbx - sp * fby
    Qt[1] = sp * fbx + cp * fby
    Qt[2] = lf * cd * Ff - lr * Fr

    # ---- d'Alembert projection on the free coordinates + speed constraint u = v
    nf = 4 if mode != 2 else 3
    A = np.zeros((nf + 1, nf + 1))
    rhs = np.zeros(nf + 1)
    for i in range(nf):
        for j in range(nf):
            A[i, j] = M[i, j]
        rhs[i] = Qt[i] + Qg[i] - bias_q[i] - M[i, 4] * thdd
    # constraint row: cos(psi) X'' + sin(psi) Y'' = -psi' v_y; multiplier = drive force
    A[0, nf] = -cp
    A[1, nf] = -sp
    A[nf, 0] = cp
    A[nf, 1] = sp
    rhs[nf] = -psid * vy
    sol = np.linalg.solve(A, rhs)
    qdd = np.zeros(5)
    for i in range(nf):
        qdd[i] = sol[i]
    qdd[4] = thdd
    drive = sol[nf]

    ds[:5] = s[5:10]
    ds[5:10] = qdd                   # qdd[4] is theta''
    ds[10] = err

    # ---- diagnostics: tilt torque (theta row), ground reaction, normal forces (P2)
    tau = 0.0
    for j in range(5):
        tau += M[4, j] * qdd[j]
    tau += bias_q[4] - Qg[4]
    acc_g = np.zeros(3)
    for k in range(6):
        a = Jall[k] @ qdd + ball[k]
        f = mk * (a - np.array([0.0, 0.0, -g]))
        Fc += f
        Mc += _cross(rall[k], f)
        acc_g += a / 6.0
    Fb = Rz.T @ Fc
    Mb = Rz.T @ Mc
    xs = np.array([lf, -lr, -lr])
    ys = np.array([0.0, 0.5 * P[_I_B], -0.5 * P[_I_B]])
    N = np.zeros(3)
    resid = 0.0
    if mode == 2:
        B = np.empty((3, 3))
        B[0, :] = 1.0
        B[1, :] = ys
        B[2, :] = -xs
        N = np.linalg.solve(B, np.array([Fb[2], Mb[0], Mb[1]]))
    else:
        # the lifted wheel carries nothing; the two grounded ones take F_z and M_y,
        # and the moment about the pivot edge must vanish: its residual is reported.
        i2 = 1 if mode == 3 else 2
        B2 = np.array([[1.0, 1.0], [-xs[0], -xs[i2]]])
        n2 = np.linalg.solve(B2, np.array([Fb[2], Mb[1]]))
        N[0] = n2[0]
        N[i2] = n2[1]
        resid = abs(ys[0] * N[0] + ys[i2] * N[i2] - Mb[0])
    out[0] = tau
    out[1:4] = N
    out[4] = Ff
    out[5] = Fr
    out[6] = delta
    out[7] = th_ref
    out[8:11] = acc_g
    out[11] = resid
    out[12] = -sp * qdd[0] + cp * qdd[1]
    out[13] = drive


_step = lumped.rk4_stepper(_eval)


@numba.njit(cache=True)
def _run(P: Array, dt: float, n_steps: int, n_sub: int):
    """Fixed-step RK4 with state switching after every step (Fig. 9)."""
    n_samp = n_steps // n_sub + 1
    S = np.zeros((n_samp, 11))
    diag = np.zeros((n_samp, 14))
    D = np.zeros((n_samp, 11))
    modes = np.zeros(n_samp, dtype=np.int64)
    ev_t = np.zeros(_MAX_EVENTS)
    ev_from = np.zeros(_MAX_EVENTS, dtype=np.int64)
    ev_to = np.zeros(_MAX_EVENTS, dtype=np.int64)
    n_ev = 0
    s = np.zeros(11)
    s[6] = 0.0
    s[5] = P[_I_V]                  # heading 0: X' = v
    mode = 2
    k = np.zeros((4, 11))
    out = np.zeros(14)
    frozen_out = np.zeros(14)
    j = 0
    for i in range(n_steps + 1):
        t = i * dt
        if i % n_sub == 0:
            if mode != 4:
                _eval(s, t, k[0], out, P, mode)
                D[j] = k[0]
                diag[j] = out
            else:
                diag[j] = frozen_out
            S[j] = s
            modes[j] = mode
            j += 1
        if i == n_steps:
            break
        if mode == 4:
            continue
        s = _step(s, t, dt, k, out, P, mode)
        tn = t + dt
        new = mode
        if mode == 2:
            _eval(s, tn, k[0], out, P, 2)
            if out[3] < 0.0:
                new = 3
            elif out[2] < 0.0:
                new = 1
        else:
            if s[3] <= 0.0:
                s[3] = 0.0
                s[8] = 0.0      # plastic touchdown of the lifted wheel
                new = 2
            elif s[3] >= P[_I_FALL]:
                new = 4
                frozen_out[:] = 0.0
                frozen_out[6] = out[6]
                frozen_out[7] = out[7]
                s[5:10] = 0.0   # the fallen vehicle lies still
        if new != mode:
            if n_ev < _MAX_EVENTS:
                ev_t[n_ev] = tn
                ev_from[n_ev] = mode
                ev_to[n_ev] = new
                n_ev += 1
            mode = new
    return S[:j], diag[:j], D[:j], modes[:j], ev_t[:n_ev], ev_from[:n_ev], ev_to[:n_ev]


def _check_inputs(scenario: str, speed_mps: float, duration_s: float | None, dt_s: float,
                  sample_rate_hz: float) -> int:
    if scenario not in SCENARIOS:
        raise ValueError(f'scenario must be one of {SCENARIOS}, got {scenario!r}')
    if not (math.isfinite(speed_mps) and speed_mps > 0.0):
        raise ValueError(f'speed_mps must be a finite number > 0, got {speed_mps!r}')
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f'duration_s must be > 0, got {duration_s!r}')
    return lumped.steps_per_sample(dt_s, sample_rate_hz)


def simulate(params: TrikeParams, scenario: str, speed_mps: float,
             duration_s: float | None = None, dt_s: float = 1e-3,
             sample_rate_hz: float = 100.0, mirror: bool = False) -> VehicleMotion:
    """Run a scenario of the switching model.

    Parameters
    ----------
    params : TrikeParams
    scenario : {'elk', 'turn'}
        ``elk``: the ISO 3888-2-like double lane change (moose test, seed 001 IV-C);
        ``turn``: straight run, then a sharp left turn (seed 001 IV-B).
    speed_mps : float
        Constant forward speed (assumption 3 of the seed), m/s.
    duration_s : float, optional
        Default: ELK course length / speed + ``elk_settle_s``; ``turn_duration_s``.
    dt_s : float
        RK4 step, s.
    sample_rate_hz : float
        Output rate; must divide 1/dt_s.
    mirror : bool
        Mirror the steering (delta -> -delta).

    Returns
    -------
    VehicleMotion
        ``extra['transitions']``: list of {'t', 'from', 'to'}; ``extra['state']``: state
        name per sample; also ``beta``, ``theta_ref`` and ``zmp_lateral_m``.
    """
    n_sub = _check_inputs(scenario, speed_mps, duration_s, dt_s, sample_rate_hz)
    if duration_s is None:
        duration_s = (params.elk_course_length_m / speed_mps + params.elk_settle_s
                      if scenario == 'elk' else params.turn_duration_s)
    n_steps = int(round(duration_s / dt_s))
    P = _pack(params, scenario, speed_mps, mirror)
    S, diag, D, modes, ev_t, ev_f, ev_to = _run(P, dt_s, n_steps, n_sub)
    t = np.arange(len(S), dtype=np.float64) * (n_sub * dt_s)
    # the pivot edge of each sample's state (fallen: the edge it fell over)
    edge_mode = np.where(modes == 4, int(ev_f[-1]) if len(ev_f) else 2, modes)
    ea = np.array([_edge(m, P) for m in (1, 2, 3)])[edge_mode - 1]
    # body orientation Rz(psi) R_edge(beta) Rx(theta) of frames {1} -> {2} -> {3}
    yaw = Rotation.from_euler('z', S[:, 2:3])
    lift = Rotation.from_rotvec(S[:, 3, None] * ea)
    body_rot = yaw * lift * Rotation.from_euler('x', S[:, 4:5])
    rpy = body_rot.as_euler('xyz')                  # ZYX roll, pitch, yaw
    # omega = psi' e_z + Rz (beta' e_a + theta' R_edge e_x), world frame
    omega = yaw.apply(S[:, 8, None] * ea + S[:, 9, None] * lift.apply([1.0, 0.0, 0.0]))
    omega[:, 2] += S[:, 7]
    wb = body_rot.apply(omega, inverse=True)
    r, p = rpy[:, 0], rpy[:, 1]
    roll_rate = wb[:, 0] + np.tan(p) * (np.sin(r) * wb[:, 1] + np.cos(r) * wb[:, 2])
    cd = np.cos(diag[:, 6])
    fallen = modes == 4
    lat = np.zeros((len(t), 3))
    lat[:, 0] = cd * diag[:, 4]
    rear = diag[:, 5]
    lat[:, 1] = np.where(modes == 2, 0.5 * rear, np.where(modes == 1, 0.0, rear))
    lat[:, 2] = np.where(modes == 2, 0.5 * rear, np.where(modes == 3, 0.0, rear))
    lat[fallen] = 0.0
    normal = np.clip(diag[:, 1:4], 0.0, None)
    speed = np.cos(S[:, 2]) * S[:, 5] + np.sin(S[:, 2]) * S[:, 6]
    body = BodyMotion('body', orientation_rpy=rpy, angular_velocity=omega,
                      acceleration=diag[:, 8:11].copy())
    names = np.array([STATE_NAMES[int(k) - 1] for k in modes])
    transitions = [{'t': float(tt), 'from': STATE_NAMES[int(a) - 1], 'to': STATE_NAMES[int(b) - 1]}
                   for tt, a, b in zip(ev_t, ev_f, ev_to)]
    zmp_y = np.where(np.abs(diag[:, 1:4].sum(axis=1)) > 0,
                     (diag[:, 2] - diag[:, 3]) * 0.5 * params.track_m
                     / np.maximum(diag[:, 1:4].sum(axis=1), 1e-9), 0.0)
    return VehicleMotion(
        model='trike', t=t, imus=(body,), tilt_angle=S[:, 4].copy(), tilt_rate=S[:, 9].copy(),
        steering=diag[:, 6].copy(), speed=speed, position=S[:, 0:2].copy(), yaw=S[:, 2].copy(),
        body_names=('body',), body_roll=rpy[:, 0:1].copy(), body_roll_rate=roll_rate[:, None],
        tire_names=('front', 'rear_left', 'rear_right'), tire_normal_force=normal,
        tire_lateral_force=lat, tilt_torque=diag[:, 0].copy(),
        lateral_acceleration=diag[:, 12].copy(),
        max_constraint_violation=float(diag[:, 11].max() / (params.mass_kg * params.gravity_mps2
                                                         * params.wheelbase_m)),
        extra={'transitions': transitions, 'state': names, 'beta': S[:, 3].copy(),
               'theta_ref': diag[:, 7].copy(), 'zmp_lateral_m': zmp_y,
               'drive_force_n': diag[:, 13].copy()},
    )


def elk_failure_speed(params: TrikeParams, speeds_mps: Any) -> float | None:
    """Lowest speed of ``speeds_mps`` at which the ELK test ends in T4 (fallen).

    Parameters
    ----------
    params : TrikeParams
    speeds_mps : iterable of float
        Speeds to try, m/s (tried in increasing order).

    Returns
    -------
    float or None
        The first failing speed, or None when the vehicle survives them all.
    """
    speeds = sorted(float(v) for v in speeds_mps)
    if not speeds:
        raise ValueError('speeds_mps must hold at least one speed')
    for v in speeds:
        transitions = cast(list[dict[str, Any]], simulate(params, 'elk', v).extra['transitions'])
        if any(tr['to'] == 'T4' for tr in transitions):
            return v
    return None
