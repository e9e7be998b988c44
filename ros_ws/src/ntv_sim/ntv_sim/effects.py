r"""The effect library: what the nominal IPM model of seed 000 leaves out (CONTRACT.md).

Each effect is a physical model with parameters (units, plausible ranges, a typical
magnitude) and a reference for its form, written once and used both by
``ntv sim --effects`` (to make a "reference vehicle") and by the gap diagnosis (as a
candidate). Two kinds:

* ``dynamics`` effects change what the roll-plane model computes: each transforms the
  :class:`~ntv_sim.ipm_sim.RunSetup` of a run (model data, input tables, force
  elements) into another, before the simulator is made from it;
* ``sensor`` effects change only what the sensors report; they act on the
  :class:`~ntv_sim.sensors.models.SensorStreams` and never re-run the dynamics.

Frames as everywhere: paper roll plane x lateral-left, y up; roll + leaning right.
"""
from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
import math
from typing import Any

from numba import njit
import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from ntv_sim.ipm_sim import RunSetup, with_road
from ntv_sim.sensors.models import RPY, ImuStream, SensorStreams, quaternion_rpy, rpy_quaternion

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Param:
    name: str
    unit: str
    low: float
    high: float
    typical: float          # a magnitude a real vehicle plausibly has
    doc: str


@dataclass(frozen=True)
class Effect:
    name: str
    kind: str               # 'dynamics' | 'sensor'
    params: tuple[Param, ...]
    reference: str
    doc: str
    apply: Callable[..., Any]    # dynamics: (RunSetup, params) -> RunSetup;
                                 # sensor: (SensorStreams, params) -> SensorStreams
    # dynamics: the largest integration step (s) at which the effect is simulated
    # accurately, given its parameters (None: the model's own, ipm_sim.DT_S)
    max_step_s: Callable[[Mapping[str, float]], float] | None = None

    def defaults(self) -> dict[str, float]:
        return {p.name: 0.0 for p in self.params}

    def check(self, params: Mapping[str, Any]) -> dict[str, float]:
        """Validate a parameter mapping (unknown keys, non-numbers, out of range)."""
        known = {p.name: p for p in self.params}
        extra = set(params) - set(known) - {'seed'}
        if extra:
            raise ValueError(f'effect {self.name}: unknown parameter {sorted(extra)[0]!r} '
                             f'(expected {", ".join(known)})')
        out = self.defaults()
        for k, v in params.items():
            if k == 'seed':
                whole = isinstance(v, int) or (isinstance(v, float) and v.is_integer())
                if isinstance(v, bool) or not whole or v < 0:
                    raise ValueError(f'effect {self.name}.seed: expected a whole number '
                                     f'>= 0, got {v!r}')
                out[k] = int(v)
                continue
            try:
                x = float(v)
            except (TypeError, ValueError):
                raise ValueError(f'effect {self.name}.{k}: expected a number, got {v!r}') from None
            p = known[k]
            if not (np.isfinite(x) and p.low <= x <= p.high):
                raise ValueError(f'effect {self.name}.{k}: {x} {p.unit} outside the plausible '
                                 f'range [{p.low}, {p.high}]')
            out[k] = x
        return out


# ------------------------------------------------------------------ dynamics effects

def _joint_friction(setup: RunSetup, p: Mapping[str, float]) -> RunSetup:
    # Coulomb friction in the suspension struts and links (S1-S3 and the parallel links
    # J7-J10 they move): F = -F_c tanh(v / v_eps), v the strut's extension rate.
    return replace(setup, strut_friction_n=np.full(len(setup.model.spring_names),
                                                   p['strut_coulomb_n']))


# The steps these two effects need, measured against a 0.125-0.25 ms reference over the
# 20 s slalom at 8 m/s (notes/speed.md): the 12-40 Hz RMS of the step's error in the IMUs'
# accelerations against that of the signal. Friction, F_c tanh(v / 0.01 m/s), is a
# damper of F_c / 0.01 N s/m near rest: RK4 goes unstable at F_c h ~ 0.15-0.2 N s
# (F_c = 200 N at 1 ms: the error 6x the signal); at F_c h <= 0.06 N s every level from
# 30 to 400 N is within 0.8 % up to 1 ms (at 2 ms, 60 N: 2.7 %). The road drives the
# tires at up to 80 Hz (10 cycles/m at 8 m/s): at 2 ms 0.8-1.8 % (typical to 10x typical
# level), at 1 ms 0.14-0.33 %.
FRICTION_STEP_NS = 0.06       # N s: the largest step times F_c
FRICTION_MAX_STEP_S = 1e-3
ROAD_STEP_S = 1e-3


def _friction_step(p: Mapping[str, float]) -> float:
    f_c = p['strut_coulomb_n']
    return min(FRICTION_MAX_STEP_S, FRICTION_STEP_NS / f_c) if f_c > 0 else math.inf


def _road_roughness(setup: RunSetup, p: Mapping[str, float]) -> RunSetup:
    layout = setup.model.data['layout']
    profile = iso8608_profile(p['gd_n0_m3'], int(p.get('seed', 0)),
                              float(layout['wheelbase_m']) + float(layout['l_c_m']),
                              coherence=p['track_coherence'],
                              coherence_decay_m=p['coherence_decay_m'])
    return with_road(setup, profile)


def _tire_lateral_compliance(setup: RunSetup, p: Mapping[str, float]) -> RunSetup:
    # Relaxation length sigma: the lateral force builds up over sigma of travel,
    # dF/ds = (f - F) / sigma (Pacejka, Tire and Vehicle Dynamics, 3rd ed., 8.2): in time a
    # first-order lag with time constant sigma / v(t).
    sigma = p['relaxation_length_m']
    if sigma <= 0:
        return setup
    d = setup.drive
    h = float(d.t[1] - d.t[0])
    # exact over each half step for f linear in it (first-order hold), the time constant
    # at the step's mean speed: F_k = a F_k-1 + (1 - a) f_k-1 + c (f_k - f_k-1), with
    # a = exp(-x), c = 1 - (1 - a) / x, x = h v / sigma. (The zero-order hold F_k = a F_k-1
    # + (1 - a) f_k lags by half a step: 1.6 % of the 12-40 Hz accelerations at 1 ms.)
    x = h * np.maximum(0.5 * (d.speed[1:] + d.speed[:-1]), 0.0) / sigma
    one_less_a = -np.expm1(-x)
    c = np.where(x > 1e-8, 1.0 - one_less_a / np.maximum(x, 1e-300), 0.5 * x)
    return replace(setup, drive=replace(d, lateral=_first_order_hold_lag(
        d.lateral, 1.0 - one_less_a, one_less_a, c)))


@njit(cache=True)
def _first_order_hold_lag(f: Array, a: Array, b: Array, c: Array) -> Array:
    """F_0 = 0, F_k = a F_k-1 + b f_k-1 + c (f_k - f_k-1) (a, b, c per interval)."""
    out = np.empty_like(f)
    out[0] = 0.0
    for k in range(1, f.size):
        out[k] = a[k - 1] * out[k - 1] + b[k - 1] * f[k - 1] + c[k - 1] * (f[k] - f[k - 1])
    return out


def _driver_lean(setup: RunSetup, p: Mapping[str, float]) -> RunSetup:
    # The driver sits off the centre line: m_b2's mass centre moves sideways by dx in its
    # own frame. Rebuilding the body about its new mass centre is exact: every point of
    # m_b2 (joints, spring, IMU) moves by -dx in m_b2's frame.
    return replace(setup, model=setup.model.with_mass_centre_shift('m_b2', p['offset_m']))


def _mass_error(setup: RunSetup, p: Mapping[str, float]) -> RunSetup:
    # The driver's mass differs from Table III's m_b2; inertia scales with it (same shape).
    # The path's lateral force follows the total mass.
    f = 1.0 + p['m_b2_relative']
    m = setup.model
    b = m.body('m_b2')
    new = m.with_body('m_b2', mass_kg=float(m.mass[b] * f), inertia_kgm2=float(m.inertia[b] * f))
    d = setup.drive
    return replace(setup, model=new,
                   drive=replace(d, lateral=d.lateral * (new.total_mass / m.total_mass)))


def _road_bank(setup: RunSetup, p: Mapping[str, float]) -> RunSetup:
    # A road cross-slope: gravity tilts in the road frame by the bank (+ the road falls to
    # the right) and the tires hold the vehicle on it by friction.
    bank = float(p['bank_rad'])
    m = setup.model
    d = setup.drive
    return replace(setup, drive=replace(
        d, bank_rad=bank, lateral=d.lateral + m.total_mass * m.gravity * np.sin(bank)))


# -------------------------------------------------------------------- sensor effects

def _rotate_imu(imu: ImuStream, droll: float) -> ImuStream:
    """An IMU mounted rolled by droll about its x axis relative to its body."""
    mount = Rotation.from_euler('x', droll)
    # readings in the misaligned frame: v' = Rx^T v; its orientation R Rx, written as the
    # quaternion of its roll, pitch, yaw like every orientation stream
    rpy = (Rotation.from_quat(imu.orientation) * mount).as_euler(RPY)
    return replace(imu, orientation=quaternion_rpy(rpy),
                   angular_velocity=mount.apply(imu.angular_velocity, inverse=True),
                   linear_acceleration=mount.apply(imu.linear_acceleration, inverse=True))


def _imu_misalignment(streams: SensorStreams, p: Mapping[str, float]) -> SensorStreams:
    angles = {'chassis': p['chassis_roll_rad'], 'body': p['body_roll_rad']}
    return replace(streams, imus=tuple(_rotate_imu(i, angles.get(i.name, 0.0))
                                       for i in streams.imus))


def _accel_bias(streams: SensorStreams, p: Mapping[str, float]) -> SensorStreams:
    # A constant offset on the lateral (y) and vertical (z) accelerometers. The 3DM-GX1
    # references its orientation to the gravity its accelerometers see, so a lateral bias
    # b also tilts the reported roll by atan(b / g): the sensor's own fusion (data sheet).
    out = []
    for imu in streams.imus:
        by, bz = p[f'{imu.name}_y_mps2'], p[f'{imu.name}_z_mps2']
        acc = imu.linear_acceleration + np.array([0.0, by, bz])
        rpy = rpy_quaternion(imu.orientation)
        rpy[:, 0] += np.arctan2(by, 9.81)
        out.append(replace(imu, linear_acceleration=acc, orientation=quaternion_rpy(rpy)))
    return replace(streams, imus=tuple(out))


def _pot_offset(streams: SensorStreams, p: Mapping[str, float]) -> SensorStreams:
    return replace(streams, tilt=(1.0 + p['gain_error']) * streams.tilt + p['offset_rad'])


def _shift(t: Array, x: Array, delay: float) -> Array:
    """x delayed by ``delay`` s on the uniform grid t: an exact (band-limited) fractional
    delay, the DFT times exp(-i 2 pi f delay). Linear interpolation would also low-pass
    the signal most at half-sample delays, which puts ripples of one sample period into
    any fit of a delay. The record is extended by a raised-cosine blend from its last
    value back to its first, so its periodic continuation is smooth at the wrap."""
    flat = x.reshape(x.shape[0], -1)
    n = flat.shape[0]
    dt = float(t[1] - t[0])
    pad = max(32, 2 * int(np.ceil(abs(delay) / dt)))
    w = 0.5 - 0.5 * np.cos(np.pi * (np.arange(1, 2 * pad + 1) / (2 * pad + 1)))[:, None]
    ext = np.concatenate([flat, (1 - w) * flat[-1] + w * flat[0]])
    f = np.fft.rfftfreq(ext.shape[0], dt)[:, None]
    out = np.fft.irfft(np.fft.rfft(ext, axis=0) * np.exp(-2j * np.pi * f * delay),
                       n=ext.shape[0], axis=0)[:n]
    return out.reshape(x.shape)


def _sensor_delay(streams: SensorStreams, p: Mapping[str, float]) -> SensorStreams:
    # The IMU channels lag the potentiometer by d (acquisition on two clocks).
    d = p['imu_delay_s']
    t = streams.t
    out = []
    for imu in streams.imus:
        rpy = np.unwrap(rpy_quaternion(imu.orientation), axis=0)
        out.append(replace(imu, orientation=quaternion_rpy(_shift(t, rpy, d)),
                           angular_velocity=_shift(t, imu.angular_velocity, d),
                           linear_acceleration=_shift(t, imu.linear_acceleration, d)))
    return replace(streams, imus=tuple(out))


# ------------------------------------------------------------------------- the table

LIBRARY: dict[str, Effect] = {e.name: e for e in (
    Effect('joint_friction', 'dynamics',
           (Param('strut_coulomb_n', 'N', 0.0, 400.0, 60.0,
                  'Coulomb friction force in each suspension (S1, S2, S3 and their links)'),),
           'Coulomb friction, smoothed as F_c tanh(v / 0.01 m/s) (Armstrong-Helouvry, '
           'Dupont, Canudas de Wit, Automatica 30(7), 1994)',
           'Friction in the suspension pivots and struts. Pivot friction of the six-link '
           'mechanism is not modelled: with theta_d prescribed the mechanism moves as one '
           'rigid assembly and its pivot torques cancel in the roll dynamics.',
           _joint_friction, _friction_step),
    Effect('road_roughness', 'dynamics',
           (Param('gd_n0_m3', 'm^3', 0.0, 1e-3, 64e-6,
                  'ISO 8608 displacement PSD Gd(n0) at n0 = 0.1 cycle/m of each track '
                  '(class B: 64e-6)'),
            Param('track_coherence', '1', 0.0, 1.0, 0.5,
                  'left/right track coherence c at long wavelengths (the roll input is '
                  "the tracks' difference, of PSD 2 (1 - g(n)) Gd(n))"),
            Param('coherence_decay_m', 'm', 0.0, 100.0, 3.0,
                  'the coherence falls as g(n) = c exp(-n L) with spatial frequency n '
                  '(cycles/m); 0: constant over the band. Assumed typical: 1/e at 3 m '
                  'wavelength, about two track widths')),
           'ISO 8608:2016 road profile, Gd(n) = Gd(n0) (n / n0)^-2, random phases; two '
           'parallel tracks whose coherence falls with spatial frequency (real roads: '
           'with wavenumber x track width, Bogsjo/Ammon; an exponential is its '
           'two-number form, a constant its one-number form)',
           'A road height profile under the tires instead of a flat road: W2 and W3 on the '
           'right and left track, W1 (front and rear wheel) on the centre line, their mean.',
           _road_roughness, lambda p: ROAD_STEP_S),
    Effect('imu_misalignment', 'sensor',
           (Param('chassis_roll_rad', 'rad', -0.1, 0.1, 0.02, 'roll of the chassis IMU mount'),
            Param('body_roll_rad', 'rad', -0.1, 0.1, 0.02, 'roll of the body IMU mount')),
           'small mounting rotation of the sensor frame (Titterton & Weston, Strapdown '
           'Inertial Navigation Technology, 2nd ed., 2004, ch. 8)',
           'An IMU mounted rolled relative to the body it sits on.', _imu_misalignment),
    Effect('accel_bias', 'sensor',
           (Param('chassis_y_mps2', 'm/s^2', -1.0, 1.0, 0.1, 'chassis IMU lateral bias'),
            Param('chassis_z_mps2', 'm/s^2', -1.0, 1.0, 0.1, 'chassis IMU vertical bias'),
            Param('body_y_mps2', 'm/s^2', -1.0, 1.0, 0.1, 'body IMU lateral bias'),
            Param('body_z_mps2', 'm/s^2', -1.0, 1.0, 0.1, 'body IMU vertical bias')),
           'constant accelerometer offset (3DM-GX1 data sheet: bias stability 0.01 g)',
           "Constant accelerometer offsets; the sensor's gravity-referenced roll tilts "
           'with the lateral one.', _accel_bias),
    Effect('pot_offset', 'sensor',
           (Param('offset_rad', 'rad', -0.1, 0.1, 0.02, 'potentiometer zero offset'),
            Param('gain_error', '1', -0.3, 0.3, 0.05, 'relative gain error')),
           'linear calibration error of a potentiometer, theta_m = (1 + k) theta + c',
           'Potentiometer zero offset and gain error.', _pot_offset),
    Effect('sensor_delay', 'sensor',
           (Param('imu_delay_s', 's', -0.1, 0.1, 0.02,
                  'delay of the IMU channels relative to the potentiometer'),),
           'time offset between two acquisition clocks',
           'A time offset between the IMU channels and the potentiometer.', _sensor_delay),
    Effect('tire_lateral_compliance', 'dynamics',
           (Param('relaxation_length_m', 'm', 0.0, 2.0, 0.4,
                  'tire relaxation length: the lateral force lags by sigma / v'),),
           'first-order relaxation-length tire model (Pacejka, Tire and Vehicle Dynamics, '
           '3rd ed., 2012, sec. 8.2)',
           'Lateral tire force that builds up over the relaxation length instead of '
           'following the path at once (rigid lateral contact).', _tire_lateral_compliance),
    Effect('driver_lean', 'dynamics',
           (Param('offset_m', 'm', -0.1, 0.1, 0.02,
                  "sideways shift of m_b2's mass centre in its own frame, + to the left"),),
           'rigid-body mass-centre shift', 'The driver sitting off the centre line.',
           _driver_lean),
    Effect('mass_error', 'dynamics',
           (Param('m_b2_relative', '1', -0.4, 0.4, 0.1,
                  "relative error of m_b2's mass (and inertia), e.g. a heavier driver"),),
           'parameter error of Table III', "A body's mass or inertia differs from the tables.",
           _mass_error),
    Effect('road_bank', 'dynamics',
           (Param('bank_rad', 'rad', -0.1, 0.1, 0.02,
                  "road cross-slope, + when the road falls to the vehicle's right"),),
           'constant cross-slope: gravity tilted in the road frame',
           'A road cross-slope (bank) instead of a level road.', _road_bank),
)}
EFFECT_NAMES = tuple(LIBRARY)


def iso8608_profile(gd_n0_m3: float, seed: int, wheel_gap_m: float,
                    n_band: tuple[float, float] = (0.05, 10.0), n_waves: int = 200,
                    coherence: float = 0.0, coherence_decay_m: float = 0.0
                    ) -> RoadProfile:
    """A road profile h(s, tire) of ISO 8608 displacement PSD Gd(n) = Gd(n0) (n/n0)^-2.

    Sum of cosines at log-spaced spatial frequencies with random phases, amplitude
    sqrt(2 Gd(n) dn) each (the standard spectral representation). The two tracks share a
    common part: L = sqrt(g) C + sqrt(1 - g) A, R = sqrt(g) C + sqrt(1 - g) B with C, A, B
    independent of PSD Gd, so each track has PSD Gd and the two coherence
    g(n) = c exp(-n coherence_decay_m) at each wave's spatial frequency n (cycles/m; 0 m:
    the constant c). W1 runs on the centre line (L + R) / 2: the mean of the front wheel
    and of the rear wheel, which runs ``wheel_gap_m`` later on the same line.
    """
    if not 0.0 <= coherence <= 1.0:
        raise ValueError(f'track coherence must be in [0, 1], got {coherence}')
    if not (math.isfinite(coherence_decay_m) and coherence_decay_m >= 0.0):
        raise ValueError(f'coherence decay must be a length >= 0 m, got {coherence_decay_m}')
    rng = np.random.default_rng(seed)
    edges = np.geomspace(*n_band, n_waves + 1)
    n = np.sqrt(edges[1:] * edges[:-1])
    # the parts are made at Gd(n0) = 1 m^3 and scaled: a part is then the same for every
    # level (_UnitParts)
    amp = np.sqrt(2 * (n / 0.1) ** -2 * np.diff(edges))
    scale = math.sqrt(gd_n0_m3)
    road_key = (seed, tuple(n_band), n_waves, coherence, coherence_decay_m)
    phases = {k: rng.uniform(0, 2 * np.pi, n_waves) for k in ('common', 'left', 'right')}
    if coherence_decay_m == 0.0:
        # constant: the shares scale whole parts
        amps = dict.fromkeys(phases, amp)
        wc, wi = np.sqrt(coherence), np.sqrt(1.0 - coherence)
    else:
        # per wave: the shares go into the amplitudes
        gamma = coherence * np.exp(-n * coherence_decay_m)
        amps = {'common': amp * np.sqrt(gamma), 'left': amp * np.sqrt(1.0 - gamma),
                'right': amp * np.sqrt(1.0 - gamma)}
        wc, wi = (1.0 if coherence > 0 else 0.0), 1.0

    wavenumber = 2 * np.pi * n

    def part(s: Array, name: str) -> Array:
        # height and slope (d/ds) of a part on the points s: shape (2, *s.shape)
        s = np.ascontiguousarray(s, float)
        return scale * _UNIT_PARTS.get(
            (road_key, name, s.shape, s.tobytes()),
            lambda: _cosine_sum(s.ravel(), amps[name], wavenumber, phases[name]
                                ).reshape((2, *s.shape)))

    def mix(s: Array, shares: tuple[tuple[float, str], ...]) -> Array:
        # a share of 0 (tracks identical or independent) costs nothing
        return sum((w * part(s, name) for w, name in shares if w != 0.0),
                   np.zeros((2, *np.shape(s))))

    def track(s: Array, side: str) -> Array:
        return mix(s, ((wc, 'common'), (wi, side)))

    def centre(s: Array) -> Array:
        return mix(s, ((wc, 'common'), (0.5 * wi, 'left'), (0.5 * wi, 'right')))

    def both(s: Array, tire: str) -> Array:
        if tire == 'W1':
            return 0.5 * (centre(s) + centre(np.asarray(s) - wheel_gap_m))
        return track(s, 'right' if tire == 'W2' else 'left')
    return RoadProfile(lambda s, tire: both(s, tire)[0], lambda s, tire: both(s, tire)[1])


@dataclass(frozen=True)
class RoadProfile:
    """A road h(s, tire) (m) that also gives its slope dh/ds exactly (``with_road`` takes
    the slope of any other road by central differences)."""

    height: Callable[[Array, str], Array]
    slope: Callable[[Array, str], Array]

    def __call__(self, s: Array, tire: str) -> Array:
        return self.height(s, tire)


class _UnitParts:
    """The parts (common, left, right track; Gd(n0) = 1 m^3) of the road profiles made
    lately in this process, by everything that determines them, up to ``max_bytes``
    (least recently used out). The tires, the rear one shifted, ask for the same few
    parts again; and a diagnosis simulates the same probe road on the same runs at
    every value of an effect it fits under the road (``ntv_gap.compound.under_road``:
    ~12 road fits of 8 simulations, each ~80 % cosine sums without this). A part is the
    same computed or found."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._parts: OrderedDict[tuple[Any, ...], Array] = OrderedDict()
        self._bytes = 0

    def get(self, key: tuple[Any, ...], make: Callable[[], Array]) -> Array:
        if key in self._parts:
            self._parts.move_to_end(key)
            return self._parts[key]
        value = make()
        value.setflags(write=False)
        self._parts[key] = value
        self._bytes += value.nbytes
        while self._bytes > self.max_bytes and len(self._parts) > 1:
            self._bytes -= self._parts.popitem(last=False)[1].nbytes
        return value


# 128 MB: a road fit of four 20 s runs asks for 24 parts of 320 kB
_UNIT_PARTS = _UnitParts(128 << 20)


@njit(cache=True)
def _cosine_sum(s: Array, amp: Array, wavenumber: Array, phase: Array) -> Array:
    """sum_j amp_j cos(wavenumber_j s_i + phase_j) and its derivative in s for every s_i
    (rows 0 and 1), without the (len(s), n_waves) temporaries of the numpy expression
    (4x faster)."""
    out = np.empty((2, s.size))
    for i in range(s.size):
        acc = 0.0
        rate = 0.0
        for j in range(amp.size):
            x = wavenumber[j] * s[i] + phase[j]
            acc += amp[j] * math.cos(x)
            rate -= amp[j] * wavenumber[j] * math.sin(x)
        out[0, i] = acc
        out[1, i] = rate
    return out


def split(effects: list[tuple[str, Mapping[str, Any]]]
          ) -> tuple[list[tuple[Effect, dict]], list[tuple[Effect, dict]]]:
    """Validate (name, params) pairs; return (dynamics, sensor) lists."""
    dyn: list[tuple[Effect, dict]] = []
    sen: list[tuple[Effect, dict]] = []
    for name, params in effects:
        if name not in LIBRARY:
            raise ValueError(f'unknown effect {name!r} (known: {", ".join(EFFECT_NAMES)})')
        e = LIBRARY[name]
        (dyn if e.kind == 'dynamics' else sen).append((e, e.check(params)))
    return dyn, sen


def apply_sensor_effects(streams: SensorStreams, sensor_effects: list[tuple[Effect, dict]]
                         ) -> SensorStreams:
    for e, p in sensor_effects:
        streams = e.apply(streams, p)
    return streams
