"""The compiled online step (online_kernel) against the array code it replaces, sample by
sample: hard inputs that lift tires, unload the vehicle and roll it over, turned and
moved IMUs, non-finite values."""
import math

import numpy as np
import pytest

from ntv_estimation import ground_forces as gf
from ntv_estimation import online_kernel as kern
from ntv_estimation import pipeline as pl

FIELDS = ('force', 'spring', 'heave', 'pitch', 'roll_deflection', 'contact', 'status',
          'acceleration', 'theta_d', 'theta_m', 'l_mo')


def hard_inputs(n=3000, seed=7):
    """Lateral specific force up to 12 m/s^2 (tires lift, rollovers), vertical dips
    below a_y_min (no load), a yawing and rolling orientation, gyro noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    rows = []
    for k in range(2):
        r = np.zeros((n, 10))
        roll = 0.3 * np.sin(2 * np.pi * 0.2 * t + k) + 0.01 * rng.standard_normal(n)
        yaw = 0.5 * t
        cr, sr, cy, sy = np.cos(roll / 2), np.sin(roll / 2), np.cos(yaw / 2), np.sin(yaw / 2)
        r[:, :4] = np.column_stack([sr * cy, -sr * sy, cr * sy, cr * cy])
        r[:, 4:7] = 0.5 * rng.standard_normal((n, 3))
        r[:, 7] = rng.standard_normal(n)
        r[:, 8] = 12.0 * np.sin(2 * np.pi * 0.1 * t) + 0.5 * rng.standard_normal(n)
        r[:, 9] = 9.81 + 0.5 * rng.standard_normal(n)
        r[(t % 7.0) < 0.3, 9] = 0.2
        rows.append(r)
    return t, rows[0], rows[1], 0.3 * np.sin(2 * np.pi * 0.13 * t)


def assert_same(ref, new, where):
    """Every field: status and contact equal, NaN where the reference has NaN, values
    within 1e-12 of the field's largest magnitude over the run."""
    for f in FIELDS:
        a = np.array([np.asarray(getattr(s, f), float) for s in ref])
        b = np.array([np.asarray(getattr(s, f), float) for s in new])
        if f in ('status', 'contact'):
            assert np.array_equal(a, b), (where, f)
            continue
        fin = np.isfinite(a)
        assert np.array_equal(fin, np.isfinite(b)), (where, f)
        scale = max(np.max(np.abs(a[fin]), initial=0.0), 1e-300)
        assert np.max(np.abs(a[fin] - b[fin]), initial=0.0) <= 1e-12 * scale, (where, f)


def run(est, t, ch, bd, th):
    return [est.step(t[k], ch[k], bd[k], th[k]) for k in range(len(t))]


@pytest.mark.parametrize('method', ['paper', 'kalman'])
@pytest.mark.parametrize('geometry', ['paper', 'exact'])
def test_kernel_equals_the_array_path_on_hard_inputs(method, geometry):
    cfg = pl.EstimatorConfig(method=method, geometry=geometry, mass_centre=geometry)
    t, ch, bd, th = hard_inputs()
    ref = run(pl.ArrayOnlineEstimator(cfg), t, ch, bd, th)
    new = run(pl.OnlineEstimator(cfg), t, ch, bd, th)
    status = {int(s.status) for s in ref}
    assert status == {gf.STATUS_OK, gf.STATUS_TIRE_LIFTED, gf.STATUS_NO_LOAD,
                      gf.STATUS_SINGULAR}                 # every branch of the solver
    assert_same(ref, new, (method, geometry))


@pytest.mark.parametrize('method', ['paper', 'kalman'])
def test_kernel_equals_the_array_path_with_turned_and_moved_imus(method, tmp_path):
    f = tmp_path / 'vehicle.yaml'
    f.write_text('base: ipm\nimus:\n'
                 '  - name: chassis\n    position_m: [-0.06, 0.04, 0.05]\n'
                 '    orientation_xyzw: [0.007162568, -0.010348101, 0.017524119, 0.999767233]\n'
                 '  - name: body\n    position_m: [0.28, -0.03, -0.02]\n'
                 '    orientation_xyzw: [-0.012510998, 0.022148105, -0.025883027, 0.999341286]\n'
                 'sensors:\n  potentiometer:\n    offset_rad: 0.012\n    gain: 0.97\n')
    from ntv_sim import vehicle
    v = vehicle.load(f)
    cfg = pl.paper_config() if method == 'paper' else pl.EstimatorConfig()
    t, ch, bd, th = hard_inputs(1500, seed=3)
    ref = run(pl.ArrayOnlineEstimator(cfg, v), t, ch, bd, th)
    new = run(pl.OnlineEstimator(cfg, v), t, ch, bd, th)
    assert_same(ref, new, method)


@pytest.mark.parametrize('method', ['paper', 'kalman'])
def test_kernel_equals_the_array_path_on_non_finite_samples(method):
    """NaN and inf readings (the node rejects them before; the estimator alone does not):
    a NaN gyro rate, a NaN theta_d, a zero and an infinite quaternion, repeated stamps."""
    cfg = pl.paper_config() if method == 'paper' else pl.EstimatorConfig()
    t, ch, bd, th = hard_inputs(400, seed=5)
    ch[50, 4] = np.nan
    th[120] = np.nan
    bd[200, :4] = 0.0
    ch[300, 3] = np.inf
    t[350] = t[349]
    ref = run(pl.ArrayOnlineEstimator(cfg), t, ch, bd, th)
    new = run(pl.OnlineEstimator(cfg), t, ch, bd, th)
    assert ref[120].status == gf.STATUS_SINGULAR
    assert_same(ref, new, method)


def test_reset_starts_a_new_record():
    t, ch, bd, th = hard_inputs(300)
    est = pl.OnlineEstimator(pl.paper_config())
    first = run(est, t, ch, bd, th)
    est.reset()
    again = run(est, t, ch, bd, th)
    assert_same(first, again, 'reset')


def test_interp_is_numpys():
    rng = np.random.default_rng(0)
    xp = np.linspace(-0.5, 0.5, 201)
    fp = np.cumsum(rng.standard_normal(201))
    x = np.concatenate([rng.uniform(-0.5, 0.5, 2000), xp, [-0.5, 0.5, math.nan]])
    got = np.array([kern._interp(v, xp, fp) for v in x])
    assert np.array_equal(got, np.interp(x, xp, fp), equal_nan=True)


def test_step_rejects_rows_of_the_wrong_size():
    est = pl.OnlineEstimator(pl.paper_config())
    with pytest.raises(ValueError):
        est.step(0.0, np.zeros(9), np.zeros(10), 0.0)
