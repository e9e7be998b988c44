r"""The linearised tilt loop: plant from the simulator, motor, controller, margins.

Plant: the IPM roll-plane model of ntv_sim with J_r,d dropped (controller mode),
linearised numerically at the static equilibrium theta_d = 0 on a straight road. The 24
absolute coordinates are reduced to the 7 degrees of freedom by an orthonormal basis N of
the null space of Phi_q; x = [z, z'] with q = q0 + N z projected back onto the
constraints, and central differences of N^T q''(q, q', tau) give A and B. The output is
theta_d = psi_m_b2 - psi_m_b1. The two modes of the whole vehicle's free lateral drift
(eigenvalues ~ +/-1e-4: nothing in the roll plane resists a lateral shift) are not driven
by an internal torque; an ordered real Schur form splits them off and they are dropped.
The remaining plant has one unstable real pole (+5.5 rad/s: m_b2 is an inverted pendulum
on J1) and the chassis roll modes on the suspension and tires.

Loop (sample time T = 10 ms, one command per potentiometer sample, held by the motor
input: zero-order hold): G(z) = ZOH{M(s) P(s)} with the motor M(s) = w^2 / (s^2 + 2 zeta
w s + w^2) of ntv_sim.ipm_sim.TiltMotor, and the controller's feedback path
C(z) = Kp + Ki T z/(z - 1) + Kd F(z) (1 - z^-1)/T, F the first-order rate filter of
:mod:`.pi`. L = C G, broken at the torque command.

Because the open loop is unstable, "gain margin" is a range: the loop stays stable for
gains k L with k in (k_low, k_high); both are reported (k_low < 1 < k_high). The phase
margin is read at the crossover |L| = 1 and the delay margin is PM / omega_c. The
bandwidth is the -3 dB frequency of the reference-to-theta_d response (reference path
Kp + Ki/s + Kd s: the PI loop feeds the limited target's rate forward; small signals,
below the rate limit).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import math

import control as ct
import numpy as np
import numpy.typing as npt
from scipy import linalg

from ntv_control.errors import GainError
from ntv_control.pi import TiltGains

Array = npt.NDArray[np.float64]
SAMPLE_TIME_S = 0.01


@dataclass(frozen=True)
class MotorParams:
    natural_frequency_radps: float
    damping_ratio: float
    max_torque_nm: float


def default_motor() -> MotorParams:
    """The simulator's tilt motor (ntv_sim.ipm_sim.TiltMotor), the one place it is set."""
    from ntv_sim.ipm_sim import TiltMotor
    m = TiltMotor()
    return MotorParams(m.natural_frequency_radps, m.damping_ratio, m.max_torque_nm)


@lru_cache(maxsize=4)
def plant(data_path: str | None = None, eps: float = 1e-6) -> tuple[Array, Array, Array]:
    """(A, B, C) of torque at J1 -> theta_d, linearised from the simulator's model."""
    from ntv_sim import vehicle
    from ntv_sim.model import ipm
    from ntv_sim.model import multibody as mb
    m = vehicle.load(data_path).model
    eq = ipm.equilibrium(m, 0.0)
    rows = m.rows(free_tilt=True)
    forces = m.force_elements()
    nt, n3 = len(m.tire_names), m.q0.size
    b1, b2 = (int(b) for b in m.tilt_bodies)
    basis = linalg.null_space(ipm.jacobian(m, eq.q, True), rcond=1e-9)
    d = basis.shape[1]

    def f(z: Array, zd: Array, tau: float) -> Array:
        q, _, _ = mb.project(eq.q + basis @ z, np.zeros(n3), np.zeros(3), rows, 5)
        inputs = (np.zeros(nt), np.zeros(nt), 0.0, tau, np.zeros(n3))
        qdd = mb.accelerations(q, basis @ zd, np.zeros(3), rows, forces, inputs)[0]
        return basis.T @ qdd

    a = np.zeros((2 * d, 2 * d))
    a[:d, d:] = np.eye(d)
    zero = np.zeros(d)
    for i in range(d):
        e = np.zeros(d)
        e[i] = eps
        a[d:, i] = (f(e, zero, 0.0) - f(-e, zero, 0.0)) / (2 * eps)
        a[d:, d + i] = (f(zero, e, 0.0) - f(zero, -e, 0.0)) / (2 * eps)
    b = np.zeros((2 * d, 1))
    b[d:, 0] = (f(zero, zero, 1.0) - f(zero, zero, -1.0)) / 2
    sel = np.zeros(n3)
    sel[3 * b2 + 2], sel[3 * b1 + 2] = 1.0, -1.0
    c = np.zeros((1, 2 * d))
    c[0, :d] = sel @ basis
    # split off the lateral drift modes (|lambda| < 1e-2), which the torque does not drive
    t_, z_, sdim = linalg.schur(a, output='real', sort=lambda re, im: math.hypot(re, im) > 1e-2)
    bz, cz = z_.T @ b, c @ z_
    if np.abs(bz[sdim:]).max(initial=0.0) > 1e-6 * np.abs(bz).max():
        raise GainError('linearised plant: the drift modes are driven by the tilt torque')
    return t_[:sdim, :sdim], bz[:sdim], cz[:, :sdim]


def plant_ss(data_path: str | None = None) -> ct.StateSpace:
    a, b, c = plant(data_path)
    return ct.ss(a, b, c, np.zeros((1, 1)))


def gravity_stiffness_nm_per_rad(data_path: str | None = None) -> float:
    """1 / P(0): the stiffness of m_b2 about J1 at zero torque (negative: it falls)."""
    return float(1.0 / np.real(plant_ss(data_path)(0.0)).item())


def motor_tf(motor: MotorParams) -> ct.TransferFunction:
    w, z = motor.natural_frequency_radps, motor.damping_ratio
    return ct.tf([w * w], [1.0, 2 * z * w, w * w])


def controller_tf(g: TiltGains, dt: float = SAMPLE_TIME_S) -> tuple[ct.TransferFunction,
                                                                       ct.TransferFunction]:
    """(feedback path C(z) on theta, reference path R(z) on r), both in N m/rad."""
    a = 1.0 - math.exp(-2 * math.pi * g.rate_filter_hz * dt)
    integ = ct.tf([dt, 0], [1, -1], dt)                  # T z/(z-1)
    rate = ct.tf([a, -a], [1, -(1 - a)], dt) * (1.0 / dt)  # F(z) (1 - z^-1)/T
    fb = g.kp_nm_per_rad + g.ki_nm_per_rad_s * integ + g.kd_nm_s_per_rad * rate
    ref = (g.kp_nm_per_rad + g.ki_nm_per_rad_s * integ
           + g.kd_nm_s_per_rad * ct.tf([1, -1], [1, 0], dt) * (1.0 / dt))  # Kd r', r' unfiltered
    return fb, ref


@dataclass(frozen=True)
class LoopReport:
    """Stability and performance of the linearised loop (what ``check`` refuses on)."""

    stable: bool
    max_pole_abs: float                # largest closed-loop |z|
    open_loop_unstable_poles_radps: tuple[float, ...]
    gravity_stiffness_nm_per_rad: float
    gain_margin_low: float             # the loop is stable for k L, k_low < k < k_high
    gain_margin_high: float
    gain_margin_high_db: float
    gain_margin_low_db: float
    phase_margin_deg: float
    crossover_hz: float
    delay_margin_s: float
    bandwidth_hz: float
    reason: str


def _closed_loop_max_pole(gd: ct.StateSpace, fb: ct.TransferFunction, k: float) -> float:
    cl = ct.feedback(gd, k * ct.ss(fb), sign=-1)
    return float(np.abs(cl.poles()).max())


def analyse(gains: TiltGains, motor: MotorParams | None = None,
            dt: float = SAMPLE_TIME_S, data_path: str | None = None) -> LoopReport:
    motor = motor or default_motor()
    p = plant_ss(data_path)
    g_cont = ct.series(ct.ss(motor_tf(motor)), p)
    gd = ct.sample_system(g_cont, dt, method='zoh')
    fb, ref = controller_tf(gains, dt)
    unstable = tuple(sorted(float(x.real) for x in p.poles() if x.real > 1e-6))
    k_grav = float(-1.0 / np.real(p(0.0)).item())
    max_pole = _closed_loop_max_pole(gd, fb, 1.0)
    stable = max_pole < 1.0 - 1e-9

    def stable_at(k: float) -> bool:
        return _closed_loop_max_pole(gd, fb, k) < 1.0 - 1e-9

    k_low = k_high = math.nan
    if stable:
        lo, hi = 1.0, 1.0
        while stable_at(lo / 2) and lo > 1e-4:
            lo /= 2
        a, b = lo / 2, lo
        for _ in range(30):
            mid = math.sqrt(a * b)
            a, b = (a, mid) if stable_at(mid) else (mid, b)
        k_low = b
        while stable_at(hi * 2) and hi < 1e4:
            hi *= 2
        a, b = hi, hi * 2
        for _ in range(30):
            mid = math.sqrt(a * b)
            a, b = (mid, b) if stable_at(mid) else (a, mid)
        k_high = a
    # phase margin at the (highest) crossover, on a dense grid below Nyquist
    w = np.logspace(-1, math.log10(math.pi / dt * 0.999), 4000)
    loop = ct.series(gd, ct.ss(fb))
    resp = np.asarray(loop(np.exp(1j * w * dt))).ravel()
    mag = np.abs(resp)
    cross = np.where((mag[:-1] >= 1.0) & (mag[1:] < 1.0))[0]
    if cross.size:
        i = int(cross[-1])
        wc = float(w[i])
        pm = float(180.0 + np.degrees(np.angle(resp[i])))
        pm = (pm + 180.0) % 360.0 - 180.0
    else:
        wc, pm = math.nan, math.nan
    delay = math.radians(pm) / wc if (cross.size and pm > 0) else math.nan
    # reference -> theta_d
    tr = ct.feedback(gd, ct.ss(fb)) * ct.ss(ref)
    rresp = np.abs(np.asarray(tr(np.exp(1j * w * dt))).ravel())
    dc = float(rresp[0]) if stable else math.nan          # 0.1 rad/s: the integrator's DC
    below = np.where(rresp < dc / math.sqrt(2))[0] if stable else np.array([], int)
    bw = float(w[below[0]] / (2 * math.pi)) if below.size else math.nan
    reason = 'ok'
    if not stable:
        reason = (f'closed loop unstable with the motor model (largest closed-loop pole '
                  f'|z| = {max_pole:.4f} >= 1 at T = {dt} s)')
        if gains.kd_nm_s_per_rad == 0:
            reason += ('; without rate feedback (kd = 0) the inverted pendulum on J1 '
                       'cannot be stabilised by PI alone (Routh: no s^2 term)')
        elif gains.kp_nm_per_rad <= k_grav:
            reason += (f'; kp must exceed the gravity stiffness {k_grav:.0f} N m/rad '
                       'of m_b2 on J1')
    return LoopReport(
        stable=stable, max_pole_abs=max_pole, open_loop_unstable_poles_radps=unstable,
        gravity_stiffness_nm_per_rad=-k_grav, gain_margin_low=k_low, gain_margin_high=k_high,
        gain_margin_high_db=20 * math.log10(k_high) if stable else math.nan,
        gain_margin_low_db=20 * math.log10(k_low) if stable else math.nan,
        phase_margin_deg=pm, crossover_hz=wc / (2 * math.pi), delay_margin_s=delay,
        bandwidth_hz=bw, reason=reason)


def check(gains: TiltGains, motor: MotorParams | None = None,
          min_phase_margin_deg: float = 20.0) -> LoopReport:
    """The report, or GainError with the reason when the loop is unstable or fragile."""
    rep = analyse(gains, motor)
    if not rep.stable:
        raise GainError(rep.reason)
    if not rep.phase_margin_deg >= min_phase_margin_deg:
        raise GainError(f'phase margin {rep.phase_margin_deg:.1f} deg below '
                        f'{min_phase_margin_deg:g} deg (crossover {rep.crossover_hz:.2f} Hz)')
    return rep
