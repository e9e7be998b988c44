r"""What each IMU reads -> what the estimator's equations take: body axes, reference point.

The paper forms the mass centre's specific force from two IMUs taken to sit at the mass
centre of m_b1 (chassis) and "at the approximated mass center of the other bodies"
(body, on m_b2), axis-aligned. A real IMU sits elsewhere and is turned; the vehicle file
says how (``imus``: ``position_m``, ``orientation_xyzw``, :mod:`ntv_sim.vehicle`). Each
IMU's (N, 10) rows [q xyzw, gyro, specific force] are

1. turned into its body's axes: with R_m the mounting (sensor -> body),
   omega_b = R_m omega_s, f_b = R_m f_s, and the body's orientation R_b = R_s R_m^T;
2. moved to the IMU's reference point r on its body (chassis: m_b1's mass centre; body:
   the mass centre of m_b2..m_b8 at t = 0, Table III, on m_b2), the rigid-body transfer
   f_r = f_b - alpha x d - omega x (omega x d), d = position - r (body axes), omega the
   body-axes gyro and alpha its time derivative (the backward difference, online and
   offline alike, so that both estimate the same numbers).

With the paper's mounting (the default vehicle file) step 1 is the identity and step 2
moves the body IMU by 0.3 mm (its stated -0.1605 m against the -0.1608 m the table gives).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from ntv_sim.vehicle import Vehicle

Array = npt.NDArray[np.float64]


def quaternion_product(a: Array, b: Array) -> Array:
    """Hamilton product a b of (N, 4) and (4,) quaternions [x, y, z, w]: the rotation
    R(a) R(b); the norm of ``a`` is kept (a zero quaternion stays zero)."""
    ax, ay, az, aw = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bx, by, bz, bw = b
    return np.column_stack([aw * bx + ax * bw + ay * bz - az * by,
                            aw * by - ax * bz + ay * bw + az * bx,
                            aw * bz + ax * by - ay * bx + az * bw,
                            aw * bw - ax * bx - ay * by - az * bz])


def _cross(a: Array, b: Array) -> Array:
    """Row-wise a x b of (N, 3) arrays (np.cross costs ~30 us a call on one row: the node
    calls this per sample)."""
    return np.column_stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]])


@dataclass(frozen=True)
class ImuFrame:
    """How one IMU's readings are turned and moved (see the module docstring)."""

    name: str
    mount: Rotation               # sensor axes -> body axes
    lever_m: Array                # (3,) the sensor from its reference point, body axes

    def body_rows(self, rows: Array) -> Array:
        """(N, 10) rows in the body's axes (orientation: the body's)."""
        out = np.array(rows, dtype=float)
        if self.mount.magnitude() == 0.0:
            return out
        m = self.mount.as_matrix()
        out[:, 4:7] = out[:, 4:7] @ m.T
        out[:, 7:10] = out[:, 7:10] @ m.T
        out[:, :4] = quaternion_product(out[:, :4], self.mount.inv().as_quat())
        return out

    def at_reference(self, rows: Array, alpha: Array) -> Array:
        """Body-axes ``rows`` with the specific force moved to the reference point;
        ``alpha`` (N, 3) the body-axes angular acceleration, rad/s^2."""
        if not np.any(self.lever_m):
            return rows
        out = np.array(rows, dtype=float)
        w = out[:, 4:7]
        d = np.broadcast_to(self.lever_m, w.shape)
        out[:, 7:10] -= _cross(alpha, d) + _cross(w, _cross(w, d))
        return out


def reference_point(v: Vehicle, imu: str) -> Array:
    """The reference point of an IMU in its body's axes (REP 103, from the body's mass
    centre): the chassis IMU's is m_b1's mass centre, the body IMU's the mass centre of
    every body but m_b1 at t = 0."""
    m = v.model
    mount = m.imu(imu)
    if imu == 'chassis':
        return np.zeros(3)
    q0 = m.q0.reshape(-1, 3)[:, :2]
    others = np.arange(m.n_bodies) != m.tilt_bodies[0]
    centre = (m.mass[others, None] * q0[others]).sum(0) / m.mass[others].sum()
    rel = centre - q0[m.body(mount.body)]               # paper (x left, y up)
    return np.array([0.0, rel[0], rel[1]])


def frames(v: Vehicle) -> dict[str, ImuFrame]:
    """Both IMUs' frames of a vehicle."""
    out = {}
    for name in ('chassis', 'body'):
        mount = v.model.imu(name)
        out[name] = ImuFrame(name, mount.rotation, mount.position_m - reference_point(v, name))
    return out


def angular_acceleration(omega: Array, t: Array) -> Array:
    """d omega / dt by the backward difference (zero at the first sample), (N, 3)."""
    out = np.zeros_like(omega)
    out[1:] = np.diff(omega, axis=0) / np.diff(t)[:, None]
    return out
