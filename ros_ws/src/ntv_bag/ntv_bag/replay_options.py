"""Options of the bag player: shared by ``ntv replay`` and the ``bag_player`` node.

Plain argparse, no ROS client library: the verb and the node both import this module and not
each other. The arguments are read once into :class:`ReplayOptions`, which checks them.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import math
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The player's options, shared by ``ntv replay`` and the ``bag_player`` node."""
    parser.add_argument('bag', type=Path, help='bag directory (or .mcap / .db3 file)')
    parser.add_argument('--rate', type=float, default=1.0, metavar='R',
                        help='playback speed factor (default 1.0)')
    parser.add_argument('--loop', action='store_true', help='play again and again until SIGINT')
    parser.add_argument('--clock', action='store_true',
                        help='publish rosgraph_msgs/Clock on /clock from the bag time')
    parser.add_argument('--clock-rate', type=float, default=100.0, metavar='HZ',
                        help='/clock ticks per second of bag time with --clock (default 100)')
    parser.add_argument('--topics', nargs='+', metavar='T', help='only these topics')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='skip the first S seconds of the bag')
    parser.add_argument('--wait-subscribers', type=int, default=0, metavar='N',
                        help='before playing, wait until every topic has N subscribers')
    parser.add_argument('--wait-for', nargs='+', metavar='T',
                        help='before playing, wait until each of these published topics '
                             '(or /clock) has a subscriber')
    parser.add_argument('--wait-timeout', type=float, default=10.0, metavar='S',
                        help='longest wait for --wait-subscribers/--wait-for, s (default 10)')
    parser.add_argument('--delay', type=float, default=0.0, metavar='S',
                        help='wait S seconds before playing (lets subscribers match)')
    parser.add_argument('--json', type=Path, metavar='PATH',
                        help='write counts and timing statistics here at the end')


@dataclass(frozen=True)
class ReplayOptions:
    """What to play and how (``--json`` is the caller's: the node returns its report).

    ``remap``: (bag topic, published topic) pairs, as ``ros2 bag play --remap``; a bag
    topic may be published under several names (``ntv replay --remap``; the node
    executable takes ROS's own ``--ros-args -r FROM:=TO``).
    """

    bag: Path
    rate: float = 1.0
    loop: bool = False
    clock: bool = False
    clock_rate_hz: float = 100.0
    topics: tuple[str, ...] | None = None  # None: every topic of the bag
    start_offset_s: float = 0.0
    wait_subscribers: int = 0
    wait_timeout_s: float = 10.0
    wait_for: tuple[str, ...] = ()           # published names (or /clock)
    delay_s: float = 0.0
    remap: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f'--rate must be > 0, got {self.rate}')
        for name, v in (('--start-offset', self.start_offset_s),
                        ('--wait-timeout', self.wait_timeout_s), ('--delay', self.delay_s)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be >= 0 s, got {v}')
        if self.clock and not (math.isfinite(self.clock_rate_hz) and self.clock_rate_hz > 0):
            raise ValueError(f'--clock-rate must be > 0 Hz, got {self.clock_rate_hz}')
        if self.wait_subscribers < 0:
            raise ValueError(f'--wait-subscribers must be >= 0, got {self.wait_subscribers}')
        for src, dst in self.remap:
            if not (src.startswith('/') and dst.startswith('/')):
                raise ValueError(f'remap {src}:={dst}: topic names must be absolute')

    def published(self, topic: str) -> list[str]:
        """The names a bag topic is published under."""
        return [dst for src, dst in self.remap if src == topic] or [topic]

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ReplayOptions:
        """The options parsed by :func:`add_arguments`."""
        return cls(args.bag, args.rate, args.loop, args.clock, args.clock_rate,
                   tuple(args.topics) if args.topics else None, args.start_offset,
                   args.wait_subscribers, args.wait_timeout, tuple(args.wait_for or ()),
                   args.delay)
