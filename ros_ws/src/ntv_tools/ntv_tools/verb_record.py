"""`ntv record --out BAG [--topics T...] [--storage mcap|sqlite3]`: record from the graph.

The same code as the ``bag_recorder`` node executable (bag_recorder_node.record); rclpy
is imported only when the verb runs, so other verbs start without it.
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


def add_parser(subparsers) -> None:
    """Register the ``record`` verb."""
    parser = subparsers.add_parser(
        'record', help='record topics from the ROS graph into a bag',
        description='Record topics of the ROS graph into a rosbag2 bag (MCAP by default) '
                    'until SIGINT/SIGTERM; a SIGKILL leaves a readable bag.')
    add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Record; returns the exit code (bad input raises ValueError: exit 2 in the CLI)."""
    from ntv_tools import bag_recorder_node
    return bag_recorder_node.record(args)
