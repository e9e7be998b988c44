"""The ``main`` of every node: spin, one line and exit 2 on bad configuration, clean stop.

The shutdown pattern of ``demo_nodes_py`` at Jazzy (STYLE.md): create the node, spin,
catch KeyboardInterrupt and ExternalShutdownException, destroy the node and
``try_shutdown`` in ``finally``.

The bag recorder and player do not spin until shutdown: they run once, stop on a signal
after finishing their work, and return a report, which their ``main`` and their verb
print the same way (:func:`report_main`, :func:`print_report`).
"""
from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator
from contextlib import contextmanager
import json
from pathlib import Path
import signal
import sys
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args


def spin_node(prog: str, make_node: Callable[[], Node], args: list[str] | None = None,
              config_errors: tuple[type[BaseException], ...] = (ValueError,)) -> int:
    """Run ``make_node()`` until shutdown; returns the process exit code.

    A ``config_errors`` exception (bad parameters, unstable gains) becomes one line on
    stderr and exit status 2.
    """
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        rclpy.spin(node)
    except config_errors as e:
        print(f'{prog}: error: {e}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException, SystemExit):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


@contextmanager
def rclpy_until_signal(ros_args: list[str] | None) -> Iterator[list[bool]]:
    """rclpy initialised with SIGINT and SIGTERM only setting a flag; shut down on exit.

    Why our own handlers, not rclpy's: a signal only sets the flag (the yielded list
    becomes non-empty), so the caller's loop can finish its work (take the messages still
    queued, close the bag) before rclpy shuts down. The previous handlers come back on
    exit.
    """
    stop: list[bool] = []
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda *_: stop.append(True))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)


def print_report(label: str, report: dict[str, Any], json_path: Path | None) -> None:
    """The report as one line ``<label>: <json>`` on stdout, and indented to ``json_path``."""
    print(f'{label}: ' + json.dumps(report), flush=True)
    if json_path:
        json_path.write_text(json.dumps(report, indent=2) + '\n', encoding='utf-8')


def report_main(prog: str, label: str, description: str,
                add_arguments: Callable[[argparse.ArgumentParser], None],
                run: Callable[[argparse.Namespace, list[str]], dict[str, Any]],
                argv: list[str] | None = None) -> int:
    """The ``main`` of a node that runs once and reports; returns the exit code.

    ROS arguments (``--ros-args ...``) pass to rclpy as ``run``'s second argument, the
    others are the node's options. The report is printed as the node's verb prints it
    (:func:`print_report`, ``--json``); bad input is one line on stderr and exit 2.
    """
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_arguments(parser)
    args = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        print_report(label, run(args, argv), args.json)
    except (ValueError, OSError) as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        return 2
    return 0
