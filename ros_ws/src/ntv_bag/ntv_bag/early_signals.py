"""SIGINT and SIGTERM taken from a node executable's first line, before its imports.

A node's imports (rclpy, numpy, scipy, the models) take seconds on a loaded machine, and
a launch system stops a whole group at once, often while its nodes still start: with
Python's default handlers that was a KeyboardInterrupt traceback and exit -2. The entry
point of each node executable calls :func:`install` first; :func:`requested` tells
:func:`ntv_bag.node_main.spin_node` that a stop came before it took over. No rclpy here.
"""
from __future__ import annotations

import signal

_requested: list[bool] = []


def install() -> None:
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: _requested.append(True))


def requested() -> bool:
    return bool(_requested)
