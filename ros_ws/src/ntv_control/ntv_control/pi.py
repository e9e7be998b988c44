r"""The tilt loop on theta_d: PI with rate feedback, anti-windup, rate and angle limits.

Seed 001 closes its tilt loop with "a conventional PI control" on a second-order motor
model. Here the plant is different: with J_r,d free, m_b2 (141 kg, mass centre ~ 0.63 m
above J1) is an inverted pendulum on J1. Linearising the simulator (loop_analysis) gives
theta_d(s)/tau(s) with one real pole at +5.5 rad/s (gravity stiffness ~ -945 N m/rad over
an effective inertia ~ 32 kg m^2). For 1 / (J s^2 - K) under u = Kp e + Ki/s e the
characteristic polynomial is J s^3 + (Kp - K) s + Ki: its s^2 coefficient is zero, so by
Routh no PI gains stabilise it. The law therefore adds rate feedback (the s^2 term):

    e = r - theta
    u = Kp e + Ki int(e) + Kd (r' - theta'_f)            theta'_f: filtered difference
    tau_cmd = sat(u, +/- max_torque)

``r`` is the law's target after the angle limit (+/- angle_limit, inside the tilt
limiters) and the rate limit (+/- max_rate); r' is that limited rate, known exactly, so
the derivative term acts on the measurement only (no kick) and a rate-limited ramp is
followed without steady error. An optional feedforward torque (the law's, see
:mod:`.laws`) is added before the saturation; it does not depend on theta, so it leaves
the loop's margins unchanged. Anti-windup: conditional integration (the integrator
holds while the output is saturated and the error would drive it further) plus
back-calculation of the integral to the saturated output (time constant ``aw_time_s``).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from ntv_bag.params import check_ranges, param
from ntv_control.errors import GainError, InputError


def gain(default: float, description: str, lo: float, hi: float) -> float:
    """A gain field: a node parameter that ``ros2 param set`` may change while running."""
    return param(default, description, lo, hi, runtime=True)


@dataclass(frozen=True)
class TiltGains:
    """Gains and limits of the tilt loop, each a node parameter; validated on construction."""

    kp_nm_per_rad: float = gain(2000.0, 'proportional gain on theta_d, N m/rad', 0.0, 1e6)
    ki_nm_per_rad_s: float = gain(2000.0, 'integral gain, N m/(rad s)', 0.0, 1e6)
    kd_nm_s_per_rad: float = gain(
        330.0, 'rate feedback on the differentiated potentiometer, N m s/rad', 0.0, 1e6)
    rate_filter_hz: float = gain(25.0, 'low-pass of the theta_d rate, Hz', 0.5, 49.0)
    max_torque_nm: float = gain(1000.0, 'torque command limit, N m', 1.0, 3000.0)
    max_rate_radps: float = gain(1.2, 'target rate limit, rad/s', 0.01, 20.0)
    angle_limit_rad: float = gain(
        0.33, 'target angle limit, rad (at most the tilt limiters)', 0.0, 1.0)
    aw_time_s: float = gain(0.1, 'anti-windup back-calculation time, s', 0.001, 10.0)

    def __post_init__(self) -> None:
        check_ranges(self, GainError)


class TiltPI:
    """One step per potentiometer sample; the state is the limited target, the integral
    and the rate filter."""

    def __init__(self, gains: TiltGains) -> None:
        self.gains = gains
        self.reset()

    def reset(self, theta_rad: float | None = None) -> None:
        self.r = theta_rad
        self.integral = 0.0
        self.theta_prev: float | None = theta_rad
        self.rate_f = 0.0
        self.saturated = False

    def set_gains(self, gains: TiltGains) -> None:
        """Bumpless: keeps the integral's torque Ki * int(e) across a change of Ki."""
        if self.gains.ki_nm_per_rad_s > 0 and gains.ki_nm_per_rad_s > 0:
            self.integral *= self.gains.ki_nm_per_rad_s / gains.ki_nm_per_rad_s
        self.gains = gains

    def limited_target(self, target_rad: float, dt_s: float) -> tuple[float, float]:
        """Angle limit, then rate limit; returns (r, r')."""
        g = self.gains
        want = min(max(target_rad, -g.angle_limit_rad), g.angle_limit_rad)
        if self.r is None:
            self.r = want
            return want, 0.0
        step = min(max(want - self.r, -g.max_rate_radps * dt_s), g.max_rate_radps * dt_s)
        self.r += step
        return self.r, step / dt_s

    def step(self, target_rad: float, theta_rad: float, dt_s: float,
             feedforward_nm: float = 0.0) -> float:
        """Torque command (N m, on m_b2 relative to m_b1) for this sample; the
        feedforward is added before the saturation."""
        if not (math.isfinite(target_rad) and math.isfinite(theta_rad)):
            raise InputError(f'target and theta must be finite, got {target_rad}, {theta_rad}')
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise InputError(f'dt must be > 0 s, got {dt_s}')
        g = self.gains
        if self.theta_prev is None:
            self.theta_prev = theta_rad
            if self.r is None:                    # start where the body is: no step
                self.r = min(max(theta_rad, -g.angle_limit_rad), g.angle_limit_rad)
        r, r_dot = self.limited_target(target_rad, dt_s)
        raw_rate = (theta_rad - self.theta_prev) / dt_s
        self.theta_prev = theta_rad
        a = 1.0 - math.exp(-2 * math.pi * g.rate_filter_hz * dt_s)
        self.rate_f += a * (raw_rate - self.rate_f)       # first-order low-pass
        e = r - theta_rad
        u_unsat = (g.kp_nm_per_rad * e + g.ki_nm_per_rad_s * self.integral
                   + g.kd_nm_s_per_rad * (r_dot - self.rate_f) + feedforward_nm)
        u = min(max(u_unsat, -g.max_torque_nm), g.max_torque_nm)
        self.saturated = u != u_unsat
        # conditional integration: hold the integral when saturated and e drives it further
        if not (self.saturated and e * u_unsat > 0):
            self.integral += e * dt_s
        if self.saturated and g.ki_nm_per_rad_s > 0:      # back-calculation
            self.integral += (u - u_unsat) / g.ki_nm_per_rad_s * (dt_s / g.aw_time_s)
        return u
