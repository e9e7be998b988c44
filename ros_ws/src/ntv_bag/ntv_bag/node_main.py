"""The plumbing of every node: ``main``, parameters from a record, the health report.

Shutdown: create the node, spin until a signal sets a flag, destroy the node and shut
rclpy down (:func:`spin_node`; why not rclpy's own signal handlers: there). A bad
parameter -- a value its record refuses, one out of its declared range, one of the wrong
type -- is one line on stderr and exit 2 (:func:`spin_node`); at run time ``ros2 param
set`` gets the same one-line reason in ``SetParametersResult`` (:func:`declare_record`,
:func:`on_set_record`).

The bag recorder and player do not spin until shutdown: they run once, stop on a signal
after finishing their work, and return a report, which their ``main`` and their verb
print the same way (:func:`report_main`, :func:`print_report`).
"""
from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import fields, replace
import json
from pathlib import Path
import signal
import sys
from typing import Any, TypeVar

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from ntv_bag import early_signals

R = TypeVar('R')
SPIN_PERIOD_S = 0.1      # a signal stops spin_node's executor within this wall time


class NodeConfigError(ValueError):
    """A parameter that rclpy refused at declaration (out of its range, wrong type)."""


def spin_node(prog: str, make_node: Callable[[], Node], args: list[str] | None = None,
              exit_code: Callable[[Node], int] | None = None) -> int:
    """Run ``make_node()`` until a signal or the node's own end; returns the exit code.

    Bad configuration (a ValueError while the node is made: the records' checks,
    :class:`NodeConfigError`) becomes one line on stderr and exit status 2; else the
    code is 0, or what ``exit_code(node)`` says at the end. An exception while spinning
    is a bug and keeps its traceback.

    Why not ``rclpy.spin`` with rclpy's signal handlers: those shut the context down
    under a running wait or callback (RCLError "publisher's context is invalid", "failed
    to initialize wait set", exit 1), and a second SIGINT during the clean-up killed the
    process (exit -2). Here SIGINT and SIGTERM, once or many times, only set a flag
    (:func:`rclpy_until_signal`); the executor stops between callbacks (within
    ``SPIN_PERIOD_S``), then the node is destroyed and rclpy shut down, in that order.
    """
    code = 0
    with rclpy_until_signal(args, restore=False) as stop:
        if stop:                           # stopped while starting: no node to make
            return 0
        try:
            node = make_node()
        except ValueError as e:
            print(f'{prog}: error: {e}', file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            while not stop:
                executor.spin_once(timeout_sec=SPIN_PERIOD_S)
        except SystemExit:                 # the node's own end (sim_node: exit_at_end)
            pass
        finally:
            if exit_code is not None:
                code = exit_code(node)
            executor.shutdown()
            node.destroy_node()
    return code


def relative(topic: str) -> str:
    """A contract topic name (``/ntv/imu/chassis``) as the name a node uses
    (``ntv/imu/chassis``): resolved in the node's namespace, so ``__ns:=/car1`` or a launch
    file's ``PushROSNamespace`` moves a whole vehicle, and in the root namespace it is the
    contract's name. ``/diagnostics``, ``/clock`` and ``/tf`` stay absolute (one graph-wide
    topic each, as ROS tools expect)."""
    return topic.lstrip('/')


def declare_record(node: Node, cls: type[R]) -> R:
    """One ROS parameter per field of the frozen dataclass ``cls`` (fields made by
    :func:`ntv_bag.params.param`), declared with its descriptor; returns the record of
    the values given, which validates them.

    Raises
    ------
    ValueError
        The record refuses a value, or rclpy does (out of range, wrong type:
        :class:`NodeConfigError`), with the parameter's name.
    """
    values = {}
    for f in fields(cls):                                       # type: ignore[arg-type]
        d = ParameterDescriptor(description=f.metadata['description'],
                                read_only=not f.metadata.get('runtime', False))
        if 'range' in f.metadata:
            lo, hi = f.metadata['range']
            if isinstance(f.default, int):
                d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
            else:
                d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                             to_value=float(hi), step=0.0)]
        try:
            values[f.name] = node.declare_parameter(f.name, f.default, d).value
        except ParameterException as exc:
            raise NodeConfigError(f'parameter {f.name}: {exc}') from None
    return cls(**values)


def on_set_record(node: Node, current: Callable[[], R], apply: Callable[[R], None]) -> None:
    """``ros2 param set`` of a field of the record ``current()`` builds the new record
    (its checks) and hands it to ``apply`` (which may refuse too, with a ValueError);
    refused with the one-line reason otherwise. rclpy itself refuses read-only fields
    and values outside the declared range."""
    names = {f.name for f in fields(current())}                # type: ignore[arg-type]

    def callback(params: list) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in names}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            apply(replace(current(), **changes))                # type: ignore[type-var]
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(callback)


def diagnostics(node: Node, name: str, hardware_id: str, level: int, message: str,
                values: Mapping[str, Any]) -> DiagnosticArray:
    """One ``/diagnostics`` array of a node's status (levels: ntv_bag.input_guard).

    ``/diagnostics`` is one topic for the whole graph: a node in a namespace puts it in
    front of the name (``/car1 ntv_sim: sim_node``), so two vehicles' reports differ."""
    ns = node.get_namespace()
    st = DiagnosticStatus(name=name if ns == '/' else f'{ns} {name}',
                          hardware_id=hardware_id, level=bytes([level]), message=message)
    st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    arr = DiagnosticArray(status=[st])
    arr.header.stamp = node.get_clock().now().to_msg()
    return arr


@contextmanager
def rclpy_until_signal(ros_args: list[str] | None, restore: bool = True
                       ) -> Iterator[list[bool]]:
    """rclpy initialised with SIGINT and SIGTERM only setting a flag; shut down on exit.

    Why our own handlers, not rclpy's: a signal only sets the flag (the yielded list
    becomes non-empty), so the caller's loop can finish its work (take the messages still
    queued, close the bag) before rclpy shuts down. The previous handlers come back on
    exit, unless not ``restore``: then they are ignored (a node process that ends next; a
    late second signal would otherwise be a KeyboardInterrupt traceback or exit -2).
    """
    stop: list[bool] = [True] if early_signals.requested() else []
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda *_: stop.append(True))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        rclpy.try_shutdown()
        for s, handler in previous.items():
            # not restored: ignored from here (Python's finalization puts SIG_DFL back in
            # place of a Python handler, so a late signal would kill the ending process)
            signal.signal(s, handler if restore else signal.SIG_IGN)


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
    (:func:`print_report`, ``--json``); bad input is one line on stderr and exit 2; a
    report with an ``error`` (the work stopped short, e.g. the disk filled) is printed,
    the error repeated on stderr, and the exit status is 3 (:func:`report_code`).
    """
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_arguments(parser)
    args = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        report = run(args, argv)
        print_report(label, report, args.json)
    except (ValueError, OSError) as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        return 2
    return report_code(prog, report)


def report_code(prog: str, report: dict[str, Any]) -> int:
    """Exit status of a finished report: 3 (and the error on stderr) if it has one."""
    if 'error' not in report:
        return 0
    print(f'{prog}: {report["error"]}', file=sys.stderr)
    return 3
