"""The one fan-out engine: a Dask distributed client behind a concurrent.futures Executor.

Every place that fans simulations out (the Monte Carlo floor and the candidates' fits of
a diagnosis, the blind suite's cases, ``ntv sweep``'s points) takes an ``Executor`` or
None (in process). :func:`executor` gives one: with ``scheduler`` (``tcp://host:8786``)
the tasks go to that running cluster; without it a local cluster of ``workers``
processes starts and stops with the command; ``workers <= 1`` runs in process, no Dask.

What makes results independent of the engine: every task carries its own inputs and its
own seed (never a worker's state), results are returned in submission order (``map``)
or keyed by the task, and the workers run one thread each (Dask's nanny sets
``OMP_NUM_THREADS=1``: no BLAS threading that could change the rounding). A worker lost
mid-run is survived: the scheduler runs its tasks again on another worker (up to
``distributed.scheduler.allowed-failures`` = 3 losses per task) and the task, being a
pure function of its inputs, returns the same result.

Workers need only the installed workspace (``source ros_ws/install/setup.bash`` before
``dask worker``); functions travel by reference (module and name), arguments by pickle.
"""
from __future__ import annotations

import argparse
from collections.abc import Iterator
from concurrent.futures import Executor
from contextlib import contextmanager
import os


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``--workers`` and ``--scheduler`` (CONTRACT.md, options for work that fans out)."""
    p.add_argument('--workers', type=int, default=None,
                   help='processes of the local cluster (default: the cores; 1: in process)')
    p.add_argument('--scheduler', default=None, metavar='ADDRESS',
                   help='run the tasks on this Dask cluster (tcp://host:8786) instead')


def default_workers() -> int:
    """The cores this process may use."""
    return len(os.sched_getaffinity(0))


@contextmanager
def executor(workers: int | None = None, scheduler: str | None = None
             ) -> Iterator[Executor | None]:
    """An Executor on the cluster at ``scheduler``, else on a local cluster of ``workers``
    single-threaded processes (default: the cores), else None for ``workers <= 1``."""
    workers = default_workers() if workers is None else workers
    if scheduler is None and workers <= 1:
        yield None
        return
    from distributed import Client, LocalCluster
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout='20s')
        except OSError as e:
            raise ValueError(f'no Dask scheduler at {scheduler}: {e}') from None
        cluster = None
    else:
        # no dashboard: a second command on the machine would fight for port 8787
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        # pure=False: keys are not hashed from the (large) arguments; each call is a task
        yield client.get_executor(pure=False)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def workers_of(pool: Executor | None) -> int:
    """How many worker threads run the tasks of ``pool`` (1 in process)."""
    client = getattr(pool, '_client', None)
    if client is None:
        return 1
    return int(sum(client.nthreads().values()))
