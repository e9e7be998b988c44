"""``ntv check BAG``: what to run first on a new recording (CONTRACT.md, ``ntv check``)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from ntv_ingest import check, options
from ntv_sim import vehicle


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'check', help='can forces, compare and gap diagnose use this recording?',
        description='Per topic: count, rate, jitter, gaps, header stamp minus log time, '
                    'rejected samples; the clock offset between the two IMUs; then for '
                    'forces, compare and gap diagnose whether the recording can be used '
                    'and, if not, the one reason. Exit 0 when every verb can use it, 2 '
                    'otherwise.')
    p.add_argument('bag')
    options.add_arguments(p)
    p.add_argument('--json', default=None, help='write the result JSON here')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    opts = options.from_args(args)
    vehicle.load(opts.vehicle)            # a bad vehicle file: its one-line error, exit 2
    res = check.check(args.bag, opts)
    if args.json:
        Path(args.json).write_text(json.dumps(res.to_json(), indent=2) + '\n')
    print(check.format_text(res))
    return 0 if res.ok else 2
