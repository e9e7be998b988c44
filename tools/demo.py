#!/usr/bin/env python3
"""`make demo`: the main job on the default IPM vehicle, as a user would run it.

1. static equilibrium against the paper's Table II;
2. the 8.0 m/s slalom with driver tilt, offline, into a bag;
3. the closed tilt loop: sim_node, estimator_node and tilt_controller_node as three
   processes over DDS, recorded by `ntv record`;
4. the paper's verification (`ntv compare`) on the shipped slalom test set, a table of
   the roll errors per speed and tilt mode, and the figures;
5. the sim-to-real gap diagnosis on the test set.
Everything lands in results/demo/.
"""
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / 'results' / 'demo'
INSTALL = ROOT / 'ros_ws' / 'install'
SET = ROOT / 'bags' / 'slalom'


def ntv(*args: object, quiet: bool = False) -> subprocess.CompletedProcess:
    p = subprocess.run(['ntv', *map(str, args)], capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f'demo: ntv {" ".join(map(str, args))} failed: {p.stderr.strip()}')
    if not quiet and p.stdout.strip():
        print(p.stdout.rstrip())
    return p


def step(title: str) -> None:
    print(f'\n== {title}', flush=True)


def closed_loop(out: Path) -> None:
    """Three nodes over DDS through the 8.0 m/s slalom; ntv record writes the bag."""
    exe = {name: INSTALL / pkg / 'lib' / pkg / name for pkg, name in (
        ('ntv_sim', 'sim_node'), ('ntv_estimation', 'estimator_node'),
        ('ntv_control', 'tilt_controller_node'))}
    bag = out / 'closed_loop_8.0'
    if bag.exists():
        shutil.rmtree(bag)
    procs = []
    try:
        procs.append(subprocess.Popen(['ntv', 'record', '--out', str(bag)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        procs.append(subprocess.Popen([str(exe['estimator_node'])], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        procs.append(subprocess.Popen([str(exe['tilt_controller_node'])],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(3.0)                      # discovery before the run starts
        sim = subprocess.run([str(exe['sim_node']), '--ros-args', '-p', 'tilt:=controller',
                              '-p', 'speed_mps:=8.0', '-p', 'duration_s:=10.0',
                              '-p', 'lockstep:=true', '-p', 'exit_at_end:=true'],
                             capture_output=True, text=True, timeout=180)
        if sim.returncode != 0:
            print(f'demo: sim_node exited {sim.returncode}: {sim.stderr.strip()[-500:]}')
        time.sleep(1.0)
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
    from ntv_bag.reader import bag_info
    info = bag_info(bag)
    counts = {t: v['count'] for t, v in info['topics'].items()}
    print(f'recorded {sum(counts.values())} messages into {bag}:')
    for t, n in sorted(counts.items()):
        print(f'  {t:28s} {n}')
    from ntv_ingest.recording import read_recording
    run = read_recording(bag, require=())
    if run.truth is not None:
        import numpy as np
        roll = np.abs(run.truth['body_roll']).max(0)
        print(f'  max |roll| m_b1 {roll[0]:.3f} rad, m_b2 {roll[1]:.3f} rad, '
              f'max |theta_d| {np.abs(run.truth["theta_d"]).max():.3f} rad')


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault('ROS_LOG_DIR', str(OUT / 'ros_log'))

    step('1. static equilibrium (seed 000 Table II: model mass centre [0, 0.5488] m)')
    ntv('equilibrium', '--model', 'ipm', '--json', OUT / 'equilibrium.json')

    step('2. slalom at 8.0 m/s with driver tilt, offline')
    bag = OUT / 'slalom_8.0_driver'
    if bag.exists():
        shutil.rmtree(bag)
    ntv('sim', '--model', 'ipm', '--scenario', 'slalom', '--speed', 8.0, '--tilt', 'driver',
        '--out', bag, '--json', OUT / 'slalom_8.0_driver.json')
    ntv('forces', bag, '--json', OUT / 'forces_8.0_driver.json')

    step('3. closed tilt loop over DDS: sim_node + estimator_node + tilt_controller_node')
    closed_loop(OUT)

    step("4. the paper's verification (ntv compare) on the slalom test set "
         '(simulated stand-ins: bags/README.md)')
    rows = []
    for b in sorted(SET.iterdir()):
        j = OUT / 'compare' / f'{b.name}.json'
        j.parent.mkdir(parents=True, exist_ok=True)
        ntv('compare', b, '--figures', OUT / 'figures', '--json', j, quiet=True)
        rows.append(json.loads(j.read_text()))
    print(f'{"speed m/s":>9} {"tilt":>7} {"rms m_b1":>10} {"rms m_b2":>10} '
          f'{"max m_b1":>10} {"max m_b2":>10}   (roll error, rad)')
    for r in sorted(rows, key=lambda r: (r['tilt'], r['speed_mps'])):
        print(f'{r["speed_mps"]:9.1f} {r["tilt"]:>7} {r["rms_roll_rad"]["m_b1"]:10.4f} '
              f'{r["rms_roll_rad"]["m_b2"]:10.4f} {r["max_abs_roll_error_rad"]["m_b1"]:10.4f} '
              f'{r["max_abs_roll_error_rad"]["m_b2"]:10.4f}')
    print(f'figures: {OUT / "figures"}/<bag>_roll.png, <bag>_torque_j2.png')

    step('5. sim-to-real gap diagnosis on the test set (fit: 4.7-6.9 m/s, held out: 8.0 m/s)')
    fit = [SET / f'{v}_{t}' for v in ('4.7', '5.5', '6.9') for t in ('none', 'driver')]
    hold = [SET / f'8.0_{t}' for t in ('none', 'driver')]
    ntv('gap', 'diagnose', '--fit', *fit, '--holdout', *hold, '--json', OUT / 'gap.json',
        '--report', OUT / 'gap_report')
    print(f'\nresults: {OUT}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
