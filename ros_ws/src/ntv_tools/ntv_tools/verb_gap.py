"""``ntv gap``: sim-to-real gap diagnosis (``diagnose``) and its blind validation (``blind``).

Thin CLI over :mod:`ntv_gap` (CONTRACT.md verbs and JSON keys).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from ntv_ingest import options
from ntv_sim import fanout


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser('gap', help='sim-to-real gap diagnosis',
                              description='Where the measurement departs from the nominal '
                                          'model, which unmodelled effect causes it, and how '
                                          'far it shrinks on held-out runs.')
    sub = p.add_subparsers(dest='gap_verb', required=True, parser_class=type(p))
    d = sub.add_parser('diagnose', help='diagnose recorded bags against the nominal model')
    d.add_argument('--fit', nargs='+', required=True, metavar='BAG',
                   help='runs to fit on (bags, or directories: every bag under them)')
    d.add_argument('--holdout', nargs='+', required=True, metavar='BAG',
                   help='runs to score on (never fitted; bags or directories)')
    d.add_argument('--json', default=None, help='write the contract JSON here')
    d.add_argument('--report', default=None, metavar='DIR', help='write an HTML report here')
    fanout.add_arguments(d)
    options.add_arguments(d)
    d.set_defaults(func=run_diagnose)
    b = sub.add_parser('blind', help='blind validation suite (hidden truths)')
    b.add_argument('--cases', type=int, default=60)
    b.add_argument('--seed', type=int, default=0)
    b.add_argument('--duration', type=float, default=None, metavar='S',
                   help='length of every run (default 12 s, the layout the detection '
                        'thresholds were measured on; shorter: a quick check)')
    b.add_argument('--compound', type=int, default=0, metavar='K',
                   help='add K cases of two and three library effects at once '
                        '(alternately), each at 2x or 5x its detection threshold')
    b.add_argument('--json', default=None)
    fanout.add_arguments(b)
    b.add_argument('--out', default=None, metavar='DIR',
                   help='keep the bags and per-case results here (default: a temp dir)')
    b.set_defaults(func=run_blind)


def _is_bag(p: Path) -> bool:
    return p.is_file() or (p / 'metadata.yaml').is_file() or any(
        q.suffix in ('.mcap', '.db3') for q in p.iterdir())


def _bags(paths: list[str]) -> list[str]:
    """The bags of ``paths``: a bag itself, or every bag under a directory (sorted)."""
    out = []
    for path in map(Path, paths):
        if not path.exists():
            raise ValueError(f'bag {path} does not exist')
        if _is_bag(path):
            out.append(str(path))
            continue
        found = sorted(str(d) for d in path.rglob('*') if d.is_dir() and _is_bag(d)
                       and not any(_is_bag(a) for a in d.parents if path in a.parents))
        if not found:
            raise ValueError(f'{path}: no bag under this directory')
        out += found
    return out


def run_diagnose(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ntv_bag.reader import bag_identity, same_recording
    from ntv_gap import diagnose as dg
    from ntv_gap import report
    from ntv_gap.runs import from_recording
    from ntv_sim import vehicle
    from ntv_tools import reading
    args.fit, args.holdout = _bags(args.fit), _bags(args.holdout)
    ids = {p: bag_identity(p) for p in list(args.fit) + list(args.holdout)}
    for f in args.fit:
        for h in args.holdout:
            why = same_recording(ids[f], ids[h])
            if why:
                raise ValueError(f'--fit {f} and --holdout {h} are the same recording ({why}): '
                                 f'a held-out run must never be fitted')
    opts = options.from_args(args)
    v = vehicle.load(opts.vehicle)
    fit = [from_recording(reading.read(p, opts, 'gap'), v) for p in args.fit]
    hold = [from_recording(reading.read(p, opts, 'gap'), v) for p in args.holdout]
    total = dg.expected_sims(len(fit) + len(hold))
    with fanout.executor(args.workers, args.scheduler) as pool, \
            tqdm(total=total, desc='ntv gap', unit='sim', disable=None, file=sys.stderr) as bar:
        d = dg.diagnose([r for r, _ in fit], [r for r, _ in hold], [i for _, i in fit],
                        [i for _, i in hold], pool=pool, progress=bar.update)
    out = {**report.to_json(d), 'vehicle': v.source}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + '\n')
    if args.report:
        page = report.write_html(d, args.report)
        print(f'report: {page}', file=sys.stderr)
    print(report.summary(d))
    return 0


def run_blind(args: argparse.Namespace) -> int:
    from ntv_gap import blind
    if args.cases < 1:
        raise ValueError(f'--cases must be >= 1, got {args.cases}')
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f'--duration must be > 0 s, got {args.duration}')
    if args.compound < 0:
        raise ValueError(f'--compound must be >= 0, got {args.compound}')
    res = blind.run_suite(args.cases, args.seed, workers=args.workers, out_dir=args.out,
                          scheduler=args.scheduler, duration_s=args.duration or blind.DURATION_S,
                          compound=args.compound)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + '\n')
    print(blind.summary(res))
    return 0
