"""Fan-out figures for notes/scale_out.md, measured in one run (JSON on stdout).

- per-task overhead: N trivial tasks (a 270 kB argument, the pickled size of a 12 s
  MeasuredRun, a float back) on the old process pool (fork, 2 processes) and on a Dask
  local cluster (2 single-threaded workers), after a warm-up; and each engine's start-up;
- the blind suite (``--cases``, ``--duration``) and a ``--points``-point sweep (speeds x
  seeds, 2 s runs, max roll) on Dask local clusters of 1 and 2 workers: wall time and
  speed-up.

Run from the repo root in the workspace environment (nice it on a shared machine):
    source ros_ws/install/setup.bash
    nice -n 10 .venv/bin/python tools/bench_fanout.py --cases 4 --duration 5 --points 200
"""
import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import multiprocessing as mp
import os
import tempfile
import time

import numpy as np


def _echo(x: np.ndarray) -> float:
    return float(x[0])


def _timed(ex, arg: np.ndarray, n: int, t0: float) -> tuple[float, float]:
    """Start-up (from ``t0`` through a warm-up of 10 tasks) and ms per task of ``n``."""
    list(ex.map(_echo, [arg] * 10))
    t1 = time.perf_counter()
    list(ex.map(_echo, [arg] * n))
    return t1 - t0, 1e3 * (time.perf_counter() - t1) / n


def overhead(n: int) -> dict:
    from distributed import Client
    arg = np.zeros(34000)                                  # 272 kB
    out: dict = {'overhead_tasks': n}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(2, mp_context=mp.get_context('fork')) as pool:
        out['pool_startup_s'], out['pool_per_task_ms'] = _timed(pool, arg, n, t0)
    t0 = time.perf_counter()
    with _cluster(2) as cluster, Client(cluster) as client:
        out['dask_startup_s'], out['dask_per_task_ms'] = _timed(
            client.get_executor(pure=False), arg, n, t0)
    return out


def _cluster(workers: int):
    from distributed import LocalCluster
    return LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None)


def blind(cases: int, duration: float) -> dict:
    from ntv_gap import blind as bl
    out = {'blind_cases': cases, 'blind_duration_s': duration}
    for w in (1, 2):
        with _cluster(w) as c:
            t0 = time.perf_counter()
            bl.run_suite(cases, 11, scheduler=c.scheduler_address, duration_s=duration)
            out[f'blind_{w}_workers_wall_s'] = time.perf_counter() - t0
    out['blind_speedup'] = out['blind_1_workers_wall_s'] / out['blind_2_workers_wall_s']
    return out


def sweep(points: int) -> dict:
    from distributed import Client

    from ntv_control import sweep as sw
    speeds = np.linspace(4.0, 9.0, points // 10)
    plan = [{'duration_s': 2.0, 'speed_mps': float(v), 'seed': s}
            for v in speeds for s in range(10)]
    out = {'sweep_points': len(plan)}
    for w in (1, 2):
        with _cluster(w) as c, Client(c) as client, tempfile.TemporaryDirectory() as tmp:
            ex = client.get_executor(pure=False)
            t0 = time.perf_counter()
            sw.run_sweep('ipm', 'slalom', 'max_roll_rad', plan, tmp, ex)
            out[f'sweep_{w}_workers_wall_s'] = time.perf_counter() - t0
    out['sweep_speedup'] = out['sweep_1_workers_wall_s'] / out['sweep_2_workers_wall_s']
    out['sweep_per_point_s_1_worker'] = out['sweep_1_workers_wall_s'] / len(plan)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--tasks', type=int, default=400)
    ap.add_argument('--cases', type=int, default=4)
    ap.add_argument('--duration', type=float, default=5.0)
    ap.add_argument('--points', type=int, default=200)
    a = ap.parse_args()
    res = {'cores': len(os.sched_getaffinity(0)), 'load_avg_start': os.getloadavg()[0]}
    res.update(overhead(a.tasks))
    res.update(sweep(a.points))
    res.update(blind(a.cases, a.duration))
    res['load_avg_end'] = os.getloadavg()[0]
    print(json.dumps(res, indent=2))


if __name__ == '__main__':
    main()
