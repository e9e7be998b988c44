r"""Forces from the ground on each tire: seed 000 Appendix F, (F1)-(F19), vectorized.

::

            front P_A (l_a ahead of O)          z forward
                 |                              ^
      P_D -------+-------- P_E   (w apart)      |
      left       P_B (l_ob behind O)  right     +--> x left (paper frame)
                 |
            rear P_C (l_c behind P_B)

The chassis is a massless rigid cross on four equivalent springs (F1)-(F4). With the
friction proportionality (F12)-(F19) every force component of tire i is a multiple of
its normal force F_y,i, so the seven unknowns

    u = [F_yf, F_yr, F_ysl, F_ysr, Delta z, psi, Delta phi]

satisfy seven equations: the four spring laws (F5)-(F8), the vertical balance (F9) and
the two moment balances (F10), (F11). (F10) is bilinear (sum F_y * Delta z); with (F9)
in the system, sum F_y = m a_y exactly, so the product is replaced by m a_y Delta z and
the system is linear: one batched 7 x 7 solve per sample, no iteration.

Readings of the OCR'd text (notes/estimation.md gives the reasons):

* side lever: (F7), (F8), (F11) print ``l_c`` for the side wheels, whose contact points
  lie on the cross at P_B, l_ob behind O. ``side_lever='l_ob'`` (default) uses l_ob;
  ``'l_c'`` keeps the print.
* Delta z is the compression at O (F = k Delta z > 0 under load), so O moves DOWN by
  Delta z; GroundForces.heave (+ up) is -Delta z.
* (F12)-(F19) divide by a_y: every row is multiplied by a_y before it is formed. When
  a_y < ``a_y_min`` (the vehicle is nearly weightless: a jump, a sensor fault) the tires
  carry at most m a_y_min, the model has no meaning, and all forces are set to zero
  (STATUS_NO_LOAD).

``geometry='paper'`` takes the lever arms as the paper writes them: side contacts at
+/- w/2, front and rear on the centre line, M at h_o along the tilted body axis plus
l_mo at theta_m from J1 (F10). ``geometry='exact'`` takes them from the simulator's
static configuration at that theta_d (:mod:`.kinematics`): contact points that move
with camber, J1 that moves with the chassis roll, the exact mass centre.

Negative normal forces: (Appendix F) "If a normal force is negative or zero, its value
is reset as zero." The most negative tire of a sample is lifted: its spring row is
replaced by F_y,i = 0 (the spring of a tire off the ground carries nothing and its
deflection no longer ties the cross), and the sample is solved again; repeated until
no normal force is negative (at most three times). A system that is singular, or whose
solution needs deflections no spring can give (a rollover: two tires left and the
cross would have to rotate freely), is marked STATUS_SINGULAR and its values are left
as NaN for the caller to hold the last valid solution.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_estimation.errors import ConfigError, InputError
from ntv_estimation.kinematics import Kinematics

Array = npt.NDArray[np.float64]
STATUS_OK, STATUS_TIRE_LIFTED, STATUS_NO_LOAD, STATUS_SINGULAR = 0, 1, 2, 3
_K_REF = 1.0e4          # N/m: deflection unknowns are solved as K_REF * deflection (N)
_COND_MAX = 1.0e10
_MAX_DEFLECTION = 0.3   # m or rad: beyond this no spring of the vehicle can follow


@dataclass(frozen=True)
class VehicleParams:
    """Masses, equivalent-spring constants and the 3-D layout the solver needs."""

    mass_kg: float
    gravity_mps2: float
    k_f: float          # front suspension, N/m (half of S1: S1 models front + rear)
    k_r: float
    k_sl: float
    k_sr: float
    k_tf: float         # front tire, N/m (half of W1's K_t)
    k_tr: float
    k_tsl: float
    k_tsr: float
    l_a: float
    l_ob: float
    l_c: float
    w: float
    h_o: float
    psi_f: float
    psi_r: float
    side_lever: str = 'l_ob'

    def __post_init__(self) -> None:
        for name in ('mass_kg', 'gravity_mps2', 'k_f', 'k_r', 'k_sl', 'k_sr', 'k_tf', 'k_tr',
                     'k_tsl', 'k_tsr', 'l_a', 'l_c', 'w', 'h_o'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f'{name} must be a finite number > 0, got {v}')
        if not (np.isfinite(self.l_ob) and self.l_ob >= 0):
            raise ConfigError(f'l_ob must be >= 0, got {self.l_ob}')
        for name in ('psi_f', 'psi_r'):
            v = getattr(self, name)
            if not (np.isfinite(v) and abs(v) < 1.2):
                raise ConfigError(f'{name} must be a finite angle below 1.2 rad, got {v}')
        if self.side_lever not in ('l_ob', 'l_c'):
            raise ConfigError(f"side_lever must be 'l_ob' or 'l_c', got {self.side_lever!r}")

    @property
    def side_arm(self) -> float:
        return self.l_ob if self.side_lever == 'l_ob' else self.l_c


def params_from_model_data(data: dict[str, Any], side_lever: str = 'l_ob') -> VehicleParams:
    """Springs from Tables V-VI, layout from the ``layout`` section of the same file."""
    try:
        susp = {s['name']: s for s in data['suspensions']}
        tires = {t['name']: t for t in data['tires']}
        lay = data['layout']
        mass = float(sum(b['mass_kg'] for b in data['bodies']))
        return VehicleParams(
            mass_kg=mass, gravity_mps2=float(data['gravity_mps2']),
            k_f=0.5 * float(susp['S1']['stiffness_npm']),
            k_r=0.5 * float(susp['S1']['stiffness_npm']),
            k_sl=float(susp['S3']['stiffness_npm']), k_sr=float(susp['S2']['stiffness_npm']),
            k_tf=0.5 * float(tires['W1']['stiffness_npm']),
            k_tr=0.5 * float(tires['W1']['stiffness_npm']),
            k_tsl=float(tires['W3']['stiffness_npm']), k_tsr=float(tires['W2']['stiffness_npm']),
            l_a=float(lay['l_a_m']), l_ob=float(lay['l_ob_m']), l_c=float(lay['l_c_m']),
            w=float(lay['track_w_m']), h_o=float(lay['h_o_m']),
            psi_f=float(lay['psi_f_rad']), psi_r=float(lay['psi_r_rad']),
            side_lever=side_lever)
    except (KeyError, TypeError) as e:
        raise ConfigError(f'vehicle data: missing or malformed entry {e}') from None


def equivalent_springs(p: VehicleParams, kin: Kinematics) -> tuple[Array, Array, Array, Array]:
    """(F1)-(F4): vertical constants of suspension and tire in series, N/m."""
    cb = np.cos(kin.theta_b)
    k_fv = p.k_f * p.k_tf / (p.k_tf + p.k_f * cb)                       # (F1)
    k_rv = p.k_r * p.k_tr / (p.k_tr + p.k_r * cb)                       # (F2)
    k_slv = p.k_sl * p.k_tsl / (p.k_tsl + p.k_sl * np.cos(kin.theta_sl))  # (F3)
    k_srv = p.k_sr * p.k_tsr / (p.k_tsr + p.k_sr * np.cos(kin.theta_sr))  # (F4)
    return k_fv, k_rv, k_slv, k_srv


@dataclass(frozen=True)
class Solution:
    """Per-sample result; forces in the paper frame (x lateral left, y up, z forward)."""

    force: Array          # (N, 4, 3) N, tires front, rear, left, right; (x, y, z)
    spring: Array         # (N, 4) N, F1..F4 (F5)-(F8)
    heave: Array          # (N,) m, Delta z, + compression (O down)
    pitch: Array          # (N,) rad, psi
    roll: Array           # (N,) rad, Delta phi
    contact: Array        # (N, 4) bool
    status: npt.NDArray[np.uint8]   # (N,)
    residual_f9: Array    # (N,) N, |sum F_y - m a_y| of (F9) as printed
    residual_f10: Array   # (N,) N m, (F10) as printed (with sum F_y, not m a_y)
    residual_f11: Array   # (N,) N m


def _lever_terms(p: VehicleParams, kin: Kinematics, geometry: str) -> dict[str, Array]:
    """Lateral tire positions, M position from O2 and the angle of the O2-O leg."""
    if geometry == 'paper':
        n = kin.theta_b.shape
        half = np.full(n, 0.5 * p.w)
        leg = kin.theta_b                                    # (F10) as printed
        x_m = -(p.h_o * np.sin(leg) + kin.l_mo * np.sin(kin.theta_m))
        y_m = p.h_o * np.cos(leg) + kin.l_mo * np.cos(kin.theta_m)
        return {'x': np.stack([np.zeros(n), np.zeros(n), half, -half], -1),
                'x_m': x_m, 'y_m': y_m, 'leg': leg}
    if geometry == 'exact':
        x_m = kin.x_j1 + kin.l_cj_x
        y_m = kin.h_j1 + kin.l_cj_y
        return {'x': np.stack([kin.x_front, kin.x_front, kin.x_left, kin.x_right], -1),
                'x_m': x_m, 'y_m': y_m, 'leg': kin.phi}
    raise ConfigError(f"geometry must be 'paper' or 'exact', got {geometry!r}")


def solve(accel: Array, kin: Kinematics, p: VehicleParams, geometry: str = 'paper',
          a_y_min: float = 0.5) -> Solution:
    """Ground forces for N samples of mass-centre specific force ``accel`` (N, 3).

    ``accel`` is [a_x, a_y, a_z] of Appendix F (lateral left, vertical incl. gravity,
    longitudinal), m/s^2; ``kin`` the kinematics at the same N samples.
    """
    a = np.asarray(accel, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f'accel: expected shape (N, 3), got {a.shape}')
    n = a.shape[0]
    if kin.theta_b.shape != (n,):
        raise InputError(f'kinematics: expected {n} samples, got {kin.theta_b.shape}')
    m = p.mass_kg
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    finite = np.all(np.isfinite(a), 1) & np.isfinite(kin.theta_b)
    no_load = finite & (ay < a_y_min)
    ok = finite & ~no_load
    ay_s = np.where(ok, ay, 1.0)                 # a safe divisor, used only where ok
    ax_s, az_s = np.where(ok, ax, 0.0), np.where(ok, az, 0.0)
    rx, rz = ax_s / ay_s, az_s / ay_s            # (F12)-(F19) ratios, a_y >= a_y_min
    k_fv, k_rv, k_slv, k_srv = equivalent_springs(p, kin)
    sb, cb = np.sin(kin.theta_b), np.cos(kin.theta_b)
    lev = _lever_terms(p, kin, geometry)
    xi = lev['x']
    # spring force per unit normal force, F_i = c_i F_y,i (F5)-(F8) left sides
    c = np.stack([rz * np.sin(p.psi_f) - rx * np.cos(p.psi_f) * sb + np.cos(p.psi_f) * cb,
                  rz * np.sin(p.psi_r) - rx * np.cos(p.psi_r) * sb + np.cos(p.psi_r) * cb,
                  -rx * np.sin(kin.theta_sl) + np.cos(kin.theta_sl),
                  -rx * np.sin(kin.theta_sr) + np.cos(kin.theta_sr)], -1)
    d = np.stack([np.cos(p.psi_f) * cb, np.cos(p.psi_r) * cb, np.cos(kin.theta_sl),
                  np.cos(kin.theta_sr)], -1)
    kv = np.stack([k_fv, k_rv, k_slv, k_srv], -1)
    arm = p.side_arm
    lam = np.array([p.l_a, -(p.l_ob + p.l_c), -arm, -arm])           # pitch levers
    mu = -xi                                                          # roll levers
    A = np.zeros((n, 7, 7))
    b = np.zeros((n, 7))
    for i in range(4):
        # c_i d_i F_y,i - k_i,v (Delta z + lam_i psi + mu_i Delta phi) = 0
        A[:, i, i] = c[:, i] * d[:, i]
        A[:, i, 4] = -kv[:, i] / _K_REF
        A[:, i, 5] = -kv[:, i] * lam[i] / _K_REF
        A[:, i, 6] = -kv[:, i] * mu[:, i] / _K_REF
    A[:, 4, :4] = 1.0                                                 # (F9)
    b[:, 4] = m * ay_s
    lx, ly = kin.l_cj_x, kin.l_cj_y
    A[:, 5, :4] = xi                                                  # (F10)
    A[:, 5, 4] = -(m * ay_s * np.tan(lev['leg']) + m * ax_s) / _K_REF
    A[:, 5, 6] = m * (ay_s * ly + ax_s * lx) / _K_REF
    b[:, 5] = m * ay_s * lev['x_m'] - m * ax_s * lev['y_m']
    A[:, 6, :4] = -lam                                                # (F11)
    A[:, 6, 4] = m * az_s / _K_REF
    A[:, 6, 5] = m * ay_s * kin.l_mo / _K_REF
    A[:, 6, 6] = -m * az_s * lx / _K_REF
    b[:, 6] = m * az_s * lev['y_m']

    active = np.ones((n, 4), bool)
    u = np.full((n, 7), np.nan)
    singular = ~finite.copy()
    todo = ok.copy()
    for _ in range(4):
        idx = np.flatnonzero(todo)
        if idx.size == 0:
            break
        As = A[idx].copy()
        bs = b[idx].copy()
        off = ~active[idx]
        for i in range(4):
            rows = np.flatnonzero(off[:, i])
            As[rows, i, :] = 0.0
            As[rows, i, i] = 1.0
            bs[rows, i] = 0.0
        scale = np.max(np.abs(As), axis=2, keepdims=True)
        As = As / scale
        bs = bs / scale[..., 0]
        cond = np.linalg.cond(As)
        good = np.isfinite(cond) & (cond < _COND_MAX)
        singular[idx[~good]] = True
        gi = idx[good]
        if gi.size:
            u[gi] = np.linalg.solve(As[good], bs[good][..., None])[..., 0]
        fy = u[gi, :4]
        neg = (fy < 0) & active[gi]
        lift = np.any(neg, 1)
        todo = np.zeros(n, bool)
        if np.any(lift):
            rows = gi[lift]
            worst = np.argmin(np.where(neg[lift], fy[lift], np.inf), 1)
            active[rows, worst] = False
            todo[rows] = np.any(active[rows], 1)
            singular[rows[~np.any(active[rows], 1)]] = True
    fy = u[:, :4]
    defl = u[:, 4:] / _K_REF
    bad = singular | np.any(np.abs(defl) > _MAX_DEFLECTION, 1) | ~np.all(np.isfinite(u), 1)
    bad &= ~no_load
    fy = np.where(active, np.clip(fy, 0.0, None), 0.0)
    force = np.stack([fy * rx[:, None], fy, fy * rz[:, None]], -1)
    spring = c * fy
    status = np.full(n, STATUS_OK, np.uint8)
    status[np.any(~active, 1)] = STATUS_TIRE_LIFTED
    status[no_load] = STATUS_NO_LOAD
    force[no_load] = 0.0
    spring[no_load] = 0.0
    defl[no_load] = 0.0
    active[no_load] = False
    status[bad] = STATUS_SINGULAR
    force[bad] = np.nan
    spring[bad] = np.nan
    defl[bad] = np.nan
    # residuals of the equations as printed (sum F_y, not m a_y, in (F10))
    sfy = force[:, :, 1].sum(1)
    r9 = np.abs(sfy - m * np.where(no_load, 0.0, ay))
    dz, ps, dp = defl[:, 0], defl[:, 1], defl[:, 2]
    r10 = (np.sum(xi * force[:, :, 1], 1) + (-sfy * np.tan(lev['leg']) - m * ax_s) * dz
           + m * (ay_s * ly + ax_s * lx) * dp - m * ay_s * lev['x_m'] + m * ax_s * lev['y_m'])
    r11 = (m * az_s * dz + m * ay_s * kin.l_mo * ps - m * az_s * lx * dp
           - force[:, :, 1] @ lam - m * az_s * lev['y_m'])
    r10[no_load] = 0.0
    r11[no_load] = 0.0
    return Solution(force=force, spring=spring, heave=dz, pitch=ps, roll=dp,
                    contact=active & ~bad[:, None], status=status, residual_f9=r9,
                    residual_f10=np.abs(r10), residual_f11=np.abs(r11))
