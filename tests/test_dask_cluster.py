"""The fan-out on a real Dask cluster (issue: scale out on Dask).

A `dask scheduler` and two `dask worker` processes on loopback, started from the venv in
the workspace environment as a user would (README, "Running on a Dask cluster"). The same
`ntv gap blind` and `ntv sweep` run on a local cluster and on this one give the same JSON;
during the blind suite on the cluster one worker is killed (SIGKILL, its whole process
group) while it runs a case (a fresh worker joins after it), and the result is still the
same. Only wall-clock times
(``wall_s``) may differ between runs: they are removed before comparing.
"""
import json
import os
from pathlib import Path
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

REPO = Path(__file__).resolve().parents[1]
DASK = REPO / '.venv' / 'bin' / 'dask'
NTV = REPO / 'ros_ws' / 'install' / 'ntv_tools' / 'bin' / 'ntv'
GRID = """grid:
  speed_mps: [5.0, 8.0]
  tilt: [driver, controller]
  seed: [0, 1]
fixed: {duration_s: 2.0}
"""


def _port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _start(args: list[str], env: dict, log: Path) -> subprocess.Popen:
    # own session: the worker's nanny and its worker process die together (killpg)
    return subprocess.Popen([str(DASK), *args], env=env, stdout=log.open('w'),
                            stderr=subprocess.STDOUT, start_new_session=True)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=30)


@pytest.fixture
def cluster(ws_env, tmp_path):
    from distributed import Client
    address = f'tcp://127.0.0.1:{_port()}'
    host, port = address[6:].split(':')
    procs = {'scheduler': _start(['scheduler', '--host', host, '--port', port,
                                  '--no-dashboard'], ws_env, tmp_path / 'scheduler.log')}
    try:
        def worker(name: str) -> subprocess.Popen:
            return _start(['worker', address, '--name', name, '--nthreads', '1',
                           '--no-dashboard', '--local-directory', str(tmp_path / name)],
                          ws_env, tmp_path / f'{name}.log')
        for name in ('w0', 'w1'):
            procs[name] = worker(name)
        with Client(address, timeout='60s') as client:
            client.wait_for_workers(2, timeout=120)
        yield address, procs, worker
    finally:
        for p in list(procs.values()):
            _stop(p)


def _ntv(ws_env, *args) -> None:
    out = subprocess.run([sys.executable, str(NTV), *map(str, args)], env=ws_env,
                         capture_output=True, text=True, timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]


def _without_wall(x):
    if isinstance(x, dict):
        return {k: _without_wall(v) for k, v in x.items() if k != 'wall_s'}
    if isinstance(x, list):
        return [_without_wall(v) for v in x]
    return x


def _kill_while_busy(address: str, procs: dict, name: str, record: dict, start) -> None:
    """SIGKILL the worker ``name`` two seconds into its first task, then start another
    (as a cluster gets its lost machine back; the run's length stays that of two workers)."""
    from distributed import Client
    with Client(address, timeout='60s') as client:
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:
            busy = {client.scheduler_info()['workers'][a]['name']: keys
                    for a, keys in client.processing().items() if keys}
            if name in busy:
                time.sleep(2.0)
                record['tasks_on_it'] = len(busy[name])
                os.killpg(procs[name].pid, signal.SIGKILL)
                procs['w2'] = start('w2')
                return
            time.sleep(0.2)


def test_blind_and_sweep_on_a_cluster_match_the_local_run(cluster, ws_env, tmp_path):
    address, procs, worker = cluster
    grid = tmp_path / 'grid.yaml'
    grid.write_text(GRID)
    sweep = ['sweep', '--grid', grid, '--metric', 'max_roll_rad']
    runs = {}
    for how, extra in (('in_process', ['--workers', '1']), ('local', ['--workers', '2']),
                       ('cluster', ['--scheduler', address])):
        _ntv(ws_env, *sweep, '--out', tmp_path / f'sweep_{how}', *extra)
        runs[how] = json.loads((tmp_path / f'sweep_{how}' / 'sweep.json').read_text())
    assert len(runs['local']['runs']) == 8
    assert [runs[h]['workers'] for h in runs] == [1, 2, 2]
    for how in ('local', 'cluster'):
        assert runs[how]['runs'] == runs['in_process']['runs'], how

    blind = ['gap', 'blind', '--cases', 4, '--seed', 5, '--duration', 4.2]
    _ntv(ws_env, *blind, '--workers', '2', '--json', tmp_path / 'local.json')
    record: dict = {}
    killer = threading.Thread(target=_kill_while_busy,
                              args=(address, procs, 'w0', record, worker))
    killer.start()
    _ntv(ws_env, *blind, '--scheduler', address, '--json', tmp_path / 'cluster.json')
    killer.join()
    assert record.get('tasks_on_it', 0) >= 1, 'the worker was not killed during a case'
    assert procs['w0'].poll() is not None
    local = json.loads((tmp_path / 'local.json').read_text())
    remote = json.loads((tmp_path / 'cluster.json').read_text())
    assert local['cases'] == 4
    assert _without_wall(remote) == _without_wall(local)
