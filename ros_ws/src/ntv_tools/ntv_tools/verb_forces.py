"""``ntv forces BAG``: the ground-force estimator offline over a whole bag (seed 000 IV)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from ntv_estimation import pipeline
from ntv_ingest import options
from ntv_ingest.recording import Recording
from ntv_sim import vehicle
from ntv_tools import reading


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'forces', help='estimate the ground forces on each tire over a bag',
        description='Two IMUs and the theta_d potentiometer -> low-pass -> (6)-(13) and '
                    '(F1)-(F19) -> forces from the ground on the front, rear, left and right '
                    'tires, every sample of the recording put on the 100 Hz grid; compared '
                    'with /ntv/sim/truth when the bag has it.')
    p.add_argument('bag')
    p.add_argument('--method', default='kalman', choices=pipeline.METHODS,
                   help="'paper': the 3 Hz low-pass as published; 'kalman' (default): the "
                        'Kalman estimator, less lag')
    p.add_argument('--zero-phase', action='store_true',
                   help='paper method: filter forward and backward (no lag, offline only)')
    options.add_arguments(p)
    p.add_argument('--json', default=None, help='write the result JSON here')
    p.set_defaults(func=run)


def estimate(rec: Recording, method: str, v: vehicle.Vehicle, zero_phase: bool = False
             ) -> pipeline.ForceEstimate:
    imus = {i.name: i for i in rec.streams.imus}
    return pipeline.estimate_bag_arrays(rec.streams.t, imus['chassis'], imus['body'],
                                        rec.streams.tilt, method=method, zero_phase=zero_phase,
                                        vehicle=v)


def run(args: argparse.Namespace) -> int:
    opts = options.from_args(args)
    v = vehicle.load(opts.vehicle)
    rec = reading.read(args.bag, opts, 'forces')
    est = estimate(rec, args.method, v, args.zero_phase)
    out = {'bag': str(args.bag), 'method': args.method, 'samples': int(est.t.size),
           'vehicle': v.source, 'conditioned': rec.report.lines()}
    if rec.truth is not None:
        tr = rec.truth
        cmp = pipeline.compare_truth(est, tr['t'], tr['tire_names'], tr['tire_normal_force'],
                                     tr['tire_lateral_force'])
        out['rms_error_N'] = cmp['rms_error_N']
        out['lag_s'] = cmp.get('lag_s')
        out['compared_samples'] = cmp['samples']
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + '\n')
    print(f'{out["samples"]} samples, method {args.method}')
    for tire, err in (out.get('rms_error_N') or {}).items():
        print(f'  {tire}: rms error normal {err["normal"]:.1f} N, lateral {err["lateral"]:.1f} N')
    return 0
