"""The linearised loop: plant facts, margins of the default gains, refusals, and the
nonlinear closed loop meeting the linear numbers."""
import control as ct
import numpy as np
import pytest

from ntv_control import loop_analysis as la
from ntv_control.errors import GainError
from ntv_control.pi import TiltGains, TiltPI


def test_plant_is_inverted_pendulum():
    p = la.plant_ss()
    unstable = [x for x in p.poles() if x.real > 0]
    assert len(unstable) == 1 and 4.0 < unstable[0].real < 7.0
    assert -1100 < la.gravity_stiffness_nm_per_rad() < -800


def test_default_margins():
    r = la.check(TiltGains())
    assert r.stable
    assert r.phase_margin_deg > 30
    assert r.gain_margin_low < 0.7 and r.gain_margin_high > 1.6
    assert r.bandwidth_hz > 1.0
    assert r.delay_margin_s > 0.05


def test_pi_alone_refused_with_reason():
    with pytest.raises(GainError, match='Routh'):
        la.check(TiltGains(kd_nm_s_per_rad=0.0))
    with pytest.raises(GainError, match='gravity stiffness'):
        la.check(TiltGains(kp_nm_per_rad=500.0))
    with pytest.raises(GainError):
        la.check(TiltGains(kd_nm_s_per_rad=2000.0))        # too much rate gain: unstable


def _linear_step(g: TiltGains, n: int, amp: float) -> np.ndarray:
    gd = ct.sample_system(ct.series(ct.ss(la.motor_tf(la.default_motor())), la.plant_ss()),
                          la.SAMPLE_TIME_S, method='zoh')
    fb, ref = la.controller_tf(g)
    tr = ct.feedback(gd, ct.ss(fb)) * ct.ss(ref)
    return amp * ct.step_response(tr, T=np.arange(n) * la.SAMPLE_TIME_S).outputs.ravel()


def test_nonlinear_closed_loop_meets_linear_numbers():
    """A small step of the target on the full simulator (at rest, no rate limit active)
    follows the linear model, settles, and its rise time matches the bandwidth."""
    from ntv_sim import ipm_sim, vehicle
    g = TiltGains(max_rate_radps=20.0)
    amp, n = 0.02, 300
    sim = ipm_sim.make_simulator(vehicle.load().model,
                                 ipm_sim.RunConfig(0.0, 'controller', duration_s=3.0))
    pi = TiltPI(g)
    pi.reset(0.0)
    theta = [0.0]
    for _ in range(n - 1):
        sim.advance(pi.step(amp, theta[-1], 0.01))
        theta.append(float(sim.motion(start=sim.k).tilt_angle[0]))
    theta = np.array(theta)
    lin = _linear_step(g, n, amp)
    # sample k of both: k commands applied (the command of sample k acts over k -> k+1)
    assert np.abs(theta - lin).max() < 0.1 * amp
    assert abs(theta[-1] - amp) < 0.03 * amp
    r = la.analyse(g)
    t = np.arange(n) * 0.01
    rise = t[np.argmax(theta >= 0.9 * amp)] - t[np.argmax(theta >= 0.1 * amp)]
    # 10-90 % rise of a loop with bandwidth f_b: ~ 0.35 / f_b (within a factor 2)
    assert 0.5 * 0.35 / r.bandwidth_hz < rise < 2.0 * 0.35 / r.bandwidth_hz
    # the overshoot the linear loop predicts (large for a step: the reference-rate
    # feedforward kicks; in operation the 1.2 rad/s rate limit removes the step)
    assert abs(theta.max() - lin.max()) < 0.1 * amp
