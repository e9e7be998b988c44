"""Physics checks of the IPM roll-plane model (seed 000): the model is checked by physics.

Each tolerance says where it comes from; none is tuned to what the code happens to give.
"""
import numpy as np
import pytest

from ntv_sim import ipm_sim, vehicle
from ntv_sim.course import SteadyTurn
from ntv_sim.model import ipm
from ntv_sim.model import multibody as mb
from ntv_sim.sensors import models as sensors


@pytest.fixture(scope='module')
def model():
    return vehicle.load().model


@pytest.fixture(scope='module')
def eq(model):
    return ipm.equilibrium(model)


def test_initial_configuration_closes_every_joint(model):
    # Tables III and IV are printed to 0.1 mm; the joints close to round-off, which
    # shows the tables were read consistently (a misread cell opens a joint by mm).
    gaps = ipm.joint_gaps(model)
    assert set(gaps) == {f'J{k}' for k in range(1, 12)} | {'J_rd'}
    assert max(gaps.values()) < 1e-12, gaps


def test_rank_based_degrees_of_freedom(model):
    # Gruebler: 8 bodies x 3 - (2+2+2+1+2+2+1+1+1+1+2) = 7 free; J_r,d drives one:
    # chassis x, y, roll + the three suspensions remain.
    assert ipm.degrees_of_freedom(model, free_tilt=True) == 7
    assert ipm.degrees_of_freedom(model) == 6


def test_equilibrium_balances_weight_and_is_symmetric(model, eq):
    weight = model.total_mass * model.gravity
    fn = eq.tire_normal_n
    assert sum(fn.values()) == pytest.approx(weight, rel=1e-9)
    assert fn['W2'] == pytest.approx(fn['W3'], rel=1e-9)
    assert abs(eq.com[0]) < 1e-9
    assert abs(eq.driving_torque_nm) < 1e-6            # symmetric: J_r,d holds nothing
    assert eq.max_constraint_violation < 1e-12
    assert eq.max_force_residual < 1e-6 * weight


@pytest.mark.xfail(strict=True, reason=(
    'Table II (model mass centre y = 0.5488 m) is not reproduced by the tables as printed '
    'with the road at y = 0: the equilibrium mass centre is 0.5585 m (9.7 mm higher). '
    'No single plausibly garbled cell explains it; the tables do not print the road level. '
    'See test_table_ii_with_the_road_where_the_side_tires_are_unloaded and the note.'))
def test_equilibrium_matches_table_ii(eq):
    assert eq.com == pytest.approx([0.0, 0.5488], abs=2e-3)


def test_table_ii_with_the_road_where_the_side_tires_are_unloaded(model):
    # Reading: Table III/IV describe the vehicle standing on undeflected side tires, so
    # the road lies l_o below the side tires' P points (Table VIII): y = 0.092 - 0.102.
    b = model.body('m_b5')
    p_y = model.q0[3 * b + 1] + model.tr_s[1, 1]
    road = p_y - model.tr_len[1]
    assert road == pytest.approx(-0.0100, abs=1e-4)
    e = ipm.equilibrium(model, road_height_m=road)
    assert e.com == pytest.approx([0.0, 0.5488], abs=2e-3)


def test_equilibrium_is_a_rigid_shift_with_the_road(model, eq):
    # Physics: moving a flat road moves the resting vehicle with it, nothing else.
    e = ipm.equilibrium(model, road_height_m=-0.01)
    assert e.com[1] - eq.com[1] == pytest.approx(-0.01, abs=1e-9)
    assert e.tire_normal_n['W1'] == pytest.approx(eq.tire_normal_n['W1'], rel=1e-9)


def test_schur_solution_equals_dense_augmented_system(model, eq):
    # Solve eq. (3) as printed, a dense (3n + nc) system, and compare with the kernel's
    # Schur complement route at random states; agreement to 1e-9 relative.
    rng = np.random.default_rng(3)
    rows, forces = model.rows(), model.force_elements()
    n3 = model.q0.size
    nt = len(model.tire_names)
    for _ in range(5):
        q = eq.q + rng.normal(0, 1e-3, n3)
        qd = rng.normal(0, 0.1, n3)
        drive = np.array([0.05, 0.2, -0.3])
        q, qd, _ = mb.project(q, qd, drive, rows, 5)
        inputs = mb.Inputs(np.zeros(nt), np.zeros(nt), 300.0, 0.0, np.zeros(n3))
        qdd, lam, _, _ = mb.accelerations(q, qd, drive, rows, forces, inputs)
        qf, _, _ = mb.forces(q, qd, forces, inputs)
        _, _, gam, _ = mb.constraints(q, qd, drive, rows, True)
        jac = ipm.jacobian(model, q)
        big = np.block([[np.diag(1 / model.minv), jac.T],
                        [jac, np.zeros((jac.shape[0], jac.shape[0]))]])
        ref = np.linalg.solve(big, np.concatenate([qf, gam]))
        assert np.allclose(qdd, ref[:n3], rtol=1e-9, atol=1e-9 * np.abs(ref[:n3]).max())
        assert np.allclose(lam, ref[n3:], rtol=1e-9, atol=1e-9 * np.abs(ref[n3:]).max())


def test_gamma_is_the_acceleration_term_of_the_constraints(model, eq):
    # gamma must equal -(d/dt Phi_q) q' : check against a finite difference of Phi_q q'.
    rng = np.random.default_rng(5)
    rows = model.rows()
    q = eq.q + rng.normal(0, 1e-3, eq.q.size)
    qd = rng.normal(0, 0.3, eq.q.size)
    drive = np.zeros(3)
    _, _, gam, _ = mb.constraints(q, qd, drive, rows, True)
    eps = 1e-6
    jp = ipm.jacobian(model, q + eps * qd) @ qd
    jm = ipm.jacobian(model, q - eps * qd) @ qd
    assert np.allclose(gam, -(jp - jm) / (2 * eps), atol=1e-7)


def test_free_fall_without_contact(model, eq):
    # Lifted 0.5 m, no tire touches: every body accelerates at -g, the joints carry no
    # force beyond the springs' internal ones, so the mass centre falls at exactly g.
    rows, forces = model.rows(), model.force_elements()
    q = eq.q.copy()
    q[1::3] += 0.5
    nt = len(model.tire_names)
    qdd, lam, fn, _ = mb.accelerations(q, np.zeros_like(q), np.zeros(3), rows, forces,
                                       mb.Inputs(np.zeros(nt), np.zeros(nt), 0.0, 0.0,
                                                 np.zeros_like(q)))
    assert np.all(fn == 0)
    a_com = (qdd.reshape(-1, 3)[:, 1] * model.mass).sum() / model.total_mass
    assert a_com == pytest.approx(-model.gravity, rel=1e-12)


def test_tire_is_unilateral_and_its_damper_never_pulls(model, eq):
    forces = model.force_elements()
    nt = len(model.tire_names)
    q = eq.q.copy()
    up = np.zeros_like(q)
    up[1::3] = 0.3                      # all bodies moving up fast: dampers would pull
    flat = mb.Inputs(np.zeros(nt), np.zeros(nt), 0.0, 0.0, np.zeros_like(q))
    _, fn, _ = mb.forces(q, up, forces, flat)
    _, fn0, _ = mb.forces(q, np.zeros_like(q), forces, flat)
    assert np.allclose(fn, fn0)         # spring part only: the damper term was dropped
    q[1::3] += 0.2
    _, fn_air, _ = mb.forces(q, -up, forces, flat)
    assert np.all(fn_air == 0)          # spring force <= 0: no force at all (D3)


def _chassis_free_body(model, q, qd, qdd, lam):
    # Everything acting on m_b1 comes through J1, J2, J3 and J_r,d, plus gravity.
    b = model.body('m_b1')
    total = np.zeros(3)
    for j in ('J1', 'J2', 'J3', 'J_rd'):
        total += ipm.reaction(model, q, lam, j, 'm_b1')
    total[1] -= model.mass[b] * model.gravity
    inertial = np.array([model.mass[b] * qdd[3 * b], model.mass[b] * qdd[3 * b + 1],
                         model.inertia[b] * qdd[3 * b + 2]])
    return total, inertial


def test_joint_reactions_balance_the_chassis(model):
    # (4)-(5): the reactions from the multipliers are the only forces on m_b1 besides
    # gravity, so they must equal m a (and I alpha) of m_b1 at every sample.
    mo = ipm_sim.simulate(model, ipm_sim.RunConfig(8.0, 'driver', duration_s=6.0))
    q, qd, qdd, lam = (mo.extra[k] for k in ('q', 'qd', 'qdd', 'lam'))
    for i in range(0, len(q), 37):
        total, inertial = _chassis_free_body(model, q[i], qd[i], qdd[i], lam[i])
        assert np.allclose(total, inertial, atol=1e-6 * model.total_mass * model.gravity)


@pytest.fixture(scope='module')
def slalom_30s(model):
    return ipm_sim.simulate(model, ipm_sim.RunConfig(8.0, 'driver', duration_s=30.0))


def test_constraint_drift_over_30_s(model, slalom_30s):
    assert slalom_30s.max_constraint_violation < 1e-8
    # recomputed independently of the integrator's own bookkeeping, at every sample
    rows = model.rows()
    worst = 0.0
    q = slalom_30s.extra['q']
    for i in range(q.shape[0]):
        drive = np.array([slalom_30s.tilt_angle[i], 0.0, 0.0])
        phi, _, _, _ = mb.constraints(q[i], np.zeros(q.shape[1]), drive, rows, False)
        worst = max(worst, np.abs(phi).max())
    assert worst < 1e-8


def test_total_lateral_force_is_m_v2_kappa(model, slalom_30s):
    # The tires share m v^2 kappa in proportion to their normal forces (F12-F19 reading).
    total = slalom_30s.tire_lateral_force.sum(1)
    expect = model.total_mass * slalom_30s.lateral_acceleration
    assert np.allclose(total, expect, atol=1e-9 * model.total_mass * model.gravity)
    fn = slalom_30s.tire_normal_force
    loaded = fn.sum(1) > 0
    share = slalom_30s.tire_lateral_force[loaded] * fn[loaded].sum(1, keepdims=True)
    assert np.allclose(share, fn[loaded] * total[loaded, None], rtol=1e-9, atol=1e-6)


def _perturbed_undamped(model, dt, duration):
    cfg = ipm_sim.RunConfig(0.0, 'none', duration_s=duration, dt_s=dt, undamped=True,
                            sample_rate_hz=40.0)
    rest = ipm_sim.make_simulator(model, cfg)
    q = rest.q.copy()
    q[1::3] += 0.002                    # drop from 2 mm: tires stay in contact (no kinks)
    qd = np.zeros_like(q)
    qd[2::3] = 0.05                     # and a roll rate
    q, qd, _ = mb.project(q, qd, rest.tables.theta[0], rest.rows, 5)
    mo = ipm_sim.make_simulator(model, cfg, state=(q, qd)).run()
    e = np.array([ipm.energy(model, a, b) for a, b in zip(mo.extra['q'], mo.extra['qd'])])
    return mo, e


def test_energy_is_conserved_when_undamped(model, eq):
    # Relative to the energy of the motion itself (E0 - E_equilibrium), the harder
    # measure: relative to the total (with gravity from the road) it would be 1e3 smaller.
    e_eq = ipm.energy(model, eq.q, np.zeros_like(eq.q))
    mo, e = _perturbed_undamped(model, 5e-4, 10.0)
    assert mo.tire_normal_force.min() > 0
    drift = np.abs(e - e[0]).max() / (e[0] - e_eq)
    assert drift < 1e-4, drift


def test_energy_drift_shrinks_at_the_integrator_order(model, eq):
    # RK4: the energy error falls by at least 2^4 per halving of the step (it is 2^5 for
    # an undamped oscillator, whose RK4 amplitude error is (w h)^6 / 144 per step); allow
    # 20 % off the asymptotic 16 for the pre-asymptotic regime.
    drifts = []
    for dt in (2.5e-3, 1.25e-3, 6.25e-4):
        _, e = _perturbed_undamped(model, dt, 10.0)
        drifts.append(np.abs(e - e[0]).max())
    assert drifts[0] / drifts[1] > 0.8 * 16, drifts
    assert drifts[1] / drifts[2] > 0.8 * 16, drifts


def test_slalom_converges_with_the_step(model):
    # The slalom's right-hand side is only piecewise smooth: the tire dampers are clipped
    # ("never pull", (D3)) at every reversal of a wheel's vertical velocity, and the
    # clothoid ends kink the curvature. At such kinks RK4 guarantees first order only, so
    # the error must shrink by >= 2 x 0.8 per halving; the integrator's own order shows on
    # the smooth undamped run (test_energy_drift_shrinks_at_the_integrator_order).
    def roll(tilt, dt):
        return ipm_sim.simulate(model, ipm_sim.RunConfig(8.0, tilt, duration_s=8.0,
                                                         dt_s=dt)).body_roll
    ref = roll('none', 3.125e-4)
    err = [np.abs(roll('none', dt) - ref).max() for dt in (5e-3, 2.5e-3, 1.25e-3)]
    assert err[0] / err[1] > 0.8 * 2, err
    assert err[1] / err[2] > 0.8 * 2, err
    assert err[0] < 1.745e-6, err          # even 5 ms: 1e-3 of the IMU's 0.1 deg resolution
    # With the driver, the input itself is solved on its own 0.1 ms grid: every step gives
    # the same run to within 1e-3 of the 3DM-GX1's 0.1 deg resolution.
    ref = roll('driver', 3.125e-4)
    for dt in (5e-3, 1e-3):
        assert np.abs(roll('driver', dt) - ref).max() < 1.745e-6


def test_mirrored_slalom_gives_mirrored_roll(model):
    a = ipm_sim.simulate(model, ipm_sim.RunConfig(8.0, 'driver', duration_s=10.0))
    b = ipm_sim.simulate(model, ipm_sim.RunConfig(8.0, 'driver', duration_s=10.0, mirror=True))
    assert np.abs(a.body_roll).max() > 0.1
    assert np.allclose(b.body_roll, -a.body_roll, rtol=0, atol=1e-9)
    assert np.allclose(b.tire_normal_force[:, [0, 2, 1]], a.tire_normal_force,
                       rtol=0, atol=1e-9 * model.total_mass * model.gravity)


def test_gyro_integrates_to_the_true_roll(model):
    mo = ipm_sim.simulate(model, ipm_sim.RunConfig(8.0, 'driver', duration_s=10.0))
    s = sensors.measure(mo, noise=False)
    for k, imu in enumerate(s.imus):
        rate = imu.angular_velocity[:, 0]           # sensor x is the roll axis
        dt = mo.t[1] - mo.t[0]
        roll = np.concatenate([[0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)])
        roll += mo.body_roll[0, k]
        # trapezoid at 100 Hz on a signal with roll-rate bandwidth ~ 3 Hz
        assert np.abs(roll - mo.body_roll[:, k]).max() < 2e-3


def test_steady_turn_specific_force(model):
    # At rest in a steady turn the chassis IMU, rotated back to the world, reads the
    # centripetal v^2 kappa horizontally and g vertically.
    v, radius = 6.0, 25.0
    mo = ipm_sim.simulate(model, ipm_sim.RunConfig(v, 'driver', duration_s=12.0),
                          course=SteadyTurn(radius, 15.0))
    s = sensors.measure(mo, noise=False)
    late = mo.t > 10.0
    for imu in s.imus:
        rot = sensors.rotation_rpy(sensors.rpy_quaternion(imu.orientation[late]))
        f_world = np.einsum('nij,nj->ni', rot, imu.linear_acceleration[late])
        lateral = np.hypot(f_world[:, 0], f_world[:, 1])
        assert np.allclose(lateral, v * v / radius, rtol=2e-3)
        assert np.allclose(f_world[:, 2], model.gravity, rtol=1e-4)
        # the gyro's z sees the yaw rate v kappa, tilted with the body
        w = np.einsum('nij,nj->ni', rot, imu.angular_velocity[late])
        assert np.allclose(w[:, 2], v / radius, rtol=1e-3)


def test_noise_is_seeded(model):
    mo = ipm_sim.simulate(model, ipm_sim.RunConfig(5.5, 'none', duration_s=3.0))
    a = sensors.measure(mo, rng=np.random.default_rng(7))
    b = sensors.measure(mo, rng=np.random.default_rng(7))
    c = sensors.measure(mo, rng=np.random.default_rng(8))
    assert np.array_equal(a.imus[0].linear_acceleration, b.imus[0].linear_acceleration)
    assert not np.array_equal(a.imus[0].linear_acceleration, c.imus[0].linear_acceleration)


@pytest.mark.parametrize('key, value, word', [
    (('bodies', 0, 'mass_kg'), -73.7, 'mass_kg'),
    (('suspensions', 0, 'stiffness_npm'), 'abc', 'stiffness_npm'),
])
def test_bad_vehicle_data_names_the_key(model, key, value, word):
    import copy
    data = copy.deepcopy(model.data)
    node = data
    for k in key[:-1]:
        node = node[k]
    node[key[-1]] = value
    with pytest.raises(ipm.ModelDataError, match=word):
        ipm.build(data)


def test_missing_key_is_named(model):
    import copy
    data = copy.deepcopy(model.data)
    del data['tires'][1]['stiffness_npm']
    with pytest.raises(ipm.ModelDataError, match=r"tires\[1\]: missing key 'stiffness_npm'"):
        ipm.build(data)
