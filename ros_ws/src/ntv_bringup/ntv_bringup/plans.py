"""What each launch file of ntv_bringup starts, as plain data (no launch, no rclpy).

A launch file (``launch/*.launch.py``) reads its arguments, asks a function here for the
:class:`Plan` and turns it into ``launch_ros`` actions: ``PushROSNamespace`` for the
namespace, ``SetParameter`` for the values every node of the plan shares (the ``/**`` of
a parameter file), one ``Node`` per process with its parameter files and its own
values. Where the ``launch`` package is missing (the PyPI wheels of these machines),
:func:`command` gives the same processes as command lines with the same parameters, so
tests and scripts start what ``ros2 launch`` starts.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Process:
    """One process: a node executable (``package``/``executable``) or, with
    ``package`` empty, a command (``ntv replay``)."""

    package: str
    executable: str
    parameters: dict[str, Any] = field(default_factory=dict)
    param_files: tuple[str, ...] = ()        # names in share/ntv_bringup/config
    arguments: tuple[str, ...] = ()          # the executable's own arguments
    remaps: tuple[tuple[str, str], ...] = ()  # (from, to) topic names, as ``-r from:=to``


@dataclass(frozen=True)
class Plan:
    namespace: str
    shared: dict[str, Any]                   # every node of the plan (``/**``)
    processes: tuple[Process, ...]


def _ns(namespace: str) -> str:
    ns = namespace.strip()
    if ns and not ns.startswith('/'):
        ns = '/' + ns
    return ns.rstrip('/') if ns != '/' else ''


def _shared(vehicle_file: str, use_sim_time: bool) -> dict[str, Any]:
    # A node that has no such parameter ignores it (rclpy: undeclared overrides).
    out: dict[str, Any] = {'use_sim_time': bool(use_sim_time)}
    if vehicle_file:
        out['vehicle_file'] = vehicle_file
    return out


def closed_loop(namespace: str = '', vehicle_file: str = '', speed_mps: float = -1.0,
                tilt: str = 'controller', law: str = 'steering',
                use_sim_time: bool = False) -> Plan:
    """sim_node + estimator_node + tilt_controller_node (the loop of ``make demo``)."""
    sim: dict[str, Any] = {'tilt': tilt, 'speed_mps': float(speed_mps)}
    return Plan(_ns(namespace), _shared(vehicle_file, use_sim_time), (
        Process('ntv_sim', 'sim_node', sim, ('closed_loop.yaml',)),
        Process('ntv_estimation', 'estimator_node', {}, ('closed_loop.yaml',)),
        Process('ntv_control', 'tilt_controller_node', {'law': law}, ('closed_loop.yaml',)),
    ))


# What estimator_node reads (CONTRACT.md, "Topics"); the bag publishes them under these names.
ESTIMATOR_INPUTS = ('/ntv/imu/chassis', '/ntv/imu/body', '/ntv/tilt/potentiometer')


def replay_estimation(bag: str, namespace: str = '', vehicle_file: str = '',
                      rate: float = 1.0, loop: bool = False) -> Plan:
    """``ntv replay --clock`` of a bag and the estimator on its time (``use_sim_time``,
    from ``replay_estimation.yaml``'s ``/**``).

    The replay waits until the estimator has matched its inputs and /clock (up to 30 s):
    started together, the estimator would miss the first seconds of the bag while DDS
    discovery runs. In a namespace the estimator reads the bag's topics, which keep
    their names, and publishes its own."""
    args = [bag, '--clock', '--rate', f'{rate:g}', '--wait-for', *ESTIMATOR_INPUTS,
            '/clock', '--wait-timeout', '30'] + (['--loop'] if loop else [])
    remaps = tuple((t.lstrip('/'), t) for t in ESTIMATOR_INPUTS) if _ns(namespace) else ()
    return Plan(_ns(namespace), _shared(vehicle_file, use_sim_time=True), (
        Process('', 'ntv', arguments=('replay', *args)),
        Process('ntv_estimation', 'estimator_node', {}, ('replay_estimation.yaml',),
                remaps=remaps),
    ))


def command(plan: Plan, process: Process, config_dir: Path, install: Path | None = None
            ) -> list[str]:
    """The command line that starts ``process`` as the launch file does: namespace,
    the shared values, the parameter files, then its own values (later wins, as in
    launch_ros)."""
    if not process.package:
        return [process.executable, *process.arguments]
    exe = (str(install / process.package / 'lib' / process.package / process.executable)
           if install else process.executable)
    out = [exe, *process.arguments, '--ros-args']
    if plan.namespace:
        out += ['-r', f'__ns:={plan.namespace}']
    for k, v in plan.shared.items():
        out += ['-p', f'{k}:={_value(v)}']
    for name in process.param_files:
        out += ['--params-file', str(config_dir / name)]
    for k, v in process.parameters.items():
        out += ['-p', f'{k}:={_value(v)}']
    for src, dst in process.remaps:
        out += ['-r', f'{src}:={dst}']
    return out


def _value(v: Any) -> str:
    return str(v).lower() if isinstance(v, bool) else str(v)
