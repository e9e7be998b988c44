"""Benchmark of the IPM multibody kernel, measured side by side in one run.

Figures (keys carry their unit):

* ``sim_step_us``: one 1 ms RK4 step of :func:`ntv_sim.model.multibody.integrate`
  (4 solves of (3) + projection), warm, from a 20 s slalom at 8 m/s;
* ``sim_slalom_20s_wall_s``: the whole run, ``ipm_sim.make_simulator`` + ``run()`` (which
  includes ``motion()``), and ``sim_real_time_factor`` = 20 s / that;
* ``baseline_numpy_step_us``: the same step written plainly: the dense (3n + nc) system
  (3) assembled with numpy and solved by ``numpy.linalg.solve`` at every stage, the
  projection likewise dense (same model functions, called from Python);
* ``mujoco_step_us``: ``mj_step`` of a comparable planar 8-body chain (the IPM masses and
  inertias, a floating base on two slides and a hinge, seven hinges, 1 ms, RK4), or
  ``None`` with ``mujoco_reason`` when the package is missing.

Every figure is the median of ``repeats`` runs; the ratios are medians of the ratios of
runs taken back to back, since these machines are noisy.
"""
from __future__ import annotations

from collections.abc import Callable
import time
from typing import Any

import numpy as np

from ntv_sim import ipm_sim, vehicle
from ntv_sim.model import ipm
from ntv_sim.model import multibody as mb

SLALOM_SPEED_MPS = 8.0
SLALOM_DURATION_S = 20.0


def _times(fn: Callable[[], object], repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _slalom_inputs(model: ipm.IpmModel) -> tuple[ipm_sim.IpmSimulator, tuple[Any, ...], int]:
    """The simulator of the benchmark's slalom, the arguments of its whole-run
    :func:`~ntv_sim.model.multibody.integrate` call and its number of steps."""
    cfg = ipm_sim.RunConfig(SLALOM_SPEED_MPS, 'driver', duration_s=SLALOM_DURATION_S)
    sim = ipm_sim.make_simulator(model, cfg)
    n = cfg.steps_per_sample
    steps = cfg.n_samples * n
    args = (sim.q, sim.qd, cfg.dt_s, steps, n, sim.tables, sim.q_extra, sim.rows, sim.forces)
    return sim, args, steps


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


def mujoco_chain_xml(model: ipm.IpmModel, dt_s: float = 1e-3) -> str:
    """MJCF of a planar chain of the IPM's bodies (x-z plane, hinges about y)."""
    inertia = np.asarray(model.inertia)
    mass = np.asarray(model.mass)
    link = 0.15
    bodies = ''
    close = ''
    for k in range(model.n_bodies):
        pos = '0 0 0.6' if k == 0 else f'{link} 0 0'
        joints = ('<joint name="x" type="slide" axis="1 0 0"/>'
                  '<joint name="z" type="slide" axis="0 0 1"/>'
                  '<joint name="r0" type="hinge" axis="0 1 0"/>') if k == 0 else \
            f'<joint name="r{k}" type="hinge" axis="0 1 0" damping="1"/>'
        i = inertia[k]
        bodies += (f'<body name="b{k}" pos="{pos}">{joints}'
                   f'<inertial pos="{link / 2} 0 0" mass="{mass[k]}" '
                   f'diaginertia="{i} {i} {i}"/>')
        close += '</body>'
    return (f'<mujoco model="ipm_chain"><option timestep="{dt_s}" integrator="RK4" '
            f'gravity="0 0 -{model.gravity}"><flag contact="disable"/></option>'
            f'<worldbody>{bodies}{close}</worldbody></mujoco>')


def _mujoco_runner(model: ipm.IpmModel, steps: int) -> tuple[Callable[[], None] | None, str]:
    """A closure running ``steps`` mj_step calls, and the version (or why not)."""
    try:
        import mujoco
    except ImportError as e:
        return None, f'mujoco not importable: {e}'
    mjm = mujoco.MjModel.from_xml_string(mujoco_chain_xml(model))
    data = mujoco.MjData(mjm)

    def run() -> None:
        mujoco.mj_resetData(mjm, data)
        data.qvel[2:] = 0.1
        for _ in range(steps):
            mujoco.mj_step(mjm, data)
    run()
    return run, str(mujoco.__version__)


def run_sim_bench(repeats: int = 5) -> dict[str, Any]:
    """All figures, measured back to back in this process (see the module docstring)."""
    model = vehicle.load().model
    sim, args, steps = _slalom_inputs(model)
    mb.integrate(*args)                                    # warm (and compile if cold)
    step = _numpy_step(model, sim)
    numpy_steps = 100
    q0, qd0 = sim.q.copy(), sim.qd.copy()

    def numpy_run() -> None:
        q, qd = q0, qd0
        for k in range(numpy_steps):
            q, qd = step(q, qd, 2 * k)
    numpy_run()
    cfg = ipm_sim.RunConfig(SLALOM_SPEED_MPS, 'driver', duration_s=SLALOM_DURATION_S)

    def whole() -> None:
        ipm_sim.make_simulator(model, cfg).run()
    whole()
    mj_steps = 20000
    mj_run, mj_info = _mujoco_runner(model, mj_steps)
    ours, base, walls, mj = [], [], [], []
    for _ in range(repeats):
        ours.append(_times(lambda: mb.integrate(*args), 1)[0] / steps * 1e6)
        base.append(_times(numpy_run, 1)[0] / numpy_steps * 1e6)
        walls.append(_times(whole, 1)[0])
        if mj_run is not None:
            mj.append(_times(mj_run, 1)[0] / mj_steps * 1e6)
    ours_a, base_a = np.array(ours), np.array(base)
    out: dict[str, Any] = {
        'sim_step_us': float(np.median(ours_a)),
        'sim_slalom_20s_wall_s': float(np.median(walls)),
        'sim_real_time_factor': float(SLALOM_DURATION_S / np.median(walls)),
        'baseline_numpy_step_us': float(np.median(base_a)),
        'speedup_vs_numpy': float(np.median(base_a / ours_a)),
        'repeats': repeats,
    }
    if mj:
        out['mujoco_step_us'] = float(np.median(mj))
        out['ratio_vs_mujoco'] = float(np.median(ours_a / np.array(mj)))
        out['mujoco_version'] = mj_info
    else:
        out['mujoco_step_us'] = None
        out['ratio_vs_mujoco'] = None
        out['mujoco_reason'] = mj_info
    return out


if __name__ == '__main__':  # pragma: no cover
    for key, value in run_sim_bench().items():
        print(f'{key}: {value}')
