"""`ntv record --out BAG [--topics T...] [--storage mcap|sqlite3]`: record from the graph.

The same code as the ``bag_recorder`` node executable: bag_recorder_node.record returns
the report, printed here as the node's main prints it. rclpy is imported only when the
verb runs, so other verbs start without it.
"""
import argparse

from ntv_bag import record_options


def add_parser(subparsers) -> None:
    """Register the ``record`` verb."""
    parser = subparsers.add_parser(
        'record', help='record topics from the ROS graph into a bag',
        description='Record topics of the ROS graph into a rosbag2 bag (MCAP by default) '
                    'until SIGINT/SIGTERM; a SIGKILL leaves a readable bag.')
    record_options.add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Record; returns the exit code (bad input raises ValueError: exit 2 in the CLI)."""
    from ntv_bag import bag_recorder_node, node_main
    report = bag_recorder_node.record(record_options.RecordOptions.from_args(args))
    node_main.print_report('ntv record', report, args.json)
    return node_main.report_code('ntv record', report)
