"""Options of the bag recorder: shared by ``ntv record`` and the ``bag_recorder`` node.

Plain argparse, no ROS client library: the verb and the node both import this module and not
each other. The arguments are read once into :class:`RecordOptions`, which checks them.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import math
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The recorder's options, shared by ``ntv record`` and the ``bag_recorder`` node."""
    parser.add_argument('--out', required=True, type=Path,
                        help='bag directory to create (must not exist)')
    parser.add_argument('--topics', nargs='+', metavar='T',
                        help='topics to record (default: every contract topic)')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                        help='storage plugin (default: mcap)')
    parser.add_argument('--json', type=Path, metavar='PATH',
                        help='write {"messages": {topic: count}, ...} here at the end')
    parser.add_argument('--flush-period', type=float, default=0.5, metavar='S',
                        help='make the bag durable at least this often, s (default 0.5)')


@dataclass(frozen=True)
class RecordOptions:
    """What to record and how (``--json`` is the caller's: the node returns its report)."""

    out: Path
    topics: tuple[str, ...] | None = None  # None: every contract topic
    storage: str = 'mcap'
    flush_period_s: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.flush_period_s) and self.flush_period_s > 0):
            raise ValueError(f'--flush-period must be > 0 s, got {self.flush_period_s}')

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> RecordOptions:
        """The options parsed by :func:`add_arguments`."""
        return cls(args.out, tuple(args.topics) if args.topics else None, args.storage,
                   args.flush_period)
