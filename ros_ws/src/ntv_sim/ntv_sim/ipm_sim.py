r"""Forward simulation of the IPM roll-plane model through the slalom (seed 000 V-VI).

The roll-plane model of :mod:`ntv_sim.model.ipm` is driven by

* the path: the vehicle runs the slalom of :mod:`ntv_sim.course` at a constant speed v,
  or a path given as speed and yaw rate over time (a measured run: the replay); the
  ground's lateral (centripetal) force m v r (= m v^2 kappa(s) on a course) is shared
  among the tires in proportion to their normal forces, the paper's own friction
  assumption (F12)-(F19); the IMUs read the bodies' motion carried along the path
  (:func:`imu_motion`);
* the tilt at J_r,d, by mode:
  ``none``        theta_d = 0 (the "without tilting" runs, Figs. 19, 21, 23, 25);
  ``driver``      theta_d follows the lean that balances the lateral acceleration, with a
                  preview, the tilt limiters and a second-order lag (assumed driver model,
                  data/ipm.yaml ``driver``);
  ``controller``  theta_d is free: J_r,d is dropped and a tilt-motor torque acts at J1
                  between m_b1 and m_b2, commanded sample by sample (``advance``);
* a road profile under each tire and user force plugins (CONTRACT.md ``--effects``).

A run goes one way, and :func:`make_simulator` is the one place that takes it::

    RunConfig -> scenario: DriveInputs (tilt, lateral force, road) -> RunSetup
              -> dynamics effects: RunSetup -> RunSetup (ntv_sim.effects)
              -> IpmSimulator (integrate) -> VehicleMotion -> sensors

An effect changes the model or the inputs before the simulator exists; the simulator
only reads its setup.

The integration step (RK4 + projection, :mod:`.model.multibody`) is chosen by measured
accuracy (notes/speed.md: each output against a 0.125-0.25 ms reference over the 20 s
slalom at 8 m/s). :data:`DT_S` = 2.5 ms for the model and the effects whose inputs are
smooth: the step's error is 4e-5 m/s^2 at most in the IMUs' accelerations (0.15 % of
their noise per sample), 3e-7 rad in roll, 2e-3 N in a tire's normal force, under 0.8 % of
the signal's own 12-40 Hz content. A dynamics effect that needs less says so
(``Effect.max_step_s``: strut friction, a rough road); force plugins and road functions,
whose content the tables do not show, and the tilt controller's motor and end stops run
at :data:`FINE_DT_S` = 1 ms, the step of every run before this choice.
The fastest mode of the model, a side wheel on its tire (k = 1.1e5 N/m on 8.6 kg plus the
suspension), has omega ~ 125 rad/s: omega h = 0.31 at 2.5 ms, against RK4's 2.8.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
import math
from typing import Any, NamedTuple

from numba import njit, typeof, types
import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from ntv_sim.course import Slalom, SteadyTurn
from ntv_sim.effects_file import EffectsFileError
from ntv_sim.model import batch, schur_code
from ntv_sim.model import ipm as ipm_model
from ntv_sim.model import multibody as mb
from ntv_sim.model.motion import BodyMotion, VehicleMotion
from ntv_sim.sensors.models import RPY, compose_quaternions, quaternion_rpy
from ntv_sim.validity import RunStatus, first_departure, static_rollover_angle

Array = npt.NDArray[np.float64]
TILT_MODES = ('none', 'driver', 'controller')
PluginFn = Callable[[float, Array, Array], Array]     # (t, q, qd) -> generalised forces
RoadFn = Callable[[Array, str], Array]                 # (s, tire) -> road height
AccelFn = Callable[[int, Array, Array], Array]         # (grid row, q, qd) -> q''


DT_S = 2.5e-3       # the default integration step (module docstring: measured)
FINE_DT_S = 1e-3    # inputs the tables do not hold: plugins, road functions, the motor


def step_for(sample_rate_hz: float, nominal_s: float = DT_S) -> float:
    """The integration step nearest ``nominal_s`` that divides the sample period into a
    whole number of steps (2.5 ms at 100 Hz; 2.513 ms for a sensor 0.5 % slow, 99.5 Hz)."""
    return 1.0 / (sample_rate_hz * max(1, round(1.0 / (sample_rate_hz * nominal_s))))


def step_at_most(sample_rate_hz: float, max_s: float) -> float:
    """The largest step of at most ``max_s`` that divides the sample period."""
    return 1.0 / (sample_rate_hz * max(1, math.ceil(1.0 / (sample_rate_hz * max_s) - 1e-9)))


def effects_step(dynamics: Sequence[tuple[Any, Mapping[str, Any]]]) -> float:
    """The largest step at which these dynamics effects are accurate (``Effect.max_step_s``
    of their parameters; inf: no bound of their own)."""
    need = [float(e.max_step_s(p)) for e, p in dynamics
            if getattr(e, 'max_step_s', None) is not None]
    return min(need, default=math.inf)


def step_limit(tilt: str, dynamics: Sequence[tuple[Any, Mapping[str, Any]]] = (),
               road: RoadFn | None = None, plugins: Sequence[PluginFn] = ()) -> float:
    """The step a run is given (module docstring): FINE_DT_S with the tilt controller, a
    road function or force plugins, else DT_S; less where a dynamics effect needs less."""
    base = FINE_DT_S if (tilt == 'controller' or road is not None or plugins) else DT_S
    return min(base, effects_step(dynamics))


@dataclass(frozen=True)
class RunConfig:
    """One forward run; validated on construction."""

    speed_mps: float
    tilt: str = 'driver'
    duration_s: float = 20.0
    dt_s: float = 0.0            # s; 0: chosen (step_limit), dividing the sample period
    sample_rate_hz: float = 100.0
    mirror: bool = False
    undamped: bool = False
    # the step was chosen (dt_s 0), so for_effects may refine it (kept by replace())
    auto_step: bool = field(default=False, compare=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.speed_mps) and self.speed_mps >= 0):
            raise ValueError(f'speed must be >= 0 m/s, got {self.speed_mps}')
        if self.tilt not in TILT_MODES:
            raise ValueError(f'tilt must be one of {", ".join(TILT_MODES)}, got {self.tilt!r}')
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f'duration must be > 0 s, got {self.duration_s}')
        if not (np.isfinite(self.sample_rate_hz) and self.sample_rate_hz > 0):
            raise ValueError(f'sample rate must be > 0 Hz, got {self.sample_rate_hz}')
        if self.dt_s == 0.0:
            object.__setattr__(self, 'auto_step', True)
            object.__setattr__(self, 'dt_s', step_for(
                self.sample_rate_hz, FINE_DT_S if self.tilt == 'controller' else DT_S))
        if not (0 < self.dt_s <= 0.01):
            raise ValueError(f'dt must be in (0, 0.01] s, got {self.dt_s}')
        ratio = 1.0 / (self.sample_rate_hz * self.dt_s)
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f'the sample period 1/{self.sample_rate_hz} Hz must be a whole '
                             f'number of steps of {self.dt_s} s')

    @classmethod
    def for_record(cls, t: Array, speed_mps: float, dt_s: float = 0.0) -> RunConfig:
        """A run as long as a record sampled uniformly at ``t`` (from its first sample),
        its tilt prescribed (the record's theta_d drives J_r,d)."""
        return cls(speed_mps, 'driver', duration_s=float(t[-1] - t[0]), dt_s=dt_s,
                   sample_rate_hz=1.0 / float(t[1] - t[0]))

    def for_effects(self, dynamics: Sequence[tuple[Any, Mapping[str, Any]]] = (),
                    road: RoadFn | None = None, plugins: Sequence[PluginFn] = ()
                    ) -> RunConfig:
        """This run with its step for these effects: a chosen step (``dt_s`` 0) made fine
        enough (:func:`step_limit`); a step the caller set is kept, unless an effect is
        inaccurate at it (:func:`effects_step`: refused, its numbers would be wrong)."""
        if not self.auto_step:
            need = effects_step(dynamics)
            if self.dt_s > need * (1.0 + 1e-9):
                raise ValueError(f'integration step {self.dt_s * 1e3:.4g} ms: these effects '
                                 f'are simulated accurately at {need * 1e3:.4g} ms or less')
            return self
        limit = step_limit(self.tilt, dynamics, road, plugins)
        if self.dt_s <= limit * (1.0 + 1e-9):
            return self
        return replace(self, dt_s=step_at_most(self.sample_rate_hz, limit))

    @property
    def steps_per_sample(self) -> int:
        return int(round(1.0 / (self.sample_rate_hz * self.dt_s)))

    @property
    def n_samples(self) -> int:
        return int(round(self.duration_s * self.sample_rate_hz))

    @property
    def t_half(self) -> Array:
        """The half-step grid of the inputs, s: index 2k is the start of step k."""
        n_half = 2 * self.n_samples * self.steps_per_sample + 1
        return np.arange(n_half, dtype=np.float64) * (self.dt_s / 2)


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
        ad, bd = zoh(np.array([[0, 1], [-w * w, -2 * z * w]]), np.array([[0], [w * w]]), h)
        return ad, bd.ravel()


def zoh(a: Array, b: Array, h: float) -> tuple[Array, Array]:
    """Ad, Bd of x' = A x + B u with u held over h: the blocks of exp([[A, B], [0, 0]] h),
    as ``scipy.signal.cont2discrete(..., method='zoh')`` forms them (scipy.signal is not
    imported for it: its import takes about 1 s of every ``ntv sim``)."""
    n, m = b.shape
    ms = _expm(h * np.block([[a, b], [np.zeros((m, n + m))]]))
    return ms[:n, :n], ms[:n, n:]


def _expm(x: Array) -> Array:
    """exp(x) of a small matrix by scaling and squaring its Taylor series: scaled to
    |x|_1 <= 1/2, 18 terms leave < 1e-22. (scipy.linalg.expm agrees to round-off, 1e-16
    relative, but takes 10-25 ms on these 3 x 3 matrices, measured: most of a
    simulator's set-up.)"""
    norm = float(np.abs(x).sum(axis=0).max())
    squarings = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    scaled = x / 2.0 ** squarings
    term = np.eye(x.shape[0])
    total = term.copy()
    for k in range(1, 19):
        term = term @ scaled / k
        total = total + term
    for _ in range(squarings):
        total = total @ total
    return total


DRIVER_GRID_S = 1e-4          # the driver model is solved on its own fine grid


def driver_tilt(model: ipm_model.IpmModel, lateral_mps2: Callable[[Array], Array],
                t: Array, straight_beyond_s: tuple[float, float] | None = None) -> Array:
    """theta_d, theta_d', theta_d'' of the assumed driver at the (uniform) times ``t``.

    theta* = -atan(a(t + t_p) / g), a the path's lateral acceleration (+ left) as a
    function of time, clipped at the tilt limiters, through a critically damped
    second-order lag. The lag is solved on its own fixed 0.1 ms grid (exact ZOH
    discretisation) and read off at ``t``, so the driver is the same whatever the
    integration step; theta'' follows from the lag's equation at ``t``.
    ``straight_beyond_s``: times before and after which ``lateral_mps2`` is exactly 0
    (a course's straights); the target is evaluated only between them (the same
    numbers: on the 2e5 points of a 20 s run it took 4 ms of the driver's 8, measured).
    """
    d = model.data['driver']
    limit = float(model.data['tilt_limit_rad'])
    w, z = float(d['lag_natural_frequency_radps']), float(d['lag_damping_ratio'])
    preview = float(d['preview_s'])

    def target(tt: Array) -> Array:
        return np.clip(-np.arctan(lateral_mps2(tt + preview) / model.gravity), -limit, limit)
    fine = np.arange(0.0, float(t[-1]) + 2 * DRIVER_GRID_S, DRIVER_GRID_S)
    if straight_beyond_s is None:
        lo, u, straight = 0, target(fine), 0.0
    else:
        # on the straights the target is the one 1 s into the first (its sign of zero
        # too); the span widened by 10 grid points against the rounding of t + t_p
        straight = float(target(np.array([straight_beyond_s[0] - preview - 1.0]))[0])
        lo, hi = np.searchsorted(fine, [straight_beyond_s[0] - preview - 10 * DRIVER_GRID_S,
                                        straight_beyond_s[1] - preview + 10 * DRIVER_GRID_S])
        u = target(fine[lo:hi])
    a = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    b = np.array([[0.0], [w * w]])
    ad, bd = zoh(a, b, DRIVER_GRID_S)
    th, thd = _lag_at(np.ascontiguousarray(ad), np.ascontiguousarray(bd).ravel(),
                      np.ascontiguousarray(u, dtype=float), int(lo), straight, fine,
                      np.ascontiguousarray(t))
    acc = w * w * (target(t) - th) - 2 * z * w * thd
    return np.column_stack([th, thd, acc])


@njit(cache=True, error_model='numpy')
def _lag_step(ad, bd, x0, x1, uk):
    """One step of x[k+1] = Ad x[k] + Bd u[k], summed as ``multibody.zoh_response`` sums."""
    s0 = 0.0
    s0 += ad[0, 0] * x0
    s0 += ad[0, 1] * x1
    s1 = 0.0
    s1 += ad[1, 0] * x0
    s1 += ad[1, 1] * x1
    return s0 + bd[0] * uk, s1 + bd[1] * uk


@njit(cache=True, error_model='numpy')
def _lag_at(ad, bd, u, lo, straight, grid, t):
    """The two states of x[k+1] = Ad x[k] + Bd u[k], x[0] = 0, on ``grid``, read off at
    the sorted times ``t`` (grid[0] <= t < grid[-1]) by linear interpolation: what
    ``multibody.zoh_response`` (the recurrence of scipy.signal.dlsim, C = I) and then
    ``np.interp`` of each state give, in their order of operations (the same numbers),
    without the state history (its 2e5 points and the two interpolations over them took
    2.7 ms of a 20 s run, measured). u[k] is ``u[k - lo]`` where that is given, else
    ``straight``."""
    th = np.empty(t.shape[0])
    thd = np.empty(t.shape[0])
    x0, x1 = 0.0, 0.0                        # the state at grid[k]
    k = 0
    for i in range(t.shape[0]):
        ti = t[i]
        while grid[k + 1] <= ti:
            x0, x1 = _lag_step(ad, bd, x0, x1,
                               u[k - lo] if lo <= k < lo + u.shape[0] else straight)
            k += 1
        if ti == grid[k]:
            th[i], thd[i] = x0, x1
        else:
            y0, y1 = _lag_step(ad, bd, x0, x1,
                               u[k - lo] if lo <= k < lo + u.shape[0] else straight)
            dx = grid[k + 1] - grid[k]
            th[i] = (y0 - x0) / dx * (ti - grid[k]) + x0
            thd[i] = (y1 - x1) / dx * (ti - grid[k]) + x1
    return th, thd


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


# ----------------------------------------------------------------- the run's setup

@dataclass(frozen=True)
class DriveInputs:
    """What drives one run, on its half-step grid (:attr:`RunConfig.t_half`): the path the
    vehicle follows (speed, yaw rate and what integrates from them) and the roll-plane
    inputs."""

    t: Array                 # (2n+1,) s
    s: Array                 # (2n+1,) distance along the path, m
    speed: Array             # (2n+1,) forward speed, m/s
    yaw_rate: Array          # (2n+1,) rad/s, + turning left
    heading: Array           # (2n+1,) rad, from the world x axis
    xy: Array                # (2n+1, 2) world position of the path point, m
    theta: Array             # (2n+1, 3) theta_d, theta_d', theta_d'' at J_r,d
    lateral: Array           # (2n+1,) total lateral ground force, N
    road_y: Array            # (2n+1, nt) road height under each tire, paper y, m
    road_yd: Array           # (2n+1, nt) its rate, m/s
    bank_rad: float = 0.0    # road cross-slope, + falling to the vehicle's right


@dataclass(frozen=True)
class RunSetup:
    """Everything a simulator is made from; the dynamics effects transform it."""

    model: ipm_model.IpmModel
    config: RunConfig
    drive: DriveInputs
    strut_friction_n: Array | None = None      # Coulomb friction of each suspension
    plugins: tuple[PluginFn, ...] = ()         # Python force elements (CONTRACT.md)


def slalom_course(model: ipm_model.IpmModel, mirror: bool = False) -> Slalom:
    """The slalom of the vehicle data's ``course``."""
    c = model.data['course']
    return Slalom(float(c['radius_m']), float(c['offset_m']), float(c['lead_in_m']), mirror,
                  float(c['transition_m']), float(c['relaxation_m']))


def _cumtrapz(y: Array, t: Array) -> Array:
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])


INPUT_KEYS = ('theta', 'lateral', 'speed', 'yaw_rate')


def scenario_drive(model: ipm_model.IpmModel, config: RunConfig, course: Slalom | SteadyTurn,
                   inputs: Mapping[str, Array]) -> DriveInputs:
    """The drive of the scenario on a flat, level road.

    The path: ``course`` at the constant speed of ``config`` unless ``inputs`` give the
    path as ``speed`` and ``yaw_rate`` (a measured run; heading and position then
    integrate from them, from heading 0 at the origin). The roll-plane inputs: theta_d by
    the tilt mode and the path's lateral force m v r, each unless ``inputs`` gives it
    (``theta`` (2n+1, 3), ``lateral`` (2n+1,)). Every table is on the half-step grid."""
    t = config.t_half
    given: dict[str, Array] = {}
    for key, value in inputs.items():
        if key not in INPUT_KEYS:
            raise ValueError(f'unknown input table {key!r} (expected one of '
                             f'{", ".join(INPUT_KEYS)})')
        expect = (t.size, 3) if key == 'theta' else t.shape
        value = np.asarray(value, float)
        if value.shape != expect or not np.all(np.isfinite(value)):
            raise ValueError(f'input {key}: expected finite values of shape {expect}, '
                             f'got {value.shape}')
        given[key] = value.copy()
    if ('speed' in given) != ('yaw_rate' in given):
        raise ValueError('a measured path needs both input tables speed and yaw_rate')
    if 'speed' in given:
        speed, yaw_rate = given['speed'], given['yaw_rate']
        s = _cumtrapz(speed, t)
        heading = _cumtrapz(yaw_rate, t)
        xy = np.column_stack([_cumtrapz(speed * np.cos(heading), t),
                              _cumtrapz(speed * np.sin(heading), t)])

        def lateral_mps2(tt: Array) -> Array:
            return np.interp(tt, t, speed * yaw_rate)
        straight = None
    else:
        v = config.speed_mps
        speed = np.full(t.size, v)
        s = v * t
        yaw_rate = speed * course.curvature(s)
        x, y, heading = course.pose(s)
        xy = np.column_stack([x, y])

        def lateral_mps2(tt: Array) -> Array:
            # exact at any time (the driver's own grid), not read off this run's grid
            return v * v * course.curvature(v * tt)
        span = course.straight_beyond_m() if v > 0 else None
        straight = None if span is None else (span[0] / v, span[1] / v)
    theta = given.get('theta')
    if theta is None:
        theta = (driver_tilt(model, lateral_mps2, t, straight) if config.tilt == 'driver'
                 else np.zeros((t.size, 3)))
    lateral = given.get('lateral')
    if lateral is None:
        lateral = model.total_mass * speed * yaw_rate
    nt = len(model.tire_names)
    return DriveInputs(t, s, speed, yaw_rate, heading, xy, theta, lateral,
                       np.zeros((t.size, nt)), np.zeros((t.size, nt)))


def with_road(setup: RunSetup, road: RoadFn) -> RunSetup:
    """The setup on a road of heights ``road(s, tire)`` (m) under each tire; their rates
    from the road's slope along s: its own (``road.slope(s, tire)``, as
    ``effects.RoadProfile`` has) or by central differences."""
    eps = 1e-4
    d = setup.drive
    road_y = np.zeros_like(d.road_y)
    road_yd = np.zeros_like(d.road_yd)
    slope = getattr(road, 'slope', None)
    for w, name in enumerate(setup.model.tire_names):
        y = np.asarray(road(d.s, name), float)
        dy = (np.asarray(slope(d.s, name), float) if slope is not None else
              (np.asarray(road(d.s + eps, name), float)
               - np.asarray(road(d.s - eps, name), float)) / (2 * eps))
        if y.shape != d.s.shape or not np.all(np.isfinite(y)) or not np.all(np.isfinite(dy)):
            raise ValueError(f'road profile for {name}: expected finite heights '
                             f'of shape {d.s.shape}, got {y.shape}')
        road_y[:, w] = y
        road_yd[:, w] = dy * d.speed
    return replace(setup, drive=replace(d, road_y=road_y, road_yd=road_yd))


def bank_forces(model: ipm_model.IpmModel, bank_rad: float) -> Array:
    """Gravity on a banked road, less the kernel's vertical gravity: paper x gets
    -m g sin(bank), y gets back m g (1 - cos(bank))."""
    extra = np.zeros(model.q0.size)
    if bank_rad:
        g = model.gravity
        extra[0::3] = -model.mass * g * np.sin(bank_rad)
        extra[1::3] = model.mass * g * (1 - np.cos(bank_rad))
    return extra


def make_simulator(model: ipm_model.IpmModel, config: RunConfig, *,
                   course: Slalom | SteadyTurn | None = None,
                   inputs: Mapping[str, Array] | None = None, road: RoadFn | None = None,
                   plugins: Sequence[PluginFn] = (),
                   dynamics: Sequence[tuple[Any, Mapping[str, Any]]] = (),
                   motor: TiltMotor | None = None,
                   state: tuple[Array, Array] | None = None) -> IpmSimulator:
    """The one factory of simulators: the scenario's drive (:func:`scenario_drive`; the
    course defaults to the data's slalom), then the ``road`` profile (s, tire) -> height,
    then each dynamics effect (Effect, params) of :mod:`ntv_sim.effects` transforms the
    setup in turn; the simulator is made from the result. ``state``: (q, q') at t = 0
    instead of the static equilibrium at rest."""
    return IpmSimulator(make_setup(model, config, course=course, inputs=inputs, road=road,
                                   plugins=plugins, dynamics=dynamics), motor, state)


def make_setup(model: ipm_model.IpmModel, config: RunConfig, *,
               course: Slalom | SteadyTurn | None = None,
               inputs: Mapping[str, Array] | None = None, road: RoadFn | None = None,
               plugins: Sequence[PluginFn] = (),
               dynamics: Sequence[tuple[Any, Mapping[str, Any]]] = ()) -> RunSetup:
    """The setup :func:`make_simulator` makes its simulator of (the same arguments)."""
    fine = config.for_effects(dynamics, road, plugins)
    if fine is not config and inputs:
        raise ValueError(f'the inputs are sampled for a {config.dt_s * 1e3:.4g} ms step; '
                         f'these effects need {fine.dt_s * 1e3:.4g} ms (RunConfig.for_effects '
                         'before sampling them)')
    config = fine
    course = course or slalom_course(model, config.mirror)
    setup = RunSetup(model, config, scenario_drive(model, config, course, inputs or {}),
                     plugins=tuple(plugins))
    if road is not None:
        setup = with_road(setup, road)
    for effect, params in dynamics:
        setup = effect.apply(setup, params)
    return setup


def rest_equilibria(setups: Sequence[RunSetup]) -> None:
    """The static equilibria the simulators of ``setups`` start from, found side by side:
    the dynamic relaxations of those of one topology in the batched kernel (the same
    numbers as one by one; :func:`ntv_sim.model.ipm.equilibria`)."""
    ipm_model.equilibria([rest_call(s) for s in setups],
                         lambda calls: batch.side_by_side(calls, threads=1))


def rest_call(setup: RunSetup) -> tuple[ipm_model.IpmModel, float, float, Array, float]:
    """The arguments of :func:`ntv_sim.model.ipm.equilibrium` of a run's rest state: the
    inputs at t = 0 on a road at 0 (the simulator lifts it onto the road)."""
    d = setup.drive
    return (setup.model, float(d.theta[0, 0]), 0.0, bank_forces(setup.model, d.bank_rad),
            float(d.lateral[0]))


def simulate(model: ipm_model.IpmModel, config: RunConfig, **kwargs: Any) -> VehicleMotion:
    """One forward run with tilt ``none`` or ``driver`` (see :func:`make_simulator`)."""
    return make_simulator(model, config, **kwargs).run()


def rk4_step(acc: AccelFn, q: Array, qd: Array, g: int, h: float) -> tuple[Array, Array]:
    """One classical RK4 step of q'' = acc(row, q, q') from row g of the half-step grid
    (stages at rows g, g + 1, g + 1, g + 2)."""
    a1 = acc(g, q, qd)
    q2, v2 = q + 0.5 * h * qd, qd + 0.5 * h * a1
    a2 = acc(g + 1, q2, v2)
    q3, v3 = q + 0.5 * h * v2, qd + 0.5 * h * a2
    a3 = acc(g + 1, q3, v3)
    q4, v4 = q + h * v3, qd + h * a3
    a4 = acc(g + 2, q4, v4)
    return (q + h / 6 * (qd + 2 * v2 + 2 * v3 + v4),
            qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4))


@dataclass(frozen=True)
class CompiledPlugin:
    """A force plugin written as a numba function ``force(t, q, qd, params)`` -> the
    generalised forces (3n,), compiled for one explicit signature (float64, two C arrays
    of float64, the type of ``params``), with its parameters. Called from Python it is an
    ordinary plugin (``plugin(t, q, qd)``); a simulator whose one plugin is compiled steps
    it in compiled code (:func:`_plugin_integrate`, the same arithmetic as the Python RK4
    it replaces: ~0.25 ms a step there, most of it the calls from Python)."""

    force: Any
    params: tuple[Any, ...]

    def __call__(self, t: float, q: Array, qd: Array) -> Array:
        return self.force(float(t), np.ascontiguousarray(q, float),
                          np.ascontiguousarray(qd, float), self.params)

    def integrator(self, *args: Any) -> Callable[..., mb.Trajectory]:
        """:func:`_plugin_integrate` compiled for this force and these arguments (after
        the force and its parameters). The force is typed by its signature (a first-class
        function), not by its dispatcher: numba's cache holds the first across processes,
        the second never hits (measured: 10 s of compiling in each process)."""
        sig = ((types.FunctionType(self.force.nopython_signatures[0]), typeof(self.params))
               + tuple(typeof(a) for a in args))
        if sig not in _plugin_integrate.overloads:
            _plugin_integrate.compile(sig)
        compiled: Any = _plugin_integrate.overloads[sig]
        return compiled.entry_point


@njit(cache=True, error_model='numpy')
def _plugin_acc(force, params, t, g, q, qd, tables, q_extra, rows, elements, pattern):
    """q'' (and the sample's lambda and tire forces) at grid row g, the plugin's forces
    added as :meth:`IpmSimulator._inputs` adds them (to ``q_extra``)."""
    extra = q_extra + force(t[g], q, qd, params)
    return mb.accelerations(q, qd, tables.theta[g], rows, elements,
                            mb.Inputs(tables.road_y[g], tables.road_yd[g], tables.lateral[g],
                                      tables.torque[g], extra), pattern)


@njit(cache=True, error_model='numpy')
def _plugin_integrate(force, params, t, q, qd, h, n_steps, sample_every, tables, q_extra,
                      rows, elements, pattern):
    """:meth:`IpmSimulator._advance_python` with one :class:`CompiledPlugin`, compiled:
    :func:`rk4_step` of the same accelerations, :func:`~.model.multibody.project` (2
    iterations) after each step, written as they are (the same operations in the same
    order). ``t``: the times of the tables' rows. Returns a
    :class:`~.model.multibody.Trajectory` as the kernel does."""
    n3 = q.shape[0]
    ns = n_steps // sample_every + 1
    nt = tables.road_y.shape[1]
    out_q = np.zeros((ns, n3))
    out_qd = np.zeros((ns, n3))
    out_qdd = np.zeros((ns, n3))
    out_lam = np.zeros((ns, rows.kind.shape[0]))
    out_fn = np.zeros((ns, nt))
    out_fl = np.zeros((ns, nt))
    worst = 0.0
    for k in range(n_steps + 1):
        g = 2 * k
        a1, lam, fn, fl = _plugin_acc(force, params, t, g, q, qd, tables, q_extra, rows,
                                      elements, pattern)
        if k % sample_every == 0:
            s = k // sample_every
            out_q[s] = q
            out_qd[s] = qd
            out_qdd[s] = a1
            out_lam[s] = lam
            out_fn[s] = fn
            out_fl[s] = fl
        if k == n_steps:
            break
        q2, v2 = q + 0.5 * h * qd, qd + 0.5 * h * a1
        a2 = _plugin_acc(force, params, t, g + 1, q2, v2, tables, q_extra, rows, elements,
                         pattern)[0]
        q3, v3 = q + 0.5 * h * v2, qd + 0.5 * h * a2
        a3 = _plugin_acc(force, params, t, g + 1, q3, v3, tables, q_extra, rows, elements,
                         pattern)[0]
        q4, v4 = q + h * v3, qd + h * a3
        a4 = _plugin_acc(force, params, t, g + 2, q4, v4, tables, q_extra, rows, elements,
                         pattern)[0]
        q, qd, viol = mb.project(q + h / 6 * (qd + 2 * v2 + 2 * v3 + v4),
                                 qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4),
                                 tables.theta[g + 2], rows, 2, pattern)
        worst = max(worst, viol)
    return mb.Trajectory(q, qd, out_q, out_qd, out_qdd, out_lam, out_fn, out_fl, worst)


# ----------------------------------------------------------------------- the simulator

class _Samples:
    """The samples recorded so far: rows of preallocated arrays, one per output, grown by
    doubling. A kernel call's block of samples is copied in once (as lists of per-sample
    arrays, joined when read, they cost ~5 ms of a 20 s run's 30 ms outside the kernel,
    measured); ``drop`` moves the rows kept to the front, so a live run that forgets
    each sample stays within its first allocation."""

    FIELDS = ('q', 'qd', 'qdd', 'lam', 'fn', 'fl', 'torque')

    def __init__(self, shapes: Mapping[str, tuple[int, ...]], capacity: int) -> None:
        self.n = 0
        self._rows = {k: np.empty((capacity,) + shapes[k]) for k in self.FIELDS}

    def append(self, rows: Mapping[str, Array]) -> None:
        """Append the same number of rows to every output."""
        end = self.n + len(rows['q'])
        capacity = len(self._rows['q'])
        if end > capacity:
            for k, a in self._rows.items():
                grown = np.empty((max(end, 2 * capacity),) + a.shape[1:])
                grown[:self.n] = a[:self.n]
                self._rows[k] = grown
        for k in self.FIELDS:
            self._rows[k][self.n:end] = rows[k]
        self.n = end

    def __getitem__(self, key: str) -> Array:
        """The rows of output ``key`` recorded so far (a view: copy to keep)."""
        return self._rows[key][:self.n]

    def keep(self, n: int) -> None:
        """Drop the rows from ``n`` on."""
        self.n = min(self.n, n)

    def drop(self, n: int) -> None:
        """Drop the first ``n`` rows."""
        n = min(n, self.n)
        for a in self._rows.values():
            a[:self.n - n] = a[n:self.n]
        self.n -= n


class RunInterrupted(Exception):
    """A run stopped before its end on request (not an error of the model)."""


class IpmSimulator:
    """The IPM roll-plane model on its course, advanced one sensor sample at a time.

    Made by :func:`make_simulator`. ``run()`` integrates the whole run in compiled calls
    of ``CHUNK_SAMPLES`` each when nothing needs Python in the loop (tilt
    ``none``/``driver`` without plugins, or with one :class:`CompiledPlugin`);
    ``advance(torque_cmd)`` steps one sensor
    period, for the ROS node and the closed tilt loop. Either ends the run at the first
    sample the model cannot represent (:mod:`ntv_sim.validity`): :attr:`status` says
    what and when, and the motion stops there.
    """

    CHUNK_SAMPLES = 100          # 1 s at 100 Hz between checks of the model's validity
    CAPACITY_SAMPLES = 4096      # the outputs' first allocation at most (_Samples)

    def __init__(self, setup: RunSetup, motor: TiltMotor | None = None,
                 state: tuple[Array, Array] | None = None) -> None:
        self.setup = setup
        self.model = model = setup.model
        self.config = config = setup.config
        self.plugins = setup.plugins
        # one compiled plugin: stepped in compiled calls, chunk by chunk, as the kernel is
        self._compiled = (setup.plugins[0] if len(setup.plugins) == 1
                          and isinstance(setup.plugins[0], CompiledPlugin) else None)
        self.motor = motor or TiltMotor()
        self._ad, self._bd = self.motor.discretise(config.dt_s / 2)
        free = config.tilt == 'controller'
        self.rows = model.rows(free_tilt=free)
        # multibody.integrate with the Schur factor of these rows unrolled (same numbers)
        self._kernel = schur_code.kernel(self.rows)
        self._pattern = mb._symbolic(self.rows)      # the Python-stepped paths' solves
        self.forces = model.force_elements(undamped=config.undamped,
                                           strut_friction_n=setup.strut_friction_n,
                                           tilt_stop=free)
        d = setup.drive
        self.q_extra = bank_forces(model, d.bank_rad)
        # the torque table is the one the run writes: the tilt motor's, sample by sample
        # (filled now, not lazily mapped zeros: a live run's memory stays flat)
        self.tables = mb.InputTables(d.theta, d.road_y, d.road_yd, d.lateral,
                                     np.full(d.t.size, 0.0))
        self.motor_state = np.zeros(2)                   # tau, tau'
        self.q, self.qd = state if state is not None else self._rest_state()
        self.k = 0                                        # samples taken so far
        self.max_violation = 0.0
        self.status = RunStatus()
        height = float(ipm_model.mass_centre(model, self.q)[1] - np.mean(d.road_y[0]))
        self.rollover_angle_rad = static_rollover_angle(
            0.5 * float(model.data['layout']['track_w_m']), height)
        self._side_tires = tuple(model.side_tires)       # _check's, once (a property)
        # at most a run's samples in the first allocation (a long live run forgets them)
        nt = len(model.tire_names)
        self._out = _Samples({'q': (self.q.size,), 'qd': (self.q.size,),
                              'qdd': (self.q.size,), 'lam': (self.rows.kind.shape[0],),
                              'fn': (nt,), 'fl': (nt,), 'torque': ()},
                             min(config.n_samples + 1, self.CAPACITY_SAMPLES))
        self._spacing: Array | float | None = None        # of the grid (_path_rates)
        self._base = 0                 # the sample _out starts at (see forget)
        self._record(0)
        self._check(0)

    @property
    def done(self) -> bool:
        """The run is over: at its end, or where the model stopped holding."""
        return self.k >= self.config.n_samples or not self.status.ok

    def _rest_state(self) -> tuple[Array, Array]:
        """The static equilibrium under the inputs at t = 0, lifted by the mean road
        height under the tires, at rest."""
        d = self.setup.drive
        n3 = self.model.q0.size
        try:
            eq = ipm_model.equilibrium(*rest_call(self.setup))
            lift = np.zeros(n3)
            lift[1::3] = float(np.mean(d.road_y[0]))
            q, _, _ = mb.project(eq.q + lift, np.zeros(n3), d.theta[0], self.rows, 3)
        except ValueError as exc:
            heights = ', '.join(f'{n} {h:.3g} m' for n, h in
                                zip(self.model.tire_names, d.road_y[0]))
            raise ipm_model.ModelDataError(
                f'no static equilibrium at t = 0 under these inputs (theta_d '
                f'{d.theta[0, 0]:.3g} rad, road under {heights}): {exc}') from None
        return q, np.zeros(n3)

    # -- stepping -------------------------------------------------------------------------
    def _inputs(self, g: int, q: Array, qd: Array) -> mb.Inputs:
        extra = self.q_extra
        if self.plugins:
            t = float(self.setup.drive.t[g])
            extra = self.q_extra.copy()      # the bank's gravity, then each plugin's forces
            for fn in self.plugins:
                f = np.asarray(fn(t, q, qd), float)
                if f.shape != q.shape or not np.all(np.isfinite(f)):
                    raise EffectsFileError(
                        f'force plugin returned {f.shape} values or a non-finite one at t = '
                        f'{t:.3f} s; expected {q.shape[0]} finite generalised forces')
                extra = extra + f
        tb = self.tables
        return mb.Inputs(tb.road_y[g], tb.road_yd[g], tb.lateral[g], tb.torque[g], extra)

    def _record(self, g: int) -> None:
        qdd, lam, fn, fl = mb.accelerations(self.q, self.qd, self.tables.theta[g], self.rows,
                                            self.forces, self._inputs(g, self.q, self.qd),
                                            self._pattern)
        self._out.append({'q': self.q[None], 'qd': self.qd[None], 'qdd': qdd[None],
                          'lam': lam[None], 'fn': fn[None], 'fl': fl[None],
                          'torque': self.tables.torque[g:g + 1]})

    def _set_motor(self, g0: int, n_half: int, torque_cmd: float) -> None:
        cmd = float(np.clip(torque_cmd, -self.motor.max_torque_nm, self.motor.max_torque_nm))
        x = self.motor_state
        torque = self.tables.torque
        for g in range(g0 + 1, g0 + n_half + 1):
            x = self._ad @ x + self._bd * cmd
            torque[g] = x[0]
        self.motor_state = x

    def _lost_rank(self, exc: ValueError) -> None:
        """A kernel found the constraints singular in the step to sample k + 1."""
        t = (self.k + 1) / self.config.sample_rate_hz
        g = 2 * (self.k + 1) * self.config.steps_per_sample
        road = ', '.join(f'{n} {h:.3g} m' for n, h in
                         zip(self.model.tire_names, self.tables.road_y[g]))
        self.status = RunStatus(
            'left_model_validity', t, f'no configuration meets the joints, the tilt and the '
            f'road any more (the constraints lost rank: {exc}); theta_d '
            f'{self.tables.theta[g, 0]:.3g} rad, road under {road}')

    def _check(self, start: int) -> None:
        """End the run at the first sample from ``start`` on that departs from the model."""
        o = self._out
        b1 = int(self.model.tilt_bodies[0])
        q = o['q'][start - self._base:]
        found = first_departure((start + np.arange(q.shape[0])) / self.config.sample_rate_hz,
                                q[:, 3 * b1 + 2], o['fn'][start - self._base:],
                                self.rollover_angle_rad, 'the chassis m_b1',
                                self._side_tires, self.model.tire_names)
        if found is None:
            return
        i, self.status = found
        keep = start + i + 1
        o.keep(keep - self._base)
        self.k = keep - 1

    def forget(self, before: int) -> None:
        """Drop the recorded samples before ``before``: a live run publishes each sample
        once, so its memory stays flat over any duration; :meth:`motion` then starts at
        ``before`` or later."""
        drop = before - self._base
        if drop > 0:
            self._out.drop(drop)
            self._base = before

    def advance(self, torque_cmd: float = 0.0) -> None:
        """Integrate one sensor period; ``torque_cmd`` (N m) drives the tilt motor."""
        cfg = self.config
        if self.done:
            raise RuntimeError('the run is over')
        n = cfg.steps_per_sample
        g0 = 2 * self.k * n
        if cfg.tilt == 'controller':
            self._set_motor(g0, 2 * n, torque_cmd)
        try:
            if self.plugins and self._compiled is None:
                q, qd, viol = self._advance_python(g0, n)
            else:
                run = self._integrate(g0, n)
                q, qd, viol = run.q, run.qd, run.max_violation
            q_prev, qd_prev = self.q, self.qd
            self.q, self.qd = q, qd
            try:
                self._record(g0 + 2 * n)
            except ValueError:
                self.q, self.qd = q_prev, qd_prev
                raise
        except EffectsFileError:
            raise
        except ValueError as exc:                  # the kernels raise only on lost rank
            self._lost_rank(exc)
            return
        self.max_violation = max(self.max_violation, viol)
        self.k += 1
        self._check(self.k)

    def _integrate(self, g0: int, steps: int) -> mb.Trajectory:
        """``steps`` steps from grid row ``g0`` in one compiled call: the kernel, or with a
        compiled plugin :func:`_plugin_integrate`."""
        cfg = self.config
        rows = slice(g0, g0 + 2 * steps + 1)
        window = self.tables.window(rows)
        if self._compiled is not None:
            args = (self.setup.drive.t[rows], self.q, self.qd, cfg.dt_s, steps,
                    cfg.steps_per_sample, window, self.q_extra, self.rows, self.forces,
                    self._pattern)
            return self._compiled.integrator(*args)(self._compiled.force,
                                                    self._compiled.params, *args)
        return self._kernel.integrate(self.q, self.qd, cfg.dt_s, steps, cfg.steps_per_sample,
                                      window, self.q_extra, self.rows, self.forces)

    def _advance_python(self, g0: int, n: int) -> tuple[Array, Array, float]:
        """RK4 + projection with Python force plugins evaluated at every stage."""
        theta = self.tables.theta

        def acc(gi: int, qq: Array, vv: Array) -> Array:
            return mb.accelerations(qq, vv, theta[gi], self.rows, self.forces,
                                    self._inputs(gi, qq, vv), self._pattern)[0]
        q, qd = self.q, self.qd
        worst = 0.0
        for step in range(n):
            g = g0 + 2 * step
            q, qd = rk4_step(acc, q, qd, g, self.config.dt_s)
            q, qd, viol = mb.project(q, qd, theta[g + 2], self.rows, 2, self._pattern)
            worst = max(worst, float(viol))
        return q, qd, worst

    def run(self, should_stop: Callable[[], bool] | None = None) -> VehicleMotion:
        """Integrate to the end (tilt none/driver), or to where the model stops holding,
        and return the motion. ``should_stop`` is asked between chunks (a node shutting
        down while its run is computed): True raises :class:`RunInterrupted`."""
        cfg = self.config
        if cfg.tilt == 'controller':
            raise ValueError('tilt controller needs a torque per sample: use advance()')
        n = cfg.steps_per_sample
        while not self.done:
            if should_stop is not None and should_stop():
                raise RunInterrupted(f'run stopped at sample {self.k}')
            if self.plugins and self._compiled is None:
                self.advance()
                continue
            m = min(self.CHUNK_SAMPLES, cfg.n_samples - self.k)
            g0 = 2 * self.k * n
            try:
                run = self._integrate(g0, m * n)
            except ValueError:
                # the rank was lost in this chunk: step it sample by sample to say where
                for _ in range(m):
                    if self.done:
                        break
                    self.advance()
                continue
            self._take(run, g0, m)
        return self.motion()

    def _take(self, run: mb.Trajectory, g0: int, m: int) -> None:
        """Append the ``m`` samples a kernel call from grid row ``g0`` returned, then end
        the run where they depart from the model."""
        n = self.config.steps_per_sample
        self.q, self.qd = run.q, run.qd
        self.max_violation = max(self.max_violation, run.max_violation)
        self._out.append({'q': run.sample_q[1:], 'qd': run.sample_qd[1:],
                          'qdd': run.sample_qdd[1:], 'lam': run.sample_lam[1:],
                          'fn': run.sample_fn[1:], 'fl': run.sample_fl[1:],
                          'torque': self.tables.torque[g0 + 2 * n:g0 + 2 * m * n + 1:2 * n]})
        start = self.k + 1
        self.k += m
        self._check(start)

    # -- outputs --------------------------------------------------------------------------
    def _path_rates(self, g: npt.NDArray[Any]) -> tuple[Array, Array]:
        """The path's acceleration and yaw acceleration at grid rows ``g``
        (:func:`gradient_at`; the grid's spacings once: a live run asks for one sample at a
        time, and the grid of a 10-min run has 1.2e6 points)."""
        if self._spacing is None:
            self._spacing = grid_spacing(self.setup.drive.t)
        d = self.setup.drive
        return (gradient_at(d.speed, self._spacing, g),
                gradient_at(d.yaw_rate, self._spacing, g))

    def motion(self, start: int = 0) -> VehicleMotion:
        """The motion sampled so far (from sample ``start``), as a :class:`VehicleMotion`."""
        m = self.model
        o = self._out
        if start < self._base:
            raise ValueError(f'samples before {self._base} were dropped (forget)')
        i0 = start - self._base
        q, qd, qdd = o['q'][i0:].copy(), o['qd'][i0:].copy(), o['qdd'][i0:].copy()
        lam = o['lam'][i0:].copy()
        n = q.shape[0]
        cfg = self.config
        index = start + np.arange(n)
        t = index / cfg.sample_rate_hz
        g = index * 2 * cfg.steps_per_sample
        d = self.setup.drive
        accel, yaw_accel = self._path_rates(g)
        path = PathSamples(d.speed[g], accel, d.yaw_rate[g], yaw_accel, d.heading[g])
        b1, b2 = m.tilt_bodies
        roll = q[:, [3 * b1 + 2, 3 * b2 + 2]]
        roll_rate = qd[:, [3 * b1 + 2, 3 * b2 + 2]]
        imus = tuple(imu_motion(m, mount, q, qd, qdd, path, d.bank_rad) for mount in m.imus)
        fn = o['fn'][i0:].copy()
        tilt = roll[:, 1] - roll[:, 0]
        # (4)-(5) at every sample in one compiled call each (reaction() per sample)
        j2 = ipm_model.reaction_history(m, q, lam, 'J2', 'm_b1')[:, :2].reshape(n, 2)
        tilt_torque = (ipm_model.reaction_history(
            m, q, lam, m.joint_names[-1], m.body_names[m.tilt_bodies[0]])[:, 2]
                       if cfg.tilt != 'controller'
                       else -o['torque'][i0:])
        extra = {'q': q, 'qd': qd, 'qdd': qdd, 'lam': lam,
                 'j2_reaction_on_m_b1': j2,              # paper frame [F_x, F_y], N
                 'motor_torque': o['torque'][i0:].copy(), 'tilt_mode': cfg.tilt}
        wheelbase = float(m.data['layout']['wheelbase_m'])
        # front steering angle that tracks the path: kinematic delta = atan(L kappa)
        curvature = path.yaw_rate / np.maximum(path.speed, MIN_STEER_SPEED_MPS)
        return VehicleMotion(
            model='ipm', t=t, imus=imus, tilt_angle=tilt,
            tilt_rate=roll_rate[:, 1] - roll_rate[:, 0],
            steering=np.arctan(wheelbase * curvature), speed=path.speed,
            position=d.xy[g], yaw=path.heading,
            body_names=('m_b1', 'm_b2'), body_roll=roll, body_roll_rate=roll_rate,
            tire_names=m.tire_names, tire_normal_force=fn,
            tire_lateral_force=o['fl'][i0:].copy(), tilt_torque=tilt_torque,
            lateral_acceleration=self.tables.lateral[g] / m.total_mass,
            max_constraint_violation=float(self.max_violation), extra=extra,
            status=self.status)


def run_batch(sims: Sequence[IpmSimulator], threads: int = 0) -> list[VehicleMotion]:
    """:meth:`IpmSimulator.run` of several unstarted simulators side by side, in parallel
    over the cores (``threads`` 0: one per core): variants with their own parameters,
    inputs and effects. The variants of one step, length and constraint topology run
    together in the batched kernel (:mod:`.model.batch`: SIMD across them, blocks of
    them in threads) when there are at least ``batch.MIN_VARIANTS`` of them, any other
    alone in a thread (:func:`~ntv_sim.model.multibody.integrate_many`). Each motion is the
    one its own ``run()`` gives (the same numbers), ended where the model stops holding (its
    ``max_constraint_violation`` then covers the steps integrated beyond, to the end). A
    variant whose whole-run call fails (its constraints lose rank) is run by its own
    ``run()``, chunk by chunk, which says where."""
    for sim in sims:
        if sim.k or sim.plugins or sim.config.tilt == 'controller':
            raise ValueError('a batch holds unstarted runs with tilt none or driver, '
                             'without force plugins')

    def args(sim: IpmSimulator) -> tuple[Any, ...]:
        cfg = sim.config
        n = cfg.steps_per_sample
        return (sim.q, sim.qd, cfg.dt_s, cfg.n_samples * n, n, sim.tables, sim.q_extra,
                sim.rows, sim.forces)

    def whole(sim: IpmSimulator) -> mb.Trajectory | None:
        try:
            return sim._kernel.integrate(*args(sim))
        except ValueError:
            return None
    runs = batch.side_by_side([args(sim) for sim in sims], threads)
    alone = [i for i, run in enumerate(runs) if run is None]
    for i, run in zip(alone, mb.integrate_many(whole, [(sims[i],) for i in alone], threads)):
        runs[i] = run
    for sim, run in zip(sims, runs):
        if run is None:
            sim.run()
        else:
            sim._take(run, 0, sim.config.n_samples)
    return [sim.motion() for sim in sims]


def grid_spacing(t: Array) -> Array | float:
    """The spacings of the points ``t``, one number when they are all equal: as
    ``np.gradient`` takes its coordinates (numpy 2's ``gradient``)."""
    dx = np.diff(t)
    return float(dx[0]) if bool((dx == dx[0]).all()) else dx


def gradient_at(f: Array, dx: Array | float, g: npt.NDArray[Any]) -> Array:
    """``np.gradient(f, t)[g]`` (second order inside, first at the ends; ``dx``:
    :func:`grid_spacing` of t) at the rows ``g`` only, in its order of operations (the
    same numbers: the whole grid's two gradients took 0.7 ms of a 20 s run, measured)."""
    g = np.asarray(g)
    out = np.empty(g.shape)
    inner = (g > 0) & (g < f.size - 1)
    i = g[inner]
    if np.ndim(dx) == 0:
        out[inner] = (f[i + 1] - f[i - 1]) / (2. * dx)
        first = last = dx
    else:
        dx1, dx2 = dx[i - 1], dx[i]           # type: ignore[index]
        a = -(dx2) / (dx1 * (dx1 + dx2))
        b = (dx2 - dx1) / (dx1 * dx2)
        c = dx1 / (dx2 * (dx1 + dx2))
        out[inner] = a * f[i - 1] + b * f[i] + c * f[i + 1]
        first, last = dx[0], dx[-1]           # type: ignore[index]
    out[g == 0] = (f[1] - f[0]) / first
    out[g == f.size - 1] = (f[-1] - f[-2]) / last
    return out


MIN_STEER_SPEED_MPS = 0.1     # below it the kinematic steering angle is that of 0.1 m/s


class PathSamples(NamedTuple):
    """The path at the sample times: speed (m/s), its rate (m/s^2), yaw rate (rad/s), its
    rate (rad/s^2), heading (rad)."""

    speed: Array
    accel: Array
    yaw_rate: Array
    yaw_accel: Array
    heading: Array


def imu_motion(model: ipm_model.IpmModel, mount: ipm_model.ImuMount, q: Array, qd: Array,
               qdd: Array, path: PathSamples, bank_rad: float = 0.0) -> BodyMotion:
    r"""World-frame kinematics of an IMU: its body's roll-plane motion carried along the
    path, the sensor frame turned by its mounting (vehicle file ``imus``: ``position_m``
    in the body frame from its mass centre, ``orientation_xyzw``).

    The path frame H (x forward, y left, z up, level) moves with the path point O and
    turns at the yaw rate r; O's acceleration is the path's, (v', v r, 0) in H. The
    roll-plane model drives its bodies with the lateral ground force m v r along the road
    (paper x), so the motion of the sensor point P relative to O is the model's: its
    paper-frame acceleration (r_b'' + alpha x s - w^2 s, s the mounting point turned by
    the body's roll psi) less the path's v r, in the road frame, which a bank rolls about
    the forward axis. P sits at u = (forward_m, u_y, u_z) in H (u_y: its lateral place
    less the system mass centre's, rolled by the bank like its height u_z), so

        a = O'' + R_bank (a_paper - (v r, 0)) + 2 omega_H x u' + omega_H' x u
              + omega_H x (omega_H x u),           omega_H = r z
        a_x = v' - 2 r u_y' - r' u_y - r^2 u_x,   a_y = v r + [R_bank ...]_y + r' u_x - r^2 u_y

    (without a bank, a_y is the paper-x acceleration plus the yaw terms); for two points of
    one body the difference is the rigid-body transfer alpha x s + omega x (omega x s),
    omega = (psi', 0, r), alpha = (psi'', psi' r, r'). Angular velocity: the body's roll
    rate about the forward axis plus r about the vertical. The sensor frame is the body's
    (roll psi + bank, heading) turned by the mounting's quaternion.
    """
    b = model.body(mount.body)
    n = q.shape[0]
    px, py = mount.paper_point
    psi, w, al = q[:, 3 * b + 2], qd[:, 3 * b + 2], qdd[:, 3 * b + 2]
    c, sn = np.cos(psi), np.sin(psi)
    sx, sy = c * px - sn * py, sn * px + c * py
    # paper-frame acceleration of the mounting point: r'' + alpha x s - w^2 s
    ax = qdd[:, 3 * b] - al * sy - w * w * sx
    ay = qdd[:, 3 * b + 1] + al * sx - w * w * sy
    r, rd = path.yaw_rate, path.yaw_accel
    v_r = path.speed * r
    # the road frame (paper x lateral-left, y up) is rolled by the bank about the forward
    # axis
    cb, sb = np.cos(bank_rad), np.sin(bank_rad)
    lat = v_r + cb * (ax - v_r) - sb * ay
    up = sb * (ax - v_r) + cb * ay
    m = model.mass
    rel = q[:, 3 * b] + sx - q[:, 0::3] @ m / m.sum()
    rel_d = qd[:, 3 * b] - w * sy - qd[:, 0::3] @ m / m.sum()
    height, height_d = q[:, 3 * b + 1] + sy, qd[:, 3 * b + 1] + w * sx
    u_y = cb * rel - sb * height
    u_yd = cb * rel_d - sb * height_d
    u_x = float(mount.position_m[0])
    a_fwd = path.accel - 2 * r * u_yd - rd * u_y - r * r * u_x
    lat = lat + rd * u_x - r * r * u_y
    ch, sh = np.cos(path.heading), np.sin(path.heading)
    acc = np.column_stack([ch * a_fwd - sh * lat, sh * a_fwd + ch * lat, up])
    omega = np.column_stack([ch * w, sh * w, r])
    # the body's rotation times the mounting's, both as scipy's Rotation normalises them
    # (its product written out: the same bits, 0.3 ms for 2001 samples instead of 1.1)
    body = Rotation.from_quat(quaternion_rpy(np.column_stack([psi + bank_rad, np.zeros(n),
                                                              path.heading]))).as_quat()
    rpy = Rotation.from_quat(compose_quaternions(body, mount.rotation.as_quat()[None])
                             ).as_euler(RPY)
    rpy[:, 0] = _nearest_branch(rpy[:, 0], psi + bank_rad)
    rpy[:, 2] = _nearest_branch(rpy[:, 2], path.heading)
    return BodyMotion(mount.name, rpy, omega, acc)


def _nearest_branch(angle: Array, near: Array) -> Array:
    """``angle`` plus the multiple of 2 pi that brings it nearest ``near``."""
    return angle + 2 * np.pi * np.round((near - angle) / (2 * np.pi))
