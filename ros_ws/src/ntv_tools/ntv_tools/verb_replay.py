"""`ntv replay BAG [--rate R] [--loop] [--clock] [--topics T...] [--start-offset S]
[--remap FROM:=TO ...] [--map FILE] [--vehicle FILE]`.

The same code as the ``bag_player`` node executable: bag_player_node.replay returns the
report, printed here as the node's main prints it. The bag's messages are published as
recorded (bit for bit, with their timing); ``--remap``/``--map`` rename the topics they
are published on, as ``ros2 bag play --remap`` (a bag topic read as two contract topics
is published on both). Before playing, the recording is read through the ingestion
layer and what it would condition (rates, rejected samples, holes, clock offset) is said
on stderr: the estimator node on the other end rejects the same samples.
"""
import argparse
import sys

from ntv_bag import replay_options
from ntv_ingest import options
from ntv_ingest.errors import IngestError
from ntv_ingest.recording import read_recording
from ntv_sim import vehicle


def add_parser(subparsers) -> None:
    """Register the ``replay`` verb."""
    parser = subparsers.add_parser(
        'replay', help='publish a bag on the ROS graph with its original timing',
        description="Publish a rosbag2 bag on the ROS graph with its original timing "
                    "(or --rate), restoring each topic's QoS; --clock publishes /clock; "
                    '--remap FROM:=TO publishes a bag topic as a contract topic.')
    replay_options.add_arguments(parser)
    options.add_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Replay; returns the exit code (bad input raises ValueError: exit 2 in the CLI)."""
    from dataclasses import replace

    from ntv_bag import bag_player_node, node_main
    opts = options.from_args(args)
    play = replace(replay_options.ReplayOptions.from_args(args),
                   remap=tuple((src, dst) for dst, src in opts.sources))
    vehicle.load(opts.vehicle)                     # checked: the nodes that listen take it
    try:
        for line in read_recording(args.bag, opts, require=()).report.lines():
            print(f'ntv replay: {args.bag}: {line}', file=sys.stderr)
    except IngestError as exc:                     # played as it is all the same
        print(f'ntv replay: {args.bag}: measured topics not conditioned: {exc}',
              file=sys.stderr)
    report = bag_player_node.replay(play)
    node_main.print_report('ntv replay', report, args.json)
    return 0
