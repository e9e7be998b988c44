"""The fast kernel (sparse Schur + Cholesky, work arrays) against plain dense references."""
import numpy as np
import pytest

from ntv_sim import ipm_sim, vehicle
from ntv_sim.model import ipm, schur_code
from ntv_sim.model import multibody as mb


@pytest.fixture(scope='module')
def model():
    return vehicle.load().model


@pytest.mark.parametrize('free_tilt', [False, True])
def test_accelerations_equal_dense_solve_of_eq_3(model, free_tilt):
    # Dense (3n + nc) system of (3) by numpy.linalg.solve; 1e-9 relative (conditioning).
    rng = np.random.default_rng(11)
    rows, forces = model.rows(free_tilt), model.force_elements()
    eq = ipm.equilibrium(model)
    n3 = eq.q.size
    nt = len(model.tire_names)
    for _ in range(5):
        drive = np.array([0.05, 0.2, -0.3])
        q, qd, _ = mb.project(eq.q + rng.normal(0, 1e-3, n3), rng.normal(0, 0.1, n3),
                              drive, rows, 5)
        inputs = mb.Inputs(np.zeros(nt), np.zeros(nt), 300.0, 40.0, np.zeros(n3))
        qdd, lam, _, _ = mb.accelerations(q, qd, drive, rows, forces, inputs)
        qf, _, _ = mb.forces(q, qd, forces, inputs)
        _, _, gam, _ = mb.constraints(q, qd, drive, rows, True)
        jac = ipm.jacobian(model, q, free_tilt)
        nr = jac.shape[0]
        big = np.block([[np.diag(1 / model.minv), jac.T], [jac, np.zeros((nr, nr))]])
        ref = np.linalg.solve(big, np.concatenate([qf, gam]))
        assert np.allclose(qdd, ref[:n3], rtol=1e-9, atol=1e-9 * np.abs(ref[:n3]).max())
        assert np.allclose(lam, ref[n3:], rtol=1e-9, atol=1e-9 * np.abs(ref[n3:]).max())


def test_sparse_factor_equals_dense_cholesky(model):
    rows = model.rows()
    eq = ipm.equilibrium(model)
    _, jac, _, _ = mb.constraints(eq.q, np.zeros_like(eq.q), np.zeros(3), rows, False)
    sym = mb._symbolic(rows)
    nr = jac.shape[0]
    a = np.zeros((nr, nr))
    dinv = np.zeros(nr)
    mb._factor_into(jac, rows.minv, sym, a, dinv)
    b = np.random.default_rng(2).normal(size=nr)
    x = np.zeros(nr)
    mb._solve_factored(a, dinv, sym, b, np.zeros(nr), x)
    dense = ipm.jacobian(model, eq.q)
    schur = dense @ (rows.minv[:, None] * dense.T)
    assert np.allclose(x, np.linalg.solve(schur, b), rtol=1e-10, atol=0)


def test_one_step_matches_full_newton_projection(model):
    # integrate's projection (Newton until |Phi| <= tol, factor reused for q') against
    # project() with full iterations, over a slalom stretch with an arc end in it.
    cfg = ipm_sim.RunConfig(8.0, 'driver', duration_s=4.0)
    sim = ipm_sim.make_simulator(model, cfg)
    q, qd = sim.q, sim.qd
    # every 7th step of the 4 s (the tables' length at whatever the default step is)
    for k in range(0, cfg.n_samples * cfg.steps_per_sample, 7):
        step = mb.integrate(q, qd, cfg.dt_s, 1, 1, sim.tables.window(slice(2 * k, 2 * k + 3)),
                            sim.q_extra, sim.rows, sim.forces)
        q1, qd1 = step.q, step.qd
        assert step.max_violation < 1e-13
        q2, qd2, _ = mb.project(q1, qd1, sim.tables.theta[2 * k + 2], sim.rows, 3)
        assert np.abs(q2 - q1).max() < 1e-11          # |Phi| 1e-13 through the Schur inverse
        assert np.abs(qd2 - qd1).max() < 1e-9           # follows project()'s own q shift
        q, qd = q1, qd1


def test_reaction_history_equals_reaction(model):
    mo = ipm_sim.simulate(model, ipm_sim.RunConfig(8.0, 'driver', duration_s=3.0))
    q, lam = mo.extra['q'], mo.extra['lam']
    j2 = ipm.reaction_history(model, q, lam, 'J2', 'm_b1')
    for i in range(0, len(q), 29):
        assert np.allclose(j2[i], ipm.reaction(model, q[i], lam[i], 'J2', 'm_b1'),
                           rtol=0, atol=1e-12 * model.total_mass * model.gravity)
        assert mo.tilt_torque[i] == pytest.approx(
            ipm.constraint_torque_on_chassis(model, q[i], lam[i]), abs=1e-9)


def test_equilibrium_cache_returns_copies(model):
    a = ipm.equilibrium(model, road_height_m=-0.003)
    a.q[:] = 0.0
    b = ipm.equilibrium(model, road_height_m=-0.003)
    assert np.abs(b.q).max() > 0.1


@pytest.mark.parametrize('tilt', ['driver', 'controller'])
def test_generated_kernel_equals_the_sparse_kernel_to_the_bit(model, tilt):
    # schur_code unrolls the factor and solves in the sparse loops' order of operations,
    # so its integrate must give the same numbers exactly (driven and free tilt rows).
    cfg = ipm_sim.RunConfig(8.0, tilt, duration_s=3.0)
    sim = ipm_sim.make_simulator(model, cfg)
    if tilt == 'controller':
        sim.tables.torque[:] = 200.0 * np.sin(np.linspace(0.0, 9.0, sim.tables.torque.size))
    steps = cfg.n_samples * cfg.steps_per_sample
    args = (sim.q, sim.qd, cfg.dt_s, steps, cfg.steps_per_sample, sim.tables, sim.q_extra,
            sim.rows, sim.forces)
    a = mb.integrate(*args)
    b = schur_code.kernel(sim.rows).integrate(*args)
    assert np.abs(a.sample_q[:, 2::3]).max() > 0.01          # it moved
    for name in a._fields:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_generated_kernel_is_one_module_per_topology(model):
    assert schur_code.kernel(model.rows()) is schur_code.kernel(model.rows())
    assert schur_code.kernel(model.rows()) is not schur_code.kernel(model.rows(True))
    # the geometry is not part of the pattern: a moved mass centre shares the kernel
    shifted = model.with_mass_centre_shift('m_b2', 0.02)
    assert schur_code.kernel(shifted.rows()) is schur_code.kernel(model.rows())


def test_batch_runs_each_variant_as_its_own_run(model):
    # run_batch (the variants in threads) against each simulator's own run():
    # variants that differ in masses (driver lean: the geometry too), speed (the drive),
    # bank (the extra forces), strut friction and tilt mode, the same numbers to the bit;
    # one of them rolls over and is ended where its own run ends.
    from ntv_sim import effects as fx

    def sim(speed, tilt='driver', dynamics=()):
        cfg = ipm_sim.RunConfig(speed, tilt, duration_s=3.0)
        return ipm_sim.make_simulator(model, cfg, dynamics=[(fx.LIBRARY[n], p)
                                                            for n, p in dynamics])
    specs = [(8.0, 'driver', ()), (6.0, 'none', ()),
             (8.0, 'driver', [('driver_lean', {'offset_m': 0.05})]),
             (7.0, 'driver', [('road_bank', {'bank_rad': 0.03}),
                              ('mass_error', {'m_b2_relative': 0.2})]),
             (8.0, 'driver', [('joint_friction', {p.name: 30.0 for p in
                                                  fx.LIBRARY['joint_friction'].params})]),
             (30.0, 'none', ())]
    alone = [sim(*s).run() for s in specs]
    batch = ipm_sim.run_batch([sim(*s) for s in specs])
    assert alone[-1].status.status != 'ok' and alone[0].status.ok
    for a, b in zip(alone, batch):
        assert a.status == b.status
        assert np.array_equal(a.t, b.t)
        assert np.array_equal(a.body_roll, b.body_roll)
        assert np.array_equal(a.tire_normal_force, b.tire_normal_force)
        for k in ('q', 'qd', 'qdd', 'lam'):
            assert np.array_equal(a.extra[k], b.extra[k]), k
        if a.status.ok:
            assert a.max_constraint_violation == b.max_constraint_violation
        else:       # the batch integrated on to the end: its residual covers more steps
            assert a.max_constraint_violation <= b.max_constraint_violation < 1e-12
    with pytest.raises(ValueError, match='unstarted runs'):
        ipm_sim.run_batch([sim(8.0), sim(8.0, 'controller')])


def test_compiled_plugin_steps_as_the_python_rk4_to_the_bit(model):
    # ipm_sim._plugin_integrate is the Python plugin path (rk4_step, project) compiled:
    # the same force stepped by either gives the same numbers, sample for sample.
    from numba import njit, types

    @njit(types.float64[::1](types.float64, types.float64[::1], types.float64[::1],
                             types.UniTuple(types.float64, 3)))
    def tilt_damper(t, q, qd, params):
        k, c, i = params       # a roll moment on m_b2 against its rate, one that varies in t
        f = np.zeros(q.size)
        f[int(i)] = -c * qd[int(i)] + k * np.sin(7.0 * t)
        return f
    plug = ipm_sim.CompiledPlugin(tilt_damper, (40.0, 30.0, 3.0 * model.body('m_b2') + 2))
    cfg = ipm_sim.RunConfig(8.0, 'driver', duration_s=2.0, sample_rate_hz=200.0)
    compiled = ipm_sim.make_simulator(model, cfg, plugins=[plug])
    assert compiled._compiled is plug
    a = compiled.run()
    b = ipm_sim.make_simulator(model, cfg, plugins=[lambda t, q, qd: plug(t, q, qd)]).run()
    assert a.status.ok and b.status.ok and a.t.size == b.t.size == 401
    free = ipm_sim.make_simulator(model, cfg).run()
    assert np.abs(a.extra['q'] - free.extra['q']).max() > 1e-4      # the plugin acts
    for key in ('q', 'qd', 'qdd', 'lam'):
        assert np.array_equal(a.extra[key], b.extra[key]), key
    assert np.array_equal(a.tire_normal_force, b.tire_normal_force)
    assert a.max_constraint_violation == b.max_constraint_violation


def test_driver_is_its_plain_form_to_the_bit(model):
    # driver_tilt evaluates the target only between the straights and reads the lag off
    # without storing it (_lag_at); written plainly (target everywhere, the recurrence
    # zoh_response, np.interp of each state) it gives the same numbers, mirrored too
    for mirror in (False, True):
        cfg = ipm_sim.RunConfig(6.0, 'driver', duration_s=8.0, mirror=mirror)
        course = ipm_sim.slalom_course(model, mirror)
        got = ipm_sim.scenario_drive(model, cfg, course, {}).theta
        d = model.data['driver']
        w, z = float(d['lag_natural_frequency_radps']), float(d['lag_damping_ratio'])
        limit, t = float(model.data['tilt_limit_rad']), cfg.t_half

        def target(tt, course=course, preview=float(d['preview_s']), limit=limit):
            lateral = 36.0 * course.curvature(6.0 * (tt + preview))
            return np.clip(-np.arctan(lateral / model.gravity), -limit, limit)
        fine = np.arange(0.0, t[-1] + 2 * ipm_sim.DRIVER_GRID_S, ipm_sim.DRIVER_GRID_S)
        ad, bd = ipm_sim.zoh(np.array([[0.0, 1.0], [-w * w, -2 * z * w]]),
                             np.array([[0.0], [w * w]]), ipm_sim.DRIVER_GRID_S)
        x = mb.zoh_response(ad, bd.ravel(), target(fine))
        th, thd = np.interp(t, fine, x[:, 0]), np.interp(t, fine, x[:, 1])
        want = np.column_stack([th, thd, w * w * (target(t) - th) - 2 * z * w * thd])
        assert np.abs(want[:, 0]).max() > 0.1
        assert np.array_equal(got, want)


def test_course_curvature_on_any_order_of_distances(model):
    # sorted distances take the searchsorted spans, others the whole array: the same
    # numbers at the same points (every course: smoothed clothoids, sharp ones, jumps)
    from ntv_sim.course import Slalom
    rng = np.random.default_rng(2)
    s = np.sort(rng.uniform(-5.0, 70.0, 4000))
    order = rng.permutation(s.size)
    for course in (ipm_sim.slalom_course(model), Slalom(relaxation_m=0.0),
                   Slalom(transition_m=0.0, relaxation_m=0.3, mirror=True)):
        k = course.curvature(s)
        assert np.abs(k).max() > 0.01
        assert np.array_equal(course.curvature(s[order]), k[order])


def test_imu_frame_product_is_scipys_to_the_bit():
    from scipy.spatial.transform import Rotation

    from ntv_sim.sensors.models import compose_quaternions
    rng = np.random.default_rng(3)
    body = Rotation.from_quat(rng.normal(size=(500, 4)))
    mount = Rotation.from_rotvec(rng.normal(0.0, 0.05, 3))
    got = Rotation.from_quat(compose_quaternions(body.as_quat(), mount.as_quat()[None]))
    assert np.array_equal(got.as_quat(), (body * mount).as_quat())


def test_path_rates_at_the_samples_are_numpys_gradient():
    # ipm_sim.gradient_at: np.gradient of the whole grid read at some rows, the same
    # numbers, on an evenly spaced grid (numpy's scalar branch) and the half-step grid
    rng = np.random.default_rng(5)
    for t in (np.arange(4001) * 0.5, ipm_sim.RunConfig(8.0, duration_s=5.0).t_half,
              np.cumsum(rng.uniform(0.5, 1.5, 3001))):
        f = np.sin(t / 7.0) + rng.normal(0.0, 1e-3, t.size)
        rows = np.array([0, 1, 2, t.size // 3, t.size - 2, t.size - 1])
        dx = ipm_sim.grid_spacing(t)
        assert np.array_equal(ipm_sim.gradient_at(f, dx, rows), np.gradient(f, t)[rows])
        assert np.array_equal(ipm_sim.gradient_at(f, dx, np.arange(t.size)), np.gradient(f, t))


def test_plugin_runs_keep_the_banks_gravity(model):
    # with force plugins the generalised forces start from the bank's gravity components
    # (they started from zeros: a banked run with a plugin slid 2.2 m sideways in 3 s);
    # a plugin of no force then gives the banked run without it, Python or compiled
    from numba import njit, types

    from ntv_sim import effects as fx

    @njit(types.float64[::1](types.float64, types.float64[::1], types.float64[::1],
                             types.UniTuple(types.float64, 3)))
    def nothing(t, q, qd, params):
        return np.zeros(q.size)
    cfg = ipm_sim.RunConfig(8.0, 'driver', duration_s=3.0, dt_s=1e-3)
    dyn = [(fx.LIBRARY['road_bank'], {'bank_rad': 0.05})]
    alone = ipm_sim.make_simulator(model, cfg, dynamics=dyn).run().extra['q']
    flat = ipm_sim.make_simulator(model, cfg).run().extra['q']
    assert np.abs(alone - flat).max() > 1e-3                  # the bank matters
    for plugin in (lambda t, q, qd: np.zeros_like(q),
                   ipm_sim.CompiledPlugin(nothing, (0.0, 0.0, 0.0))):
        got = ipm_sim.make_simulator(model, cfg, dynamics=dyn, plugins=[plugin]).run()
        assert np.abs(got.extra['q'] - alone).max() < 1e-9
