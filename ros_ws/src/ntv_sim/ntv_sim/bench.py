"""Benchmark of the IPM multibody kernel, measured side by side in one run.

Figures (keys carry their unit), all on the 20 s slalom at 8 m/s with the driver's tilt:

* ``sim_kernel_real_time_factor``: simulated seconds per wall second of the simulator's
  kernel (:func:`ntv_sim.model.schur_code.kernel`: ``multibody.integrate`` with the Schur
  factor unrolled) over the whole run in one call, at the step the simulator chooses for
  it (``sim_dt_s``: ``ipm_sim.DT_S``, by measured accuracy); ``sim_step_us`` is that per
  step; ``sim_kernel_fine_real_time_factor`` the same kernel at ``ipm_sim.FINE_DT_S``
  (1 ms, the step of every run before that choice, and MuJoCo's below);
* ``baseline_generic_real_time_factor``: the previous kernel,
  :func:`ntv_sim.model.multibody.integrate` (sparse loops over the pattern; the generated
  one's template, kept as this baseline), at the same step; ``sim_kernel_vs_generic``;
* ``mujoco_real_time_factor``: MuJoCo (from PyPI, when installed) on the same model as
  pure MJCF (:mod:`ntv_sim.mujoco_ipm`), the run's inputs as a control sequence to
  ``mujoco.rollout`` (one call into C), its default Euler integrator at 1 ms, and
  ``mujoco_2ms_real_time_factor`` at MuJoCo's default 2 ms; ``sim_kernel_vs_mujoco`` and
  ``sim_kernel_vs_mujoco_2ms`` the ratios of real-time factors; ``None`` with
  ``mujoco_reason`` when the package is missing;
* ``sim_run_wall_s`` and ``sim_run_real_time_factor``: what ``ntv sim`` reports as
  ``wall_s`` (``ntv_sim.run.simulate_run``: the scenario, the driver, the rest state, the
  kernel, the motion, the sensor models); ``sim_run_overhead_fraction`` the share of it
  spent outside the kernel;
* ``baseline_numpy_step_us``: one step written plainly: the dense (3n + nc) system (3)
  assembled with numpy and solved by ``numpy.linalg.solve`` at every stage, the
  projection likewise dense (same model functions, called from Python), at the default
  step; ``speedup_vs_numpy`` against ``sim_step_us``.

* ``batch_variants`` copies of that slalom in one call (``batch.integrate_many``: the
  batched kernel, SIMD across blocks of variants, the blocks in threads, one per core of
  ``batch_cores``), each with its own masses and spring and tire rates (+-20 %, one
  drive): ``batch_sim_s_per_wall_s_per_core`` simulated seconds per wall second per core,
  ``batch_vs_mujoco_per_core`` that against the single MuJoCo rollout at 1 ms,
  ``batch_vs_kernel_per_core`` against the single run of the kernel;
  ``batch_threads_sim_s_per_wall_s_per_core`` the same variants through the scalar
  kernel, one per thread (``multibody.integrate_many``, the batch before the batched
  kernel), and ``batch_vs_threads`` the ratio of the two.

Every figure is the median of ``repeats`` runs; the ratios are medians of the ratios of
runs taken back to back (interleaved), since these machines are noisy.
"""
from __future__ import annotations

from collections.abc import Callable
import time
from typing import Any

import numpy as np

from ntv_sim import fanout, ipm_sim, mujoco_ipm, vehicle
from ntv_sim.model import batch as batched
from ntv_sim.model import ipm, schur_code
from ntv_sim.model import multibody as mb
from ntv_sim.run import RunRequest, simulate_run

SLALOM_SPEED_MPS = 8.0
SLALOM_DURATION_S = 20.0
MUJOCO_DT_S = 1e-3
MUJOCO_DEFAULT_DT_S = 2e-3    # MuJoCo's own default timestep
MUJOCO_SETTLE_S = 2.0         # MuJoCo starts from Table III; it settles on its tires first


def _times(fn: Callable[[], object], repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _slalom_inputs(model: ipm.IpmModel, dt_s: float = 0.0
                   ) -> tuple[ipm_sim.IpmSimulator, tuple[Any, ...], int]:
    """The simulator of the benchmark's slalom, the arguments of its whole-run
    :func:`~ntv_sim.model.multibody.integrate` call and its number of steps."""
    cfg = ipm_sim.RunConfig(SLALOM_SPEED_MPS, 'driver', duration_s=SLALOM_DURATION_S,
                            dt_s=dt_s)
    sim = ipm_sim.make_simulator(model, cfg)
    n = cfg.steps_per_sample
    steps = cfg.n_samples * n
    args = (sim.q, sim.qd, cfg.dt_s, steps, n, sim.tables, sim.q_extra, sim.rows, sim.forces)
    return sim, args, steps


BATCH_VARIANTS = 256
BATCH_SPREAD = 0.2            # each varied parameter within +-20 % of the tables'


def _batch_calls(args: tuple[Any, ...], n: int) -> list[tuple[Any, ...]]:
    """The kernel's arguments for ``n`` variants of the slalom of ``args``: masses and
    inertias, spring and tire rates and dampings scaled by factors spread over
    +-BATCH_SPREAD (the geometry unchanged, so every variant starts from the nominal rest
    state), one drive."""
    q, qd, h, steps, every, tables, q_extra, rows, forces = args
    rng = np.random.default_rng(0)
    f = [rng.permutation(1.0 + BATCH_SPREAD * np.linspace(-1.0, 1.0, n)) for _ in range(3)]
    sp, tr = forces.springs, forces.tires
    return [(q, qd, h, steps, every, tables, q_extra, rows._replace(minv=rows.minv / f[0][v]),
             forces._replace(mass=forces.mass * f[0][v],
                             springs=sp._replace(stiffness=sp.stiffness * f[1][v],
                                                 damping=sp.damping * f[1][v]),
                             tires=tr._replace(stiffness=tr.stiffness * f[2][v],
                                               damping=tr.damping * f[2][v])))
            for v in range(n)]


def _numpy_step(model: ipm.IpmModel, sim: ipm_sim.IpmSimulator) -> Callable[[Any, Any, int],
                                                                           tuple[Any, Any]]:
    """One RK4 + projection step, dense numpy (the plain way to write eq. (3))."""
    rows, forces, tables = sim.rows, sim.forces, sim.tables
    minv = model.minv
    mass_matrix = np.diag(1.0 / minv)
    n3 = minv.size
    h = sim.config.dt_s

    def acc(g: int, q: Any, qd: Any) -> Any:
        qf, _, _ = mb.forces(q, qd, forces, mb.Inputs(
            tables.road_y[g], tables.road_yd[g], float(tables.lateral[g]),
            float(tables.torque[g]), sim.q_extra))
        _, _, gam, _ = mb.constraints(q, qd, tables.theta[g], rows, True)
        jac = ipm.jacobian(model, q)
        nr = jac.shape[0]
        big = np.block([[mass_matrix, jac.T], [jac, np.zeros((nr, nr))]])   # (3)
        return np.linalg.solve(big, np.concatenate([qf, gam]))[:n3]

    def step(q: Any, qd: Any, g: int) -> tuple[Any, Any]:
        q, qd = ipm_sim.rk4_step(acc, q, qd, g, h)
        # projection: one Newton step on Phi, then q' onto Phi_q q' + Phi_t = 0
        phi, _, _, _ = mb.constraints(q, qd, tables.theta[g + 2], rows, False)
        jac = ipm.jacobian(model, q)
        schur = jac @ (minv[:, None] * jac.T)
        q = q - minv * (jac.T @ np.linalg.solve(schur, phi))
        _, _, _, phit = mb.constraints(q, qd, tables.theta[g + 2], rows, False)
        jac = ipm.jacobian(model, q)
        schur = jac @ (minv[:, None] * jac.T)
        qd = qd - minv * (jac.T @ np.linalg.solve(schur, jac @ qd + phit))
        return q, qd

    return step


def _mujoco_runner(model: ipm.IpmModel, sim: ipm_sim.IpmSimulator, dt_s: float
                   ) -> tuple[Callable[[], None] | None, str]:
    """A closure rolling out the slalom in MuJoCo at step ``dt_s`` (module docstring), and
    the version (or why not)."""
    try:
        import mujoco
        from mujoco import rollout
    except ImportError as e:
        return None, f'mujoco not importable: {e}'
    mjm = mujoco.MjModel.from_xml_string(mujoco_ipm.ipm_mjcf(model, dt_s, 'Euler'))
    data = mujoco.MjData(mjm)
    for _ in range(int(round(MUJOCO_SETTLE_S / dt_s))):
        mujoco.mj_step(mjm, data)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(mjm, spec))
    mujoco.mj_getState(mjm, data, state, spec)
    steps = int(round(SLALOM_DURATION_S / dt_s))
    # the inputs at each step's start: theta_d (the tilt servo) and the lateral force
    t = np.arange(steps) * dt_s
    d = sim.setup.drive
    control = np.column_stack([np.interp(t, d.t, d.theta[:, 0]),
                               np.interp(t, d.t, d.lateral)])[None]

    def run() -> None:
        rollout.rollout(mjm, data, state[None], control)
    run()
    return run, str(mujoco.__version__)


def run_sim_bench(repeats: int = 5) -> dict[str, Any]:
    """All figures, measured back to back in this process (see the module docstring)."""
    model = vehicle.load().model
    sim, args, steps = _slalom_inputs(model)
    kernel = schur_code.kernel(sim.rows)
    _, fine_args, _ = _slalom_inputs(model, ipm_sim.FINE_DT_S)
    kernel.integrate(*args)                                # warm (and compile if cold)
    mb.integrate(*args)
    step = _numpy_step(model, sim)
    numpy_steps = 100
    q0, qd0 = sim.q.copy(), sim.qd.copy()

    def numpy_run() -> None:
        q, qd = q0, qd0
        for k in range(numpy_steps):
            q, qd = step(q, qd, 2 * k)
    numpy_run()
    request = RunRequest(model='ipm', scenario='slalom', speed_mps=SLALOM_SPEED_MPS,
                         tilt='driver', duration_s=SLALOM_DURATION_S)

    def whole() -> None:
        simulate_run(request)
    whole()
    batch = _batch_calls(args, BATCH_VARIANTS)
    batched.integrate_many(batch[:2])                      # warm (and compile if cold)
    cores = fanout.default_workers()          # integrate_many's threads
    mj_run, mj_info = _mujoco_runner(model, sim, MUJOCO_DT_S)
    mj2_run, _ = _mujoco_runner(model, sim, MUJOCO_DEFAULT_DT_S)
    ours, gen, walls, base, mj, mj2, bat, fine = [], [], [], [], [], [], [], []
    threads = []
    for _ in range(repeats):
        bat.append(_times(lambda: batched.integrate_many(batch), 1)[0])
        threads.append(_times(lambda: mb.integrate_many(kernel.integrate, batch), 1)[0])
        fine.append(_times(lambda: kernel.integrate(*fine_args), 1)[0])
        ours.append(_times(lambda: kernel.integrate(*args), 1)[0])
        gen.append(_times(lambda: mb.integrate(*args), 1)[0])
        if mj_run is not None and mj2_run is not None:
            mj.append(_times(mj_run, 1)[0])
            mj2.append(_times(mj2_run, 1)[0])
        walls.append(_times(whole, 1)[0])
        base.append(_times(numpy_run, 1)[0] / numpy_steps * 1e6)
    ours_a, gen_a = np.array(ours), np.array(gen)
    walls_a = np.array(walls)
    step_us = ours_a / steps * 1e6
    out: dict[str, Any] = {
        'sim_dt_s': float(sim.config.dt_s),
        'sim_kernel_real_time_factor': float(SLALOM_DURATION_S / np.median(ours_a)),
        'sim_step_us': float(np.median(step_us)),
        'sim_kernel_fine_real_time_factor': float(SLALOM_DURATION_S / np.median(fine)),
        'baseline_generic_real_time_factor': float(SLALOM_DURATION_S / np.median(gen_a)),
        'sim_kernel_vs_generic': float(np.median(gen_a / ours_a)),
        'sim_run_wall_s': float(np.median(walls_a)),
        'sim_run_real_time_factor': float(SLALOM_DURATION_S / np.median(walls_a)),
        'sim_run_overhead_fraction': float(np.median(1.0 - ours_a / walls_a)),
        'baseline_numpy_step_us': float(np.median(base)),
        'speedup_vs_numpy': float(np.median(np.array(base) / step_us)),
        'repeats': repeats,
    }
    bat_a = np.array(bat)
    per_core = BATCH_VARIANTS * SLALOM_DURATION_S / bat_a / cores
    out.update({'batch_variants': BATCH_VARIANTS, 'batch_cores': cores,
                'batch_wall_s': float(np.median(bat_a)),
                'batch_sim_s_per_wall_s_per_core': float(np.median(per_core)),
                'batch_vs_kernel_per_core': float(np.median(per_core * ours_a
                                                            / SLALOM_DURATION_S)),
                'batch_threads_sim_s_per_wall_s_per_core': float(np.median(
                    BATCH_VARIANTS * SLALOM_DURATION_S / np.array(threads) / cores)),
                'batch_vs_threads': float(np.median(np.array(threads) / bat_a))})
    if mj:
        mj_a, mj2_a = np.array(mj), np.array(mj2)
        out['mujoco_real_time_factor'] = float(SLALOM_DURATION_S / np.median(mj_a))
        out['sim_kernel_vs_mujoco'] = float(np.median(mj_a / ours_a))
        out['mujoco_2ms_real_time_factor'] = float(SLALOM_DURATION_S / np.median(mj2_a))
        out['sim_kernel_vs_mujoco_2ms'] = float(np.median(mj2_a / ours_a))
        out['sim_kernel_fine_vs_mujoco'] = float(np.median(mj_a / np.array(fine)))
        out['batch_vs_mujoco_per_core'] = float(np.median(per_core * mj_a
                                                          / SLALOM_DURATION_S))
        out['mujoco_version'] = mj_info
        out['mujoco_setup'] = 'pure MJCF (ntv_sim.mujoco_ipm), Euler, rollout'
    else:
        for key in ('mujoco_real_time_factor', 'sim_kernel_vs_mujoco',
                    'mujoco_2ms_real_time_factor', 'sim_kernel_vs_mujoco_2ms',
                    'batch_vs_mujoco_per_core', 'sim_kernel_fine_vs_mujoco'):
            out[key] = None
        out['mujoco_reason'] = mj_info
    return out


if __name__ == '__main__':  # pragma: no cover
    for key, value in run_sim_bench().items():
        print(f'{key}: {value}')
