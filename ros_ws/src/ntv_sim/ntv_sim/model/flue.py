"""Flue tilting three-wheeler, 6-DOF Lagrangian model (seed 002, Vieira et al.).

Two steered front wheels, one driven rear wheel; the whole vehicle tilts (leans) about
the ground line under its centre plane, and the sprung chassis heaves and pitches on three
spring/damper sets, one above each wheel (seed 002 §4, item 1)::

      side view                                   rear view
        chassis m2 (pitch theta about P_c)           \\ m2   lean phi about the
      ___________G______                               \\     ground line (+ right)
     |     k1,c1 |      | kf,cf                    ____\\____
     diag(rear)-----P_c-----(front axle, L)              diag

Generalized coordinates (17): q = (x, y, z, psi, phi, theta): world x, y of the rear
contact point diag, heave z of the chassis (from static equilibrium, along the leaned z
axis), yaw psi, roll phi (CONTRACT.md: + leaning right), pitch theta (+ nose down,
rotation about +y left).

Equations (9)-(17) as implemented
---------------------------------
M(q) q'' + C q' + K q = f(t) - h(q, q') - g(q) + A(q, t)^T lambda        (9)

* M(q) = d^2 T / dq' dq' (10), with T the kinetic energy (5) of the four masses (RW,
  MC, RFW, LFW). Each mass is represented by a six-point cluster with its mass, COG and
  principal inertias, so T, M and the velocity-product terms h = sum m J^T (J' q') are
  exact for the nested rotations Rz(psi) Rx(phi) Ry(theta) (seed (5) is its small-angle
  form; wheel spin is neglected there too).
* K = d^2 U / dq dq (11) of the springs (6)-(7): U = 1/2 k1 (z + a2 theta)^2
  + 1/2 (k3 + k4) (z - (L - a2) theta)^2, diagonal because the spring rates are in
  proportion to the static loads (k1 a2 = (k3 + k4)(L - a2)); then U = 1/2 (k1+k3+k4) z^2
  + 1/2 (k1 a2^2 + (k3+k4)(L-a2)^2) theta^2, the two terms of (7).
* g(q): the "pendulum" potential m g h cos(phi) of (7) (read: mgh2(1 + cos phi) up to a
  constant) kept nonlinear, because the lean reaches 0.63 rad; its Hessian at phi = 0
  is the negative roll stiffness K_55 = -sum m_i g h_i.
* C = d^2 F / dq' dq' (12)-(15) from the Rayleigh function of the dampers placed with the
  springs, plus the roll term 1/2 c55 (b phi')^2 of (14), c55 = c_z3 + c_z4.
* f (16): engine torque T_m / r_w at the rear contact along the heading, rolling and
  aerodynamic resistance, tilting torque M_phi, ground force F_piso = 0 (flat soil, §4
  item 9).
* no slip (§4 item 6): rear contact without lateral velocity, front axle moving along the
  steered wheels; lambda are the lateral tire forces (rear, front), A q' = 0 holds
  without an explicit time term, so lambda does no work.

Controllers (the paper's STC/PID is not specified): roll PID toward the balance lean
phi_ref = -atan(v^2 tan(delta) / (g L)) (left turn -> lean left), with the reference rate
fed forward; a speed governor holds the set speed (limit 15 m/s) with feed-forward of
the resistances, saturating at the maximum torque 73 N m.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
import math
from pathlib import Path
from typing import Any

import numba
import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from ntv_sim.model import lumped
from ntv_sim.model.motion import BodyMotion, VehicleMotion

Array = npt.NDArray[np.float64]

SCENARIOS = ('accelerate', 'steer', 'accelerate_steer')
DEFAULT_PATH = Path(__file__).parents[1] / 'data' / 'flue.yaml'


@dataclass(frozen=True)
class FlueParams:
    """Flue parameters (SI units); provenance of each value in data/flue.yaml."""

    total_mass_kg: float
    rear_mass_fraction: float
    wheelbase_m: float
    front_half_track_m: float
    rear_wheel_mass_kg: float
    front_wheel_mass_kg: float
    wheel_radius_m: float
    chassis_cog_height_m: float
    chassis_ixx_kgm2: float
    chassis_iyy_kgm2: float
    chassis_izz_kgm2: float
    suspension_stiffness_total_n_per_m: float
    suspension_damping_total_ns_per_m: float
    gravity_mps2: float
    max_engine_torque_nm: float
    max_speed_mps: float
    rolling_resistance: float
    drag_area_m2: float
    air_density_kgpm3: float
    governor_gain_nms: float
    roll_kp_nm_per_rad: float
    roll_ki_nm_per_rads: float
    roll_kd_nms_per_rad: float
    steer_amplitude_rad: float
    steer_edge_s: float
    steer_times_s: tuple[float, float, float, float]
    steer_duration_s: float
    accel_steer_edge_s: float
    accel_steer_times_s: tuple[float, float, float, float]
    accel_steer_duration_s: float
    accelerate_duration_s: float

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            vals = value if isinstance(value, tuple) else (value,)
            for v in vals:
                if not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ValueError(f'flue parameter {f.name!r} must be finite numbers, '
                                     f'got {value!r}')
            if isinstance(value, tuple):
                if len(value) != 4 or any(b <= a for a, b in zip(value, value[1:])) or value[0] < 0:
                    raise ValueError(f'flue parameter {f.name!r} must be 4 increasing times '
                                     f'>= 0, got {value!r}')
            elif value < 0.0 or (value == 0.0 and f.name not in (
                    'rolling_resistance', 'drag_area_m2', 'suspension_damping_total_ns_per_m',
                    'roll_ki_nm_per_rads', 'governor_gain_nms', 'roll_kp_nm_per_rad',
                    'roll_kd_nms_per_rad')):
                raise ValueError(f'flue parameter {f.name!r} must be > 0, got {value!r}')
        if not 0.0 < self.rear_mass_fraction < 1.0:
            raise ValueError(f"flue parameter 'rear_mass_fraction' must be in (0, 1), "
                             f'got {self.rear_mass_fraction}')
        if self.chassis_mass_kg <= 0.0:
            raise ValueError("flue parameter 'total_mass_kg' must exceed the wheel masses")
        if not 0.0 < self.chassis_cog_x_m < self.wheelbase_m:
            raise ValueError("flue parameter 'rear_mass_fraction' puts the chassis COG "
                             'outside the wheelbase')
        if self.chassis_cog_height_m <= self.wheel_radius_m:
            raise ValueError("flue parameter 'chassis_cog_height_m' must exceed 'wheel_radius_m'")
        lumped.check_inertias('flue', ('chassis_ixx_kgm2', 'chassis_iyy_kgm2', 'chassis_izz_kgm2'),
                              (self.chassis_ixx_kgm2, self.chassis_iyy_kgm2,
                               self.chassis_izz_kgm2))

    @property
    def chassis_mass_kg(self) -> float:
        """Sprung mass m2 = total - wheels (kg)."""
        return self.total_mass_kg - self.rear_wheel_mass_kg - 2.0 * self.front_wheel_mass_kg

    @property
    def chassis_cog_x_m(self) -> float:
        """a2: chassis COG ahead of the rear axle so that the total COG carries
        ``rear_mass_fraction`` on the rear axle (seed 002 §4 item 5)."""
        x_total = (1.0 - self.rear_mass_fraction) * self.wheelbase_m
        return (self.total_mass_kg * x_total
                - 2.0 * self.front_wheel_mass_kg * self.wheelbase_m) / self.chassis_mass_kg


def load_params(path: str | Path | None = None) -> FlueParams:
    """Read Flue parameters from YAML (entries ``{value: x, provenance: '...'}``).

    Parameters
    ----------
    path : str or Path, optional
        Default ``ntv_sim/data/flue.yaml``.

    Returns
    -------
    FlueParams
    """
    p = Path(path) if path is not None else DEFAULT_PATH

    def number(v: Any) -> Any:       # lists are the steering times
        return tuple(float(x) for x in v) if isinstance(v, list) else float(v)
    names = [f.name for f in fields(FlueParams)]
    return FlueParams(**lumped.read_parameters(p, names, 'flue', number))


def analytical_max_roll(params: FlueParams, speed_mps: float, delta_rad: float) -> float:
    """Balance lean magnitude atan(v^2 tan(delta) / (g L)) (seed 002 §4, analytical value).

    Parameters
    ----------
    params : FlueParams
    speed_mps : float
    delta_rad : float
        Front steering angle.

    Returns
    -------
    float
        rad, >= 0 for delta >= 0.
    """
    return math.atan(speed_mps ** 2 * math.tan(delta_rad)
                     / (params.gravity_mps2 * params.wheelbase_m))


# ------------------------------------------------------------------ numerical core
_P_L, _P_BF, _P_RW, _P_A2, _P_H2, _P_M2, _P_G, _P_K1, _P_KF, _P_C1, _P_CF, _P_CR, \
    _P_TMAX, _P_VSET, _P_CRR, _P_AERO, _P_KGOV, _P_KP, _P_KI, _P_KD, _P_DA, _P_EDGE, \
    _P_T1, _P_T2, _P_T3, _P_T4, _P_MIR, _P_MTOT, _P_TILT_ON = range(29)


def _clusters(p: FlueParams) -> tuple[Array, Array, Array]:
    """Six-point clusters: kind (0 chassis, 1 rear wheel, 2 front wheels), mass, offsets.

    Offsets: chassis d from its COG; wheels (y_base, d) with the wheel centre at
    (L, y_base, r_w) for the front ones and (0, 0, r_w) for the rear one.
    """
    def six(m: float, ixx: float, iyy: float, izz: float) -> list[tuple[float, Array]]:
        pts = []
        for ax, d in enumerate(lumped.cluster_offsets(m, ixx, iyy, izz)):
            for sg in (1.0, -1.0):
                v = np.zeros(3)
                v[ax] = sg * d
                pts.append((m / 6.0, v))
        return pts
    mw, mf = p.rear_wheel_mass_kg, p.front_wheel_mass_kg
    kinds, masses, offs = [], [], []
    for m, d in six(p.chassis_mass_kg, p.chassis_ixx_kgm2, p.chassis_iyy_kgm2, p.chassis_izz_kgm2):
        kinds.append(0)
        masses.append(m)
        offs.append([0.0, *d])
    # wheels as point masses at their centres: their own inertias (m r^2 / 4 ~ 0.2 kg m^2
    # in roll) are below 0.2 % of the vehicle's roll inertia, and spin is neglected as in (5)
    kinds.append(1)
    masses.append(mw)
    offs.append([0.0, 0.0, 0.0, 0.0])
    for yb in (p.front_half_track_m, -p.front_half_track_m):
        kinds.append(2)
        masses.append(mf)
        offs.append([yb, 0.0, 0.0, 0.0])
    return (np.array(kinds, dtype=np.int64), np.array(masses), np.array(offs))


def _pack(p: FlueParams, scenario: str, speed: float, mirror: bool, tilt_on: bool = True,
          inputs_on: bool = True) -> Array:
    L, a2 = p.wheelbase_m, p.chassis_cog_x_m
    # spring and damper rates in proportion to the static loads: K diagonal in (z, theta)
    k1 = p.suspension_stiffness_total_n_per_m * (L - a2) / L
    kf = p.suspension_stiffness_total_n_per_m * a2 / L
    c1 = p.suspension_damping_total_ns_per_m * (L - a2) / L
    cf = p.suspension_damping_total_ns_per_m * a2 / L
    c_roll = cf * p.front_half_track_m ** 2          # (14): 1/2 c55 (b phi')^2
    if scenario == 'steer':
        edge, times = p.steer_edge_s, p.steer_times_s
    elif scenario == 'accelerate_steer':
        edge, times = p.accel_steer_edge_s, p.accel_steer_times_s
    else:
        edge, times = 1.0, (1e6, 2e6, 3e6, 4e6)
    da = p.steer_amplitude_rad if scenario != 'accelerate' else 0.0
    tmax = p.max_engine_torque_nm if inputs_on else 0.0
    return np.array([
        L, p.front_half_track_m, p.wheel_radius_m, a2, p.chassis_cog_height_m,
        p.chassis_mass_kg, p.gravity_mps2, k1, kf, c1, cf, c_roll, tmax, speed,
        p.rolling_resistance if inputs_on else 0.0,
        0.5 * p.air_density_kgpm3 * p.drag_area_m2 if inputs_on else 0.0,
        p.governor_gain_nms, p.roll_kp_nm_per_rad, p.roll_ki_nm_per_rads,
        p.roll_kd_nms_per_rad, da, edge, *times, 1.0 if mirror else 0.0, p.total_mass_kg,
        1.0 if tilt_on else 0.0,
    ])


@numba.njit(cache=True)
def _steer(t: float, P: Array) -> tuple[float, float]:
    """Left-centre-right steering (Fig. 6 missing): tanh edges, returns (delta, delta')."""
    w = P[_P_EDGE]
    d = 0.0
    dd = 0.0
    sg = (1.0, -1.0, -1.0, 1.0)
    for i in range(4):
        th = math.tanh((t - P[_P_T1 + i]) / w)
        d += sg[i] * 0.5 * (1.0 + th)
        dd += sg[i] * 0.5 * (1.0 - th * th) / w
    d *= P[_P_DA]
    dd *= P[_P_DA]
    if P[_P_MIR] != 0.0:
        return -d, -dd
    return d, dd


@numba.njit(cache=True, inline='always')
def _rx(c: float, s_: float, v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    return v0, c * v1 - s_ * v2, s_ * v1 + c * v2


@numba.njit(cache=True, inline='always')
def _rz(c: float, s_: float, v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    return c * v0 - s_ * v1, s_ * v0 + c * v1, v2


@numba.njit(cache=True)
def _point(kind: int, off: Array, s: Array, P: Array, J: Array) -> tuple[Array, Array, Array]:
    """World position, bias acceleration (J' q') and Jacobian J (into ``J``) of a point.

    Chain: p = (x, y, 0) + Rz(psi) g, g = base + Rx(phi) k, and for the chassis
    k = P_c + z e_z + Ry(theta) e (pitch about P_c at axle height). Written in scalars
    (no temporaries) because it runs 4 x 9 times per step.
    """
    z, psi, phi, th = s[2], s[3], s[4], s[5]
    zd, psid, phid, thd = s[8], s[9], s[10], s[11]
    cph, sph = math.cos(phi), math.sin(phi)
    cp, sp = math.cos(psi), math.sin(psi)
    if kind == 0:
        ct, st = math.cos(th), math.sin(th)
        e0, e1, e2 = off[1], off[2], P[_P_H2] - P[_P_RW] + off[3]
        # Ry e, Ry (e_y x e), Ry (e_y x (e_y x e)) ; e_y x e = (e2, 0, -e0)
        k0 = P[_P_A2] + ct * e0 + st * e2
        k1 = e1
        k2 = P[_P_RW] + z - st * e0 + ct * e2
        t0, t1, t2 = ct * e2 - st * e0, 0.0, -st * e2 - ct * e0
        kb0, kb1, kb2 = -thd * thd * (ct * e0 + st * e2), 0.0, -thd * thd * (-st * e0 + ct * e2)
        kd1, kd2 = thd * t1, zd + thd * t2     # k' (its x part is not needed)
        dz = _rx(cph, sph, 0.0, 0.0, 1.0)
        dth = _rx(cph, sph, t0, t1, t2)
        b0, b1 = 0.0, 0.0
    else:
        k0, k1, k2 = off[1], off[2], P[_P_RW] + off[3]
        kd1, kd2 = 0.0, 0.0
        kb0, kb1, kb2 = 0.0, 0.0, 0.0
        dz = (0.0, 0.0, 0.0)
        dth = (0.0, 0.0, 0.0)
        b0, b1 = (P[_P_L], off[0]) if kind == 2 else (0.0, 0.0)
    gk = _rx(cph, sph, k0, k1, k2)
    g0, g1, g2 = b0 + gk[0], b1 + gk[1], gk[2]
    # e_x x k = (0, -k2, k1); e_x x (e_x x k) = (0, -k1, -k2); e_x x kdot = (0, -kd2, kd1)
    dph = _rx(cph, sph, 0.0, -k2, k1)
    gb = _rx(cph, sph, kb0, -phid * phid * k1 - 2.0 * phid * kd2 + kb1,
             -phid * phid * k2 + 2.0 * phid * kd1 + kb2)
    gd0 = dz[0] * zd + dph[0] * phid + dth[0] * thd
    gd1 = dz[1] * zd + dph[1] * phid + dth[1] * thd
    # e_z x g = (-g1, g0, 0); e_z x (e_z x g) = (-g0, -g1, 0); e_z x gdot = (-gd1, gd0, 0)
    J[:, :] = 0.0
    J[0, 0] = 1.0
    J[1, 1] = 1.0
    c = _rz(cp, sp, dz[0], dz[1], dz[2])
    J[0, 2], J[1, 2], J[2, 2] = c[0], c[1], c[2]
    c = _rz(cp, sp, -g1, g0, 0.0)
    J[0, 3], J[1, 3], J[2, 3] = c[0], c[1], c[2]
    c = _rz(cp, sp, dph[0], dph[1], dph[2])
    J[0, 4], J[1, 4], J[2, 4] = c[0], c[1], c[2]
    c = _rz(cp, sp, dth[0], dth[1], dth[2])
    J[0, 5], J[1, 5], J[2, 5] = c[0], c[1], c[2]
    bb = _rz(cp, sp, -psid * psid * g0 - 2.0 * psid * gd1 + gb[0],
             -psid * psid * g1 + 2.0 * psid * gd0 + gb[1], gb[2])
    pz = _rz(cp, sp, g0, g1, g2)
    pos = np.empty(3)
    pos[0], pos[1], pos[2] = s[0] + pz[0], s[1] + pz[1], pz[2]
    bias = np.empty(3)
    bias[0], bias[1], bias[2] = bb[0], bb[1], bb[2]
    return pos, bias, pos


@numba.njit(cache=True)
def _eval(s: Array, t: float, ds: Array, out: Array, P: Array, kinds: Array, masses: Array,
          offs: Array) -> None:
    """Right-hand side of (9) with the no-slip constraints; diagnostics into ``out``.

    out: 0 delta, 1 engine torque, 2 tilt torque, 3 rear lateral force, 4 front lateral
    force (perpendicular to the wheels), 5-7 chassis-COG acceleration (world),
    8 path lateral acceleration, 9 energy T + U, 10 rear spring+damper force,
    11 front spring+damper force, 12 phi_ref.
    """
    L = P[_P_L]
    g = P[_P_G]
    psi, phi = s[3], s[4]
    xd, yd, psid, phid = s[6], s[7], s[9], s[10]
    z, th, zd, thd = s[2], s[5], s[8], s[11]
    delta, deltad = _steer(t, P)
    cp, sp = math.cos(psi), math.sin(psi)
    u = cp * xd + sp * yd

    M = np.zeros((6, 6))
    Q = np.zeros(6)
    J = np.zeros((3, 6))
    qd = s[6:12]
    kin = 0.0
    pot = 0.0
    for i in range(len(masses)):
        pos, b, _ = _point(kinds[i], offs[i], s, P, J)
        m = masses[i]
        for a in range(6):
            # (10) M = sum m J^T J; h = sum m J^T (J' q'); gravity: pendulum of (7)
            Q[a] -= m * (J[0, a] * b[0] + J[1, a] * b[1] + (J[2, a] * (b[2] + g)))
            for c in range(a, 6):
                M[a, c] += m * (J[0, a] * J[0, c] + J[1, a] * J[1, c] + J[2, a] * J[2, c])
        v0 = 0.0
        v1 = 0.0
        v2 = 0.0
        for c in range(6):
            v0 += J[0, c] * qd[c]
            v1 += J[1, c] * qd[c]
            v2 += J[2, c] * qd[c]
        kin += 0.5 * m * (v0 * v0 + v1 * v1 + v2 * v2)
        pot += m * g * pos[2]
    for a in range(6):
        for c in range(a):
            M[a, c] = M[c, a]

    a2 = P[_P_A2]
    d1 = z + a2 * th
    df = z - (L - a2) * th
    d1d = zd + a2 * thd
    dfd = zd - (L - a2) * thd
    f1 = -P[_P_K1] * d1 - P[_P_C1] * d1d        # (11)-(15): spring + damper, rear
    ff = -P[_P_KF] * df - P[_P_CF] * dfd         # front pair
    pre = P[_P_M2] * g                           # static preload, z = 0 at rest
    Q[2] += f1 + ff + pre
    Q[5] += a2 * f1 - (L - a2) * ff
    Q[4] -= P[_P_CR] * phid                      # (14) roll damping c55 b^2
    pot += 0.5 * P[_P_K1] * d1 * d1 + 0.5 * P[_P_KF] * df * df - pre * z

    # speed governor (limit 15 m/s, max 73 N m) with resistance feed-forward
    res = P[_P_CRR] * P[_P_MTOT] * g * math.tanh(u / 0.1) + P[_P_AERO] * u * abs(u)
    tq = P[_P_RW] * res + P[_P_KGOV] * (P[_P_VSET] - u)
    tq = min(max(tq, 0.0), P[_P_TMAX])
    fx = tq / P[_P_RW] - res
    Q[0] += fx * cp
    Q[1] += fx * sp

    # roll PID toward the balance lean (the paper's STC/PID, read as direct tilt control)
    kb = u * u * math.tan(delta) / (g * L)
    phi_ref = -math.atan(kb)
    phid_ref = -(u * u * deltad / (math.cos(delta) ** 2 * g * L)) / (1.0 + kb * kb)
    tau = 0.0
    if P[_P_TILT_ON] != 0.0:
        tau = (P[_P_KP] * (phi_ref - phi) + P[_P_KI] * s[12]
               + P[_P_KD] * (phid_ref - phid))
    Q[4] += tau

    # no-slip constraints A q' = 0 and their derivative A q'' = -A' q'
    A = np.zeros((2, 6))
    A[0, 0] = -sp
    A[0, 1] = cp
    spd = math.sin(psi + delta)
    cpd = math.cos(psi + delta)
    A[1, 0] = -spd
    A[1, 1] = cpd
    A[1, 3] = L * math.cos(delta)
    adq0 = -psid * u
    adq1 = -(psid + deltad) * (cpd * xd + spd * yd) - L * math.sin(delta) * deltad * psid
    K = np.zeros((8, 8))
    r = np.zeros(8)
    K[:6, :6] = M
    K[:6, 6:] = -A.T
    K[6:, :6] = A
    r[:6] = Q
    r[6] = -adq0
    r[7] = -adq1
    sol = np.linalg.solve(K, r)
    for i in range(6):
        ds[i] = s[6 + i]
        ds[6 + i] = sol[i]
    ds[12] = phi_ref - phi

    # chassis COG (cluster centre) acceleration
    e0 = np.zeros(4)
    pos, b, _ = _point(0, e0, s, P, J)
    acc = J @ sol[:6] + b
    out[0] = delta
    out[1] = tq
    out[2] = tau
    out[3:5] = sol[6:8]
    out[5:8] = acc
    out[8] = -sp * sol[0] + cp * sol[1]          # inertial, includes u psi'
    out[9] = kin + pot
    out[10] = -f1
    out[11] = -ff
    out[12] = phi_ref


_step = lumped.rk4_stepper(_eval)


@numba.njit(cache=True)
def _run(s0: Array, P: Array, kinds: Array, masses: Array, offs: Array, dt: float,
         n_steps: int, n_sub: int):
    """Fixed-step RK4 of (9); samples every ``n_sub`` steps."""
    n_samp = n_steps // n_sub + 1
    S = np.zeros((n_samp, 13))
    diag = np.zeros((n_samp, 13))
    D = np.zeros((n_samp, 13))
    s = s0.copy()
    k = np.zeros((4, 13))
    out = np.zeros(13)
    j = 0
    for i in range(n_steps + 1):
        t = i * dt
        if i % n_sub == 0:
            _eval(s, t, k[0], out, P, kinds, masses, offs)
            S[j] = s
            diag[j] = out
            D[j] = k[0]
            j += 1
        if i == n_steps:
            break
        s = _step(s, t, dt, k, out, P, kinds, masses, offs)
    return S[:j], diag[:j], D[:j]


def _rpy_omega(S: Array) -> tuple[Array, Array]:
    """ZYX roll/pitch/yaw of Rz(psi) Rx(phi) Ry(theta) and the world angular velocity."""
    yaw = Rotation.from_euler('z', S[:, 3:4])
    lean = Rotation.from_euler('x', S[:, 4:5])
    rpy = (yaw * lean * Rotation.from_euler('y', S[:, 5:6])).as_euler('xyz')
    # omega = psi' e_z + Rz (phi' e_x + theta' Rx e_y)
    local = S[:, 11, None] * lean.apply([0.0, 1.0, 0.0])
    local[:, 0] += S[:, 10]
    omega = yaw.apply(local)
    omega[:, 2] += S[:, 9]
    return rpy, omega


def simulate(params: FlueParams, scenario: str, speed_mps: float,
             duration_s: float | None = None, dt_s: float = 1e-3,
             sample_rate_hz: float = 100.0, mirror: bool = False) -> VehicleMotion:
    """Run a scenario of seed 002 §4.

    Parameters
    ----------
    params : FlueParams
    scenario : {'accelerate', 'steer', 'accelerate_steer'}
        ``accelerate``: 0 -> ``speed_mps`` at full torque (Figs. 7-8); ``steer``: left,
        centre, right steering at constant ``speed_mps`` (Fig. 9); ``accelerate_steer``:
        both (Fig. 11).
    speed_mps : float
        Set speed (constant speed for ``steer``, top speed otherwise), 0 < v <= 15 m/s.
    duration_s : float, optional
        Default per scenario from the parameters.
    dt_s, sample_rate_hz : float
        RK4 step and output rate (the rate must divide 1/dt_s).
    mirror : bool
        Mirror the steering.

    Returns
    -------
    VehicleMotion
        ``body_roll`` is the roll coordinate phi; ``extra`` has ``pitch``, ``heave``,
        ``engine_torque``, ``energy`` and ``phi_ref``.
    """
    if scenario not in SCENARIOS:
        raise ValueError(f'scenario must be one of {SCENARIOS}, got {scenario!r}')
    if not (math.isfinite(speed_mps) and 0.0 < speed_mps <= params.max_speed_mps):
        raise ValueError(f'speed_mps must be in (0, {params.max_speed_mps}] m/s, got {speed_mps!r}')
    if duration_s is None:
        duration_s = {'accelerate': params.accelerate_duration_s, 'steer': params.steer_duration_s,
                      'accelerate_steer': params.accel_steer_duration_s}[scenario]
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f'duration_s must be > 0, got {duration_s!r}')
    n_sub = lumped.steps_per_sample(dt_s, sample_rate_hz)
    P = _pack(params, scenario, speed_mps, mirror)
    s0 = np.zeros(13)
    s0[6] = speed_mps if scenario == 'steer' else 0.0
    return _motion(params, P, s0, duration_s, dt_s, n_sub)


def _motion(params: FlueParams, P: Array, s0: Array, duration_s: float, dt_s: float,
            n_sub: int) -> VehicleMotion:
    kinds, masses, offs = _clusters(params)
    S, diag, D = _run(s0, P, kinds, masses, offs, dt_s, int(round(duration_s / dt_s)), n_sub)
    t = np.arange(len(S), dtype=np.float64) * (n_sub * dt_s)
    rpy, omega = _rpy_omega(S)
    g = params.gravity_mps2
    speed = np.cos(S[:, 3]) * S[:, 6] + np.sin(S[:, 3]) * S[:, 7]
    # normal forces: wheel weight + spring/damper + static preload share; the front pair
    # splits by the tilt torque (the ground reacts the roll moment there), quasi-static
    m2, L, a2 = params.chassis_mass_kg, params.wheelbase_m, params.chassis_cog_x_m
    n_rear = params.rear_wheel_mass_kg * g + m2 * g * (L - a2) / L + diag[:, 10]
    n_front = 2 * params.front_wheel_mass_kg * g + m2 * g * a2 / L + diag[:, 11]
    dn = diag[:, 2] / params.front_half_track_m
    normal = np.clip(np.column_stack([0.5 * (n_front + dn), 0.5 * (n_front - dn), n_rear]),
                     0.0, None)
    cd = np.cos(diag[:, 0])
    lat = np.column_stack([0.5 * cd * diag[:, 4], 0.5 * cd * diag[:, 4], diag[:, 3]])
    body = BodyMotion('body', orientation_rpy=rpy, angular_velocity=omega,
                      acceleration=diag[:, 5:8].copy())
    return VehicleMotion(
        model='flue', t=t, imus=(body,), tilt_angle=S[:, 4].copy(), tilt_rate=S[:, 10].copy(),
        steering=diag[:, 0].copy(), speed=speed, position=S[:, 0:2].copy(), yaw=S[:, 3].copy(),
        body_names=('body',), body_roll=S[:, 4:5].copy(), body_roll_rate=S[:, 10:11].copy(),
        tire_names=('front_left', 'front_right', 'rear'), tire_normal_force=normal,
        tire_lateral_force=lat, tilt_torque=diag[:, 2].copy(),
        lateral_acceleration=diag[:, 8].copy(),
        extra={'pitch': S[:, 5].copy(), 'heave': S[:, 2].copy(), 'engine_torque': diag[:, 1].copy(),
               'energy': diag[:, 9].copy(), 'phi_ref': diag[:, 12].copy(),
               'longitudinal_acceleration': np.cos(S[:, 3]) * D[:, 6] + np.sin(S[:, 3]) * D[:, 7]},
    )


def free_response(params: FlueParams, speed_mps: float, delta_rad: float, phi0_rad: float,
                  z0_m: float, theta0_rad: float, duration_s: float,
                  dt_s: float = 1e-3) -> VehicleMotion:
    """Inputs off (no engine torque, no tilting torque, no resistances): the free motion
    of (9) from an initial lean, heave and pitch, at constant steering ``delta_rad``.

    With zero damping the energy ``extra['energy']`` (T + U) must stay constant.
    """
    P = _pack(params, 'steer', speed_mps, False, tilt_on=False, inputs_on=False)
    P[_P_T1:_P_T4 + 1] = (-1e6, 1e6, 2e6, 3e6)     # delta = amplitude from t = 0
    P[_P_DA] = delta_rad
    s0 = np.zeros(13)
    s0[2], s0[4], s0[5] = z0_m, phi0_rad, theta0_rad
    s0[6] = speed_mps
    s0[9] = speed_mps * math.tan(delta_rad) / params.wheelbase_m   # consistent with A q' = 0
    return _motion(params, P, s0, duration_s, dt_s, 1)


def linear_matrices(params: FlueParams) -> tuple[Array, Array, Array]:
    """M, C, K of (9)-(15) linearized at rest upright (q = 0, q' = 0), by differentiation
    of the implemented generalized forces (K includes the pendulum term K_55 < 0)."""
    kinds, masses, offs = _clusters(params)
    P = _pack(params, 'accelerate', 1.0, False, tilt_on=False, inputs_on=False)
    P[_P_KGOV] = 0.0

    def gen_force(s: Array) -> tuple[Array, Array]:
        Mm = np.zeros((6, 6))
        Q = np.zeros(6)
        J = np.zeros((3, 6))
        for i in range(len(masses)):
            _, b, _ = _point(int(kinds[i]), offs[i], s, P, J)
            Mm += masses[i] * (J.T @ J)
            Q += masses[i] * (J[2, :] * (-params.gravity_mps2))
        a2, L = P[_P_A2], P[_P_L]
        d1, df = s[2] + a2 * s[5], s[2] - (L - a2) * s[5]
        d1d, dfd = s[8] + a2 * s[11], s[8] - (L - a2) * s[11]
        f1 = -P[_P_K1] * d1 - P[_P_C1] * d1d
        ff = -P[_P_KF] * df - P[_P_CF] * dfd
        Q[2] += f1 + ff + P[_P_M2] * params.gravity_mps2
        Q[5] += a2 * f1 - (L - a2) * ff
        Q[4] -= P[_P_CR] * s[10]
        return Mm, Q

    s = np.zeros(13)
    M, _ = gen_force(s)
    K = np.zeros((6, 6))
    C = np.zeros((6, 6))
    eps = 1e-6
    for j in range(6):
        sp_, sm_ = s.copy(), s.copy()
        sp_[j] += eps
        sm_[j] -= eps
        K[:, j] = -(gen_force(sp_)[1] - gen_force(sm_)[1]) / (2 * eps)
        sp_, sm_ = s.copy(), s.copy()
        sp_[6 + j] += eps
        sm_[6 + j] -= eps
        C[:, j] = -(gen_force(sp_)[1] - gen_force(sm_)[1]) / (2 * eps)
    return M, C, K
