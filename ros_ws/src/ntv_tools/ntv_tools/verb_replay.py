"""`ntv replay BAG [--rate R] [--loop] [--clock] [--topics T...] [--start-offset S]`.

The same code as the ``bag_player`` node executable: bag_player_node.replay returns the
report, printed here as the node's main prints it.
"""
import argparse

from ntv_bag import replay_options


def add_parser(subparsers) -> None:
    """Register the ``replay`` verb."""
    parser = subparsers.add_parser(
        'replay', help='publish a bag on the ROS graph with its original timing',
        description="Publish a rosbag2 bag on the ROS graph with its original timing "
                    "(or --rate), restoring each topic's QoS; --clock publishes /clock.")
    replay_options.add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Replay; returns the exit code (bad input raises ValueError: exit 2 in the CLI)."""
    from ntv_bag import bag_player_node, node_main
    report = bag_player_node.replay(replay_options.ReplayOptions.from_args(args))
    node_main.print_report('ntv replay', report, args.json)
    return 0
