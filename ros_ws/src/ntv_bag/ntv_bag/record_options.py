"""Options of the bag recorder: shared by ``ntv record`` and the ``bag_recorder`` node.

Plain argparse, no rclpy: the verb and the node both import this module and not
each other.
"""
import argparse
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
