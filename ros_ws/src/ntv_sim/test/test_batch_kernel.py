"""The batched kernel (model/batch.py) against the scalar one, variant by variant."""
import numpy as np
import pytest

from ntv_sim import bench, effects, ipm_sim, vehicle
from ntv_sim.model import batch, schur_code
from ntv_sim.model import multibody as mb


@pytest.fixture(scope='module')
def model():
    return vehicle.load().model


def _args(sim):
    cfg = sim.config
    n = cfg.steps_per_sample
    return (sim.q, sim.qd, cfg.dt_s, cfg.n_samples * n, n, sim.tables, sim.q_extra, sim.rows,
            sim.forces)


def test_sincos_within_an_ulp_of_libm():
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.uniform(-60.0, 60.0, 20000), rng.uniform(-1e-3, 1e-3, 2000),
                        np.arange(-40, 41) * (np.pi / 4), [0.0, -0.0, 5e-324, 1e5]])
    got = np.array([mb._sincos(v) for v in x])
    for k, ref in enumerate((np.sin(x), np.cos(x))):
        ulp = np.abs(got[:, k] - ref) / np.spacing(np.abs(ref))
        assert ulp.max() <= 1.0


def test_batch_kernel_equals_scalar_kernel(model):
    # One batch of variants that differ in masses and rates (the bench's), geometry and
    # masses (driver lean, mass error), drive (speed), extra forces (bank) and strut
    # friction (the tanh loop), at one step: each equals its own scalar kernel call to
    # the bit, in blocks of 3 over 2 threads; windows of WINDOW_STEPS cut the 1.5 s run.
    def sim(speed, dynamics=()):
        cfg = ipm_sim.RunConfig(speed, 'driver', duration_s=1.5, dt_s=1e-3)
        return ipm_sim.make_simulator(model, cfg, dynamics=[(effects.LIBRARY[n], p)
                                                            for n, p in dynamics])
    friction = [p.name for p in effects.LIBRARY['joint_friction'].params]
    sims = [sim(8.0), sim(6.5, [('driver_lean', {'offset_m': 0.05})]),
            sim(7.0, [('road_bank', {'bank_rad': 0.03}), ('mass_error', {'m_b2_relative': 0.2})]),
            sim(8.0, [('joint_friction', dict.fromkeys(friction, 40.0))]),
            sim(8.0, [('joint_friction', {friction[0]: 20.0})])]
    calls = [_args(s) for s in sims] + bench._batch_calls(_args(sims[0]), 3)
    assert calls[0][3] > batch.WINDOW_STEPS
    kernel = schur_code.kernel(sims[0].rows)
    got = batch.integrate_many(calls, threads=2, block=3)
    for args, run in zip(calls, got):
        want = kernel.integrate(*args)
        assert run is not None
        for name, a, b in zip(want._fields, want, run):
            assert np.array_equal(a, b), name


def test_batch_flags_a_failed_variant_and_runs_the_others(model):
    # an angle beyond _sincos's range: the scalar kernel raises, the batch returns None
    # for that variant alone
    cfg = ipm_sim.RunConfig(8.0, 'driver', duration_s=0.2)
    args = _args(ipm_sim.make_simulator(model, cfg))
    q = args[0].copy()
    q[2::3] += 2.0 * np.pi * 2.0 ** 19          # every body turned by 2^19 turns
    wild = (q,) + args[1:]
    with pytest.raises(ValueError, match='2\\^20'):
        mb.integrate(*wild)
    good, bad = batch.integrate_many([args, wild])
    assert bad is None
    assert np.array_equal(good.sample_q, mb.integrate(*args).sample_q)
    with pytest.raises(ValueError, match='one step'):
        batch.integrate_many([args, _args(ipm_sim.make_simulator(
            model, ipm_sim.RunConfig(8.0, 'driver', duration_s=0.3)))])
