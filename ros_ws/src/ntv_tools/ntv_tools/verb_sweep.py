"""``ntv sweep``: many simulations over a grid of parameters, one metric each (CONTRACT.md).

Thin CLI over :mod:`ntv_control.sweep`; the tasks fan out through :mod:`ntv_sim.fanout`.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

from ntv_sim import fanout
from ntv_sim.run import MODELS


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'sweep', help='many simulations over a grid of parameters, one metric each',
        description='Simulate every point of a grid (or a Latin hypercube) over speed, tilt '
                    'mode, vehicle-file values, effect parameters and seeds; one metric per '
                    'run. Results stream to OUT/runs.jsonl: a sweep interrupted and started '
                    'again with the same --out runs only the points not done.')
    p.add_argument('--model', default='ipm', choices=sorted(MODELS))
    p.add_argument('--scenario', default=None, help="default: the model's first")
    p.add_argument('--grid', required=True, metavar='FILE', help='grid YAML (ntv_control.sweep)')
    p.add_argument('--metric', required=True,
                   help='max_roll_rad, lift_off_s, rollover_margin, force_rms_error_n, '
                        'tilt_tracking_rms_rad')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='runs.jsonl (streamed), sweep.json, sweep.csv, sweep.png '
                        '(default: results/sweep/<grid file name>, from here)')
    p.add_argument('--json', default=None, help='also write the contract JSON here')
    p.add_argument('--plot-axes', nargs='+', default=None, metavar='AXIS',
                   help='one or two axes to plot over (default: the first swept ones)')
    fanout.add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ntv_control import sweep
    scenario = args.scenario or MODELS[args.model][0]
    points = sweep.load_plan(args.grid)
    sweep.check(args.model, scenario, args.metric, points)
    axes = args.plot_axes or sweep.swept_axes(points)[:2]
    for a in axes:
        if a not in points[0]:
            raise ValueError(f'--plot-axes: {a} is not an axis of {args.grid}')
    out = Path(args.out) if args.out else Path('results', 'sweep', Path(args.grid).stem)
    t0 = time.perf_counter()
    with fanout.executor(args.workers, args.scheduler) as pool, \
            tqdm(total=len(points), desc='ntv sweep', unit='run', disable=None,
                 file=sys.stderr) as bar:
        workers = fanout.workers_of(pool)
        runs = sweep.run_sweep(args.model, scenario, args.metric, points, out, pool,
                               progress=bar.update)
    res = {'model': args.model, 'scenario': scenario, 'metric_name': args.metric,
           'runs': runs, 'wall_s': time.perf_counter() - t0, 'workers': workers}
    text = json.dumps(res, indent=2) + '\n'
    (out / 'sweep.json').write_text(text)
    if args.json:
        Path(args.json).write_text(text)
    sweep.write_csv(runs, out / 'sweep.csv')
    if axes:
        sweep.plot(runs, axes, args.metric, out / 'sweep.png')
    print(f'ntv sweep: {len(runs)} runs of {args.model} {scenario}, metric {args.metric}, '
          f'{res["wall_s"]:.1f} s on {workers} worker(s); {out}')
    return 0
