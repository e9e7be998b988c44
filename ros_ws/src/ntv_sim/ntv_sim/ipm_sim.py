r"""Forward simulation of the IPM roll-plane model through the slalom (seed 000 V-VI).

The roll-plane model of :mod:`ntv_sim.model.ipm` is driven by

* the path: the vehicle runs the slalom of :mod:`ntv_sim.course` at a constant speed v;
  the ground's lateral (centripetal) force m v^2 kappa(s) is shared among the tires in
  proportion to their normal forces, the paper's own friction assumption (F12)-(F19);
* the tilt at J_r,d, by mode:
  ``none``        theta_d = 0 (the "without tilting" runs, Figs. 19, 21, 23, 25);
  ``driver``      theta_d follows the lean that balances the lateral acceleration, with a
                  preview, the tilt limiters and a second-order lag (assumed driver model,
                  data/ipm.yaml ``driver``);
  ``controller``  theta_d is free: J_r,d is dropped and a tilt-motor torque acts at J1
                  between m_b1 and m_b2, commanded sample by sample (``advance``);
* a road profile under each tire and user force plugins (CONTRACT.md ``--effects``).

The integration step is 1 ms by default (RK4 + projection, :mod:`.model.multibody`); the
fastest mode of the model, a side wheel on its tire (k = 1.1e5 N/m on 8.6 kg plus the
suspension), has omega ~ 125 rad/s, so omega h = 0.125: RK4 is accurate to ~1e-5 per
period there and far from its stability limit (2.8).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
import numpy.typing as npt
from scipy import signal

from ntv_sim.course import Slalom, SteadyTurn
from ntv_sim.model import ipm as ipm_model
from ntv_sim.model import multibody as mb
from ntv_sim.model.motion import BodyMotion, VehicleMotion

Array = npt.NDArray[np.float64]
TILT_MODES = ('none', 'driver', 'controller')
PluginFn = Callable[[float, Array, Array], Array]     # (t, q, qd) -> generalised forces
RoadFn = Callable[[Array, str], Array]                 # (s, tire) -> road height


@dataclass(frozen=True)
class RunConfig:
    """One forward run; validated on construction."""

    speed_mps: float
    tilt: str = 'driver'
    duration_s: float = 20.0
    dt_s: float = 1e-3
    sample_rate_hz: float = 100.0
    mirror: bool = False
    undamped: bool = False

    def __post_init__(self) -> None:
        if not (np.isfinite(self.speed_mps) and self.speed_mps >= 0):
            raise ValueError(f'speed must be >= 0 m/s, got {self.speed_mps}')
        if self.tilt not in TILT_MODES:
            raise ValueError(f'tilt must be one of {", ".join(TILT_MODES)}, got {self.tilt!r}')
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f'duration must be > 0 s, got {self.duration_s}')
        if not (0 < self.dt_s <= 0.01):
            raise ValueError(f'dt must be in (0, 0.01] s, got {self.dt_s}')
        if not self.sample_rate_hz > 0:
            raise ValueError(f'sample rate must be > 0 Hz, got {self.sample_rate_hz}')
        ratio = 1.0 / (self.sample_rate_hz * self.dt_s)
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f'the sample period 1/{self.sample_rate_hz} Hz must be a whole '
                             f'number of steps of {self.dt_s} s')

    @property
    def steps_per_sample(self) -> int:
        return int(round(1.0 / (self.sample_rate_hz * self.dt_s)))

    @property
    def n_samples(self) -> int:
        return int(round(self.duration_s * self.sample_rate_hz))


@dataclass(frozen=True)
class TiltMotor:
    """Tilt motor at J1 for ``controller`` mode: a second-order lag from command to torque.

    tau'' + 2 zeta omega tau' + omega^2 tau = omega^2 sat(tau_cmd). Seed 001 identifies
    its tilt motor offline as a second-order system without printing numbers; these are
    assumed for a geared DC motor tilting a 141 kg body: 8 Hz bandwidth, zeta = 0.7,
    +/-1000 N m. The limit was 300 N m, below even the static torque that holds the free
    body at the tilt limiter (gravity stiffness ~ 945 N m/rad about J1, linearised,
    x 0.35 rad ~ 330 N m). The slalom at 8 m/s needs more: the untilted body alone takes
    ~ 230 N m against the lateral acceleration, and where the arcs meet the curvature
    (and the steering) reverses in one step, so a body leaning -0.26 rad into the first
    arc must be held against gravity and the reversed lateral acceleration at once and
    then driven across: the ``none`` run's constraint torque peaks at 530 N m there, and
    the steering-law loop (ntv_control, notes/control.md) falls over with 600 N m,
    completes offline with 800 N m but not over DDS (one period of command latency at the
    arc change), and completes with margin (no saturation offline) with 1000 N m.
    1000 N m is plausible for a geared tilt drive of this size (about 2 kW through 80:1).
    """

    natural_frequency_radps: float = 2 * np.pi * 8.0
    damping_ratio: float = 0.7
    max_torque_nm: float = 1000.0

    def discretise(self, h: float) -> tuple[Array, Array]:
        w, z = self.natural_frequency_radps, self.damping_ratio
        sys = signal.cont2discrete((np.array([[0, 1], [-w * w, -2 * z * w]]),
                                    np.array([[0], [w * w]]), np.eye(2), np.zeros((2, 1))),
                                   h, method='zoh')
        return np.asarray(sys[0]), np.asarray(sys[1]).ravel()


DRIVER_GRID_S = 1e-4          # the driver model is solved on its own fine grid


def driver_tilt(model: ipm_model.IpmModel, course: Slalom, speed: float, t: Array) -> Array:
    """theta_d, theta_d', theta_d'' of the assumed driver at the (uniform) times ``t``.

    theta* = -atan(v^2 kappa(s + v t_p) / g), clipped at the tilt limiters, through a
    critically damped second-order lag. The lag is solved on its own fixed 0.1 ms grid
    (exact ZOH discretisation) and read off at ``t``, so the driver is the same whatever
    the integration step; theta'' follows from the lag's equation at ``t``.
    """
    d = model.data['driver']
    limit = float(model.data['tilt_limit_rad'])
    w, z = float(d['lag_natural_frequency_radps']), float(d['lag_damping_ratio'])
    preview = float(d['preview_s'])

    def target(tt: Array) -> Array:
        s = speed * (tt + preview)
        return np.clip(-np.arctan(speed ** 2 * course.curvature(s) / model.gravity),
                       -limit, limit)
    fine = np.arange(0.0, float(t[-1]) + 2 * DRIVER_GRID_S, DRIVER_GRID_S)
    a = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    b = np.array([[0.0], [w * w]])
    ad, bd, *_ = signal.cont2discrete((a, b, np.eye(2), np.zeros((2, 1))), DRIVER_GRID_S,
                                      method='zoh')
    # the recurrence of signal.dlsim (C = I, x0 = 0), compiled: dlsim loops in Python
    x = mb.zoh_response(np.ascontiguousarray(ad), np.ascontiguousarray(bd).ravel(),
                        np.ascontiguousarray(target(fine), dtype=float))
    th = np.interp(t, fine, x[:, 0])
    thd = np.interp(t, fine, x[:, 1])
    acc = w * w * (target(t) - th) - 2 * z * w * thd
    return np.column_stack([th, thd, acc])


def sampled_tilt(t: Array, theta: Array, t_half: Array) -> Array:
    """theta_d, theta_d', theta_d'' on ``t_half`` from a sampled theta_d (a measurement).

    A cubic spline through the samples: theta'' is continuous (the derivatives of a linear
    interpolation between samples are steps and spikes at every sample, which would drive
    the model with spurious accelerations). Held at the ends.
    """
    from scipy import interpolate
    spline = interpolate.CubicSpline(t, theta)
    tt = np.clip(t_half, t[0], t[-1])
    return np.column_stack([spline(tt), spline(tt, 1), spline(tt, 2)])


@dataclass
class _Outputs:
    q: list[Array] = field(default_factory=list)
    qd: list[Array] = field(default_factory=list)
    qdd: list[Array] = field(default_factory=list)
    lam: list[Array] = field(default_factory=list)
    fn: list[Array] = field(default_factory=list)
    fl: list[Array] = field(default_factory=list)
    torque: list[float] = field(default_factory=list)


class IpmSimulator:
    """The IPM roll-plane model on the slalom, advanced one sensor sample at a time.

    ``run()`` integrates the whole run in one compiled call when nothing needs Python in
    the loop (tilt ``none``/``driver`` without plugins); ``advance(torque_cmd)`` steps one
    sensor period, for the ROS node and the closed tilt loop.
    """

    def __init__(self, model: ipm_model.IpmModel, config: RunConfig,
                 course: Slalom | SteadyTurn | None = None, plugins: Sequence[PluginFn] = (),
                 road: RoadFn | None = None, motor: TiltMotor | None = None,
                 dynamics: Sequence[tuple[Any, dict]] = (),
                 inputs: dict[str, Array] | None = None) -> None:
        """``dynamics``: (Effect, params) of :mod:`ntv_sim.effects` applied before the run.
        ``inputs``: replace the scenario's input tables on the half-step grid, ``theta``
        (2n+1, 3) and/or ``lateral`` (2n+1,) (the replay of a measured run)."""
        self.model = model
        self.config = config
        course_data = model.data['course']
        self.course = course or Slalom(float(course_data['radius_m']),
                                       float(course_data['offset_m']),
                                       float(course_data['lead_in_m']), config.mirror,
                                       float(course_data['transition_m']))
        self.plugins = tuple(plugins)
        self.motor = motor or TiltMotor()
        self._ad, self._bd = self.motor.discretise(config.dt_s / 2)
        h = config.dt_s
        n_half = 2 * config.n_samples * config.steps_per_sample + 1
        self.t_half = np.arange(n_half) * (h / 2)
        self.s_half = config.speed_mps * self.t_half
        self.theta = (driver_tilt(model, self.course, config.speed_mps, self.t_half)
                      if config.tilt == 'driver' else np.zeros((n_half, 3)))
        self.lateral = (model.total_mass * config.speed_mps ** 2
                        * self.course.curvature(self.s_half))
        for key, value in (inputs or {}).items():
            if key not in ('theta', 'lateral'):
                raise ValueError(f'unknown input table {key!r}')
            expect = self.theta.shape if key == 'theta' else self.lateral.shape
            value = np.asarray(value, float)
            if value.shape != expect or not np.all(np.isfinite(value)):
                raise ValueError(f'input {key}: expected finite values of shape {expect}, '
                                 f'got {value.shape}')
            setattr(self, key, value.copy())
        nt = len(model.tire_names)
        self.road_y = np.zeros((n_half, nt))
        self.road_yd = np.zeros((n_half, nt))
        self.bank_rad = 0.0
        self.strut_friction: Array | None = None
        if road is not None:
            self.set_road(road)
        for effect, params in dynamics:
            effect.apply(self, params)
        free = config.tilt == 'controller'
        self.rows = self.model.rows(free_tilt=free)
        self.forces = self.model.force_elements(undamped=config.undamped,
                                                strut_friction_n=self.strut_friction,
                                                tilt_stop=free)
        self.q_extra = self._bank_forces()
        self.motor_state = np.zeros(2)                   # tau, tau'
        self.torque_half = np.zeros(n_half)
        eq = ipm_model.equilibrium(self.model, float(self.theta[0, 0]), 0.0, self.q_extra,
                                   float(self.lateral[0]))
        self.q, _, _ = mb.project(eq.q + self._road_offset(), np.zeros(self.model.q0.size),
                                  self.theta[0], self.rows, 3)
        self.qd = np.zeros(self.model.q0.size)
        self.k = 0                                        # samples taken so far
        self.max_violation = 0.0
        self._out = _Outputs()
        self._record(2 * 0)

    # -- hooks of the dynamics effects (ntv_sim.effects) ----------------------------------
    def set_road(self, road: RoadFn) -> None:
        """Road heights under each tire from ``road(s, tire)`` (m), rates by central
        differences along s."""
        eps = 1e-4
        s = self.s_half
        v = self.config.speed_mps
        for w, name in enumerate(self.model.tire_names):
            y = np.asarray(road(s, name), float)
            dy = (np.asarray(road(s + eps, name), float)
                  - np.asarray(road(s - eps, name), float)) / (2 * eps)
            if y.shape != s.shape or not np.all(np.isfinite(y)) or not np.all(np.isfinite(dy)):
                raise ValueError(f'road profile for {name}: expected finite heights '
                                 f'of shape {s.shape}, got {y.shape}')
            self.road_y[:, w] = y
            self.road_yd[:, w] = dy * v

    def set_strut_friction(self, coulomb_n: Array) -> None:
        self.strut_friction = np.asarray(coulomb_n, float)

    def set_bank(self, bank_rad: float) -> None:
        """A road cross-slope: gravity tilts in the road frame by ``bank_rad`` (+ the road
        falls to the right) and the tires hold the vehicle on it by friction."""
        self.bank_rad = float(bank_rad)
        self.lateral = self.lateral + self.model.total_mass * self.model.gravity * np.sin(
            self.bank_rad)

    def rebuild_model(self, model: ipm_model.IpmModel) -> None:
        """Swap in a model with other data; the path's lateral force follows its mass."""
        self.lateral = self.lateral * (model.total_mass / self.model.total_mass)
        self.model = model

    def shift_mass_centre(self, body: str, dx_m: float) -> None:
        """Move a body's mass centre by dx (its own frame, paper x) keeping every point of
        the body where it is: the body-fixed offsets of its joints, springs, tires and IMUs
        all change by -dx."""
        import copy
        data = copy.deepcopy(self.model.data)
        for b in data['bodies']:
            if b['name'] == body:
                b['position'] = [b['position'][0] + dx_m, b['position'][1]]
        for group, keys in (('joints', ('point_i', 'point_j')),
                            ('suspensions', ('point_i', 'point_j'))):
            for e in data[group]:
                for side, key in zip(e['bodies'], keys):
                    if side == body:
                        e[key] = [e[key][0] - dx_m, e[key][1]]
        for group in ('tires', 'imus'):
            for e in data[group]:
                key = 'point'
                if e['body'] == body:
                    e[key] = [e[key][0] - dx_m, e[key][1]]
        self.model = ipm_model.build(data)

    def _bank_forces(self) -> Array:
        """Gravity on a banked road, less the kernel's vertical gravity: paper x gets
        -m g sin(bank), y gets back m g (1 - cos(bank))."""
        extra = np.zeros(self.model.q0.size)
        if self.bank_rad:
            g = self.model.gravity
            extra[0::3] = -self.model.mass * g * np.sin(self.bank_rad)
            extra[1::3] = self.model.mass * g * (1 - np.cos(self.bank_rad))
        return extra

    # -- stepping -------------------------------------------------------------------------
    def _road_offset(self) -> Array:
        """Lift the equilibrium by the road height at the start (mean under the tires)."""
        off = np.zeros(self.model.q0.size)
        off[1::3] = float(np.mean(self.road_y[0]))
        return off

    def _inputs(self, g: int, q: Array, qd: Array) -> tuple:
        extra = self.q_extra
        if self.plugins:
            t = float(self.t_half[g])
            extra = np.zeros_like(q)
            for fn in self.plugins:
                f = np.asarray(fn(t, q, qd), float)
                if f.shape != q.shape or not np.all(np.isfinite(f)):
                    raise ValueError(f'force plugin returned {f.shape} values or a non-finite '
                                     f'one; expected {q.shape[0]} finite generalised forces')
                extra = extra + f
        return (self.road_y[g], self.road_yd[g], self.lateral[g], self.torque_half[g], extra)

    def _record(self, g: int) -> None:
        qdd, lam, fn, fl = mb.accelerations(self.q, self.qd, self.theta[g], self.rows,
                                            self.forces, self._inputs(g, self.q, self.qd))
        o = self._out
        o.q.append(self.q.copy())
        o.qd.append(self.qd.copy())
        o.qdd.append(qdd)
        o.lam.append(lam)
        o.fn.append(fn)
        o.fl.append(fl)
        o.torque.append(float(self.torque_half[g]))

    def _set_motor(self, g0: int, n_half: int, torque_cmd: float) -> None:
        cmd = float(np.clip(torque_cmd, -self.motor.max_torque_nm, self.motor.max_torque_nm))
        x = self.motor_state
        for g in range(g0 + 1, g0 + n_half + 1):
            x = self._ad @ x + self._bd * cmd
            self.torque_half[g] = x[0]
        self.motor_state = x

    def advance(self, torque_cmd: float = 0.0) -> None:
        """Integrate one sensor period; ``torque_cmd`` (N m) drives the tilt motor."""
        cfg = self.config
        if self.k >= cfg.n_samples:
            raise RuntimeError('the run is over')
        n = cfg.steps_per_sample
        g0 = 2 * self.k * n
        if cfg.tilt == 'controller':
            self._set_motor(g0, 2 * n, torque_cmd)
        if self.plugins:
            self._advance_python(g0, n)
        else:
            sl = slice(g0, g0 + 2 * n + 1)
            (self.q, self.qd, *_, worst) = mb.integrate(
                self.q, self.qd, cfg.dt_s, n, n, self.theta[sl], self.road_y[sl],
                self.road_yd[sl], self.lateral[sl], self.torque_half[sl], self.q_extra,
                self.rows, self.forces)
            self.max_violation = max(self.max_violation, worst)
        self.k += 1
        self._record(g0 + 2 * n)

    def _advance_python(self, g0: int, n: int) -> None:
        """RK4 + projection with Python force plugins evaluated at every stage."""
        h = self.config.dt_s
        q, qd = self.q, self.qd
        for step in range(n):
            g = g0 + 2 * step

            def acc(gi: int, qq: Array, vv: Array) -> Array:
                return mb.accelerations(qq, vv, self.theta[gi], self.rows, self.forces,
                                        self._inputs(gi, qq, vv))[0]
            a1 = acc(g, q, qd)
            q2, v2 = q + 0.5 * h * qd, qd + 0.5 * h * a1
            a2 = acc(g + 1, q2, v2)
            q3, v3 = q + 0.5 * h * v2, qd + 0.5 * h * a2
            a3 = acc(g + 1, q3, v3)
            q4, v4 = q + h * v3, qd + h * a3
            a4 = acc(g + 2, q4, v4)
            q = q + h / 6 * (qd + 2 * v2 + 2 * v3 + v4)
            qd = qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            q, qd, viol = mb.project(q, qd, self.theta[g + 2], self.rows, 2)
            self.max_violation = max(self.max_violation, float(viol))
        self.q, self.qd = q, qd

    def run(self) -> VehicleMotion:
        """Integrate to the end (tilt none/driver) and return the motion."""
        cfg = self.config
        if cfg.tilt == 'controller':
            raise ValueError('tilt controller needs a torque per sample: use advance()')
        if self.plugins:
            while self.k < cfg.n_samples:
                self.advance()
            return self.motion()
        n = cfg.steps_per_sample
        remaining = cfg.n_samples - self.k
        g0 = 2 * self.k * n
        sl = slice(g0, g0 + 2 * remaining * n + 1)
        (self.q, self.qd, oq, oqd, oqdd, olam, ofn, ofl, worst) = mb.integrate(
            self.q, self.qd, cfg.dt_s, remaining * n, n, self.theta[sl], self.road_y[sl],
            self.road_yd[sl], self.lateral[sl], self.torque_half[sl], self.q_extra,
            self.rows, self.forces)
        self.max_violation = max(self.max_violation, worst)
        o = self._out
        for arrs, new in ((o.q, oq), (o.qd, oqd), (o.qdd, oqdd), (o.lam, olam), (o.fn, ofn),
                          (o.fl, ofl)):
            arrs.extend(new[1:])
        o.torque.extend(self.torque_half[sl][2 * n::2 * n])
        self.k = cfg.n_samples
        return self.motion()

    # -- outputs --------------------------------------------------------------------------
    def motion(self, start: int = 0) -> VehicleMotion:
        """The motion sampled so far (from sample ``start``), as a :class:`VehicleMotion`."""
        m = self.model
        o = self._out
        q, qd, qdd = np.array(o.q[start:]), np.array(o.qd[start:]), np.array(o.qdd[start:])
        lam = np.array(o.lam[start:])
        n = q.shape[0]
        cfg = self.config
        index = start + np.arange(n)
        t = index / cfg.sample_rate_hz
        g = index * 2 * cfg.steps_per_sample
        v = cfg.speed_mps
        s = v * t
        x, y, heading = self.course.pose(s)
        yaw_rate = v * self.course.curvature(s)
        b1, b2 = m.tilt_bodies
        roll = q[:, [3 * b1 + 2, 3 * b2 + 2]]
        roll_rate = qd[:, [3 * b1 + 2, 3 * b2 + 2]]
        imus = []
        for imu in m.data['imus']:
            b = m.body(imu['body'])
            p = np.asarray(imu['point'], float)
            psi, w, al = q[:, 3 * b + 2], qd[:, 3 * b + 2], qdd[:, 3 * b + 2]
            c, sn = np.cos(psi), np.sin(psi)
            sx, sy = c * p[0] - sn * p[1], sn * p[0] + c * p[1]
            # paper-frame acceleration of the mounting point: r'' + alpha x s - w^2 s
            ax = qdd[:, 3 * b] - al * sy - w * w * sx
            ay = qdd[:, 3 * b + 1] + al * sx - w * w * sy
            ch, sh = np.cos(heading), np.sin(heading)
            # paper (x lateral-left, y up) = road frame (y, z); the road frame is rolled by
            # the bank about the forward axis, then turned by the heading
            cb, sb = np.cos(self.bank_rad), np.sin(self.bank_rad)
            lat, up = cb * ax - sb * ay, sb * ax + cb * ay
            acc = np.column_stack([-sh * lat, ch * lat, up])
            omega = np.column_stack([ch * w, sh * w, yaw_rate])
            rpy = np.column_stack([psi + self.bank_rad, np.zeros(n), heading])
            imus.append(BodyMotion(str(imu['name']), rpy, omega, acc))
        fn = np.array(o.fn[start:])
        tilt = roll[:, 1] - roll[:, 0]
        # (4)-(5) at every sample in one compiled call each (reaction() per sample)
        j2 = ipm_model.reaction_history(m, q, lam, 'J2', 'm_b1')[:, :2].reshape(n, 2)
        tilt_torque = (ipm_model.reaction_history(
            m, q, lam, m.joint_names[-1], m.body_names[m.tilt_bodies[0]])[:, 2]
                       if cfg.tilt != 'controller'
                       else -np.array(o.torque[start:]))
        extra = {'q': q, 'qd': qd, 'qdd': qdd, 'lam': lam,
                 'j2_reaction_on_m_b1': j2,              # paper frame [F_x, F_y], N
                 'motor_torque': np.array(o.torque[start:]),
                 'phase': self.course.phase(s),
                 'tilt_mode': cfg.tilt, 'speed_mps': v}
        return VehicleMotion(
            model='ipm', t=t, imus=tuple(imus), tilt_angle=tilt,
            tilt_rate=roll_rate[:, 1] - roll_rate[:, 0], steering=self._steering(s),
            speed=np.full(n, v), position=np.column_stack([x, y]), yaw=heading,
            body_names=('m_b1', 'm_b2'), body_roll=roll, body_roll_rate=roll_rate,
            tire_names=m.tire_names, tire_normal_force=fn, tire_lateral_force=np.array(o.fl[start:]),
            tilt_torque=tilt_torque, lateral_acceleration=self.lateral[g] / m.total_mass,
            max_constraint_violation=float(self.max_violation), extra=extra)

    def _steering(self, s: Array) -> Array:
        """Front steering angle that tracks the path: kinematic delta = atan(L kappa)."""
        wheelbase = float(self.model.data['layout']['wheelbase_m'])
        return np.arctan(wheelbase * self.course.curvature(s))


def simulate(model: ipm_model.IpmModel, config: RunConfig, **kwargs: object) -> VehicleMotion:
    """One forward run with tilt ``none`` or ``driver`` (see :class:`IpmSimulator`)."""
    return IpmSimulator(model, config, **kwargs).run()  # type: ignore[arg-type]
