"""ntv_estimation core against the simulator: (6)-(13), the solver, the slalom at 8 m/s."""
import dataclasses

import numpy as np
import pytest
from scipy import signal

from ntv_estimation import ground_forces as gf
from ntv_estimation import kinematics as kn
from ntv_estimation import lowpass
from ntv_estimation import pipeline as pl
from ntv_estimation.errors import ConfigError, InputError


@pytest.fixture(scope='module')
def model():
    from ntv_sim import vehicle
    return vehicle.load().model


@pytest.fixture(scope='module')
def table(model):
    return kn.table_for(model)


@pytest.fixture(scope='module')
def params(model):
    return gf.params_from_model_data(model.data)


@pytest.fixture(scope='module')
def slalom8(model):
    from ntv_sim.ipm_sim import RunConfig, simulate
    from ntv_sim.sensors.models import measure
    motion = simulate(model, RunConfig(8.0, 'driver'))
    return motion, measure(motion, noise=False)


# ---------------------------------------------------------------- (6)-(13)

def test_kinematics_against_settled_simulator(model, table):
    """(6)-(13) at many theta_d against the simulator held still at each theta_d."""
    from ntv_sim.ipm_sim import RunConfig, make_simulator
    levels = np.linspace(-0.45, 0.45, 13)
    hold = 3.0                                    # s per level; damped modes settle in < 1 s
    cfg = RunConfig(0.0, 'driver', duration_s=hold * len(levels))
    tt = cfg.t_half
    k = np.minimum((tt // hold).astype(int), len(levels) - 1)
    prev = np.where(k > 0, levels[np.maximum(k - 1, 0)], 0.0)
    tau = np.clip((tt - k * hold) / 0.5, 0.0, 1.0)        # 0.5 s smooth step to each level
    sm = tau * tau * tau * (10 - 15 * tau + 6 * tau * tau)
    th = prev + (levels[k] - prev) * sm
    dt = tt[1] - tt[0]
    theta = np.column_stack([th, np.gradient(th, dt), np.gradient(np.gradient(th, dt), dt)])
    motion = make_simulator(model, cfg, inputs={'theta': theta}).run()
    ends = (np.arange(len(levels)) + 1) * int(hold * 100) - 1
    q = motion.extra['q'][ends]
    cols = kn.configuration_columns(model, q)
    kin = table.evaluate(motion.tilt_angle[ends], 'exact')
    for name in ('theta_b', 'phi', 'theta_sl', 'theta_sr'):
        assert np.max(np.abs(getattr(kin, name) - cols[name])) < 2e-4, name
    assert np.max(np.abs(kin.l_cj_x - cols['l_cj_x'])) < 2e-4
    assert np.max(np.abs(kin.l_cj_y - cols['l_cj_y'])) < 2e-4
    # (12), (13) from the definition: M relative to J1
    assert np.allclose(kin.theta_m, -np.arctan2(cols['l_cj_x'], cols['l_cj_y']), atol=1e-3)
    assert np.allclose(kin.l_mo, np.hypot(cols['l_cj_x'], cols['l_cj_y']), atol=2e-4)
    # theta_d is the relative angle of the two bodies: (6) - (7) = theta_d
    assert np.allclose(kin.theta_b - kin.phi, motion.tilt_angle[ends], atol=2e-4)


def test_kinematics_paper_approximation_close_to_exact(table):
    th = np.linspace(-0.35, 0.35, 29)
    p, e = table.evaluate(th, 'paper'), table.evaluate(th, 'exact')
    assert np.all(np.abs(p.theta_m - e.theta_m) < 0.06)     # the two-mass model's error
    assert np.all(np.sign(p.theta_m[th > 0.05]) == np.sign(e.theta_m[th > 0.05]))
    assert table.max_branch_gap_rad < 2e-3


def test_kinematics_mirror_symmetry(table):
    th = np.linspace(0.02, 0.4, 10)
    a, b = table.evaluate(th, 'exact'), table.evaluate(-th, 'exact')
    assert np.allclose(a.theta_b, -b.theta_b, atol=5e-4)
    assert np.allclose(a.theta_m, -b.theta_m, atol=1e-3)
    assert np.allclose(a.theta_sl, -b.theta_sr, atol=5e-4)


# ---------------------------------------------------------------- solver

@pytest.mark.parametrize('geometry', ['paper', 'exact'])
def test_straight_running_static_split(table, params, geometry):
    """At rest: sum = m g, left = right, front+rear = the roll model's W1 at theta_d = 0."""
    g = params.gravity_mps2
    kin = table.evaluate(np.array([0.0]), 'exact')
    s = gf.solve(np.array([[0.0, g, 0.0]]), kin, params, geometry)
    fy = s.force[0, :, 1]
    assert abs(fy.sum() - params.mass_kg * g) < 1e-9 * params.mass_kg * g
    assert abs(fy[2] - fy[3]) < 1.0
    assert abs(fy[0] + fy[1] - 1054.86) < 2.0           # layout l_c derived for this
    assert np.allclose(s.force[0, :, 0], 0) and np.allclose(s.force[0, :, 2], 0)
    assert s.status[0] == gf.STATUS_OK


def test_steady_turn_moment_and_friction(table, params):
    """Steady turn, no tilt: the roll moment balance by hand, friction ratio a_x / a_y."""
    g, m = params.gravity_mps2, params.mass_kg
    kin = table.evaluate(np.array([0.0]), 'paper')
    ax = 2.0
    s = gf.solve(np.array([[ax, g, 0.0]]), kin, params, 'paper')
    fy = s.force[0, :, 1]
    # (F10) without deflections: (F_sl - F_sr) w/2 = -m a_x (h_o + l_mo) - m g l_mo sin(theta_m)
    y_m = params.h_o + kin.l_mo[0] * np.cos(kin.theta_m[0])
    expect = -m * ax * y_m / (params.w / 2)
    assert abs((fy[2] - fy[3]) - expect) < 0.03 * abs(expect)
    assert fy[3] > fy[2]                                   # turning left loads the right tire
    assert np.allclose(s.force[0, :, 0], fy * ax / g)      # (F16)-(F19)
    assert s.residual_f9[0] < 1e-9 * m * g
    assert s.residual_f10[0] < 1e-6 * m * g


def test_one_tire_off(table, params):
    """A turn hard enough to lift the inner tire: it reads zero and the rest carries m a_y."""
    g, m = params.gravity_mps2, params.mass_kg
    kin = table.evaluate(np.array([0.0]), 'paper')
    s = gf.solve(np.array([[-9.0, g, 0.0]]), kin, params, 'paper')
    fy = s.force[0, :, 1]
    assert s.status[0] == gf.STATUS_TIRE_LIFTED
    assert fy[3] == 0.0 and not s.contact[0, 3]
    assert np.all(fy >= 0)
    assert abs(fy.sum() - m * g) < 1e-6 * m * g
    assert s.residual_f10[0] < 1e-6 * m * g


def test_singular_and_degenerate_inputs(table, params):
    g = params.gravity_mps2
    kin = table.evaluate(np.zeros(5), 'paper')
    acc = np.array([[0.0, 0.0, 0.0],          # a_y = 0: no load, no division
                    [1.0, 1e-12, 3.0],
                    [0.0, -g, 0.0],             # upside down
                    [np.nan, g, 0.0],
                    [60.0, g, 0.0]])            # rollover: no quasi-static solution
    s = gf.solve(acc, kin, params, 'paper')
    assert list(s.status[:3]) == [gf.STATUS_NO_LOAD] * 3
    assert np.all(s.force[:3] == 0)
    assert s.status[3] == gf.STATUS_SINGULAR and s.status[4] == gf.STATUS_SINGULAR
    with pytest.raises(InputError):
        gf.solve(np.zeros((3, 2)), kin, params)
    with pytest.raises(ConfigError):
        dataclasses.replace(params, w=-1.0)


# ---------------------------------------------------------------- filter

def test_lowpass_online_equals_offline_and_starts_settled():
    rng = np.random.default_rng(3)
    x = 9.81 + rng.standard_normal((500, 4))
    off = lowpass.filter_offline(x)
    lp = lowpass.LowPass(4)
    on = np.array([lp.step(r) for r in x])
    assert np.allclose(on, off)
    for order in (1, 2, 4, 8):            # lfilter per section vs sosfilt: rounding only
        lp = lowpass.LowPass(4, order=order)
        on = np.array([lp.step(r) for r in x])
        assert np.allclose(on, lowpass.filter_offline(x, order=order), rtol=1e-12, atol=0.0)
    const = lowpass.filter_offline(np.full((50, 1), 3.0))
    assert np.allclose(const, 3.0)                        # sosfilt_zi: no start transient
    w, h = signal.sosfreqz(lowpass.design(), worN=[3.0], fs=100.0)
    assert abs(abs(h[0]) - 1 / np.sqrt(2)) < 1e-6          # -3 dB at 3 Hz


# ---------------------------------------------------------------- slalom, 8 m/s, noise-free

def _settled(t):
    return t >= 1.0


def test_paper_pipeline_slalom_8mps(model, slalom8, table):
    motion, s = slalom8
    est = pl.estimate_bag_arrays(s.t, s.imus[0], s.imus[1], s.tilt, 'paper')
    mg = model.total_mass * model.gravity
    use = _settled(est.t)
    # (F9) at solver tolerance, every sample
    assert np.max(est.residual_f9) < 1e-9 * mg
    # total normal force: the estimate is m * LP(a_y) by (F9), so it equals the truth seen
    # through the same 3 Hz filter, to the unsprung-mass error of the two IMUs
    truth_tot = motion.tire_normal_force.sum(1)
    lp_tot = lowpass.filter_offline(truth_tot[:, None])[:, 0]
    assert np.max(np.abs(est.normal.sum(1) - lp_tot)[use]) < 0.01 * mg
    # against the raw truth the filter's 75 ms lag shows where a_y changes fast (the driver
    # leaning in at the arc ends): outside the manoeuvre within 1 %, RMS < 1.5 %
    la = motion.lateral_acceleration
    active = np.flatnonzero(np.abs(la) > 1e-6)
    quiet = use & ((est.t < est.t[active[0]] - 0.5) | (est.t > est.t[active[-1]] + 1.0))
    raw = est.normal.sum(1) - truth_tot
    assert np.max(np.abs(raw)[quiet]) < 0.01 * mg
    assert np.sqrt(np.mean(raw[use] ** 2)) < 0.015 * mg

    # per tire: tolerance = what the paper's quasi-static equations leave out, derived
    # from the simulator's own state, seen through the same filter:
    #  (1) the rate of change of angular momentum about M, H' = sum I psi'' + m (r - r_M) x a,
    #      which (F10) sets to zero; it moves load between the side tires by H' / w;
    #  (2) the static mismatch of the spring cross and the roll model at the tilts used
    #      (from the quasi-static table: both at rest, same theta_d);
    #  (3) 1 % of m g for the unsprung masses the IMUs do not see.
    q, qdd = motion.extra['q'], motion.extra['qdd']
    n = q.shape[0]
    qb, ab = q.reshape(n, -1, 3), qdd.reshape(n, -1, 3)
    rm = (qb[:, :, :2] * model.mass[None, :, None]).sum(1) / model.total_mass
    am = (ab[:, :, :2] * model.mass[None, :, None]).sum(1) / model.total_mass
    d, da = qb[:, :, :2] - rm[:, None], ab[:, :, :2] - am[:, None]
    hdot = (model.inertia * ab[:, :, 2]).sum(1) + (model.mass * (d[..., 0] * da[..., 1]
                                                                 - d[..., 1] * da[..., 0])).sum(1)
    dyn = np.abs(lowpass.filter_offline(hdot[:, None])[:, 0]) / table.columns['x_left'].mean() / 2
    th_used = np.abs(est.theta_d).max()
    grid = table.grid[np.abs(table.grid) <= th_used + 0.01]
    kin_g = table.evaluate(grid, 'paper')
    params = gf.params_from_model_data(model.data)
    static = gf.solve(np.tile([0.0, model.gravity, 0.0], (grid.size, 1)), kin_g, params, 'paper')
    sim_static = {w: np.interp(grid, table.grid, table.columns[f'normal_{w}'])
                  for w in ('W1', 'W2', 'W3')}
    est_static = {'W1': static.force[:, 0, 1] + static.force[:, 1, 1],
                  'W2': static.force[:, 3, 1], 'W3': static.force[:, 2, 1]}
    lp_truth = lowpass.filter_offline(motion.tire_normal_force)
    en = est.tire_normal()
    for j, w in enumerate(motion.tire_names):
        stat = np.max(np.abs(est_static[w] - sim_static[w]))
        tol = (dyn if w != 'W1' else 0.0) + stat + 0.01 * mg
        err = np.abs(en[w] - lp_truth[:, j])
        assert np.all(err[use] <= tol[use] if np.ndim(tol) else err[use] <= tol), \
            (w, float(err[use].max()), float(np.max(tol)))


def test_kalman_beats_paper_on_slalom_8mps(model, slalom8):
    motion, s = slalom8
    res = {}
    for method in ('paper', 'kalman'):
        est = pl.estimate_bag_arrays(s.t, s.imus[0], s.imus[1], s.tilt, method)
        res[method] = pl.compare_truth(est, motion.t, motion.tire_names,
                                       motion.tire_normal_force, motion.tire_lateral_force)
        assert res[method]['samples'] == int(np.sum(est.t >= 1.0))
    for w in ('W2', 'W3'):
        assert res['kalman']['rms_error_N'][w]['normal'] < res['paper']['rms_error_N'][w]['normal']
        # the Kalman estimate is never later than the paper's (it may lead a little: the
        # gyro-aided theta_d has no delay), and its lead stays within the paper's lag scale
        lag_k, lag_p = res['kalman']['lag_s'][w]['normal'], res['paper']['lag_s'][w]['normal']
        assert lag_k < lag_p and abs(lag_k) < 0.05, (lag_k, lag_p)


def test_online_matches_offline(slalom8):
    motion, s = slalom8
    for method in ('paper', 'kalman'):
        cfg = pl.paper_config() if method == 'paper' else pl.EstimatorConfig()
        off = pl.estimate_bag_arrays(s.t[:300], s.imus[0].__class__(
            s.imus[0].name, s.imus[0].orientation[:300], s.imus[0].angular_velocity[:300],
            s.imus[0].linear_acceleration[:300]), pl.imu_array(s.imus[1])[:300], s.tilt[:300],
            config=cfg)
        on = pl.OnlineEstimator(cfg)
        ch, bd = pl.imu_array(s.imus[0]), pl.imu_array(s.imus[1])
        f = np.array([on.step(s.t[k], ch[k], bd[k], s.tilt[k]).force for k in range(300)])
        assert np.allclose(f, off.force, atol=1e-6), method


def test_input_errors():
    with pytest.raises(InputError):
        pl.estimate_bag_arrays(np.arange(5.0), np.zeros((5, 9)), np.zeros((5, 10)), np.zeros(5))
    with pytest.raises(ConfigError):
        pl.estimate_bag_arrays(np.arange(5.0), np.zeros((5, 10)), np.zeros((5, 10)),
                               np.zeros(5), 'magic')


def test_bench_functions_report_units():
    on = pl.bench_online(200, 'paper')
    off = pl.bench_offline(2000, 'paper')
    assert all(v > 0 for v in on.values()) and set(on) == {
        'online_paper_step_us', 'online_baseline_paper_array_step_us',
        'online_baseline_bare_solve_us'}
    # no order between the two: the compiled online step runs a per-sample loop about as
    # fast as the vectorized offline path (the Kalman's batch_filter is slower than it)
    assert all(v > 0 for v in off.values()) and set(off) == {
        'offline_paper_samples_per_s', 'offline_baseline_loop_samples_per_s'}
