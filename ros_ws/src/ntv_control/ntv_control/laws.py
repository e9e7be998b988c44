r"""Desired-tilt laws and the controller core that the node and the offline loop share.

Sign conventions (CONTRACT.md): roll and theta_d positive leaning right; steering delta
positive left. In a left turn (delta > 0) the centrifugal acceleration v^2 kappa points
right, out of the turn; the body balances it by leaning into the turn, to the left, which
is theta_d < 0. Seed 001 eq. 7 gives the magnitude, so here

    theta* = -asin(v^2 tan(delta) / (g l))                         (seed 001, eq. 7)

with l the wheelbase of ipm.yaml ``layout.wheelbase_m`` (assumed: seed 001 does not give
it for the IPM; the simulator steers delta = atan(l kappa), so v^2 tan(delta)/(g l) =
v^2 kappa / g). The argument is clipped to [-1, 1]; the PI loop's angle limit then keeps
the target inside the tilt limiters.

The stability measure of eq. 6 / Fig. 10, with the same signs, is the lateral offset of
the point P2 where the resultant of gravity and the centrifugal force pierces the ground,
positive to the right:

    P2 = h sin(theta_d) + v^2 h tan(delta) / (g l)                 (seed 001, eq. 6)

P2 = 0 at theta_d = theta*; the vehicle stays in state T2 (all wheels down) while |P2| is
inside the support (here: half the track, 0.475 m). h is the mass centre height.

``zero_torque`` (seed 000 Figs. 23-24; Kidane et al.): the torque at J_r,d on m_b1 is,
quasi-statically, m_b2 h_b (a_y cos(phi) + a_z sin(phi)) with a the specific force in the
road frame and phi the lean of m_b2; it vanishes when m_b2 leans along the specific force,
phi = -atan2(a_y, a_z). The estimator's filtered mass-centre specific force
(/ntv/ground_forces ``acceleration``, road frame, REP 103) gives a; the chassis roll on
its suspension (~ 0.01 rad) is neglected, so theta_target = -atan2(a_y, a_z).

Feedforward (both laws, ``feedforward_gain``): the torque the centrifugal acceleration
a = v^2 tan(delta) / l puts on m_b2 about J1 at the current target lean r,
m_b2 h_b a cos(r), is cancelled by the command -(m_b2 h_b) a cos(r), with
m_b2 h_b = 96.4 kg m (the linearised gravity stiffness 945 N m/rad over g). Where the
arcs meet, a reverses in one sample; without it the body is pushed the wrong way before
the PI loop reacts. It uses only the law's inputs, not theta_d, so it leaves the loop's
margins as loop_analysis computes them.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
import math

from ntv_bag.input_guard import out_of_envelope
from ntv_control.errors import GainError
from ntv_control.pi import TiltGains, TiltPI

LAWS = ('steering', 'zero_torque', 'off')
MODE_OFF, MODE_TRACKING, MODE_HOLD = 0, 1, 2


def steering_tilt(speed_mps: float, delta_rad: float, wheelbase_m: float,
                  gravity_mps2: float = 9.81) -> float:
    """theta* of seed 001 eq. 7 in this project's signs (rad, + right)."""
    x = speed_mps ** 2 * math.tan(delta_rad) / (gravity_mps2 * wheelbase_m)
    return -math.asin(min(max(x, -1.0), 1.0))


def p2_offset(theta_d_rad: float, speed_mps: float, delta_rad: float, wheelbase_m: float,
              height_m: float, gravity_mps2: float = 9.81) -> float:
    """P2 of seed 001 eq. 6 (m, + right): 0 when balanced."""
    return height_m * (math.sin(theta_d_rad)
                       + speed_mps ** 2 * math.tan(delta_rad) / (gravity_mps2 * wheelbase_m))


def zero_torque_tilt(a_y_mps2: float, a_z_mps2: float) -> float:
    """Lean of m_b2 along the specific force (road frame): J_r,d torque ~ 0 (rad, + right)."""
    return -math.atan2(a_y_mps2, a_z_mps2)


@dataclass(frozen=True)
class ControllerConfig:
    """What the core needs besides the gains."""

    law: str = 'steering'
    wheelbase_m: float = 0.90
    gravity_mps2: float = 9.81
    com_height_m: float = 0.52
    half_track_m: float = 0.475
    input_timeout_s: float = 0.5
    tilt_limit_rad: float = 0.35
    body_moment_kgm: float = 96.4       # m_b2 h_b about J1: gravity stiffness / g
    feedforward_gain: float = 0.0        # off: tried, it raised the RMS error (notes)

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise GainError(f'law must be one of {", ".join(LAWS)}, got {self.law!r}')
        if not (math.isfinite(self.feedforward_gain) and 0 <= self.feedforward_gain <= 2):
            raise GainError(f'feedforward_gain must be in [0, 2], got {self.feedforward_gain}')
        for name in ('wheelbase_m', 'gravity_mps2', 'com_height_m', 'half_track_m',
                     'input_timeout_s', 'tilt_limit_rad', 'body_moment_kgm'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise GainError(f'{name} must be > 0, got {v}')


@dataclass(frozen=True)
class Command:
    """One TiltCommand's content."""

    t_s: float
    theta_d_target: float          # rad, the loop's target after angle and rate limits
    theta_d_measured: float
    theta_star: float              # rad, the law's target before the limits
    torque: float
    law: str
    mode: int
    p2_m: float


class TiltController:
    """Inputs in (time-stamped), one :class:`Command` per potentiometer sample out.

    The law's inputs (odom + steering for ``steering``, ground forces for
    ``zero_torque``) go stale after ``input_timeout_s`` of their stamps; then the mode is
    HOLD: the last target is held and the PI loop keeps balancing the body on it (zero
    torque would let the inverted pendulum fall onto a limiter). When the input returns,
    tracking resumes through the rate limit, so without a jump. An input outside its
    physical envelope (:data:`ntv_bag.input_guard.ENVELOPES`) is rejected and counted by
    reason, never used: no finite message can make a law overflow.
    """

    INPUTS = ('potentiometer', 'odom', 'steering', 'ground_forces')

    def __init__(self, config: ControllerConfig, gains: TiltGains) -> None:
        if gains.angle_limit_rad > config.tilt_limit_rad:
            raise GainError(f'angle_limit_rad {gains.angle_limit_rad} is beyond the tilt '
                            f'limiters ({config.tilt_limit_rad} rad)')
        self.config = config
        self.pi = TiltPI(gains)
        self.speed: tuple[float, float] | None = None        # (t, v)
        self.delta: tuple[float, float] | None = None        # (t, delta)
        self.accel: tuple[float, float, float] | None = None  # (t, a_y, a_z)
        self.t_prev: float | None = None
        self.held_target = 0.0
        self.counts = {'rejected_inputs': 0, 'hold_entries': 0, 'commands': 0,
                       'saturated': 0}
        self.rejected: Counter[str] = Counter()
        self.mode = MODE_TRACKING
        self.last: Command | None = None

    # -- inputs ---------------------------------------------------------------------------
    def _reject(self, reason: str) -> bool:
        self.rejected[reason] += 1
        self.counts['rejected_inputs'] += 1
        return False

    def _valid(self, name: str, topic: str, t_s: float, **values: float) -> bool:
        if not math.isfinite(t_s):
            return self._reject(f'{name}_non_finite')
        reason = out_of_envelope(topic, values)
        return True if reason is None else self._reject(f'{name}_{reason}')

    def on_odom(self, t_s: float, speed_mps: float) -> None:
        if self._valid('odom', '/ntv/odom', t_s, speed=speed_mps):
            self.speed = (t_s, float(speed_mps))

    def on_steering(self, t_s: float, delta_rad: float) -> None:
        if self._valid('steering', '/ntv/steering', t_s, position=delta_rad):
            self.delta = (t_s, float(delta_rad))

    def on_ground_forces(self, t_s: float, a_y_mps2: float, a_z_mps2: float) -> None:
        if not self._valid('ground_forces', '/ntv/ground_forces', t_s,
                           acceleration_y=a_y_mps2, acceleration_z=a_z_mps2):
            return
        if a_z_mps2 <= 1.0:          # no load on the tires: no lean to balance
            self._reject('ground_forces_no_load')
            return
        self.accel = (t_s, float(a_y_mps2), float(a_z_mps2))

    def forget(self, name: str) -> None:
        """Drop what is stored of input ``name`` (:attr:`INPUTS`): its source's clock
        moved (a restarted publisher), so its stamps start again."""
        if name == 'potentiometer':
            self.t_prev = None
        else:
            setattr(self, {'odom': 'speed', 'steering': 'delta',
                           'ground_forces': 'accel'}[name], None)

    def restart(self) -> None:
        """Every input forgotten and the PI loop reset (time went back: nothing kept
        belongs to the new time line)."""
        for name in self.INPUTS:
            self.forget(name)
        self.pi.reset()
        self.mode = MODE_TRACKING

    def set_gains(self, gains: TiltGains) -> None:
        if gains.angle_limit_rad > self.config.tilt_limit_rad:
            raise GainError(f'angle_limit_rad {gains.angle_limit_rad} is beyond the tilt '
                            f'limiters ({self.config.tilt_limit_rad} rad)')
        self.pi.set_gains(gains)

    def stale_inputs(self, now_s: float) -> list[str]:
        """Names of the law's inputs older than the timeout at ``now_s``."""
        return [name for name, v in self._law_inputs()
                if v is None or now_s - v[0] > self.config.input_timeout_s]

    def _law_inputs(self) -> tuple[tuple[str, tuple[float, ...] | None], ...]:
        return {'steering': (('odom', self.speed), ('steering', self.delta)),
                'zero_torque': (('ground_forces', self.accel),),
                'off': ()}[self.config.law]

    def law_input_names(self) -> tuple[str, ...]:
        """The inputs the law reads besides the potentiometer."""
        return tuple(name for name, _ in self._law_inputs())

    def _target(self) -> float:
        c = self.config
        if c.law == 'steering':
            assert self.speed is not None and self.delta is not None
            return steering_tilt(self.speed[1], self.delta[1], c.wheelbase_m, c.gravity_mps2)
        assert self.accel is not None
        return zero_torque_tilt(self.accel[1], self.accel[2])

    # -- output ---------------------------------------------------------------------------
    def on_potentiometer(self, t_s: float, theta_rad: float) -> Command | None:
        """The command for this potentiometer sample (None for a rejected sample).

        Safe hold follows the stamps only (:meth:`stale_inputs`), never a wall or steady
        clock: a command is then the same whatever the speed of the loop (a lockstep
        simulator slower than real time, a replay at any rate), as the offline loop
        computes it.
        """
        if not self._valid('potentiometer', '/ntv/tilt/potentiometer', t_s,
                           position=theta_rad):
            return None
        c = self.config
        if self.t_prev is not None and t_s <= self.t_prev:
            self._reject('potentiometer_stamp_not_increasing')   # out of order or repeated
            return None
        dt = 0.01 if self.t_prev is None else min(t_s - self.t_prev, 0.1)
        self.t_prev = t_s
        v = self.speed[1] if self.speed else 0.0
        d = self.delta[1] if self.delta else 0.0
        p2 = p2_offset(theta_rad, v, d, c.wheelbase_m, c.com_height_m, c.gravity_mps2)
        if c.law == 'off':
            self.mode = MODE_OFF
            self.pi.reset()
            cmd = Command(t_s, 0.0, theta_rad, 0.0, 0.0, c.law, MODE_OFF, p2)
        else:
            stale = self.stale_inputs(t_s)
            if stale:
                if self.mode != MODE_HOLD:
                    self.counts['hold_entries'] += 1
                    self.held_target = self.pi.r if self.pi.r is not None else theta_rad
                self.mode = MODE_HOLD
                target = self.held_target
            else:
                self.mode = MODE_TRACKING
                target = self._target()
            ff = 0.0
            if self.mode == MODE_TRACKING and self.speed and self.delta:
                # the centrifugal torque on m_b2 about J1 at the target lean, cancelled
                # ahead of the error it would cause: -(m h) a cos(r), a = v^2 tan(delta)/l
                a = self.speed[1] ** 2 * math.tan(self.delta[1]) / c.wheelbase_m
                r_now = self.pi.r if self.pi.r is not None else target
                ff = -c.feedforward_gain * c.body_moment_kgm * a * math.cos(r_now)
            torque = self.pi.step(target, theta_rad, dt, ff)
            self.counts['saturated'] += int(self.pi.saturated)
            r = self.pi.r if self.pi.r is not None else target
            cmd = Command(t_s, r, theta_rad, target, torque, c.law, self.mode, p2)
        self.counts['commands'] += 1
        self.last = cmd
        return cmd
