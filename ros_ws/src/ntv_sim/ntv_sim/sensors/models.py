"""Sensor models: two 3DM-GX1 IMUs, the theta_d potentiometer, steering and odometry.

The IMU quantities follow REP 145: ``linear_acceleration`` is specific force (reads about
+9.81 m/s^2 on z when level at rest), ``angular_velocity`` is in the sensor frame, and
``orientation`` is the sensor frame relative to the gravity-aligned world frame. The
vehicle models hand over world-frame kinematics (:class:`~ntv_sim.model.motion.BodyMotion`);
this module rotates them into each sensor and adds the sensor's errors (the ``sensors``
section of the vehicle file, :mod:`ntv_sim.vehicle`; default the paper's 3DM-GX1 and
potentiometer). The potentiometer reads its calibration's offset + gain theta_d. With
``noise=False`` the outputs are the exact readings: no noise, bias or quantisation.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from ntv_sim import vehicle
from ntv_sim.model.motion import BodyMotion, VehicleMotion
from ntv_sim.model.multibody import zoh_response

Array = npt.NDArray[np.float64]
GRAVITY = 9.81


def imu_spec(spec: dict[str, Any], name: str) -> dict[str, Any]:
    """The error model of one IMU: ``spec['imu']`` (a vehicle file's ``sensors``) with the
    entries of ``spec['imu_overrides'][name]`` in its place (a noise density may be a
    number or one per axis [x, y, z]: the levels estimated from a recording,
    :mod:`ntv_ingest.noise`)."""
    return {**spec['imu'], **spec.get('imu_overrides', {}).get(name, {})}


# Roll, pitch, yaw (N, 3) are the ZYX angles: R = Rz(yaw) Ry(pitch) Rx(roll), which is
# scipy's extrinsic 'xyz' sequence with the angles in the order [roll, pitch, yaw].
RPY = 'xyz'


def rotation_rpy(rpy: Array) -> Array:
    """R = Rz(yaw) Ry(pitch) Rx(roll), (N, 3, 3): sensor frame -> world frame.

    Written out, as :func:`quaternion_rpy` is: scipy's ``Rotation.from_euler`` took 2 ms
    for a 20 s run's 2001 angles, a tenth of the run's simulation."""
    rpy = np.asarray(rpy, float)
    c, s = np.cos(rpy), np.sin(rpy)
    cr, cp, cy = c[..., 0], c[..., 1], c[..., 2]
    sr, sp, sy = s[..., 0], s[..., 1], s[..., 2]
    return np.stack([np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
                     np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
                     np.stack([-sp, cp * sr, cp * cr], -1)], -2)


def quaternion_rpy(rpy: Array) -> Array:
    """Quaternion [x, y, z, w] of the ZYX roll-pitch-yaw angles, (N, 4): q_z(yaw) q_y(pitch)
    q_x(roll), as scipy's ``from_euler('xyz', rpy)`` composes it (the same sign)."""
    rpy = np.asarray(rpy, float)
    c, s = np.cos(0.5 * rpy), np.sin(0.5 * rpy)
    cr, cp, cy = c[..., 0], c[..., 1], c[..., 2]
    sr, sp, sy = s[..., 0], s[..., 1], s[..., 2]
    return np.stack([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy], -1)


def compose_quaternions(p: Array, q: Array) -> Array:
    """The product p q of quaternions [x, y, z, w] (..., 4), scipy's own formula
    (``Rotation.__mul__``'s compose, the same bits for the unit quaternions its Rotation
    holds): its product took 0.9 ms for the 2001 rotations of a 20 s run, measured."""
    cross = np.cross(p[..., :3], q[..., :3])
    return np.stack([p[..., 3] * q[..., 0] + q[..., 3] * p[..., 0] + cross[..., 0],
                     p[..., 3] * q[..., 1] + q[..., 3] * p[..., 1] + cross[..., 1],
                     p[..., 3] * q[..., 2] + q[..., 3] * p[..., 2] + cross[..., 2],
                     p[..., 3] * q[..., 3] - p[..., 0] * q[..., 0] - p[..., 1] * q[..., 1]
                     - p[..., 2] * q[..., 2]], -1)


def rpy_quaternion(quat: Array) -> Array:
    """Inverse of :func:`quaternion_rpy` (ZYX), (N, 3)."""
    return Rotation.from_quat(quat).as_euler(RPY)


@dataclass(frozen=True)
class ImuStream:
    name: str
    orientation: Array            # (N, 4) quaternion x, y, z, w
    angular_velocity: Array       # (N, 3) rad/s, sensor frame
    linear_acceleration: Array    # (N, 3) m/s^2, specific force, sensor frame


@dataclass(frozen=True)
class SensorStreams:
    """Everything a real vehicle measures, at the sensor rate (odometry at its own rate)."""

    t: Array
    imus: tuple[ImuStream, ...]
    tilt: Array                   # rad, potentiometer
    steering: Array               # rad
    odom_t: Array
    odom_position: Array          # (M, 2) m
    odom_yaw: Array               # (M,) rad
    odom_speed: Array             # (M,) m/s
    odom_yaw_rate: Array          # (M,) rad/s


def ideal_imu(body: BodyMotion) -> ImuStream:
    """Exact sensor-frame readings of a mounting point."""
    to_world = rotation_rpy(body.orientation_rpy)
    f_world = body.acceleration + np.array([0.0, 0.0, GRAVITY])
    return ImuStream(body.name, quaternion_rpy(body.orientation_rpy),
                     np.einsum('nji,nj->ni', to_world, body.angular_velocity),   # R^T w
                     np.einsum('nji,nj->ni', to_world, f_world))                 # R^T f


def _quantise(x: Array, lsb: float, limit: float | None = None) -> Array:
    y = np.round(x / lsb) * lsb
    return np.clip(y, -limit, limit) if limit is not None else y


def _gauss_markov(rng: np.random.Generator, n: int, dims: int, sigma: float, tau: float,
                  dt: float) -> Array:
    """A first-order Gauss-Markov process of standard deviation sigma and correlation
    time tau, sampled every dt from its stationary distribution: e_k = a e_k-1 + w_k."""
    a = np.exp(-dt / tau)
    e = np.zeros((n, dims))
    e[0] = rng.normal(0, sigma, dims)
    drive = rng.normal(0, sigma * np.sqrt(1 - a * a), (n, dims))
    # e_k = drive_k + a e_k-1, compiled, in the order of operations of
    # scipy.signal.lfilter([1], [1, -a]) (same numbers; scipy.signal's import takes about
    # 1 s of every ntv sim, a Python loop 6 ms a call): x_k+1 = a x_k + u_k from x_0 = 0
    # with u = [e_0, drive_1, ..., drive_n-1, 0] gives e = x_1..x_n
    ad, bd = np.full((1, 1), a), np.ones(1)
    for j in range(dims):
        u = np.concatenate([e[:1, j], drive[1:, j], [0.0]])
        e[:, j] = zoh_response(ad, bd, u)[1:, 0]
    return e


@dataclass(frozen=True)
class SensorErrors:
    """Every random sensor error of a run, drawn up front so that a run measured sample by
    sample (``sim_node``) and measured at once (``ntv sim``) read the same numbers."""

    accel_bias: Array             # (n_imu, 3)
    accel_white: Array            # (n_imu, N, 3)
    gyro_bias: Array
    gyro_white: Array
    orientation: Array            # (n_imu, N, 3) slow orientation error (+ white, if any)
    tilt_white: Array             # (N,)
    steering_white: Array         # (N,)
    odom_white: Array | None = None   # (N, 2) speed, yaw rate; None: exact odometry

    @classmethod
    def draw(cls, n: int, names: tuple[str, ...], rate_hz: float, spec: dict[str, Any],
             rng: np.random.Generator) -> SensorErrors:
        """The errors of the IMUs ``names`` (each by :func:`imu_spec`) and of the joints
        and odometry. Error terms whose level is zero draw nothing, so that a spec without
        them draws the same numbers as before they existed."""
        ab, aw, gb, gw, orient = [], [], [], [], []
        for name in names:
            si = imu_spec(spec, name)
            acc_sd = np.asarray(si['accel_noise_density_mps2_rthz'], float) * np.sqrt(rate_hz / 2)
            gyr_sd = np.asarray(si['gyro_noise_density_radps_rthz'], float) * np.sqrt(rate_hz / 2)
            ab.append(rng.normal(0, float(si['accel_bias_mps2']), 3))
            aw.append(rng.normal(0, acc_sd, (n, 3)))
            gb.append(rng.normal(0, float(si['gyro_bias_radps']), 3))
            gw.append(rng.normal(0, gyr_sd, (n, 3)))
            o = _gauss_markov(rng, n, 3, float(si['orientation_accuracy_rad']),
                              float(si['orientation_error_tau_s']), 1.0 / rate_hz)
            white = float(si['orientation_noise_rad'])
            orient.append(o + rng.normal(0, white, (n, 3)) if white > 0 else o)
        tilt = rng.normal(0, float(spec['potentiometer']['noise_rad']), n)
        steer = rng.normal(0, float(spec['steering']['noise_rad']), n)
        od = spec['odom']
        sd = np.array([float(od['speed_noise_mps']), float(od['yaw_rate_noise_radps'])])
        odom = rng.normal(0, sd, (n, 2)) if np.any(sd > 0) else None
        return cls(np.array(ab), np.array(aw), np.array(gb), np.array(gw), np.array(orient),
                   tilt, steer, odom)


def apply_errors(motion: VehicleMotion, errors: SensorErrors | None, spec: dict[str, Any],
                 start: int = 0) -> tuple[tuple[ImuStream, ...], Array, Array]:
    """IMU streams, tilt and steering readings of ``motion`` whose first sample is sample
    ``start`` of the run; ``errors=None`` gives the exact readings."""
    n = motion.t.size
    sel = slice(start, start + n)
    pot = spec['potentiometer']
    reading = float(pot['offset_rad']) + float(pot['gain']) * motion.tilt_angle
    imus = []
    for i, body in enumerate(motion.imus):
        ideal = ideal_imu(body)
        if errors is None:
            imus.append(ideal)
            continue
        si = imu_spec(spec, body.name)
        a_rng, g_rng = float(si['accel_range_mps2']), float(si['gyro_range_radps'])
        acc = ideal.linear_acceleration + errors.accel_bias[i] + errors.accel_white[i, sel]
        gyr = ideal.angular_velocity + errors.gyro_bias[i] + errors.gyro_white[i, sel]
        acc = _quantise(acc, 2 * a_rng / 2 ** int(si['accel_bits']), a_rng)
        gyr = _quantise(gyr, 2 * g_rng / 2 ** int(si['gyro_bits']), g_rng)
        rpy = _quantise(body.orientation_rpy + errors.orientation[i, sel],
                        float(si['orientation_resolution_rad']))
        imus.append(ImuStream(body.name, quaternion_rpy(rpy), gyr, acc))
    if errors is None:
        return tuple(imus), reading, motion.steering.copy()
    tilt = _quantise(reading + errors.tilt_white[sel], float(pot['resolution_rad']))
    steer = _quantise(motion.steering + errors.steering_white[sel],
                      float(spec['steering']['resolution_rad']))
    return tuple(imus), tilt, steer


def measure(motion: VehicleMotion, spec: dict[str, Any] | None = None,
            rng: np.random.Generator | None = None, noise: bool = True) -> SensorStreams:
    """Sensor readings of a whole motion; ``rng`` seeds every error; ``spec``: a vehicle
    file's ``sensors`` section (default: the paper's vehicle)."""
    spec = spec or vehicle.load().sensors
    rng = rng if rng is not None else np.random.default_rng(0)
    t = motion.t
    n = t.size
    rate = 1.0 / float(t[1] - t[0]) if n > 1 else 100.0
    errors = (SensorErrors.draw(n, tuple(b.name for b in motion.imus), rate, spec, rng)
              if noise else None)
    imus, tilt, steer = apply_errors(motion, errors, spec)
    every = max(1, int(round(rate / float(spec['odom']['rate_hz']))))
    sel = slice(None, None, every)
    speed = motion.speed.copy()
    yaw_rate = motion.imus[0].angular_velocity[:, 2]      # world z: the path's yaw rate
    if errors is not None and errors.odom_white is not None:
        speed = speed + errors.odom_white[:, 0]
        yaw_rate = yaw_rate + errors.odom_white[:, 1]
    return SensorStreams(t=t, imus=imus, tilt=tilt, steering=steer,
                         odom_t=t[sel], odom_position=motion.position[sel],
                         odom_yaw=motion.yaw[sel], odom_speed=speed[sel],
                         odom_yaw_rate=yaw_rate[sel])
