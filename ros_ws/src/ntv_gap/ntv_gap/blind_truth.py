r"""The blind suite's truth: runs made in ways the diagnosis shares none of its shortcuts with.

The diagnosis takes the manoeuvre, the noise and the mounting from the run and the vehicle
file (``ntv_sim.replay``, ``ntv_ingest.noise``); a truth that drove the project's slalom
at constant speed through the simulator's own sensor kinematics, with the data sheet's
noise, would never show whether it does. Each case therefore draws (:func:`draw_case`):

* **its course**: a slalom of its own lead-in (8-22 m), radius (20-32 m) and offset
  (3-5 m), clothoids of 1.5-3 m (the ranges keep the course inside what the detection
  thresholds were measured on, 25 m / 4 m: the lateral accelerations stay within 0.8-1.25
  of the paper's);
* **per run its driver**: speed along the run v(s) = v_n (1 + drift (2 s / L - 1) +
  ripple sin(2 pi s / lambda + phi)) (drift +-8 %, ripple 2-6 % over 15-40 m); a path that
  deviates from the course: curvature kappa(s) + the sum of three waves of 10-50 m with
  0.003 1/m RMS (the lateral accelerations differ from the course's by up to 0.2 m/s^2 at
  8 m/s), smoothed in distance over a tire's relaxation length (0.3-0.6 m); a tilt of
  its own (a second-order lag of 4-8 rad/s, damping 0.7-1.0, preview 0.1-0.4 s, leaning
  0.8-1.0 of the balance lean, plus a wandering lean of 5 mrad RMS)
  instead of the project's driver model;
* **its IMU mounting**: each IMU off its nominal point (chassis +-8 cm lateral, +-10 cm
  vertical, +-40 cm forward; body +-5 cm lateral, -25..+5 cm vertical about the mass
  centre, +-30 cm forward) and turned by up to 0.05 rad about each axis; the diagnosis
  is told through a vehicle file (:func:`vehicle_file`, ``base: ipm`` and the ``imus``);
* **its sensors**: per IMU the white noise of the accelerometers and of the gyros at a
  factor of the data sheet drawn log-uniformly in [0.6, 2.5]; its own orientation error
  (a first-order Gauss-Markov process of 2-10 s at 0.5-1.5 x the sheet's accuracy, white
  noise up to 1.5 quantisation steps); the potentiometer's noise at 0.5-2 x; white
  odometry noise (speed 5-20 mm/s, yaw rate 1-4 mrad/s at 50 Hz: more would raise the
  floor of accel_y at 0.5-8 Hz above the accelerometers' own, since the replay's lateral
  input is v r); an IMU latency of 0-1.5 ms and a random-walk bias drift, as before.

The dynamics are the simulator's (integration step 0.5 ms, perturbed tables), but the
sensor readings are **computed in another form** (:func:`imu_readings`): the world
position of each IMU point and its sensor frame's rotation are built from the body
trajectories and the run's own path (integrated in distance, not in time), and
differentiated numerically at 1 kHz (acceleration by a fourth-order central difference,
angular velocity from the relative rotation of neighbouring samples), where the
simulator writes the rigid-body kinematics analytically
(``ntv_sim.ipm_sim.mounting_point_motion``). The two are checked channel by channel on a
common run (test_gap_truth.py).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
from scipy import interpolate, ndimage, signal
from scipy.spatial.transform import Rotation

from ntv_sim import effects as fx
from ntv_sim import ipm_sim
from ntv_sim.course import Slalom
from ntv_sim.model import ipm
from ntv_sim.model.motion import VehicleMotion
from ntv_sim.sensors import models as sensors

Array = npt.NDArray[np.float64]
TRUTH_DT_S = 5e-4
KINEMATICS_RATE_HZ = 1000.0      # the body trajectories are differentiated at this rate
SAMPLE_RATE_HZ = 100.0
ODOM_RATE_HZ = 50.0
DS_M = 0.01                      # the path is integrated in distance on this grid


@dataclass(frozen=True)
class Driver:
    """How one run is driven (drawn per run)."""

    drift: float
    ripple: float
    ripple_wavelength_m: float
    ripple_phase: float
    deviation: tuple[tuple[float, float, float], ...]   # (amplitude 1/m, wavelength m, phase)
    lag_radps: float
    lag_damping: float
    preview_s: float
    lean_gain: float
    lean_wander: tuple[tuple[float, float, float], ...]  # (amplitude rad, frequency Hz, phase)
    steer_smoothing_m: float = 0.45                      # sd of the curvature's smoothing


@dataclass(frozen=True)
class SensorDraw:
    """The truth's sensor chain of one case (the data sheet's numbers times these)."""

    accel_factor: dict[str, float]
    gyro_factor: dict[str, float]
    orientation_tau_s: float
    orientation_factor: float
    orientation_white_steps: float
    pot_factor: float
    odom_speed_sd: float
    odom_yaw_rate_sd: float

    @property
    def scale(self) -> float:
        """What the detection thresholds are scaled by for this case: the larger of the
        IMU noise factors' geometric mean and the potentiometer's factor (its noise, through
        the replay's theta_d'', dominates the floor at 2-25 Hz), never below 1 (below the
        sheet's noise, the floor in an effect's band may be set by what does not scale:
        the tables' 2 % uncertainty, the odometry)."""
        f = list(self.accel_factor.values()) + list(self.gyro_factor.values())
        return float(max(1.0, np.exp(np.mean(np.log(f))), self.pot_factor))


class Course(Protocol):
    """What a truth's path is drawn from: the curvature along the course (1/m, + left)."""

    def curvature(self, s: Array) -> Array: ...


@dataclass(frozen=True)
class CaseDraw:
    course: Course
    mounts: dict[str, dict[str, Any]]      # IMU name -> position_m, orientation_xyzw
    sensors: SensorDraw


def draw_course(rng: np.random.Generator) -> Slalom:
    """A case's slalom (see the module docstring)."""
    return Slalom(float(rng.uniform(20, 32)), float(rng.uniform(3, 5)),
                  float(rng.uniform(8, 22)), False, float(rng.uniform(1.5, 3.0)))


def draw_case(rng: np.random.Generator, model: ipm.IpmModel, course: Course) -> CaseDraw:
    """A case's IMU mounting and sensor chain on ``course`` (see the module docstring)."""
    # per IMU: the spans of its lateral (y), vertical (z) and forward (x) offset
    spans = {'chassis': ((-0.08, 0.08), (-0.10, 0.10), (-0.4, 0.4)),
             'body': ((-0.05, 0.05), (-0.25, 0.05), (-0.3, 0.3))}
    mounts = {}
    for mount in model.imus:
        (lat, vert, fwd) = spans[mount.name]
        # the body IMU about m_b2's mass centre: the paper's "approximated mass center of
        # the other bodies" read anywhere between below it (ours, -0.16 m) and at it
        centre = np.zeros(3) if mount.name == 'body' else np.asarray(mount.position_m, float)
        position = centre + np.array([rng.uniform(*fwd), rng.uniform(*lat), rng.uniform(*vert)])
        turn = Rotation.from_rotvec(rng.uniform(-0.05, 0.05, 3))
        mounts[mount.name] = {'position_m': [float(x) for x in position],
                              'orientation_xyzw': [float(x) for x in turn.as_quat()]}
    names = [m.name for m in model.imus]
    sen = SensorDraw({n: float(np.exp(rng.uniform(np.log(0.6), np.log(2.5)))) for n in names},
                     {n: float(np.exp(rng.uniform(np.log(0.6), np.log(2.5)))) for n in names},
                     float(rng.uniform(2, 10)), float(rng.uniform(0.5, 1.5)),
                     float(rng.uniform(0, 1.5)), float(rng.uniform(0.5, 2.0)),
                     float(rng.uniform(0.005, 0.02)), float(rng.uniform(0.001, 0.004)))
    return CaseDraw(course, mounts, sen)


def draw_driver(rng: np.random.Generator) -> Driver:
    amps = rng.normal(size=3)
    amps = 0.003 * amps / np.sqrt(np.mean(amps ** 2) * 1.5)      # 0.003 1/m RMS in all
    dev = tuple((float(a), float(rng.uniform(10, 50)), float(rng.uniform(0, 2 * np.pi)))
                for a in amps)
    wander = tuple((float(0.005 * rng.normal()), float(rng.uniform(0.1, 0.6)),
                    float(rng.uniform(0, 2 * np.pi))) for _ in range(3))
    return Driver(float(rng.uniform(-0.08, 0.08)), float(rng.uniform(0.02, 0.06)),
                  float(rng.uniform(15, 40)), float(rng.uniform(0, 2 * np.pi)), dev,
                  float(rng.uniform(4, 8)), float(rng.uniform(0.7, 1.0)),
                  float(rng.uniform(0.1, 0.4)), float(rng.uniform(0.8, 1.0)), wander,
                  float(rng.uniform(0.3, 0.6)))


def with_mounts(model: ipm.IpmModel, mounts: dict[str, dict[str, Any]]) -> ipm.IpmModel:
    """``model`` with its IMUs mounted as ``mounts`` says (vehicle file ``imus`` entries)."""
    data = {**model.data, 'imus': [{**e, **mounts.get(e['name'], {})}
                                   for e in model.data['imus']]}
    return ipm.build(data)


def vehicle_file(mounts: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The vehicle file that tells the diagnosis of the mounting (the paper's tables
    otherwise)."""
    return {'base': 'ipm', 'imus': [{'name': k, **v} for k, v in mounts.items()]}


# ------------------------------------------------------------------------ the path

@dataclass(frozen=True)
class Path:
    """The run's path on a time grid: distance, speed, curvature, heading, position."""

    t: Array
    s: Array
    speed: Array
    curvature: Array
    heading: Array
    xy: Array

    @property
    def yaw_rate(self) -> Array:
        return self.speed * self.curvature

    def at(self, t: Array) -> Path:
        """The path at other times: distance, heading and position by cubic splines
        through the distance grid (their time derivatives are what the IMUs feel; a
        linear interpolation would make the acceleration spike at every grid point),
        speed and curvature linearly."""
        t = np.asarray(t, float)
        smooth = interpolate.CubicSpline(self.t, np.column_stack([self.s, self.heading,
                                                                  self.xy]))(t)
        return Path(t, smooth[:, 0], np.interp(t, self.t, self.speed),
                    np.interp(t, self.t, self.curvature), smooth[:, 1], smooth[:, 2:])


def path(course: Course, driver: Driver, speed_mps: float, duration_s: float) -> Path:
    """The path in distance (curvature, heading and position integrated on a 1 cm grid,
    the speed a function of distance), then in time (t(s) = int ds / v)."""
    length = speed_mps * duration_s * 1.3 + 10.0
    s = np.arange(0.0, length, DS_M)
    k = course.curvature(s).astype(float)
    for a, lam, ph in driver.deviation:
        k = k + a * np.sin(2 * np.pi * s / lam + ph)
    # a vehicle cannot follow a kink of curvature: its tires build their lateral force over
    # a relaxation length (assumed 0.3-0.6 m, drawn per run), so the path's curvature is
    # the course's smoothed by a Gaussian of that sd in distance (a clothoid's corners
    # would otherwise step the yaw acceleration, content above 8 Hz no vehicle has)
    k = ndimage.gaussian_filter1d(k, driver.steer_smoothing_m / DS_M, mode='nearest')
    v = speed_mps * (1 + driver.drift * (2 * s / (speed_mps * duration_s) - 1)
                     + driver.ripple * np.sin(2 * np.pi * s / driver.ripple_wavelength_m
                                              + driver.ripple_phase))
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * DS_M)])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (np.cos(heading[1:]) + np.cos(heading[:-1]))
                                         * DS_M)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(heading[1:]) + np.sin(heading[:-1]))
                                         * DS_M)])
    t = np.concatenate([[0.0], np.cumsum(0.5 * (1 / v[1:] + 1 / v[:-1]) * DS_M)])
    return Path(t, s, v, k, heading, np.column_stack([x, y]))


def driver_tilt(p: Path, driver: Driver, model: ipm.IpmModel, t: Array) -> Array:
    """theta_d, theta_d', theta_d'' of the truth's driver on the grid ``t`` (uniform): the
    balance lean of the path's lateral acceleration ahead, scaled, plus a wandering lean,
    through a second-order lag (exact discretisation on ``t``)."""
    g = model.gravity
    limit = float(model.data['tilt_limit_rad'])
    lat = np.interp(t + driver.preview_s, p.t, p.speed * p.yaw_rate)
    target = -driver.lean_gain * np.arctan(lat / g)
    for a, f, ph in driver.lean_wander:
        target = target + a * np.sin(2 * np.pi * f * t + ph)
    target = np.clip(target, -limit, limit)
    w, z = driver.lag_radps, driver.lag_damping
    sys = signal.StateSpace(np.array([[0.0, 1.0], [-w * w, -2 * z * w]]),
                            np.array([[0.0], [w * w]]), np.eye(2), np.zeros((2, 1)))
    _, _, x = signal.lsim(sys, target, t)
    return np.column_stack([x[:, 0], x[:, 1], w * w * (target - x[:, 0]) - 2 * z * w * x[:, 1]])


# ------------------------------------------------------------ the sensors, in another form

def _fourth_order_second_derivative(x: Array, h: float) -> Array:
    out = np.gradient(np.gradient(x, h, axis=0, edge_order=2), h, axis=0, edge_order=2)
    out[2:-2] = (-x[4:] + 16 * x[3:-1] - 30 * x[2:-2] + 16 * x[1:-3] - x[:-4]) / (12 * h * h)
    return out


def _log_rate(rot: Rotation, h: float) -> Array:
    """Angular velocity in the rotating frame, from R(t-h)^T R(t+h) (central)."""
    n = len(rot)
    out = np.empty((n, 3))
    out[1:-1] = (rot[:-2].inv() * rot[2:]).as_rotvec() / (2 * h)
    out[0] = (rot[0].inv() * rot[1]).as_rotvec() / h
    out[-1] = (rot[-2].inv() * rot[-1]).as_rotvec() / h
    return out


def imu_readings(model: ipm.IpmModel, q: Array, p: Path, bank_rad: float
                 ) -> tuple[sensors.ImuStream, ...]:
    """Exact readings of every IMU of ``model`` from the body coordinates ``q`` (paper
    frame, at the uniform times ``p.t``) and the path ``p``, by numerical differentiation
    of world positions and rotations.

    World position of an IMU point: the path point (integrated in distance) plus, in the
    path's heading frame, (forward_m, lateral, height), where lateral and height are the
    point's paper coordinates less the path's own lateral motion in the paper frame
    (Y'' = v r from rest: the model moves its bodies by the lateral ground force m v r),
    rolled by the bank. Sensor frame: Rz(heading) Rx(roll + bank) R_mount."""
    h = float(p.t[1] - p.t[0])
    v_r = p.speed * p.yaw_rate
    mass = model.mass
    y0 = float(q[0, 0::3] @ mass / mass.sum())
    # twice the trapezoid integral of v r (velocity first, then position)
    vel = np.concatenate([[0.0], np.cumsum(0.5 * (v_r[1:] + v_r[:-1]) * h)])
    y_ref = y0 + np.concatenate([[0.0], np.cumsum(0.5 * (vel[1:] + vel[:-1]) * h)])
    cb, sb = np.cos(bank_rad), np.sin(bank_rad)
    heading = Rotation.from_euler('z', p.heading[:, None])
    out = []
    for mount in model.imus:
        b = model.body(mount.body)
        psi = q[:, 3 * b + 2]
        c, s = np.cos(psi), np.sin(psi)
        fwd, px, py = mount.position_m            # REP 103 x, y (paper x), z (paper y)
        lat = q[:, 3 * b] + c * px - s * py - y_ref
        up = q[:, 3 * b + 1] + s * px + c * py
        local = np.column_stack([np.full(psi.size, fwd), cb * lat - sb * up,
                                 sb * lat + cb * up])
        world = np.column_stack([p.xy, np.zeros(psi.size)]) + heading.apply(local)
        acc = _fourth_order_second_derivative(world, h)
        rot = heading * Rotation.from_euler('x', (psi + bank_rad)[:, None]) * mount.rotation
        force = rot.apply(acc + np.array([0.0, 0.0, sensors.GRAVITY]), inverse=True)
        out.append(sensors.ImuStream(mount.name, rot.as_quat(), _log_rate(rot, h), force))
    return tuple(out)


def simulate(case_model: ipm.IpmModel, draw: CaseDraw, driver: Driver, speed_mps: float,
             tilt: str, duration_s: float, dynamics: list, road: Any,
             plugins: Callable[[Path], list]
             ) -> tuple[VehicleMotion, Path, ipm.IpmModel, float]:
    """The truth's dynamics at 1 kHz: its path and driver drive the simulator (step
    TRUTH_DT_S); ``plugins``: the force plugins of a path. Returns the motion, the path on
    its grid, the model after the dynamics effects and the bank."""
    p = path(draw.course, driver, speed_mps, duration_s)
    forces = plugins(p)
    # TRUTH_DT_S, or less where an effect needs less (strong strut friction)
    step = ipm_sim.step_at_most(KINEMATICS_RATE_HZ, min(TRUTH_DT_S, ipm_sim.step_limit(
        tilt, dynamics, road, forces)))
    cfg = ipm_sim.RunConfig(speed_mps, tilt, duration_s=duration_s, dt_s=step,
                            sample_rate_hz=KINEMATICS_RATE_HZ)
    th = cfg.t_half
    on_half = p.at(th)
    theta = driver_tilt(p, driver, case_model, th) if tilt == 'driver' else np.zeros((th.size, 3))
    inputs = {'theta': theta, 'speed': on_half.speed, 'yaw_rate': on_half.yaw_rate}
    sim = ipm_sim.make_simulator(case_model, cfg, inputs=inputs, dynamics=dynamics, road=road,
                                 plugins=forces)
    motion = sim.run()
    return motion, p.at(motion.t), sim.model, sim.setup.drive.bank_rad


def measure(motion: VehicleMotion, p: Path, model: ipm.IpmModel, bank_rad: float,
            draw: CaseDraw, sheet: dict[str, Any], rng: np.random.Generator
            ) -> sensors.SensorStreams:
    """The truth's readings at SAMPLE_RATE_HZ (odometry at ODOM_RATE_HZ), its own errors."""
    q = np.asarray(motion.extra['q'])
    ideal = imu_readings(model, q, p, bank_rad)
    every = int(round(KINEMATICS_RATE_HZ / SAMPLE_RATE_HZ))
    sel = slice(None, None, every)
    t = motion.t[sel]
    n = t.size
    d = draw.sensors
    imus = []
    for imu in ideal:
        si = sensors.imu_spec(sheet, imu.name)
        a_sd = float(si['accel_noise_density_mps2_rthz']) * np.sqrt(SAMPLE_RATE_HZ / 2)
        g_sd = float(si['gyro_noise_density_radps_rthz']) * np.sqrt(SAMPLE_RATE_HZ / 2)
        acc = (imu.linear_acceleration[sel] + rng.normal(0, float(si['accel_bias_mps2']), 3)
               + rng.normal(0, d.accel_factor[imu.name] * a_sd, (n, 3)))
        gyr = (imu.angular_velocity[sel] + rng.normal(0, float(si['gyro_bias_radps']), 3)
               + rng.normal(0, d.gyro_factor[imu.name] * g_sd, (n, 3)))
        a = np.exp(-1.0 / (SAMPLE_RATE_HZ * d.orientation_tau_s))
        sigma = d.orientation_factor * float(si['orientation_accuracy_rad'])
        drive = rng.normal(0, sigma * np.sqrt(1 - a * a), (n, 3))
        drive[0] = rng.normal(0, sigma, 3)
        slow = signal.lfilter([1.0], [1.0, -a], drive, axis=0)
        res = float(si['orientation_resolution_rad'])
        rpy = (sensors.rpy_quaternion(imu.orientation[sel]) + slow
               + rng.normal(0, d.orientation_white_steps * res / np.sqrt(12), (n, 3)))
        rpy = np.round(rpy / res) * res
        imus.append(sensors.ImuStream(imu.name, sensors.quaternion_rpy(rpy), gyr, acc))
    pot = sheet['potentiometer']
    tilt = motion.tilt_angle[sel] + rng.normal(0, d.pot_factor * float(pot['noise_rad']), n)
    tilt = np.round(tilt / float(pot['resolution_rad'])) * float(pot['resolution_rad'])
    steer = motion.steering[sel] + rng.normal(0, float(sheet['steering']['noise_rad']), n)
    o_every = int(round(SAMPLE_RATE_HZ / ODOM_RATE_HZ))
    po = p.at(t[::o_every])
    return sensors.SensorStreams(
        t=t, imus=tuple(imus), tilt=tilt, steering=steer, odom_t=po.t,
        odom_position=po.xy, odom_yaw=po.heading,
        odom_speed=po.speed + rng.normal(0, d.odom_speed_sd, po.t.size),
        odom_yaw_rate=po.yaw_rate + rng.normal(0, d.odom_yaw_rate_sd, po.t.size))


def sensor_chain_extras(streams: sensors.SensorStreams, rng: np.random.Generator
                        ) -> sensors.SensorStreams:
    """What no floor models: an IMU latency (0-1.5 ms against the potentiometer) and a
    random-walk bias drift (accelerometers 0.01 m/s^2, gyros 1e-3 rad/s RMS at the end)."""
    n = streams.t.size
    imus = []
    lat = float(rng.uniform(0.0, 1.5e-3))
    for imu in streams.imus:
        walk_a = np.cumsum(rng.normal(size=(n, 3)), 0) * (0.01 / np.sqrt(n))
        walk_g = np.cumsum(rng.normal(size=(n, 3)), 0) * (1e-3 / np.sqrt(n))
        walk_a[:, 0] = 0.0
        imus.append(replace(imu, linear_acceleration=imu.linear_acceleration + walk_a,
                            angular_velocity=imu.angular_velocity + walk_g))
    streams = replace(streams, imus=tuple(imus))
    e = fx.LIBRARY['sensor_delay']
    return fx.apply_sensor_effects(streams, [(e, e.check({'imu_delay_s': lat}))])
