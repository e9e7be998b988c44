"""Desired-tilt laws, the PI loop's limits and anti-windup, the safe hold (offline loop)."""
import math

import numpy as np
import pytest

from ntv_control import laws
from ntv_control.errors import GainError
from ntv_control.pi import TiltGains, TiltPI


def test_steering_law_sign_and_eq7():
    # left turn (delta > 0): lean left, theta* < 0; eq. 7 magnitude = asin(v^2 kappa / g)
    v, l_m, kappa = 8.0, 0.9, 1 / 25.0
    delta = math.atan(l_m * kappa)
    th = laws.steering_tilt(v, delta, l_m)
    assert th < 0
    assert th == pytest.approx(-math.asin(v * v * kappa / 9.81), rel=1e-12)
    assert laws.steering_tilt(v, -delta, l_m) == pytest.approx(-th)
    assert laws.p2_offset(th, v, delta, l_m, 0.5) == pytest.approx(0.0, abs=1e-12)
    assert laws.p2_offset(0.0, v, delta, l_m, 0.5) > 0       # untilted: P2 outward (right)
    assert laws.steering_tilt(100.0, 0.5, l_m) == pytest.approx(-math.pi / 2)   # clipped


def test_zero_torque_law_leans_along_specific_force():
    # ground pushes left (a_y > 0) in a left turn: lean left
    assert laws.zero_torque_tilt(2.56, 9.81) == pytest.approx(-math.atan(2.56 / 9.81))


def test_gains_validated():
    with pytest.raises(GainError):
        TiltGains(kp_nm_per_rad=-1.0)
    with pytest.raises(ValueError):
        TiltGains(max_rate_radps=0.0)
    with pytest.raises(GainError):
        laws.TiltController(laws.ControllerConfig(tilt_limit_rad=0.3), TiltGains())


def test_rate_and_angle_limits():
    pi = TiltPI(TiltGains(max_rate_radps=1.0, angle_limit_rad=0.3))
    pi.reset(0.0)
    rs = [pi.limited_target(1.0, 0.01)[0] for _ in range(100)]
    assert np.diff(rs).max() <= 0.01 + 1e-12
    assert max(rs) == pytest.approx(0.3)


def test_anti_windup_bounds_integral():
    g = TiltGains(max_torque_nm=100.0)
    pi = TiltPI(g)
    pi.reset(0.0)
    for _ in range(500):                      # body stuck: large error, saturated output
        u = pi.step(0.3, 0.0, 0.01)
    assert u == pytest.approx(100.0)
    assert g.ki_nm_per_rad_s * pi.integral <= g.max_torque_nm * 1.01
    # when the error reverses, the output leaves saturation within a few samples
    outs = [pi.step(-0.3, 0.0, 0.01) for _ in range(40)]
    assert min(outs) < 0


def test_safe_hold_and_recovery_offline():
    from ntv_control import offline
    gap = (6.0, 7.0)
    run = offline.run_closed_loop(
        8.0, duration_s=9.0, drop=lambda topic, t: topic == '/ntv/odom' and gap[0] <= t < gap[1])
    hold = run.mode == laws.MODE_HOLD
    t_hold = run.t[hold & (run.t > 1.0)]
    assert t_hold.size > 0
    assert t_hold.min() == pytest.approx(gap[0] + 0.5 - 0.02, abs=0.03)   # 0.5 s timeout
    assert t_hold.max() < gap[1] + 0.03                                    # recovers
    assert np.all(run.mode[run.t > gap[1] + 0.05] == laws.MODE_TRACKING)
    assert np.abs(run.theta_d).max() < 0.5                                 # did not fall
