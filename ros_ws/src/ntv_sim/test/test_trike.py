"""Trike switching model (seed 001): ELK and turn results, physics properties."""
import dataclasses
import math

import numpy as np
import pytest

from ntv_sim.model import trike

KMH = 1.0 / 3.6
PAPER_60 = [('T2', 'T3', 1.3), ('T3', 'T2', 1.8), ('T2', 'T1', 2.4)]


@pytest.fixture(scope='module')
def params():
    return trike.load_params()


@pytest.fixture(scope='module')
def elk60(params):
    return trike.simulate(params, 'elk', 60 * KMH)


def _seq(mot):
    return [(e['from'], e['to']) for e in mot.extra['transitions']]


def test_elk_30_all_wheels_down(params):
    mot = trike.simulate(params, 'elk', 30 * KMH)
    assert mot.extra['transitions'] == []
    assert set(mot.extra['state']) == {'T2'}
    assert np.all(mot.tire_normal_force > 0)
    assert np.abs(mot.lateral_acceleration).max() > 2.0   # a real manoeuvre happened


def test_elk_60_sequence_and_fall(elk60):
    tr = elk60.extra['transitions']
    for (a, b, t_paper), e in zip(PAPER_60, tr):
        print(f"{a}->{b}: {e['t']:.2f} s (paper {t_paper} s)")
    assert _seq(elk60)[:3] == [(a, b) for a, b, _ in PAPER_60]
    assert tr[-1]['to'] == 'T4' and tr[-1]['from'] == 'T1'   # falls after the last lift


@pytest.mark.parametrize('k', [0, 2])
def test_elk_60_transition_times(elk60, k):
    assert abs(elk60.extra['transitions'][k]['t'] - PAPER_60[k][2]) < 0.15


@pytest.mark.xfail(strict=True, reason='T3->T2 comes at 2.4 s, not the seed 1.8 s: the lifted '
                   'phase of our assumed vehicle and course lasts until the second lane change')
def test_elk_60_touchdown_time(elk60):
    assert abs(elk60.extra['transitions'][1]['t'] - PAPER_60[1][2]) < 0.15


def test_turn_20_lifts_left_rear_then_falls_right(params):
    mot = trike.simulate(params, 'turn', 20 * KMH)
    tr = mot.extra['transitions']
    assert (tr[0]['from'], tr[0]['to']) == ('T2', 'T1')
    assert 0.8 < tr[0]['t'] < 1.2                 # seed 001 IV-B: about 1 s
    assert (tr[-1]['from'], tr[-1]['to']) == ('T1', 'T4')
    i = np.searchsorted(mot.t, tr[0]['t']) + 5
    assert mot.tire_normal_force[i, 1] == 0.0     # left rear carries nothing while lifted


def test_elk_failure_speed(params):
    v = trike.elk_failure_speed(params, np.arange(30.0, 61.0, 2.5) * KMH)
    assert v is not None and 30 * KMH < v <= 60 * KMH
    print(f'ELK first fails at {v / KMH:.1f} km/h')
    assert trike.elk_failure_speed(params, [30 * KMH]) is None


def test_mirror_symmetry(params, elk60):
    b = trike.simulate(params, 'elk', 60 * KMH, mirror=True)
    assert np.max(np.abs(elk60.body_roll + b.body_roll)) < 1e-9
    assert np.max(np.abs(elk60.position[:, 1] + b.position[:, 1])) < 1e-9
    swap = {'T1': 'T3', 'T3': 'T1', 'T2': 'T2', 'T4': 'T4'}
    assert [(swap[a], swap[c]) for a, c in _seq(elk60)] == _seq(b)
    assert [e['t'] for e in elk60.extra['transitions']] == [e['t'] for e in b.extra['transitions']]


def test_convergence_fourth_order(params):
    runs = [trike.simulate(params, 'elk', 30 * KMH, duration_s=4.0, dt_s=dt, sample_rate_hz=50.0)
            for dt in (4e-3, 2e-3, 1e-3)]
    x = [np.concatenate([r.body_roll[:, 0], r.position[:, 1], r.yaw]) for r in runs]
    e1 = np.max(np.abs(x[0] - x[1]))
    e2 = np.max(np.abs(x[1] - x[2]))
    assert 10.0 < e1 / e2 < 22.0                  # RK4: 2^4 = 16


def test_normal_forces_carry_the_weight(params, elk60):
    m, g = params.mass_kg, params.gravity_mps2
    alive = elk60.extra['state'] != 'T4'
    total = elk60.tire_normal_force[alive].sum(axis=1)
    assert np.allclose(total, m * (g + elk60.imus[0].acceleration[alive, 2]), rtol=1e-9)
    assert elk60.max_constraint_violation < 1e-9   # moment about the pivot edge in T1/T3


def test_tilt_tracks_eq7_in_a_steady_turn(params):
    p = dataclasses.replace(params, turn_steer_rad=0.05)
    mot = trike.simulate(p, 'turn', 20 * KMH, duration_s=12.0)   # PI integral settles
    v = 20 * KMH
    ref = -math.asin(v * v * math.tan(0.05) / (p.gravity_mps2 * p.wheelbase_m))   # (7)
    assert mot.tilt_angle[-1] == pytest.approx(ref, abs=1e-3)
    assert mot.extra['transitions'] == []
    # steady turn: yaw rate from the path, lateral acceleration v r
    r = mot.imus[0].angular_velocity[-1, 2]
    assert mot.lateral_acceleration[-1] == pytest.approx(v * r, rel=1e-3)


def test_appendix_coefficients(params):
    """n_beta and n_theta of the seed appendix are dr_G/dbeta, dr_G/dtheta at beta = 0
    (frame {1} axes, theta_paper = -theta), with 'b/s' read as b/2."""
    P = trike._pack(params, 'elk', 10.0, False)
    h, lf, lr, b = params.cog_height_m, params.l_f_m, params.l_r_m, params.track_m
    ea = trike._edge(3, P)
    pF = np.array([lf, 0.0, 0.0])

    def rG(beta, th):
        kt = trike._rodrigues(np.array([1.0, 0.0, 0.0]), th) @ np.array([0.0, 0.0, h])
        return pF + trike._rodrigues(ea, beta) @ (kt - pF)
    th = 0.3
    eps = 1e-6
    d_beta = (rG(eps, th) - rG(-eps, th)) / (2 * eps)
    d_th = (rG(0.0, th + eps) - rG(0.0, th - eps)) / (2 * eps)
    gam = math.atan2(b / 2, lf + lr)
    Sg, Cg, tp = math.sin(gam), math.cos(gam), -th
    n_beta = np.array([h * Sg * math.cos(tp), h * Cg * math.cos(tp),
                       -h * Cg * math.sin(tp) - lr * Sg + b / 2 * Cg])
    n_theta = np.array([0.0, h * math.cos(tp), -h * math.sin(tp)])
    assert np.allclose(d_beta, n_beta, atol=1e-8)
    assert np.allclose(-d_th, n_theta, atol=1e-8)
