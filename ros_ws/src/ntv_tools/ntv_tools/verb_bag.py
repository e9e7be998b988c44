"""``ntv bag repair BAG``: a damaged bag made complete for every reader, in place.

As ``ros2 bag reindex`` rebuilds ``metadata.yaml``, this also rebuilds the end of the
storage that a killed or disk-full recorder never wrote (summary and footer of an MCAP
file, the rollback of an sqlite3 journal): :mod:`ntv_bag.repair`. What follows the first
damage is cut off, as every reader stops there.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser('bag', help='bag maintenance (repair)',
                              description='Bag maintenance.')
    sub = p.add_subparsers(dest='bag_verb', required=True, parser_class=type(p))
    r = sub.add_parser('repair', help='make a damaged bag complete, in place',
                       description='Rewrite the end of a damaged bag (killed recorder, full '
                                   'disk, cut copy) in place so that any rosbag2 reader opens '
                                   'it: everything up to the first damage is kept.')
    r.add_argument('bag', help='bag directory')
    r.add_argument('--json', default=None, help='write the report JSON here')
    r.set_defaults(func=run_repair)


def run_repair(args: argparse.Namespace) -> int:
    from ntv_bag.repair import repair
    report = repair(args.bag)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + '\n')
    kept = sum(report['messages'].values())
    state = ('was already complete' if report['complete_before'] else
             'repaired: ' + '; '.join(
                 f'{f["file"]} cut {f["bytes_dropped"]} damaged bytes'
                 + (f' ({f["damage"]})' if f['damage'] else '') for f in report['files']))
    print(f'{args.bag}: {state}; {kept} messages on {len(report["messages"])} topics')
    return 0
