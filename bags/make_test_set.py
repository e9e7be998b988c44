#!/usr/bin/env python3
"""Rebuild the slalom test set: 4 speeds x (no tilt, driver tilt), five measured topics.

Simulated stand-ins for the paper's recordings (none are public): the reference vehicle
of reference_vehicle.yaml through the course of seed 000 (14)-(16). Every bag has its own
fixed sensor seed, so the set is rebuilt byte for byte:

    source ros_ws/install/setup.bash && python3 bags/make_test_set.py [--out DIR]
"""
import argparse
from pathlib import Path
import shutil
import sys

from ntv_sim import sim_bag
from ntv_sim.run import RunRequest, simulate_run

HERE = Path(__file__).resolve().parent
SPEEDS = (4.7, 5.5, 6.9, 8.0)           # seed 000 section VI
TILTS = ('none', 'driver')
DURATION_S = 10.0                       # lead-in, both arcs (7.5 s at 4.7 m/s), settling


def bag_name(speed: float, tilt: str) -> str:
    return f'{speed:.1f}_{tilt}'


def build(out: Path, only: tuple[str, ...] = ()) -> list[Path]:
    made = []
    for i, speed in enumerate(SPEEDS):
        for j, tilt in enumerate(TILTS):
            if only and bag_name(speed, tilt) not in only:
                continue
            path = out / bag_name(speed, tilt)
            if path.exists():
                shutil.rmtree(path)
            req = RunRequest(model='ipm', scenario='slalom', speed_mps=speed, tilt=tilt,
                             duration_s=DURATION_S, seed=100 + 10 * i + j, noise=True,
                             effects_path=str(HERE / 'reference_vehicle.yaml'))
            sim_bag.write_run(path, simulate_run(req), truth=False)
            made.append(path)
            print(f'{path}', file=sys.stderr)
    return made


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--out', default=str(HERE / 'slalom'), help='output directory')
    p.add_argument('--only', nargs='*', default=(), help='bag names, e.g. 8.0_driver')
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    build(out, tuple(args.only))
    return 0


if __name__ == '__main__':
    sys.exit(main())
