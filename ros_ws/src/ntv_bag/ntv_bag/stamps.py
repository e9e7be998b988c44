"""Time of a message: one conversion between ROS stamps and integer nanoseconds.

Stamps stay integer nanoseconds (as rosbag2 and rcl hold them) until time becomes
relative to a run's start: float64 seconds since the epoch have a grain of 238 ns at
1.7e9 s, too coarse to tell a sensor's period from its jitter.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

NS_PER_S = 1_000_000_000


def stamp_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` (a message, or a mapping with ``sec``, ``nanosec``) -> ns."""
    if isinstance(stamp, Mapping):
        return int(stamp['sec']) * NS_PER_S + int(stamp['nanosec'])
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def header_ns(msg: Any) -> int:
    """The header stamp of a message, ns."""
    return stamp_ns(msg['header']['stamp'] if isinstance(msg, Mapping) else msg.header.stamp)


def ns_fields(ns: int) -> dict[str, int]:
    """ns -> ``{'sec', 'nanosec'}`` of a ``builtin_interfaces/Time`` (nanosec in [0, 1e9))."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return {'sec': sec, 'nanosec': nanosec}


def seconds_ns(t_s: float) -> int:
    """Seconds (a time relative to a run's start) -> ns, rounded to the nearest."""
    return int(round(t_s * NS_PER_S))
