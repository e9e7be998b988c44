r"""The IPM diamond vehicle of seed 000 as a planar multibody system (Fig. 7).

::

              m_b2 (driver, frame)            paper frame: x to the LEFT, y up
                 |  J4 (slider on m_b2)
       J5 o---- m_b3 ----o J6
          |              |
     m_b4 |    J1 o      | m_b6     six-link tilting mechanism
          |   m_b1       |          (m_b1, m_b4, m_b3, m_b6, m_b2)
       J2 o--------------o J3
     J7,J8 =  S2   S1   S3  = J9,J10  parallel links + springs
     m_b5 (W2)   m_b8 (W1)   m_b7 (W3)
       right   front+rear     left

The data (Tables I, III-VIII) live in the vehicle file (``data/ipm.yaml``, read by
:mod:`ntv_sim.vehicle`); this module turns them into the
arrays of :mod:`ntv_sim.model.multibody` and offers the checks the paper's model needs:
the initial configuration, the rank-based degrees of freedom, static equilibrium
(Table II), energy, and the six-link kinematics (6)-(13) that the ground-force estimator
shares with the simulator (one source of geometry).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import copy
from dataclasses import dataclass, replace
import hashlib
import math
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import optimize
from scipy.spatial.transform import Rotation
import yaml

from ntv_sim.model import multibody as mb

Array = npt.NDArray[np.float64]
# Tilt limiters as end stops (assumed: a rubber stop that gives 1 deg under ~350 N m, and
# damping near critical for the ~65 kg m^2 tilting body).
TILT_STOP_STIFFNESS_NMPRAD = 2.0e4
TILT_STOP_DAMPING_NMSPRAD = 1.5e3


class ModelDataError(ValueError):
    """A vehicle data file is missing a key or holds an impossible value."""


def _get(d: dict[str, Any], key: str, where: str) -> Any:
    if not isinstance(d, dict) or key not in d:
        raise ModelDataError(f'{where}: missing key {key!r}')
    return d[key]


def _vec2(d: dict[str, Any], key: str, where: str) -> Array:
    v = _get(d, key, where)
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ModelDataError(f'{where}.{key}: expected [x, y], got {v!r}') from None
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ModelDataError(f'{where}.{key}: expected two finite numbers, got {v!r}')
    return a


def _positive(d: dict[str, Any], key: str, where: str, allow_zero: bool = False) -> float:
    v = _get(d, key, where)
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ModelDataError(f'{where}.{key}: expected a number, got {v!r}') from None
    if not np.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        raise ModelDataError(f'{where}.{key}: must be {">=" if allow_zero else ">"} 0, got {x}')
    return x


def _vector(d: dict[str, Any], key: str, where: str, n: int) -> Array:
    v = _get(d, key, where)
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ModelDataError(f'{where}.{key}: expected {n} numbers, got {v!r}') from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ModelDataError(f'{where}.{key}: expected {n} finite numbers, got {v!r}')
    return a


QUATERNION_TOL = 1e-3       # |q| of a mounting within 1 +- 1e-3 (rounded numbers), then normalised


@dataclass(frozen=True)
class ImuMount:
    """Where an IMU sits on its body and how it is turned (vehicle file ``imus``).

    ``position_m``: the sensor's origin in the body frame, REP 103 (x forward, y left,
    z up) from the body's mass centre; ``orientation_xyzw``: the sensor frame relative to
    the body frame (a vector v in sensor axes is R(q) v in body axes), unit norm.
    """

    name: str
    body: str
    position_m: Array             # (3,) m
    orientation_xyzw: Array       # (4,)

    @property
    def rotation(self) -> Rotation:
        """Sensor frame -> body frame."""
        return Rotation.from_quat(self.orientation_xyzw)

    @property
    def paper_point(self) -> Array:
        """The roll-plane offset from the mass centre, paper frame [x left, y up]."""
        return self.position_m[1:]


def _imu_mount(d: Any, where: str, bodies: list[str]) -> ImuMount:
    name = str(_get(d, 'name', where))
    body = _get(d, 'body', where)
    if body not in bodies:
        raise ModelDataError(f'{where}.body: unknown body {body!r}')
    q = _vector(d, 'orientation_xyzw', where, 4)
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_TOL:
        raise ModelDataError(f'{where}.orientation_xyzw: expected a unit quaternion '
                             f'[x, y, z, w], got norm {norm:.6g}')
    return ImuMount(name, str(body), _vector(d, 'position_m', where, 3), q / norm)


@dataclass(frozen=True)
class IpmModel:
    """The IPM roll-plane model: bodies, constraint rows, force elements, as arrays."""

    data: dict[str, Any]
    body_names: tuple[str, ...]
    mass: Array
    inertia: Array
    q0: Array                         # Table III positions, zero angles
    joint_names: tuple[str, ...]
    joint_rows: tuple[tuple[int, ...], ...]  # rows of each joint (tilt drive last)
    # constraint rows (multibody.ConstraintRows): type, bodies i and j, points on each
    row_type: npt.NDArray[np.int64]
    row_bi: npt.NDArray[np.int64]
    row_bj: npt.NDArray[np.int64]
    row_si: Array                     # (nr, 2) m, body i's frame
    row_sj: Array                     # (nr, 2) m, body j's frame
    row_v: Array                      # (nr, 2) LINE normal, ANGLE offset or DIST length
    row_driven: npt.NDArray[np.bool_]
    tilt_row: int                     # the row of J_r,d
    tilt_bodies: npt.NDArray[np.int64]    # (2,) m_b1, m_b2: the bodies of J1
    # suspensions S1-S3 (Tables V, VII)
    spring_names: tuple[str, ...]
    sp_b: npt.NDArray[np.int64]       # (ns, 2) the two bodies of each
    sp_si: Array                      # (ns, 2) m, attachment on the first body
    sp_sj: Array                      # (ns, 2) m, attachment on the second body
    sp_len: Array                     # (ns,) free length, m
    sp_k: Array                       # (ns,) N/m
    sp_c: Array                       # (ns,) N s/m
    # tires W1-W3 (Table VIII)
    tire_names: tuple[str, ...]
    tr_b: npt.NDArray[np.int64]       # (nt,) the body of each
    tr_s: Array                       # (nt, 2) rim point P, m
    tr_len: Array                     # (nt,) section height l_o, m
    tr_k: Array                       # (nt,) N/m
    tr_c: Array                       # (nt,) N s/m
    gravity: float                    # m/s^2
    imus: tuple[ImuMount, ...]        # the IMU mountings (vehicle file ``imus``)

    @property
    def n_bodies(self) -> int:
        return len(self.body_names)

    @property
    def total_mass(self) -> float:
        return float(self.mass.sum())

    @property
    def minv(self) -> Array:
        return 1.0 / np.repeat(np.stack([self.mass, self.mass, self.inertia], 1), 1).ravel()

    def body(self, name: str) -> int:
        return self.body_names.index(name)

    def imu(self, name: str) -> ImuMount:
        for m in self.imus:
            if m.name == name:
                return m
        raise ModelDataError(f'no IMU named {name!r} (vehicle file imus)')

    def rows(self, free_tilt: bool = False) -> mb.ConstraintRows:
        """The constraint rows for the kernels; ``free_tilt`` drops J_r,d."""
        keep = np.ones(len(self.row_type), bool)
        if free_tilt:
            keep[self.tilt_row] = False
        return mb.ConstraintRows(self.row_type[keep], self.row_bi[keep], self.row_bj[keep],
                                 self.row_si[keep], self.row_sj[keep], self.row_v[keep],
                                 self.row_driven[keep], self.minv)

    def force_elements(self, undamped: bool = False, strut_friction_n: Array | None = None,
                       tilt_stop: bool = False) -> mb.ForceElements:
        """The force elements for the kernels.

        ``strut_friction_n``: Coulomb friction of each suspension (the joint_friction
        effect). ``tilt_stop``: the tilt limiters as end stops (free J_r,d only).
        """
        z = 0.0 if undamped else 1.0
        friction = (np.zeros(len(self.sp_len)) if strut_friction_n is None
                    else np.asarray(strut_friction_n, float))
        stop = (np.array([self.tilt_limit_rad, TILT_STOP_STIFFNESS_NMPRAD,
                          TILT_STOP_DAMPING_NMSPRAD]) if tilt_stop else np.zeros(3))
        return mb.ForceElements(
            self.mass, self.gravity,
            mb.Springs(self.sp_b, self.sp_si, self.sp_sj, self.sp_len, self.sp_k,
                       self.sp_c * z, friction),
            mb.Tires(self.tr_b, self.tr_s, self.tr_len, self.tr_k, self.tr_c * z),
            self.tilt_bodies, stop)

    @property
    def tilt_limit_rad(self) -> float:
        return float(self.data['tilt_limit_rad'])

    def check_tilt(self, theta_d: float) -> float:
        """``theta_d`` if it is within the tilt limiters, else a ModelDataError with the
        range (no equilibrium exists beyond them: the body rests on a limiter)."""
        lim = self.tilt_limit_rad
        if not (math.isfinite(theta_d) and -lim <= theta_d <= lim):
            raise ModelDataError(f'theta_d {theta_d} rad: expected a finite angle within the '
                                 f"tilt limiter's range [{-lim}, {lim}] rad (vehicle data "
                                 f'tilt_limit_rad)')
        return theta_d

    @property
    def side_tires(self) -> list[int]:
        """The tires off the centre line (the side wheels W2, W3), by their rim points at
        the Table III positions."""
        x = self.q0[3 * self.tr_b] + self.tr_s[:, 0]
        half = 0.5 * float(self.data['layout']['track_w_m'])
        return [i for i in range(len(self.tire_names)) if abs(x[i]) > 0.25 * half]

    def with_body(self, name: str, mass_kg: float | None = None,
                  inertia_kgm2: float | None = None) -> IpmModel:
        """A copy with one body's mass or inertia changed (effects, sensitivity)."""
        data = yaml.safe_load(yaml.safe_dump(self.data))
        for b in data['bodies']:
            if b['name'] == name:
                if mass_kg is not None:
                    b['mass_kg'] = mass_kg
                if inertia_kgm2 is not None:
                    b['inertia_kgm2'] = inertia_kgm2
                break
        else:
            raise ModelDataError(f'no body named {name!r}')
        return build(data)

    def with_mass_centre_shift(self, body: str, dx_m: float) -> IpmModel:
        """A copy with a body's mass centre moved by dx (its own frame, paper x), every
        point of the body staying where it is: the body-fixed offsets of its joints,
        springs, tires and IMUs all change by -dx (the driver_lean effect)."""
        data = copy.deepcopy(self.data)
        for b in data['bodies']:
            if b['name'] == body:
                b['position'] = [b['position'][0] + dx_m, b['position'][1]]
        for group in ('joints', 'suspensions'):
            for e in data[group]:
                for side, key in zip(e['bodies'], ('point_i', 'point_j')):
                    if side == body:
                        e[key] = [e[key][0] - dx_m, e[key][1]]
        for e in data['tires']:
            if e['body'] == body:
                e['point'] = [e['point'][0] - dx_m, e['point'][1]]
        for e in data['imus']:                  # REP 103 y is paper x
            if e['body'] == body:
                e['position_m'] = [e['position_m'][0], e['position_m'][1] - dx_m,
                                   e['position_m'][2]]
        return build(data)


def build(data: dict[str, Any]) -> IpmModel:
    """Turn the validated data dictionary into model arrays."""
    if not isinstance(data, dict):
        raise ModelDataError('vehicle data: expected a mapping at the top level')
    gravity = _positive(data, 'gravity_mps2', 'vehicle data')
    bodies = _get(data, 'bodies', 'vehicle data')
    names: list[str] = []
    mass, inertia, pos = [], [], []
    for k, b in enumerate(bodies):
        where = f'bodies[{k}]'
        names.append(str(_get(b, 'name', where)))
        mass.append(_positive(b, 'mass_kg', where))
        inertia.append(_positive(b, 'inertia_kgm2', where))
        pos.append(_vec2(b, 'position', where))
    if len(set(names)) != len(names):
        raise ModelDataError('bodies: names must be unique')
    n = len(names)
    q0 = np.zeros(3 * n)
    for k, p in enumerate(pos):
        q0[3 * k:3 * k + 2] = p

    def body_index(name: Any, where: str) -> int:
        if name not in names:
            raise ModelDataError(f'{where}: unknown body {name!r}')
        return names.index(name)

    def pair(d: dict[str, Any], where: str) -> tuple[int, int]:
        bs = _get(d, 'bodies', where)
        if not isinstance(bs, list) or len(bs) != 2:
            raise ModelDataError(f'{where}.bodies: expected [body_i, body_j]')
        i, j = body_index(bs[0], where), body_index(bs[1], where)
        if i == j:
            raise ModelDataError(f'{where}.bodies: a joint needs two different bodies')
        return i, j

    rows: list[tuple[int, int, int, Array, Array, Array, bool]] = []
    joint_names: list[str] = []
    joint_rows: list[tuple[int, ...]] = []
    joints = _get(data, 'joints', 'vehicle data')
    for k, jd in enumerate(joints):
        where = f'joints[{k}]'
        name = str(_get(jd, 'name', where))
        typ = _get(jd, 'type', where)
        i, j = pair(jd, where)
        si, sj = _vec2(jd, 'point_i', where), _vec2(jd, 'point_j', where)
        start = len(rows)
        zero = np.zeros(2)
        if typ == 'revolute':
            rows += [(mb.POINT_X, i, j, si, sj, zero, False),
                     (mb.POINT_Y, i, j, si, sj, zero, False)]
        elif typ in ('translational', 'revolute_translational'):
            axis = _vec2(jd, 'axis_i', where)
            norm = np.hypot(*axis)
            if norm == 0:
                raise ModelDataError(f'{where}.axis_i: must not be zero')
            normal = np.array([-axis[1], axis[0]]) / norm
            rows.append((mb.LINE, i, j, si, sj, normal, False))
            if typ == 'translational':
                rows.append((mb.ANGLE, i, j, si, sj, zero, False))
        elif typ == 'revolute_revolute':
            pi_ = q0[3 * i:3 * i + 2] + si
            pj = q0[3 * j:3 * j + 2] + sj
            rows.append((mb.DIST, i, j, si, sj, np.array([np.hypot(*(pj - pi_)), 0.0]), False))
        else:
            raise ModelDataError(f'{where}.type: unknown joint type {typ!r}')
        joint_names.append(name)
        joint_rows.append(tuple(range(start, len(rows))))
    tilt = _get(data, 'tilt_joint', 'vehicle data')
    ti, tj = pair(tilt, 'tilt_joint')
    tilt_row = len(rows)
    rows.append((mb.ANGLE, ti, tj, np.zeros(2), np.zeros(2), np.zeros(2), True))
    joint_names.append(str(_get(tilt, 'name', 'tilt_joint')))
    joint_rows.append((tilt_row,))

    springs = _get(data, 'suspensions', 'vehicle data')
    sp = []
    for k, s in enumerate(springs):
        where = f'suspensions[{k}]'
        sp.append((str(_get(s, 'name', where)), pair(s, where), _vec2(s, 'point_i', where),
                   _vec2(s, 'point_j', where), _positive(s, 'length_m', where),
                   _positive(s, 'stiffness_npm', where),
                   _positive(s, 'damping_nspm', where, allow_zero=True)))
    tires = _get(data, 'tires', 'vehicle data')
    tr = []
    for k, t in enumerate(tires):
        where = f'tires[{k}]'
        tr.append((str(_get(t, 'name', where)), body_index(_get(t, 'body', where), where),
                   _vec2(t, 'point', where), _positive(t, 'section_height_m', where),
                   _positive(t, 'stiffness_npm', where),
                   _positive(t, 'damping_nspm', where, allow_zero=True)))
    imus = tuple(_imu_mount(d, f'imus[{k}]', names)
                 for k, d in enumerate(_get(data, 'imus', 'vehicle data')))
    if len({m.name for m in imus}) != len(imus):
        raise ModelDataError('imus: names must be unique')

    return IpmModel(
        data=data, body_names=tuple(names), mass=np.array(mass), inertia=np.array(inertia),
        q0=q0, joint_names=tuple(joint_names), joint_rows=tuple(joint_rows),
        row_type=np.array([r[0] for r in rows], np.int64),
        row_bi=np.array([r[1] for r in rows], np.int64),
        row_bj=np.array([r[2] for r in rows], np.int64),
        row_si=np.array([r[3] for r in rows]), row_sj=np.array([r[4] for r in rows]),
        row_v=np.array([r[5] for r in rows]),
        row_driven=np.array([r[6] for r in rows], np.bool_),
        tilt_row=tilt_row, tilt_bodies=np.array([ti, tj], np.int64),
        spring_names=tuple(s[0] for s in sp), sp_b=np.array([s[1] for s in sp], np.int64),
        sp_si=np.array([s[2] for s in sp]), sp_sj=np.array([s[3] for s in sp]),
        sp_len=np.array([s[4] for s in sp]), sp_k=np.array([s[5] for s in sp]),
        sp_c=np.array([s[6] for s in sp]),
        tire_names=tuple(t[0] for t in tr), tr_b=np.array([t[1] for t in tr], np.int64),
        tr_s=np.array([t[2] for t in tr]), tr_len=np.array([t[3] for t in tr]),
        tr_k=np.array([t[4] for t in tr]), tr_c=np.array([t[5] for t in tr]),
        gravity=gravity, imus=imus)


# ----------------------------------------------------------------------------- checks

def joint_gaps(model: IpmModel, q: Array | None = None) -> dict[str, float]:
    """Residual of each joint's equations at q (default: Table III/IV at t = 0), in m/rad."""
    q = model.q0 if q is None else q
    phi, _, _, _ = mb.constraints(q, np.zeros_like(q), np.zeros(3), model.rows(), False)
    return {name: float(np.abs(phi[list(r)]).max()) for name, r in
            zip(model.joint_names, model.joint_rows)}


def jacobian(model: IpmModel, q: Array, free_tilt: bool = False) -> Array:
    """Dense Phi_q (rows x 3n), for rank checks and tests."""
    rows = model.rows(free_tilt)
    _, jc, _, _ = mb.constraints(q, np.zeros_like(q), np.zeros(3), rows, False)
    dense = np.zeros((jc.shape[0], q.size))
    for k in range(jc.shape[0]):
        dense[k, 3 * rows.body_i[k]:3 * rows.body_i[k] + 3] += jc[k, 0]
        dense[k, 3 * rows.body_j[k]:3 * rows.body_j[k] + 3] += jc[k, 1]
    return dense


def degrees_of_freedom(model: IpmModel, q: Array | None = None,
                       free_tilt: bool = False) -> int:
    """3n minus the numerical rank of Phi_q (Gruebler count checked by the rank)."""
    q = model.q0 if q is None else q
    return q.size - int(np.linalg.matrix_rank(jacobian(model, q, free_tilt), tol=1e-9))


def mass_centre(model: IpmModel, q: Array) -> Array:
    """System mass centre [x, y] (paper frame, m); q may be (3n,) or (N, 3n)."""
    q = np.asarray(q)
    xy = q.reshape(q.shape[:-1] + (model.n_bodies, 3))[..., :2]
    return np.einsum('...bk,b->...k', xy, model.mass) / model.total_mass


def energy(model: IpmModel, q: Array, qd: Array, road_y: Array | None = None) -> float:
    """Kinetic + gravitational + elastic (suspensions, tires) energy, J."""
    qb = q.reshape(-1, 3)
    vb = qd.reshape(-1, 3)
    ke = 0.5 * float(np.sum(model.mass * (vb[:, 0] ** 2 + vb[:, 1] ** 2))
                     + np.sum(model.inertia * vb[:, 2] ** 2))
    pe = model.gravity * float(np.sum(model.mass * qb[:, 1]))
    for e in range(len(model.sp_len)):
        i, j = model.sp_b[e]
        pi_ = qb[i, :2] + _rotate(qb[i, 2], model.sp_si[e])
        pj = qb[j, :2] + _rotate(qb[j, 2], model.sp_sj[e])
        pe += 0.5 * model.sp_k[e] * (np.hypot(*(pj - pi_)) - model.sp_len[e]) ** 2
    ry = np.zeros(len(model.tr_b)) if road_y is None else road_y
    for w in range(len(model.tr_b)):
        b = model.tr_b[w]
        yp = qb[b, 1] + _rotate(qb[b, 2], model.tr_s[w])[1]
        comp = model.tr_len[w] - (yp - ry[w])
        if comp > 0:
            pe += 0.5 * model.tr_k[w] * comp ** 2
    return ke + pe


def _rotate(psi: float, v: Array) -> Array:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


@dataclass(frozen=True)
class Equilibrium:
    """Static equilibrium of the roll-plane model at a fixed theta_d."""

    q: Array
    lam: Array
    com: Array
    tire_normal_n: dict[str, float]
    suspension_force_n: dict[str, float]   # compression positive
    driving_torque_nm: float               # torque of J_r,d on m_b1
    max_constraint_violation: float
    max_force_residual: float


_EQUILIBRIUM_CACHE: dict[tuple, Equilibrium] = {}
_EQUILIBRIUM_CACHE_SIZE = 256


def model_key(model: IpmModel) -> bytes:
    """A digest of every array and number of the multibody model (what the equilibrium
    and the estimator's kinematics table depend on)."""
    h = hashlib.blake2b(digest_size=20)
    for a in (model.mass, model.inertia, model.q0, model.row_type, model.row_bi,
              model.row_bj, model.row_si, model.row_sj, model.row_v, model.row_driven,
              model.sp_b, model.sp_si, model.sp_sj, model.sp_len, model.sp_k, model.sp_c,
              model.tr_b, model.tr_s, model.tr_len, model.tr_k, model.tr_c,
              model.tilt_bodies, np.array([model.gravity])):
        arr = np.ascontiguousarray(a)
        h.update(str(arr.dtype).encode() + str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.digest()


def _copy_equilibrium(e: Equilibrium) -> Equilibrium:
    return replace(e, q=e.q.copy(), lam=e.lam.copy(), com=e.com.copy(),
                   tire_normal_n=dict(e.tire_normal_n),
                   suspension_force_n=dict(e.suspension_force_n))


def equilibrium(model: IpmModel, theta_d: float = 0.0, road_height_m: float = 0.0,
                q_extra: Array | None = None, lateral_n: float = 0.0) -> Equilibrium:
    """Solve Q(q) - Phi_q^T lam = 0, Phi(q) = 0 with the chassis x pinned at 0.

    ``q_extra`` adds constant generalised forces (e.g. the lateral gravity component on
    a banked road) and ``lateral_n`` a total lateral ground force shared by the tires.
    Results are cached per (model arrays, inputs): the simulator and the gap diagnosis
    ask for the same equilibrium hundreds of times. Each call returns its own copies.
    """
    key, args = _equilibrium_key(model, theta_d, road_height_m, q_extra, lateral_n)
    hit = _EQUILIBRIUM_CACHE.get(key)
    if hit is None:
        hit = _store(key, _solve_equilibrium(*args))
    return _copy_equilibrium(hit)


EquilibriumArgs = tuple[IpmModel, float, float, Array, float]


def equilibria(calls: Sequence[tuple[IpmModel, float, float, Array | None, float]],
               integrate_many: Callable[[list[tuple[Any, ...]]], list[Any]]) -> None:
    """Put the equilibria of ``calls`` (the arguments of :func:`equilibrium` each) into its
    cache, the dynamic relaxations of those not there through ``integrate_many``
    (:func:`.multibody.integrate` of each call of a list, side by side, the same numbers;
    None where it did not integrate one). One not found here is left to
    :func:`equilibrium`, which finds it alone or says why not, where it is asked for."""
    todo: dict[tuple[Any, ...], EquilibriumArgs] = {}
    for call in calls:
        key, args = _equilibrium_key(*call)
        _, theta_d, _, extra, lateral_n = args
        if key not in _EQUILIBRIUM_CACHE and _relaxes(theta_d, extra, lateral_n):
            todo[key] = args
    runs = integrate_many([_relaxation(*args) for args in todo.values()]) if todo else []
    for (key, args), run in zip(todo.items(), runs):
        if run is not None:
            try:
                _store(key, _solve_equilibrium(*args, relaxed=run.q))
            except ValueError:
                pass


def _equilibrium_key(model: IpmModel, theta_d: float, road_height_m: float,
                     q_extra: Array | None, lateral_n: float
                     ) -> tuple[tuple[Any, ...], EquilibriumArgs]:
    extra = np.zeros(model.q0.size) if q_extra is None else np.asarray(q_extra, float)
    key = (model_key(model), float(theta_d), float(road_height_m), extra.tobytes(),
           float(lateral_n))
    return key, (model, float(theta_d), float(road_height_m), extra, float(lateral_n))


def _store(key: tuple[Any, ...], e: Equilibrium) -> Equilibrium:
    if len(_EQUILIBRIUM_CACHE) >= _EQUILIBRIUM_CACHE_SIZE:
        _EQUILIBRIUM_CACHE.pop(next(iter(_EQUILIBRIUM_CACHE)))
    _EQUILIBRIUM_CACHE[key] = e
    return e


def _relaxes(theta_d: float, q_extra: Array, lateral_n: float) -> bool:
    """Whether the equilibrium starts from a dynamic relaxation (a load or a tilt)."""
    return not (theta_d == 0.0 and lateral_n == 0.0 and not np.any(q_extra))


def _relaxation(model: IpmModel, theta_d: float, road_height_m: float, q_extra: Array,
                lateral_n: float) -> tuple[Any, ...]:
    """The :func:`.multibody.integrate` call of a dynamic relaxation to the neighbourhood
    of a loaded equilibrium.

    From the untilted, unloaded equilibrium, theta_d and the loads are ramped in over
    1 s (smoothstep) and the damped model is integrated for 4 s more. Following the
    motion keeps the linkage on its physical assembly branch, where a Newton solve from
    the untilted configuration can jump to the mirrored branch of the parallel links;
    the least-squares solve then only polishes.
    """
    base = equilibrium(model, 0.0, road_height_m)
    h, ramp_s, hold_s = 1e-3, 1.0, 4.0
    n = int(round((ramp_s + hold_s) / h))
    t = np.arange(2 * n + 1) * (h / 2)
    u = np.clip(t / ramp_s, 0.0, 1.0)
    w = u * u * (3 - 2 * u)
    wd = 6 * u * (1 - u) / ramp_s
    wdd = (6 - 12 * u) / ramp_s ** 2 * (t < ramp_s)
    theta = np.column_stack([theta_d * w, theta_d * wd, theta_d * wdd])
    nt = len(model.tr_b)
    road = np.full((t.size, nt), float(road_height_m))
    tables = mb.InputTables(theta, road, np.zeros((t.size, nt)), lateral_n * w,
                            np.zeros(t.size))
    return (base.q, np.zeros(model.q0.size), h, n, n, tables, np.ascontiguousarray(q_extra),
            model.rows(), model.force_elements())


def _solve_equilibrium(model: IpmModel, theta_d: float, road_height_m: float,
                       q_extra: Array, lateral_n: float, relaxed: Array | None = None
                       ) -> Equilibrium:
    """Solve Q(q) - Phi_q^T lam = 0, Phi(q) = 0 with the chassis x pinned at 0.

    ``road_height_m`` is the level of a flat road in the paper frame (the tables do not
    print where the road is; 0 puts it at the frame's origin).

    Nothing in the roll plane resists a lateral shift of the whole vehicle (the tire model
    has no lateral stiffness), so the x-balance is identically zero and x is free; pinning
    x of m_b1 removes that one null direction.
    """
    rows = model.rows()
    forces = model.force_elements()
    n3 = model.q0.size
    nt = len(model.tr_b)
    drive = np.array([theta_d, 0.0, 0.0])
    inputs = mb.Inputs(np.full(nt, float(road_height_m)), np.zeros(nt), lateral_n, 0.0, q_extra)
    if not _relaxes(theta_d, q_extra, lateral_n):
        x0 = model.q0.copy()
        x0[1::3] += road_height_m
    elif relaxed is not None:      # the relaxation's end state, integrated elsewhere
        x0 = relaxed
    else:
        x0 = mb.integrate(*_relaxation(model, theta_d, road_height_m, q_extra, lateral_n)).q
    zero_v = np.zeros(n3)

    def residual(z: Array) -> Array:
        q, lam = z[:n3], z[n3:]
        qf, _, _ = mb.forces(q, zero_v, forces, inputs)
        phi, jc, _, _ = mb.constraints(q, zero_v, drive, rows, False)
        jtl = mb._jt_times(jc, rows.body_i, rows.body_j, lam, n3)
        scale = model.total_mass * model.gravity
        return np.concatenate([(qf - jtl) / scale, phi, [q[0] - 0.0]])

    z0 = np.concatenate([x0, np.zeros(len(rows.kind))])
    sol = optimize.least_squares(residual, z0, xtol=1e-15, ftol=1e-15, gtol=1e-15,
                                 method='lm', max_nfev=20000)
    q, lam = sol.x[:n3], sol.x[n3:]
    q, _, viol = mb.project(q, zero_v, drive, rows, 3)
    res = residual(np.concatenate([q, lam]))
    _, fn, _ = mb.forces(q, zero_v, forces, inputs)
    spring = {}
    qb = q.reshape(-1, 3)
    for e, name in enumerate(model.spring_names):
        i, j = model.sp_b[e]
        pi_ = qb[i, :2] + _rotate(qb[i, 2], model.sp_si[e])
        pj = qb[j, :2] + _rotate(qb[j, 2], model.sp_sj[e])
        spring[name] = float(model.sp_k[e] * (model.sp_len[e] - np.hypot(*(pj - pi_))))
    torque = constraint_torque_on_chassis(model, q, lam)
    return Equilibrium(
        q=q, lam=lam, com=mass_centre(model, q),
        tire_normal_n={n: float(f) for n, f in zip(model.tire_names, fn)},
        suspension_force_n=spring, driving_torque_nm=torque,
        max_constraint_violation=float(viol),
        max_force_residual=float(np.abs(res[:n3]).max() * model.total_mass * model.gravity))


def reaction(model: IpmModel, q: Array, lam: Array, joint: str, body: str) -> Array:
    """Generalised force [F_x, F_y, N] that joint k exerts on a body: -Phi_q^T lam_km (4)-(5)."""
    k = model.joint_names.index(joint)
    b = model.body(body)
    rows = model.rows()
    _, jc, _, _ = mb.constraints(q, np.zeros_like(q), np.zeros(3), rows, False)
    out = np.zeros(3)
    for r in model.joint_rows[k]:
        if rows.body_i[r] == b:
            out -= jc[r, 0] * lam[r]
        if rows.body_j[r] == b:
            out -= jc[r, 1] * lam[r]
    return out


def constraint_torque_on_chassis(model: IpmModel, q: Array, lam: Array) -> float:
    """Torque of the driving constraint J_r,d on m_b1 (seed 000 Figs. 23-24), N m."""
    return float(reaction(model, q, lam, model.joint_names[-1],
                          model.body_names[model.tilt_bodies[0]])[2])


def reaction_history(model: IpmModel, q: Array, lam: Array, joint: str, body: str) -> Array:
    """:func:`reaction` at every sample: q (N, 3n), lam (N, rows) -> (N, 3), one compiled call."""
    k = model.joint_names.index(joint)
    b = model.body(body)
    rows = model.rows()
    q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
    lam = np.ascontiguousarray(np.atleast_2d(lam), dtype=float)
    sel = np.array(model.joint_rows[k], np.int64)
    if lam.shape[0] != q.shape[0] or (sel.size and lam.shape[1] <= sel.max()):
        raise ValueError(f'reaction_history: expected lam of shape ({q.shape[0]}, '
                         f'>{sel.max()}), got {lam.shape}')
    return mb.joint_reactions(q, lam, rows, sel, b)
