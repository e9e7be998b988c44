r"""The vehicle file: one YAML file with what every verb and node needs to know of a vehicle.

The default is ``data/ipm.yaml``: the paper's IPM tables (seed 000) and the sensors of its
section VI. A vehicle file holds

- the multibody data (``gravity_mps2``, ``bodies``, ``joints``, ``tilt_joint``,
  ``suspensions``, ``tires``) and the course, driver, tilt limit and plan-view layout, in
  the paper's roll-plane frame (x lateral-left, y up);
- ``imus``: each IMU's body, its mounting position ``position_m`` (REP 103 body frame, x
  forward, y left, z up, from the body's mass centre, m) and its orientation
  ``orientation_xyzw`` (the sensor frame relative to the body frame);
- ``sensors``: the rates (Hz) and error models of the IMUs, the potentiometer, the
  steering and the odometry, and the potentiometer's calibration
  (reading = ``offset_rad`` + ``gain`` theta_d).

Two forms, so that a user states only what differs from the paper, or everything:

- ``base: ipm`` and overrides: mappings are merged key by key, lists of named entries
  (bodies, joints, suspensions, tires, imus) entry by entry, matched by ``name``; any other
  value replaces the base's. A key or an entry name the base lacks is an error (a full
  file adds entries);
- a full file (no ``base``): every key of the default file and no other.

In both, a value of another kind than the default's (a number, a string, a list) is an
error; then the multibody data are built (:func:`ntv_sim.model.ipm.build`) and the
sensors checked. Every error is one line naming the file and the key. ``reading``,
``what``, ``source`` and ``note`` are comments, allowed anywhere.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from functools import cached_property, lru_cache
import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from ntv_sim.model import ipm

Array = npt.NDArray[np.float64]
DEFAULT_FILE = Path(__file__).resolve().parent / 'data' / 'ipm.yaml'
BASES = ('ipm',)                       # base: ipm, the default file
DOC_KEYS = frozenset({'reading', 'what', 'source', 'note'})
IMU_NAMES = ('chassis', 'body')        # the IPM's two IMUs (CONTRACT.md topics)
JOINT_SENSORS = ('potentiometer', 'steering')


class VehicleFileError(ipm.ModelDataError):
    """A vehicle file that cannot be read: a missing, unknown or ill-typed key."""


@dataclass(frozen=True)
class Potentiometer:
    """The tilt potentiometer's linear calibration: reading = offset + gain theta_d."""

    offset_rad: float
    gain: float

    def reading(self, theta_d: Array) -> Array:
        return self.offset_rad + self.gain * np.asarray(theta_d, float)

    def theta_d(self, reading: Array) -> Array:
        return (np.asarray(reading, float) - self.offset_rad) / self.gain


@dataclass(frozen=True)
class Vehicle:
    """A vehicle file, read and checked: the model (with the IMU mountings), the sensors."""

    source: str                   # the file read, for messages
    path: Path | None             # None: the default file
    model: ipm.IpmModel

    @property
    def data(self) -> dict[str, Any]:
        return self.model.data

    @property
    def sensors(self) -> dict[str, Any]:
        """The ``sensors`` section: ``imu``, ``potentiometer``, ``steering``, ``odom``."""
        return self.model.data['sensors']

    @property
    def rate_hz(self) -> float:
        """The IMUs' rate (the simulator's sample rate, the estimator's filter design)."""
        return float(self.sensors['imu']['rate_hz'])

    @property
    def potentiometer(self) -> Potentiometer:
        p = self.sensors['potentiometer']
        return Potentiometer(float(p['offset_rad']), float(p['gain']))

    @property
    def path_text(self) -> str | None:
        """The file as a string for requests and node parameters (None: the default)."""
        if self.path is None and self.key != _default().key:
            raise VehicleFileError(f'{self.source}: not read from a file; a simulation request '
                                   f'names its vehicle by file')
        return None if self.path is None else str(self.path)

    @cached_property
    def key(self) -> str:
        """A digest of the whole content (caches keyed by vehicle)."""
        text = yaml.safe_dump(self.data, sort_keys=True)
        return hashlib.blake2b(text.encode(), digest_size=16).hexdigest()


def _kind(v: Any) -> str:
    if isinstance(v, bool):
        return 'true or false'
    if isinstance(v, (int, float)):
        return 'a number'
    if isinstance(v, str):
        return 'a string'
    if isinstance(v, list):
        return 'a list'
    if isinstance(v, dict):
        return 'a mapping'
    return type(v).__name__


def _named(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(e, dict) and 'name' in e
                                                    for e in v)


def _entry_ref(ref: list[dict[str, Any]], name: Any) -> dict[str, Any]:
    """The reference of a named entry: the entry of that name, else every key any entry
    has (the first value seen)."""
    for e in ref:
        if e['name'] == name:
            return e
    union: dict[str, Any] = {}
    for e in ref:
        for k, v in e.items():
            union.setdefault(k, v)
    return union


def _conform(node: Any, ref: Any, where: str, full: bool) -> None:
    """``node`` has the shape of ``ref`` (the default file's value at ``where``); with
    ``full`` every key of a mapping is required."""
    if isinstance(ref, dict):
        if not isinstance(node, dict):
            raise VehicleFileError(f'{where}: expected a mapping, got {_kind(node)}')
        for k, v in node.items():
            if k in DOC_KEYS:
                continue
            if k not in ref:
                raise VehicleFileError(f'unknown key {where + "." if where else ""}{k}')
            _conform(v, ref[k], f'{where}.{k}' if where else str(k), full)
        if full:
            for k in ref:
                if k not in DOC_KEYS and k not in node:
                    raise VehicleFileError(f'missing key {where + "." if where else ""}{k}')
    elif _named(ref):
        if not isinstance(node, list) or not all(isinstance(e, dict) and 'name' in e
                                                 for e in node):
            raise VehicleFileError(f'{where}: expected a list of entries with a name')
        for e in node:
            _conform(e, _entry_ref(ref, e['name']), f'{where}[{e["name"]}]', False)
    elif isinstance(ref, list):
        if not isinstance(node, list):
            raise VehicleFileError(f'{where}: expected a list, got {_kind(node)}')
        if ref and all(_kind(x) == 'a number' for x in ref):
            for x in node:
                if _kind(x) != 'a number':
                    raise VehicleFileError(f'{where}: expected numbers, got {x!r}')
    elif _kind(node) != _kind(ref):
        raise VehicleFileError(f'{where}: expected {_kind(ref)}, got {node!r}')


def _merge(base: Any, over: Any, where: str) -> Any:
    """``over`` merged onto ``base`` (both conform to the default file)."""
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = _merge(base[k], v, f'{where}.{k}' if where else str(k)) if k in base else v
        return out
    if _named(base) and isinstance(over, list):
        out_list = list(base)
        names = [e['name'] for e in base]
        for e in over:
            if e['name'] not in names:
                raise VehicleFileError(f'{where}: no entry named {e["name"]!r} in the base '
                                       f'({", ".join(map(str, names))}); a full file adds '
                                       f'entries')
            k = names.index(e['name'])
            out_list[k] = _merge(base[k], e, f'{where}[{e["name"]}]')
        return out_list
    return copy.deepcopy(over)


def _number(d: dict[str, Any], key: str, where: str, low: float = 0.0,
            strict: bool = False) -> float:
    x = float(d[key])
    if not (np.isfinite(x) and (x > low if strict else x >= low)):
        raise VehicleFileError(f'{where}.{key}: must be {">" if strict else ">="} {low:g}, '
                               f'got {d[key]!r}')
    return x


def _check_sensors(s: dict[str, Any]) -> None:
    """The sensors section's values (their keys and kinds are checked already)."""
    for name in ('imu', *JOINT_SENSORS, 'odom'):
        _number(s[name], 'rate_hz', f'sensors.{name}', strict=True)
    imu = s['imu']
    for key, value in imu.items():
        if key in DOC_KEYS:
            continue
        if key.endswith('_bits'):
            if int(value) != value or not 1 <= value <= 32:
                raise VehicleFileError(f'sensors.imu.{key}: expected a whole number of '
                                       f'bits in [1, 32], got {value!r}')
        else:
            _number(imu, key, 'sensors.imu', strict=key.endswith(('_range_mps2',
                                                                   '_range_radps', '_tau_s')))
    for name in JOINT_SENSORS:
        _number(s[name], 'noise_rad', f'sensors.{name}')
        _number(s[name], 'resolution_rad', f'sensors.{name}')
    pot = s['potentiometer']
    if not np.isfinite(float(pot['offset_rad'])):
        raise VehicleFileError(f'sensors.potentiometer.offset_rad: must be finite, got '
                               f'{pot["offset_rad"]!r}')
    _number(pot, 'gain', 'sensors.potentiometer', strict=True)


def _read(path: Path) -> Any:
    try:
        text = path.read_text()
    except OSError as exc:
        raise VehicleFileError(f'cannot read {path}: {exc.strerror or exc}') from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise VehicleFileError(f'{path}: not YAML ({str(exc).splitlines()[0]})') from None


@lru_cache(maxsize=1)
def _default_data() -> dict[str, Any]:
    data = _read(DEFAULT_FILE)
    if not isinstance(data, dict):
        raise VehicleFileError(f'{DEFAULT_FILE}: expected a mapping')
    return data


def resolve(doc: Any) -> dict[str, Any]:
    """A vehicle file's content -> the full data (``base`` merged, every key checked)."""
    ref = _default_data()
    if not isinstance(doc, dict):
        raise VehicleFileError(f'expected a mapping at the top level, got {_kind(doc)}')
    doc = dict(doc)
    base = doc.pop('base', None)
    if base is None:
        _conform(doc, ref, '', full=True)
        return copy.deepcopy(doc)
    if base not in BASES:
        raise VehicleFileError(f'base: expected one of {", ".join(BASES)}, got {base!r}')
    _conform(doc, ref, '', full=False)
    merged = _merge(copy.deepcopy(ref), doc, '')
    _conform(merged, ref, '', full=True)
    return merged


def from_data(doc: Any, source: str = 'vehicle data', path: Path | None = None) -> Vehicle:
    """A vehicle from a vehicle file's content (see the module docstring)."""
    try:
        data = resolve(doc)
        model = ipm.build(data)
        names = sorted(m.name for m in model.imus)
        if names != sorted(IMU_NAMES):
            raise VehicleFileError(f'imus: the IPM has the IMUs {" and ".join(IMU_NAMES)} '
                                   f'(CONTRACT.md topics), got {", ".join(names) or "none"}')
        _check_sensors(data['sensors'])
    except ipm.ModelDataError as exc:
        raise VehicleFileError(f'{source}: {exc}') from None
    return Vehicle(source, path, model)


def load(path: str | Path | None = None) -> Vehicle:
    """Read and check a vehicle file (None: the paper's tables, ``data/ipm.yaml``)."""
    if path is None or str(path) == '':
        return _default()
    p = Path(path)
    return from_data(_read(p), str(p), p)


@lru_cache(maxsize=1)
def _default() -> Vehicle:
    return from_data(copy.deepcopy(_default_data()), f"the paper's tables ({DEFAULT_FILE.name})")
