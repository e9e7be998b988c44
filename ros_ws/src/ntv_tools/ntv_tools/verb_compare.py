"""``ntv compare BAG``: the paper's verification (seed 000 section VI) over a bag."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from ntv_gap import compare
from ntv_ingest import options
from ntv_sim import vehicle
from ntv_tools import reading


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'compare',
        help="the paper's verification: model roll from measured inputs vs measured roll",
        description='Measured accelerations and theta_d -> 3 Hz low-pass -> (6)-(13), '
                    '(F1)-(F19) ground forces -> roll-plane model -> roll of m_b1 and m_b2, '
                    'against the roll the IMUs measured (seed 000 Figs. 19-26).')
    p.add_argument('bag')
    p.add_argument('--zero-phase', action='store_true',
                   help='filter forward and backward instead of the causal 3 Hz filter')
    p.add_argument('--figures', default=None, help='directory for the PNG figures')
    options.add_arguments(p)
    p.add_argument('--json', default=None, help='write the result JSON here')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    opts = options.from_args(args)
    v = vehicle.load(opts.vehicle)
    rec = reading.read(args.bag, opts, 'compare')
    c = compare.compare(rec, v, zero_phase=args.zero_phase)
    out = {**c.summary(), 'vehicle': v.source, 'conditioned': rec.report.lines()}
    if args.figures:
        out['figures'] = [str(p) for p in compare.plot(c, args.figures)]
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + '\n')
    r, e = out['rms_roll_rad'], out['max_abs_roll_error_rad']
    print(f'{c.name}: {c.speed_mps:.1f} m/s, tilt {out["tilt"]}: roll error rms m_b1 '
          f'{r["m_b1"]:.4f} rad, m_b2 {r["m_b2"]:.4f} rad; max m_b1 {e["m_b1"]:.4f}, '
          f'm_b2 {e["m_b2"]:.4f} rad')
    for f in out.get('figures', []):
        print(f'  figure: {f}')
    return 0
