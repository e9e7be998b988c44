"""``ntv bench``: performance figures, each beside a baseline measured in the same run.

These machines are noisy: compare the ratios (measured back to back), not the absolute
times across runs.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import platform
import time
from typing import Any


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'bench', help='performance figures with same-run baselines',
        description='Simulator kernel and run real-time factors (vs the previous kernel, '
                    'a plain numpy augmented-DAE step and, when installed, MuJoCo on the '
                    'same IPM model as pure MJCF), estimator per-sample cost and offline '
                    'throughput (vs baselines), and the time of one gap diagnosis.')
    p.add_argument('--repeats', type=int, default=5, help='repeats per figure (median)')
    p.add_argument('--skip-gap', action='store_true', help='leave the gap diagnosis out')
    p.add_argument('--json', default=None, help='write the figures JSON here')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.repeats < 1:
        raise ValueError(f'--repeats must be >= 1, got {args.repeats}')
    from ntv_estimation import pipeline
    from ntv_sim import bench as sim_bench
    t0 = time.perf_counter()
    out: dict[str, Any] = {'machine': platform.processor() or platform.machine()}
    out.update(sim_bench.run_sim_bench(repeats=args.repeats))
    for method in ('paper', 'kalman'):
        out.update(pipeline.bench_online(method=method))
        out.update(pipeline.bench_offline(method=method))
    if not args.skip_gap:
        try:
            from ntv_gap.diagnose import bench_diagnosis
        except ImportError:
            out['gap_diagnosis_reason'] = 'bench_diagnosis not available'
        else:
            out.update(bench_diagnosis())
    out['bench_wall_s'] = time.perf_counter() - t0
    text = json.dumps(out, indent=2, default=float)
    if args.json:
        Path(args.json).write_text(text + '\n')
    for k, v in out.items():
        print(f'{k:45s} {v:.4g}' if isinstance(v, float) else f'{k:45s} {v}')
    return 0
