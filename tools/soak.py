#!/usr/bin/env python3
"""Soak: the closed loop and the recorder in real time for a long run (not in make test).

    source ros_ws/install/setup.bash && .venv/bin/python tools/soak.py --minutes 10

Starts ``ntv record`` (the contract topics), estimator_node, tilt_controller_node and
sim_node (IPM slalom at 8 m/s, tilt by the controller, ``exit_at_end``) on a domain of
its own (loopback), and listens to /diagnostics. sim_node runs in ``lockstep`` as in
``make demo`` (the command of sample k before sample k+1, at most real time): free
running, the commands' DDS delay on a loaded 2-core machine rolls the IPM over within
about 1 s (measured; the offline loop with 10 samples of command delay rolls over at
2.2 s, ``ntv_control.offline.run_closed_loop(delay_samples=10)``). The run lasts
``--minutes`` of sim time (``sim_s_per_wall_s`` says how close to real time it ran);
then the estimator and the controller get 3 s to report their final counts, they and
the recorder are stopped with SIGINT, and the bag is read back.

Measured and judged (exit 0 when all hold, 1 otherwise, the numbers as JSON on stdout
and in ``--json``):

* messages: per topic, in the bag against what its publisher says it published (sim_node
  ``published_<topic>``, estimator_node ``published``, tilt_controller_node ``commands``,
  each from its last /diagnostics report): 0 lost;
* memory: each process's resident set (``/proc/PID/status`` VmRSS) every 5 s; growth =
  the mean of the last minute over the mean of the second minute (the first is start-up:
  imports, kernels, DDS discovery), under 5 %;
* health: every /diagnostics report from 5 s after the sim's first sample until its run
  ends (its 'run complete' report) is OK (before: the nodes start in sequence and each
  reports its inputs 'never received' until the sim runs; after: the sim stopped, the
  others say so). Every report is counted by node, phase and level.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]
INSTALL = REPO / 'ros_ws' / 'install'
NODES = {'sim_node': ('ntv_sim', 'sim_node'),
         'estimator_node': ('ntv_estimation', 'estimator_node'),
         'tilt_controller_node': ('ntv_control', 'tilt_controller_node')}
DIAG = {'ntv_sim: sim_node': 'sim_node', 'ntv_estimation: ground force estimator':
        'estimator_node', 'ntv_control: tilt_controller_node': 'tilt_controller_node'}
LEVELS = ('OK', 'WARN', 'ERROR', 'STALE')
SIM_TOPICS = ('/ntv/imu/chassis', '/ntv/imu/body', '/ntv/tilt/potentiometer',
              '/ntv/steering', '/ntv/odom', '/ntv/sim/truth')
SETTLE_S = 5.0
MAX_RSS_GROWTH = 0.05


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--json', type=Path, default=None)
    ap.add_argument('--keep', type=Path, default=None, metavar='DIR',
                    help='keep the bag and the logs here (default: a temp dir, removed)')
    args = ap.parse_args(argv)
    duration = 60.0 * args.minutes
    work = args.keep or Path(tempfile.mkdtemp(prefix='ntv-soak-'))
    work.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(120, 200)),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOG_DIR=str(work / 'ros_log'))
    env.pop('ROS_LOCALHOST_ONLY', None)
    os.environ.update(ROS_DOMAIN_ID=env['ROS_DOMAIN_ID'],
                      ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')

    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from ntv_bag.reader import bag_info

    rclpy.init()
    node = rclpy.create_node('ntv_soak')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    last: dict[str, tuple[int, str, dict[str, str]]] = {}
    reports: list[tuple[float, str, int, str]] = []        # (time, node, level, message)

    def on_diag(arr: DiagnosticArray) -> None:
        for st in arr.status:
            name = DIAG.get(st.name)
            if name is None:
                continue
            level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
            values = {kv.key: kv.value for kv in st.values}
            last[name] = (level, st.message, values)
            reports.append((time.monotonic(), name, level, st.message))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 1000)

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)

    logs = {}
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, cmd: list[str]) -> None:
        logs[name] = (work / f'{name}.log').open('w')
        procs[name] = subprocess.Popen(cmd, env=env, stdout=logs[name], stderr=subprocess.STDOUT)

    bag = work / 'bag'
    start('recorder', [sys.executable, '-m', 'ntv_tools.cli', 'record', '--out', str(bag),
                       '--json', str(work / 'record.json')])
    spin(3.0)
    start('estimator_node', [str(INSTALL / 'ntv_estimation/lib/ntv_estimation/estimator_node')])
    start('tilt_controller_node',
          [str(INSTALL / 'ntv_control/lib/ntv_control/tilt_controller_node')])
    spin(3.0)
    start('sim_node', [str(INSTALL / 'ntv_sim/lib/ntv_sim/sim_node'), '--ros-args',
                       '-p', 'tilt:=controller', '-p', f'duration_s:={duration}',
                       '-p', 'exit_at_end:=true', '-p', 'wait_for_subscribers:=2',
                       '-p', 'lockstep:=true'])
    rss: dict[str, list[tuple[float, int]]] = {n: [] for n in procs}
    t_first: float | None = None
    t_end: float | None = None
    next_rss = time.monotonic()
    deadline = time.monotonic() + 3.0 * duration + 120.0    # lockstep may run slower
    while time.monotonic() < deadline:
        spin(0.2)
        now = time.monotonic()
        if t_first is None and 'sim_node' in last and int(last['sim_node'][2].get('samples', 0)):
            t_first = now
        if t_end is None and 'sim_node' in last and (
                last['sim_node'][1] == 'run complete' or last['sim_node'][2].get('status', 'ok')
                != 'ok'):
            t_end = now                        # the run's final report
        if now >= next_rss:
            next_rss += 5.0
            for n, p in procs.items():
                kb = rss_kb(p.pid)
                if kb is not None:
                    rss[n].append((now, kb))
        if procs['sim_node'].poll() is not None:
            t_end = t_end or now
            break
        if any(p.poll() is not None for n, p in procs.items() if n != 'sim_node'):
            break
    spin(3.0)                                  # the final counts of estimator and controller
    finals = dict(last)
    crashed = {n: p.returncode for n, p in procs.items()
               if p.poll() is not None and n != 'sim_node'}
    for n in ('estimator_node', 'tilt_controller_node'):
        if procs[n].poll() is None:
            procs[n].send_signal(signal.SIGINT)
    spin(2.0)
    procs['recorder'].send_signal(signal.SIGINT)
    for p in procs.values():
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
    node.destroy_node()
    rclpy.shutdown()

    published: dict[str, int] = {}
    sim_values = finals.get('sim_node', (0, '', {}))[2]
    for t in SIM_TOPICS:
        if f'published_{t}' in sim_values:
            published[t] = int(sim_values[f'published_{t}'])
    published['/ntv/ground_forces'] = int(finals.get('estimator_node', (0, '', {}))[2]
                                          .get('published', -1))
    published['/ntv/tilt/command'] = int(finals.get('tilt_controller_node', (0, '', {}))[2]
                                         .get('commands', -1))
    info = bag_info(bag)
    in_bag = {t: int(d['count']) for t, d in info['topics'].items()} if 'topics' in info else {}
    lost = {t: n - in_bag.get(t, 0) for t, n in published.items()}

    growth = {}
    for n, samples in rss.items():
        if t_first is None or not samples:
            continue
        second = [kb for t, kb in samples if 60.0 <= t - t_first < 120.0]
        final = [kb for t, kb in samples if t >= samples[-1][0] - 60.0]
        if second and final:
            a, b = sum(second) / len(second), sum(final) / len(final)
            growth[n] = {'second_minute_kb': round(a), 'last_minute_kb': round(b),
                         'growth': round(b / a - 1.0, 4)}
    phases: dict[str, dict[str, dict[str, int]]] = {}
    not_ok = []
    for t, n, lv, msg in reports:
        if t_first is None or t < t_first + SETTLE_S:
            phase = 'start'
        elif t_end is None or t < t_end:
            phase = 'run'
        else:
            phase = 'end'
        c = phases.setdefault(phase, {}).setdefault(n, dict.fromkeys(LEVELS, 0))
        c[LEVELS[min(lv, 3)]] += 1
        if phase == 'run' and lv != 0:
            not_ok.append((round(t - t_first, 1), n, LEVELS[min(lv, 3)], msg))
    sim_status = sim_values.get('status', '?')
    result = {
        'minutes': args.minutes, 'sim_exit': procs['sim_node'].returncode,
        'sim_status': sim_status, 'sim_status_reason': sim_values.get('status_reason', ''),
        'sim_status_t_s': sim_values.get('status_t_s', ''),
        'sim_s_per_wall_s': (round(int(sim_values.get('samples', 0)) / 100.0
                                   / (t_end - t_first), 3) if t_first and t_end else None),
        'sim_samples': int(sim_values.get('samples', 0)),
        'crashed': crashed, 'published': published, 'in_bag': in_bag, 'lost': lost,
        'rss': growth, 'diagnostics': phases, 'not_ok_in_run': not_ok[:50],
        'n_not_ok_in_run': len(not_ok), 'work': str(work),
    }
    ok = (t_end is not None and not crashed and sim_status == 'ok'
          and all(v == 0 for v in lost.values()) and -1 not in published.values()
          and growth and all(g['growth'] < MAX_RSS_GROWTH for g in growth.values())
          and not not_ok and 'run' in phases)
    result['pass'] = bool(ok)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + '\n')
    for f in logs.values():
        f.close()
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
