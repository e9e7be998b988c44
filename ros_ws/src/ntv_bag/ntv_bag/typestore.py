"""The project's message types: rosbags' ROS 2 Jazzy typestore plus the ``ntv_msgs`` types.

Plain Python (no ROS client library): the simulator builds messages with :func:`make` offline, the
writer serializes them and the reader decodes into the same classes.
"""
from __future__ import annotations

from dataclasses import fields, is_dataclass
import functools
import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import Nodetype
from rosbags.interfaces.typing import FieldDesc
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ntv_bag.errors import BagWriteError


def _ament_prefixes() -> list[Path]:
    return [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def _msg_dirs(package: str) -> list[Path]:
    """Directories that may hold ``<package>``'s .msg files, installed ones first.

    Why the source tree too: unit tests and the simulator may run from a checkout before
    (or without) ``colcon build``; the definitions are the same files.
    """
    dirs = [p / 'share' / package / 'msg' for p in _ament_prefixes()]
    dirs.append(Path(__file__).resolve().parents[2] / package / 'msg')
    return [d for d in dirs if d.is_dir()]


def _register_package_msgs(store: Typestore, package: str) -> None:
    for directory in _msg_dirs(package):
        types: dict[str, Any] = {}
        for msg_file in sorted(directory.glob('*.msg')):
            name = f'{package}/msg/{msg_file.stem}'
            types.update(get_types_from_msg(msg_file.read_text(encoding='utf-8'), name))
        if types:
            store.register(types)
            return
    raise BagWriteError(
        f'message definitions of {package} not found: expected share/{package}/msg/*.msg '
        f'under AMENT_PREFIX_PATH or the source tree, found none')


@functools.cache
def typestore() -> Typestore:
    """The project's rosbags Typestore: ROS 2 Jazzy types plus ``ntv_msgs``.

    Returns
    -------
    rosbags.typesys.store.Typestore
        Shared instance (built once); use ``typestore().types[msgtype]`` for a class.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    _register_package_msgs(store, 'ntv_msgs')
    return store


def ensure_type(msgtype: str) -> bool:
    """Make ``msgtype`` known to :func:`typestore`, loading its .msg from the ament index.

    Parameters
    ----------
    msgtype : str
        ``pkg/msg/Name``.

    Returns
    -------
    bool
        True when the type (and what it refers to) is now known.
    """
    store = typestore()
    pending = [msgtype]
    seen = set()
    while pending:
        name = pending.pop()
        if name in store.fielddefs or name in seen:
            continue
        seen.add(name)
        parts = name.split('/')
        if len(parts) != 3 or parts[1] != 'msg':
            return False
        for directory in _msg_dirs(parts[0]):
            msg_file = directory / f'{parts[2]}.msg'
            if msg_file.is_file():
                types = get_types_from_msg(msg_file.read_text(encoding='utf-8'), name)
                store.register(types)
                break
        else:
            return False
        _consts, flds = store.fielddefs[name]
        for _fname, desc in flds:
            ref = _referenced_name(desc)
            if ref:
                pending.append(ref)
    return msgtype in store.fielddefs


def _referenced_name(desc: FieldDesc) -> str | None:
    if desc[0] == Nodetype.NAME:
        return desc[1]
    if desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return _referenced_name(desc[1][0])
    return None


_DTYPES = {
    'bool': np.bool_, 'byte': np.uint8, 'octet': np.uint8, 'char': np.uint8,
    'int8': np.int8, 'uint8': np.uint8, 'int16': np.int16, 'uint16': np.uint16,
    'int32': np.int32, 'uint32': np.uint32, 'int64': np.int64, 'uint64': np.uint64,
    'float32': np.float32, 'float64': np.float64,
}


def _default_value(desc: FieldDesc, store: Typestore) -> Any:
    if desc[0] == Nodetype.BASE:
        base = desc[1][0]
        if base == 'string' or base == 'wstring':
            return ''
        if base == 'bool':
            return False
        return 0.0 if base.startswith('float') else 0
    if desc[0] == Nodetype.NAME:
        return make(desc[1], _store=store)
    elem, size = desc[1]
    length = size if desc[0] == Nodetype.ARRAY else 0
    if elem[0] == Nodetype.BASE and elem[1][0] in _DTYPES:
        return np.zeros(length, dtype=_DTYPES[elem[1][0]])
    return [_default_value(elem, store) for _ in range(length)]


def _coerce(value: Any, desc: FieldDesc, store: Typestore) -> Any:
    """Turn plain Python (dicts, lists) into what rosbags serializes (messages, arrays)."""
    if desc[0] == Nodetype.NAME and isinstance(value, dict):
        return make(desc[1], _store=store, **value)
    if desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        elem, size = desc[1]
        if elem[0] == Nodetype.BASE and elem[1][0] in _DTYPES:
            arr: npt.NDArray[Any] = np.asarray(value, dtype=_DTYPES[elem[1][0]])
            if desc[0] == Nodetype.ARRAY and arr.shape != (size,):
                raise ValueError(f'expected {size} elements, got shape {arr.shape}')
            return arr
        return [_coerce(v, elem, store) for v in value]
    return value


def make(msgtype: str, _store: Typestore | None = None, **fields_: Any) -> Any:
    """Build a rosbags message of ``msgtype``; missing fields get ROS defaults.

    Parameters
    ----------
    msgtype : str
        ``pkg/msg/Name``, e.g. ``'sensor_msgs/msg/Imu'``.
    **fields_
        Field values. Nested messages may be given as dicts, numeric arrays as lists.

    Returns
    -------
    object
        An instance of ``typestore().types[msgtype]``.

    Examples
    --------
    >>> make('sensor_msgs/msg/JointState', name=['tilt_joint'], position=[0.1])
    """
    store = _store or typestore()
    if msgtype not in store.fielddefs:
        raise ValueError(f'unknown message type {msgtype!r}: expected a ROS 2 Jazzy or '
                         f'ntv_msgs type')
    _consts, flds = store.fielddefs[msgtype]
    names = {name for name, _ in flds}
    unknown = set(fields_) - names
    if unknown:
        raise ValueError(f'{msgtype} has no field(s) {sorted(unknown)}; expected some of '
                         f'{[n for n, _ in flds]}')
    kwargs = {}
    for name, desc in flds:
        kwargs[name] = (_coerce(fields_[name], desc, store) if name in fields_
                        else _default_value(desc, store))
    return store.types[msgtype](**kwargs)


def msg_to_dict(msg: Any) -> Any:
    """A rosbags message as plain Python (dicts, lists, numbers, strings).

    Why: the dataclasses hold numpy arrays, whose ``==`` is elementwise, so messages
    compare (and dump to JSON) through this.
    """
    if is_dataclass(msg):
        return {f.name: msg_to_dict(getattr(msg, f.name)) for f in fields(msg)}
    if isinstance(msg, np.ndarray):
        return msg.tolist()
    if isinstance(msg, (list, tuple)):
        return [msg_to_dict(v) for v in msg]
    if isinstance(msg, np.generic):
        return msg.item()
    return msg
