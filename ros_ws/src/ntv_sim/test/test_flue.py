"""Flue 6-DOF model (seed 002): the paper's roll results and physics properties."""
import dataclasses
import math

import numpy as np
import pytest

from ntv_sim.model import flue

PAPER = {15.0: (0.6307, 0.6304), 5.0: (0.0819, 0.0809)}   # numerical, analytical (rad)


@pytest.fixture(scope='module')
def params():
    return flue.load_params()


def test_wheelbase_reading_is_consistent():
    # both analytical values of seed 002 imply one wheelbase when read as atan(.) with 0.07 rad
    L = [v * v * math.tan(0.07) / (9.81 * math.tan(a)) for v, (_, a) in PAPER.items()]
    assert abs(L[0] - L[1]) < 1e-3
    assert 2.1 < L[0] < 2.3


@pytest.mark.parametrize('speed', [15.0, 5.0])
def test_analytical_roll_matches_paper(params, speed):
    a = flue.analytical_max_roll(params, speed, params.steer_amplitude_rad)
    assert abs(a - PAPER[speed][1]) < 5e-5      # the paper prints four decimals


@pytest.mark.parametrize('speed', [15.0, 5.0])
def test_max_roll_within_2_percent_of_paper(params, speed):
    mot = flue.simulate(params, 'steer', speed)
    sim = float(np.abs(mot.body_roll[:, 0]).max())
    ana = flue.analytical_max_roll(params, speed, params.steer_amplitude_rad)
    paper_num, paper_ana = PAPER[speed]
    print(f'v={speed} m/s: sim {sim:.4f} (paper {paper_num}), '
          f'analytical {ana:.4f} (paper {paper_ana})')
    assert abs(sim / paper_num - 1.0) <= 0.02
    # the simulated maximum is the balance lean plus a small tracking overshoot
    assert 0.0 <= sim - ana < 0.02 * ana


def test_left_steer_leans_left_first(params):
    mot = flue.simulate(params, 'steer', 15.0)
    i = np.argmax(np.abs(mot.body_roll[:, 0]) > 0.1)
    assert mot.steering[i] > 0 and mot.body_roll[i, 0] < 0


def test_steady_turn_kinematics(params):
    mot = flue.simulate(params, 'steer', 15.0)
    i = np.searchsorted(mot.t, 4.0)            # deep in the left hold
    r = mot.imus[0].angular_velocity[i, 2]
    assert r == pytest.approx(15.0 * math.tan(0.07) / params.wheelbase_m, rel=2e-3)
    assert mot.lateral_acceleration[i] == pytest.approx(mot.speed[i] * r, rel=2e-3)
    # IMU (chassis COG) centripetal acceleration toward the turn centre, about v r
    acc = mot.imus[0].acceleration[i, :2]
    yaw = mot.yaw[i]
    a_lat = -math.sin(yaw) * acc[0] + math.cos(yaw) * acc[1]
    assert a_lat == pytest.approx(mot.speed[i] * r, rel=0.03)
    assert mot.imus[0].orientation_rpy[i, 0] == pytest.approx(mot.body_roll[i, 0], abs=5e-3)


def test_mirror_symmetry(params):
    a = flue.simulate(params, 'steer', 15.0)
    b = flue.simulate(params, 'steer', 15.0, mirror=True)
    assert np.max(np.abs(a.body_roll + b.body_roll)) < 1e-9
    assert np.max(np.abs(a.position[:, 1] + b.position[:, 1])) < 1e-9
    assert np.max(np.abs(a.extra['pitch'] - b.extra['pitch'])) < 1e-9


def test_convergence_fourth_order(params):
    # at 5 m/s the governor torque stays inside (0, 73) N m; at 15 m/s it touches the
    # clip at 0 (a kink of the right-hand side) and RK4 loses its order there
    runs = [flue.simulate(params, 'steer', 5.0, duration_s=3.0, dt_s=dt, sample_rate_hz=50.0)
            for dt in (4e-3, 2e-3, 1e-3)]
    x = [np.concatenate([r.body_roll[:, 0], r.position[:, 1], r.extra['pitch']]) for r in runs]
    e1 = np.max(np.abs(x[0] - x[1]))
    e2 = np.max(np.abs(x[1] - x[2]))
    assert e2 > 0
    assert 10.0 < e1 / e2 < 22.0               # RK4: 2^4 = 16


def test_energy_conserved_undamped(params):
    p = dataclasses.replace(params, suspension_damping_total_ns_per_m=0.0)
    M, C, K = flue.linear_matrices(p)
    assert np.allclose(C, 0.0)                  # undamped: C of (12)-(15) vanishes

    def drift(dt):
        mot = flue.free_response(p, 10.0, 0.05, 0.05, 0.01, 0.002, 1.0, dt_s=dt)
        e = mot.extra['energy']
        return float(np.max(np.abs(e - e[0])))
    d1, d2 = drift(2e-3), drift(1e-3)
    # RK4 energy error grows like T h^4: halving h divides it by about 16; the
    # Richardson estimate d1 - d2 bounds the h = 1e-3 drift by d2 <= (d1 - d2) / 15 * 2
    assert d1 / d2 > 10.0
    assert d2 <= 2.0 * (d1 - d2) / 15.0
    assert d2 < 1e-6 * p.total_mass_kg * 9.81   # below a micro-metre of lift of the car


def test_linear_matrices(params):
    M, C, K = flue.linear_matrices(params)
    assert np.allclose(M, M.T) and np.all(np.linalg.eigvalsh(M) > 0)
    L, a2 = params.wheelbase_m, params.chassis_cog_x_m
    kt = params.suspension_stiffness_total_n_per_m
    assert K[2, 2] == pytest.approx(kt, rel=1e-6)
    # springs (7) minus the pendulum of the chassis COG above the pitch centre (axle height)
    k_pitch = kt * ((L - a2) * a2 ** 2 + a2 * (L - a2) ** 2) / L
    k_pitch -= params.chassis_mass_kg * 9.81 * (params.chassis_cog_height_m - params.wheel_radius_m)
    assert K[5, 5] == pytest.approx(k_pitch, rel=1e-6)
    mgh = 9.81 * (params.chassis_mass_kg * params.chassis_cog_height_m
                  + (params.rear_wheel_mass_kg + 2 * params.front_wheel_mass_kg)
                  * params.wheel_radius_m)
    assert K[4, 4] == pytest.approx(-mgh, rel=1e-6)   # pendulum term of (7)
    assert abs(K[2, 5]) < 1e-6 * kt                    # heave and pitch decoupled


def test_accelerate_pitch_and_speed_limit(params):
    mot = flue.simulate(params, 'accelerate', 15.0)
    assert mot.speed.max() <= 15.0 + 1e-3      # governor overshoot below 1 mm/s
    assert mot.speed[-1] > 14.9
    assert mot.extra['engine_torque'].max() == pytest.approx(73.0)
    early = mot.extra['pitch'][(mot.t > 2) & (mot.t < 10)]
    assert np.all(early < 0)                     # nose up while accelerating (Fig. 7)
    assert abs(mot.extra['pitch'][-1]) < 0.05 * abs(early).max()
    assert np.max(np.abs(mot.body_roll)) == 0.0


def test_accelerate_steer_leans_more_with_speed(params):
    mot = flue.simulate(params, 'accelerate_steer', 15.0)
    roll = mot.body_roll[:, 0]
    assert roll.min() < 0 < roll.max()           # left, then right
    assert roll.max() > abs(roll.min())          # the later (faster) turn leans more
