"""The options every verb that reads measured data takes (CONTRACT.md), parsed one way.

- ``--remap FROM:=TO`` (repeatable, as ``ros2 bag play --remap``): the bag's topic FROM
  is read as the contract topic TO. One bag topic may feed several contract topics (a
  single ``/joint_states`` holding the tilt and the steering joints).
- ``--map FILE``: YAML ``remap: {FROM: TO, ...}`` (TO may be a list), the same pairs;
  a ``--remap`` to the same contract topic takes precedence over the file.
- ``--tilt-joint NAME``: the JointState joint that is the tilt potentiometer. Default:
  ``tilt_joint`` when the messages hold it, else the only joint they hold.
  ``--steering-joint NAME`` likewise (default ``steering_joint``, else the only joint).
- ``--vehicle FILE``: the vehicle file; checked to exist and passed through.
"""
from __future__ import annotations

import argparse
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ntv_ingest import topics
from ntv_ingest.errors import OptionsError

STEP_NS = 1_000_000          # the model's integration step, 1 ms (ipm_sim.RunConfig.dt_s)


def topic_name(name: str) -> str:
    """A topic name as rosbag2 stores it: absolute."""
    name = name.strip()
    return name if name.startswith('/') else '/' + name


def parse_remap(text: str) -> tuple[str, str]:
    """``'FROM:=TO'`` -> ``(FROM, TO)``, TO a contract topic this layer reads."""
    src, sep, dst = text.partition(':=')
    if not sep or not src.strip() or not dst.strip():
        raise OptionsError(f'--remap {text!r}: expected FROM:=TO, e.g. '
                           f'/imu/front:={topics.CHASSIS}')
    return _pair(src, dst, f'--remap {text}')


def _pair(src: str, dst: str, where: str) -> tuple[str, str]:
    src, dst = topic_name(src), topic_name(dst)
    if dst not in topics.TYPES:
        raise OptionsError(f'{where}: {dst} is not a topic the verbs read (one of '
                           f'{", ".join(topics.TYPES)})')
    return src, dst


def load_map(path: str | Path) -> list[tuple[str, str]]:
    """The pairs of a ``--map`` YAML file: ``remap: {FROM: TO or [TO, ...], ...}``."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise OptionsError(f'--map {p}: {exc.strerror or exc}') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise OptionsError(f'--map {p}: not YAML ({str(exc).splitlines()[0]})') from None
    if not isinstance(doc, dict) or not isinstance(doc.get('remap'), dict):
        raise OptionsError(f'--map {p}: expected a mapping with key remap: {{FROM: TO, ...}}')
    extra = sorted(set(doc) - {'remap'})
    if extra:
        raise OptionsError(f'--map {p}: unknown key {extra[0]!r} (the file holds remap only)')
    pairs = []
    for src, dst in doc['remap'].items():
        for one in dst if isinstance(dst, list) else [dst]:
            if not isinstance(src, str) or not isinstance(one, str):
                raise OptionsError(f'--map {p}: remap key {src!r}: topic names must be strings')
            pairs.append(_pair(src, one, f'--map {p}: remap key {src}'))
    return pairs


@dataclass(frozen=True)
class IngestOptions:
    """How to read a recording; validated on construction.

    ``sources``: (contract topic, bag topic) pairs for the remapped topics (the others
    are read under their own names). ``grid_rate_hz``: the rate of the uniform grid the
    streams are resampled onto, a whole number of 1 ms model steps per sample.
    ``max_bridge_s``: the longest hole in a stream that is bridged; longer ones are a
    :class:`~ntv_ingest.errors.DropoutError`.
    """

    sources: tuple[tuple[str, str], ...] = ()
    tilt_joint: str | None = None
    steering_joint: str | None = None
    vehicle: Path | None = None
    grid_rate_hz: float = 100.0
    max_bridge_s: float = 0.1

    def __post_init__(self) -> None:
        seen: dict[str, str] = {}
        for dst, src in self.sources:
            if dst in seen and seen[dst] != src:
                raise OptionsError(f'two bag topics remapped to {dst}: {seen[dst]} and {src}')
            seen[dst] = src
        steps = 1e9 / (self.grid_rate_hz * STEP_NS) if self.grid_rate_hz > 0 else 0.0
        if not (steps >= 1 and abs(steps - round(steps)) < 1e-9):
            raise OptionsError(f'grid rate {self.grid_rate_hz} Hz: its period must be a whole '
                               f'number of 1 ms model steps (100 Hz, 50 Hz, ...)')
        if not 0 < self.max_bridge_s <= 1.0:
            raise OptionsError(f'max_bridge_s must be in (0, 1] s, got {self.max_bridge_s}')
        if self.vehicle is not None and not Path(self.vehicle).is_file():
            raise OptionsError(f'--vehicle {self.vehicle}: no such file')

    def source(self, topic: str) -> str:
        """The bag topic read as the contract topic ``topic``."""
        return dict(self.sources).get(topic, topic)

    def joint(self, topic: str) -> str | None:
        """The joint asked for on a JointState contract topic (None: the default rule)."""
        return {topics.POT: self.tilt_joint, topics.STEERING: self.steering_joint}.get(topic)

    @property
    def grid_period_ns(self) -> int:
        return int(round(1e9 / self.grid_rate_hz))


def make_options(remap: Iterable[str] = (), map_file: str | Path | None = None,
                 **kw: Any) -> IngestOptions:
    """Options from ``--remap`` texts and a ``--map`` file (the command line wins)."""
    pairs = load_map(map_file) if map_file else []
    cli = [parse_remap(r) for r in remap]
    cli_dst = {dst for _, dst in cli}
    by_dst = [(dst, src) for src, dst in pairs if dst not in cli_dst]
    by_dst += [(dst, src) for src, dst in cli]
    return IngestOptions(sources=tuple(by_dst), **kw)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--remap``, ``--map``, ``--tilt-joint``, ``--steering-joint``, ``--vehicle``."""
    g = parser.add_argument_group('reading the recording')
    g.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                   help='read the bag topic FROM as the contract topic TO (repeatable), '
                        f'e.g. /imu/front:={topics.CHASSIS}')
    g.add_argument('--map', default=None, metavar='FILE',
                   help='YAML file "remap: {FROM: TO, ...}" with the same pairs')
    g.add_argument('--tilt-joint', default=None, metavar='NAME',
                   help='the JointState joint that is the tilt potentiometer (default: '
                        'tilt_joint, else the only joint of the message)')
    g.add_argument('--steering-joint', default=None, metavar='NAME',
                   help='the JointState joint that is the steering angle (default: '
                        'steering_joint, else the only joint of the message)')
    g.add_argument('--vehicle', default=None, metavar='FILE',
                   help="vehicle file (default: the paper's IPM tables)")


def from_args(args: argparse.Namespace) -> IngestOptions:
    """The options :func:`add_arguments` parsed."""
    return make_options(args.remap, args.map, tilt_joint=args.tilt_joint,
                        steering_joint=args.steering_joint,
                        vehicle=Path(args.vehicle) if args.vehicle else None)
