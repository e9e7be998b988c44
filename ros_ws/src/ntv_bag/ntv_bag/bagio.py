"""Bag I/O of the project: rosbag2 bags (MCAP or sqlite3) written and read with rosbags.

Plain Python (no rclpy): the simulator writes bags with it offline, the recorder node
writes through it, the player and the offline tools read through it.

Layout (CONTRACT.md, "Bags"): a rosbag2 directory with ``metadata.yaml`` and one storage
file, ``<name>.mcap`` (default) or ``<name>.db3``. Every connection carries the full
message definition of its type (``ros2msg`` text with its dependencies), so any rosbag2
or MCAP reader decodes the custom ``ntv_msgs`` types without our workspace, and the
``offered_qos_profiles`` of the topic, as rosbag2 stores them, so a replay restores
each topic's QoS.

Crash safety: MCAP chunks carry a CRC and, when asked (the recorder does), are closed
and flushed every few hundred milliseconds, and ``metadata.yaml`` is refreshed with
them; a recorder killed with SIGKILL leaves a file that ends without its summary and
footer, and :func:`read_bag` recovers every complete chunk before the damage.

Reading never trusts the MCAP summary: it scans the data section record by record
(checking chunk CRCs), which is what lets it stop at the first damaged byte and keep
everything before it. Within a chunk messages come in log-time order; chunks come in
file order (time order for bags written by this module and by rosbag2).

Writing, the API the simulator uses::

    from ntv_bag import bagio
    with bagio.BagWriter('out_bag') as bag:            # storage='mcap' by default
        bag.add_topic('/ntv/imu/chassis', 'sensor_msgs/msg/Imu', qos='sensor')
        msg = bagio.make('sensor_msgs/msg/Imu', header={'stamp': {'sec': 1}})
        bag.write('/ntv/imu/chassis', t_ns, msg)
"""
from __future__ import annotations

from binascii import crc32
from collections import defaultdict
from dataclasses import dataclass, field, fields, is_dataclass
import functools
from io import BytesIO, StringIO
import os
from pathlib import Path
import shutil
import sqlite3
import struct
import tempfile
import time
from typing import Any, Iterator
import warnings

import numpy as np
from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.rosbag2 import storage_mcap as _smcap
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from ntv_bag.errors import BagReadError, BagRecoveredWarning, BagWriteError

# The contract's topics and their types (CONTRACT.md, "Topics").
CONTRACT_TOPICS: dict[str, str] = {
    '/ntv/imu/chassis': 'sensor_msgs/msg/Imu',
    '/ntv/imu/body': 'sensor_msgs/msg/Imu',
    '/ntv/tilt/potentiometer': 'sensor_msgs/msg/JointState',
    '/ntv/steering': 'sensor_msgs/msg/JointState',
    '/ntv/odom': 'nav_msgs/msg/Odometry',
    '/ntv/sim/truth': 'ntv_msgs/msg/VehicleTruth',
    '/ntv/ground_forces': 'ntv_msgs/msg/GroundForces',
    '/ntv/tilt/command': 'ntv_msgs/msg/TiltCommand',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
# Topics on the sensor-data QoS profile (CONTRACT.md: "IMU and potentiometer topics").
SENSOR_TOPICS: frozenset[str] = frozenset(
    {'/ntv/imu/chassis', '/ntv/imu/body', '/ntv/tilt/potentiometer'})

STORAGES = ('mcap', 'sqlite3')
MCAP_MAGIC = b'\x89MCAP0\r\n'
SQLITE_MAGIC = b'SQLite format 3\x00'
# rosbag2 writes an infinite duration as the largest rmw_time_t it can represent.
_INFINITE = QosTime(9223372036, 854775807)
_DEFAULT_CHUNK_BYTES = 1 << 20  # as rosbags: few chunks for offline (sim) bags


# ---------------------------------------------------------------------------------------
# Types
# ---------------------------------------------------------------------------------------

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
        types: dict = {}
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
        for _consts, flds in [store.fielddefs[name]]:
            for _fname, desc in flds:
                ref = _referenced_name(desc)
                if ref:
                    pending.append(ref)
    return msgtype in store.fielddefs


def _referenced_name(desc) -> str | None:
    kind, spec = desc
    if kind == 2:  # Nodetype.NAME
        return spec
    if kind in (3, 4):  # ARRAY, SEQUENCE
        return _referenced_name(spec[0])
    return None


_DTYPES = {
    'bool': np.bool_, 'byte': np.uint8, 'octet': np.uint8, 'char': np.uint8,
    'int8': np.int8, 'uint8': np.uint8, 'int16': np.int16, 'uint16': np.uint16,
    'int32': np.int32, 'uint32': np.uint32, 'int64': np.int64, 'uint64': np.uint64,
    'float32': np.float32, 'float64': np.float64,
}


def _default_value(desc, store: Typestore):
    kind, spec = desc
    if kind == 1:  # BASE
        base = spec[0]
        if base == 'string' or base == 'wstring':
            return ''
        if base == 'bool':
            return False
        return 0.0 if base.startswith('float') else 0
    if kind == 2:
        return make(spec, _store=store)
    elem, size = spec
    if elem[0] == 1 and elem[1][0] in _DTYPES:
        return np.zeros(size if kind == 3 else 0, dtype=_DTYPES[elem[1][0]])
    return [_default_value(elem, store) for _ in range(size if kind == 3 else 0)]


def _coerce(value, desc, store: Typestore):
    """Turn plain Python (dicts, lists) into what rosbags serializes (messages, arrays)."""
    kind, spec = desc
    if kind == 2 and isinstance(value, dict):
        return make(spec, _store=store, **value)
    if kind in (3, 4):
        elem = spec[0]
        if elem[0] == 1 and elem[1][0] in _DTYPES:
            arr = np.asarray(value, dtype=_DTYPES[elem[1][0]])
            if kind == 3 and arr.shape != (spec[1],):
                raise ValueError(f'expected {spec[1]} elements, got shape {arr.shape}')
            return arr
        return [_coerce(v, elem, store) for v in value]
    return value


def make(msgtype: str, _store: Typestore | None = None, **fields_) -> Any:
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


def msg_to_dict(msg) -> Any:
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


def stamp_ns(msg) -> int | None:
    """``header.stamp`` of a message in ns, or None when it has no header."""
    header = getattr(msg, 'header', None)
    if header is None:
        return None
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


# ---------------------------------------------------------------------------------------
# QoS
# ---------------------------------------------------------------------------------------

def qos_profile(kind: str, depth: int | None = None) -> Qos:
    """A named QoS profile as rosbag2 stores it in ``offered_qos_profiles``.

    Parameters
    ----------
    kind : {'sensor', 'default', 'latched'}
        ``sensor``: rmw_qos_profile_sensor_data (best effort, volatile, keep last 5);
        ``default``: reliable, volatile, keep last 10; ``latched``: reliable,
        transient local, keep last 1.
    depth : int, optional
        History depth instead of the profile's.
    """
    table = {
        'sensor': (QosReliability.BEST_EFFORT, QosDurability.VOLATILE, 5),
        'default': (QosReliability.RELIABLE, QosDurability.VOLATILE, 10),
        'latched': (QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1),
    }
    if kind not in table:
        raise ValueError(f'unknown QoS profile {kind!r}: expected one of {sorted(table)}')
    reliability, durability, default_depth = table[kind]
    return Qos(QosHistory.KEEP_LAST, default_depth if depth is None else depth,
               reliability, durability, _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC,
               _INFINITE, False)


def default_qos_kind(topic: str) -> str:
    """``'sensor'`` for the contract's sensor topics, ``'default'`` otherwise."""
    return 'sensor' if topic in SENSOR_TOPICS else 'default'


# ---------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------

class _CrcMcapWriter(_smcap.McapWriter):
    """rosbags' MCAP storage writer, with the chunk CRC filled in.

    Why: rosbags writes CRC 0 ("not computed"), so a flipped byte inside a chunk would
    decode as a wrong message; with the CRC every reader (rosbags, mcap, ours) rejects
    the damaged chunk instead.
    """

    def close_chunk(self) -> None:  # same as rosbags 0.11.9, plus the CRC
        w64, w32, w16, wstr, wrec = (_smcap.write_uint64, _smcap.write_uint32,
                                     _smcap.write_uint16, _smcap.write_string,
                                     _smcap.write_record)
        raw = self.chunk.bio.getvalue()
        rec = BytesIO()
        w64(rec, self.chunk.message_start_time)
        w64(rec, self.chunk.message_end_time)
        w64(rec, len(raw))
        w32(rec, crc32(raw))
        compressed = self.compressor(raw)
        wstr(rec, self.compression)
        w64(rec, len(compressed))
        rec.write(compressed)
        chunk_start = self.bio.tell()
        wrec(self.bio, 0x06, rec)
        chunk_end = self.bio.tell()
        offsets = []
        for cid, msgs in self.chunk.msgs.items():
            offsets.append((cid, self.bio.tell()))
            rec = BytesIO()
            w16(rec, cid)
            w32(rec, len(msgs) * 16)
            for ts, offset in msgs:
                w64(rec, ts)
                w64(rec, offset)
            wrec(self.bio, 0x07, rec)
        rec = BytesIO()
        w64(rec, self.chunk.message_start_time)
        w64(rec, self.chunk.message_end_time)
        w64(rec, chunk_start)
        w64(rec, chunk_end - chunk_start)
        w32(rec, len(offsets) * 10)
        for cid, offset in offsets:
            w16(rec, cid)
            w64(rec, offset)
        w64(rec, self.bio.tell() - chunk_end)
        wstr(rec, self.compression)
        w64(rec, len(compressed))
        w64(rec, len(raw))
        self.chunks.append(rec)
        self.chunk = _smcap.PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))


class _Writer(Writer):
    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _CrcMcapWriter}


class BagWriter:
    """Write a rosbag2 bag (MCAP or sqlite3) with rosbags; a context manager.

    Parameters
    ----------
    path : str or Path
        Bag directory to create (must not exist).
    storage : {'mcap', 'sqlite3'}
        Storage plugin; MCAP is the Jazzy default.
    chunk_bytes : int
        MCAP: close a chunk once it holds this many bytes.
    compress : bool
        MCAP: zstd-compress each chunk (readers decompress transparently).
    flush_every_s : float or None
        Close the pending chunk / commit, and refresh ``metadata.yaml``, at least this
        often (checked on each write). None (default) flushes only on close, which suits
        offline writers; the recorder uses 0.5 s so a SIGKILL loses at most that.

    Notes
    -----
    :meth:`close` checks that the storage holds, per topic, exactly the number of
    messages given to :meth:`write` (and ``expected`` counts, if passed), by reading the
    finished file back; it raises :class:`BagWriteError` otherwise.
    """

    def __init__(self, path, storage: str = 'mcap', *, chunk_bytes: int = _DEFAULT_CHUNK_BYTES,
                 flush_every_s: float | None = None, compress: bool = False):
        if storage not in STORAGES:
            raise BagWriteError(f'unknown storage {storage!r}: expected one of {STORAGES}')
        self.path = Path(path)
        self.storage = storage
        self.chunk_bytes = int(chunk_bytes)
        self.flush_every_s = flush_every_s
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        try:
            self._writer = _Writer(self.path, version=9, storage_plugin=plugin)
        except Exception as exc:  # rosbags' WriterError: the path exists
            raise BagWriteError(str(exc)) from None
        if compress and storage == 'mcap':
            # zstd chunk compression inside the MCAP file (rosbag2's "storage" mode): the
            # bag stays a plain rosbag2 directory that every MCAP reader opens.
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._conns: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self._last_flush = time.monotonic()
        self._open = False
        self._closed = False

    # -- lifecycle ---------------------------------------------------------------------
    def open(self) -> 'BagWriter':
        """Create the directory and storage file, and a first ``metadata.yaml``."""
        try:
            self._writer.open()
        except Exception as exc:
            raise BagWriteError(f'cannot create bag {self.path}: {exc}') from None
        self._open = True
        self._write_metadata()
        return self

    def __enter__(self) -> 'BagWriter':
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            # Keep what was written: a bag that ends early is worth more than none.
            try:
                self.close(check=False)
            except Exception:  # noqa: BLE001 - the original exception matters more
                pass
        return False

    # -- topics and messages -----------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, qos: str | Qos | list[Qos] = 'default'):
        """Register a topic (a rosbag2 connection) with its type and offered QoS.

        Parameters
        ----------
        topic : str
        msgtype : str
            ``pkg/msg/Name``; must be known to :func:`typestore` (see :func:`ensure_type`).
        qos : {'sensor', 'default', 'latched'} or Qos or list of Qos
            Stored as the connection's ``offered_qos_profiles``.
        """
        if not self._open:
            raise BagWriteError('add_topic before open: use BagWriter as a context manager')
        if topic in self._conns:
            if self._types[topic] != msgtype:
                raise BagWriteError(f'topic {topic} already added with type '
                                    f'{self._types[topic]}, got {msgtype}')
            return
        if not ensure_type(msgtype):
            raise BagWriteError(f'unknown message type {msgtype!r} for {topic}: no '
                                f'definition in the typestore or the ament index')
        if isinstance(qos, str):
            profiles = [qos_profile(qos)]
        elif isinstance(qos, Qos):
            profiles = [qos]
        else:
            profiles = list(qos)
        self._conns[topic] = self._writer.add_connection(
            topic, msgtype, typestore=typestore(), offered_qos_profiles=profiles)
        self._types[topic] = msgtype
        self.counts[topic] = 0
        self._write_metadata()

    def write(self, topic: str, t_ns: int, msg) -> None:
        """Serialize ``msg`` (a rosbags message) to CDR and write it at ``t_ns``."""
        if topic not in self._types:
            raise BagWriteError(f'write to {topic} before add_topic')
        data = typestore().serialize_cdr(msg, self._types[topic])
        self.write_raw(topic, t_ns, data)

    def write_raw(self, topic: str, t_ns: int, data: bytes | memoryview) -> None:
        """Write an already serialized (CDR, with encapsulation header) message."""
        conn = self._conns.get(topic)
        if conn is None:
            raise BagWriteError(f'write to {topic} before add_topic')
        self._writer.write(conn, int(t_ns), data)
        self.counts[topic] += 1
        storage = self._writer.storage
        if self.storage == 'mcap' and storage.chunk.bio.tell() >= self.chunk_bytes:
            storage.close_chunk()
        if (self.flush_every_s is not None
                and time.monotonic() - self._last_flush >= self.flush_every_s):
            self.flush()

    def flush(self) -> None:
        """Make everything written so far durable against a kill of this process.

        MCAP: close the pending chunk and flush the file; sqlite3: commit. Then refresh
        ``metadata.yaml``.
        """
        storage = self._writer.storage
        if storage is None:
            return
        if self.storage == 'mcap':
            if storage.chunk.msgs:
                storage.close_chunk()
            storage.bio.flush()
        else:
            storage.conn.commit()
        self._write_metadata()
        self._last_flush = time.monotonic()

    def close(self, expected: dict[str, int] | None = None, check: bool = True) -> dict[str, int]:
        """Finish the bag (summary, footer, final metadata) and check its counts.

        Parameters
        ----------
        expected : dict, optional
            Per-topic counts the caller meant to write (e.g. the recorder's callback
            counts); compared too.
        check : bool
            Read the file back and compare counts (default True).

        Returns
        -------
        dict
            Messages written per topic.
        """
        if self._closed:
            return dict(self.counts)
        self._closed = True
        if self._open:
            self._writer.close()
        if not check:
            return dict(self.counts)
        if expected is not None:
            diff = {t: (n, self.counts.get(t, 0)) for t, n in expected.items()
                    if self.counts.get(t, 0) != n}
            if diff:
                raise BagWriteError(f'{self.path}: expected counts differ from written '
                                    f'(topic: (expected, written)): {diff}')
        stored = {t: v['count'] for t, v in bag_info(self.path)['topics'].items()}
        if stored != self.counts:
            raise BagWriteError(f'{self.path}: the bag holds {stored}, but {self.counts} '
                                f'were written')
        return dict(self.counts)

    def _write_metadata(self) -> None:
        """Write ``metadata.yaml`` as rosbags' Writer.close() would, with current counts.

        Why before the end: a reader can then tell the storage plugin and file name of a
        bag whose recorder was killed (the data themselves are recovered from the file).
        """
        w = self._writer
        name = w.storage.path.name if w.storage else f'{self.path.name}.mcap'
        total = sum(self.counts.values())
        start = w.min_timestamp if total else 0
        duration = max(0, w.max_timestamp - w.min_timestamp) if total else 0
        info = {
            'version': 9,
            'storage_identifier': self.storage,
            'relative_file_paths': [name],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': total,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': c.topic, 'type': c.msgtype,
                    'serialization_format': c.ext.serialization_format,
                    'offered_qos_profiles': dump_qos_v9(c.ext.offered_qos_profiles),
                    'type_description_hash': c.digest},
                 'message_count': self.counts[t]}
                for t, c in self._conns.items()],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': total}],
            'custom_data': None,
            'ros_distro': 'rosbags',
        }
        yaml = YAML(typ='safe')
        yaml.default_flow_style = False
        out = StringIO()
        yaml.dump({'rosbag2_bagfile_information': info}, out)
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(out.getvalue(), encoding='utf-8')
        tmp.replace(self.path / 'metadata.yaml')


# ---------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------

@dataclass
class Connection:
    """One topic of a bag as read from its storage file."""

    topic: str
    msgtype: str
    msgdef: str = ''
    msgdef_encoding: str = ''
    digest: str = ''
    qos: list[Qos] = field(default_factory=list)


@dataclass
class _Storage:
    """Everything read from a bag's storage files (raw messages, in time order)."""

    path: Path
    storage: str
    files: list[Path]
    connections: dict[int, Connection]
    messages: list[tuple[int, int, bytes]]  # (connection id, t_ns, CDR bytes)
    damage: str | None = None
    reindexed: bool = False


class _Damage(Exception):
    """Internal: the storage file is damaged at this point (message says how)."""


_U16 = struct.Struct('<H').unpack_from
_U32 = struct.Struct('<I').unpack_from
_U64 = struct.Struct('<Q').unpack_from


def _str(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = _U32(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise _Damage(f'string of {n} bytes at {pos} runs past its record')
    return buf[pos + 4:end].decode('utf-8'), end


def _parse_records(buf: bytes, base: int, schemas: dict, channels: dict,
                   out: list, where: str) -> None:
    """Parse the records inside a chunk (or any record list held in memory)."""
    pos = 0
    while pos < len(buf):
        if pos + 9 > len(buf):
            raise _Damage(f'{where}: record header cut at byte {base + pos}')
        op = buf[pos]
        (size,) = _U64(buf, pos + 1)
        body = pos + 9
        if body + size > len(buf):
            raise _Damage(f'{where}: record 0x{op:02x} of {size} bytes at {base + pos} '
                          f'runs past the end')
        _record(op, buf[body:body + size], schemas, channels, out)
        pos = body + size


def _record(op: int, rec: bytes, schemas: dict, channels: dict, out: list) -> None:
    if op == 0x03:  # Schema
        (sid,) = _U16(rec, 0)
        name, p = _str(rec, 2)
        enc, p = _str(rec, p)
        (n,) = _U32(rec, p)
        schemas[sid] = (name, enc, rec[p + 4:p + 4 + n].decode('utf-8'))
    elif op == 0x04:  # Channel
        (cid,) = _U16(rec, 0)
        (sid,) = _U16(rec, 2)
        topic, p = _str(rec, 4)
        _msg_enc, p = _str(rec, p)
        (n,) = _U32(rec, p)
        meta, mp, mend = {}, p + 4, p + 4 + n
        while mp < mend:
            key, mp = _str(rec, mp)
            val, mp = _str(rec, mp)
            meta[key] = val
        name, enc, text = schemas.get(sid, ('', '', ''))
        try:
            qos = parse_qos(meta.get('offered_qos_profiles', ''))
        except Exception:  # noqa: BLE001 - a bad QoS string must not lose the data
            qos = []
        channels[cid] = Connection(topic, name, text, enc, '', qos)
    elif op == 0x05:  # Message
        if len(rec) < 22:
            raise _Damage(f'message record of {len(rec)} bytes, expected >= 22')
        (cid,) = _U16(rec, 0)
        (log_time,) = _U64(rec, 6)
        out.append((cid, log_time, rec[22:]))
    elif op in (0x01, 0x07, 0x08, 0x09, 0x0A, 0x0B, 0x0C, 0x0D, 0x0E):
        pass  # header, indexes, attachments, metadata, statistics: not needed to read
    else:
        raise _Damage(f'unknown record opcode 0x{op:02x}')


def _scan_mcap(path: Path, schemas: dict, channels: dict, out: list) -> str | None:
    """Scan an MCAP file's data section; return None if intact, else what is damaged.

    Appends the messages of every complete, CRC-valid chunk (and loose message record)
    before the damage to ``out``.
    """
    data = path.read_bytes()
    if not data.startswith(MCAP_MAGIC):
        raise BagReadError(f'{path}: expected an MCAP file (magic {MCAP_MAGIC!r}), got '
                           f'{data[:8]!r}')
    pos, end = len(MCAP_MAGIC), len(data)
    while True:
        if pos == end:
            return (f'file ends at byte {end} without a data-end record and footer '
                    f'(writer killed or file truncated)')
        if pos + 9 > end:
            return f'record header cut at byte {pos} of {end} (file truncated)'
        op = data[pos]
        (size,) = _U64(data, pos + 1)
        body = pos + 9
        if body + size > end:
            what = 'chunk' if op == 0x06 else f'record 0x{op:02x}'
            return (f'{what} at byte {pos} needs {size} bytes, only {end - body} left '
                    f'(file truncated)')
        rec = data[body:body + size]
        try:
            if op == 0x0F:  # DataEnd: everything after is summary
                return None
            if op == 0x02:
                return None
            if op == 0x06:
                chunk_msgs: list = []
                (usize,) = _U64(rec, 16)
                (crc,) = _U32(rec, 24)
                comp, p = _str(rec, 28)
                (csize,) = _U64(rec, p)
                payload = rec[p + 8:p + 8 + csize]
                if len(payload) != csize:
                    raise _Damage(f'chunk payload of {csize} bytes runs past its record')
                try:
                    raw = _smcap.DECOMPRESSORS[comp](payload, usize)
                except KeyError:
                    raise _Damage(f'unsupported chunk compression {comp!r}') from None
                except Exception as exc:  # noqa: BLE001 - a corrupt compressed stream
                    raise _Damage(f'chunk does not decompress ({exc})') from None
                if len(raw) != usize:
                    raise _Damage(f'chunk holds {len(raw)} bytes, header says {usize}')
                if crc and crc32(raw) != crc:
                    raise _Damage(f'chunk CRC mismatch (stored {crc:#010x}, computed '
                                  f'{crc32(raw):#010x})')
                _parse_records(raw, pos, schemas, channels, chunk_msgs, 'chunk')
                chunk_msgs.sort(key=lambda m: m[1])
                out.extend(chunk_msgs)
            else:
                _record(op, rec, schemas, channels, out)
        except (_Damage, struct.error, UnicodeDecodeError) as exc:
            return f'damaged record 0x{op:02x} at byte {pos}: {exc}'
        pos = body + size


def _read_sqlite(path: Path, conns: dict, out: list) -> str | None:
    """Read a rosbag2 sqlite3 database; return None if intact, else what is damaged."""
    head = path.read_bytes()[:16]
    if head != SQLITE_MAGIC:
        raise BagReadError(f'{path}: expected an SQLite rosbag2 database, got {head!r}')
    tmpdir = None
    try:
        target = path
        journal = path.with_name(path.name + '-journal')
        if journal.exists() or path.with_name(path.name + '-wal').exists():
            # A killed writer left a hot journal: rolling it back needs write access,
            # so work on a copy and keep the bag as it was found.
            tmpdir = tempfile.mkdtemp(prefix='ntv-bag-')
            target = Path(tmpdir) / path.name
            for src in path.parent.glob(path.name + '*'):
                shutil.copy2(src, Path(tmpdir) / src.name)
            db = sqlite3.connect(str(target))
        else:
            db = sqlite3.connect(f'file:{target}?mode=ro', uri=True)
        try:
            db.row_factory = sqlite3.Row
            tables = {r[0] for r in db.execute(
                "SELECT name FROM sqlite_master WHERE type='table'")}
            if not {'topics', 'messages'} <= tables:
                raise BagReadError(f'{path}: expected rosbag2 tables topics and messages, '
                                   f'got {sorted(tables)}')
            defs = {}
            if 'message_definitions' in tables:
                for r in db.execute('SELECT * FROM message_definitions'):
                    defs[r['topic_type']] = (r['encoding'], r['encoded_message_definition'])
            for r in db.execute('SELECT * FROM topics'):
                keys = r.keys()
                enc, text = defs.get(r['type'], ('', ''))
                try:
                    qos = parse_qos(r['offered_qos_profiles'])
                except Exception:  # noqa: BLE001
                    qos = []
                conns[r['id']] = Connection(
                    r['name'], r['type'], text, enc,
                    r['type_description_hash'] if 'type_description_hash' in keys else '',
                    qos)
            try:
                for r in db.execute('SELECT topic_id, timestamp, data FROM messages '
                                    'ORDER BY timestamp, id'):
                    out.append((r[0], r[1], bytes(r[2])))
            except sqlite3.DatabaseError as exc:
                return f'messages table damaged after {len(out)} rows ({exc})'
        finally:
            db.close()
    except sqlite3.DatabaseError as exc:
        raise BagReadError(f'{path}: expected an SQLite rosbag2 database, got: {exc}') from None
    finally:
        if tmpdir:
            shutil.rmtree(tmpdir, ignore_errors=True)
    return None


def _storage_files(path: Path) -> tuple[str, list[Path], bool]:
    """Storage plugin, files and whether metadata.yaml was missing (reindexed)."""
    if not path.exists():
        raise BagReadError(f'{path}: expected a rosbag2 bag directory (or .mcap/.db3 '
                           f'file), got no such path')
    if path.is_file():
        head = path.read_bytes()[:16]
        if head.startswith(MCAP_MAGIC):
            return 'mcap', [path], False
        if head == SQLITE_MAGIC:
            return 'sqlite3', [path], False
        raise BagReadError(f'{path}: expected a rosbag2 bag directory or an MCAP/sqlite3 '
                           f'file, got a file starting with {head[:8]!r}')
    meta_path = path / 'metadata.yaml'
    if meta_path.is_file():
        try:
            info = YAML(typ='safe').load(meta_path.read_text(encoding='utf-8'))
            info = info['rosbag2_bagfile_information']
            storage = info['storage_identifier']
            files = [path / f for f in info['relative_file_paths']]
            if storage in STORAGES and files and all(f.is_file() for f in files):
                if info.get('compression_mode'):
                    raise BagReadError(f'{path}: compressed bags '
                                       f'({info["compression_mode"]}) are not supported')
                return storage, files, False
        except BagReadError:
            raise
        except Exception:  # noqa: BLE001 - a bad metadata.yaml: reindex from the files
            pass
    mcaps = sorted(path.glob('*.mcap'))
    dbs = sorted(path.glob('*.db3'))
    if mcaps:
        return 'mcap', mcaps, True
    if dbs:
        return 'sqlite3', dbs, True
    found = sorted(p.name for p in path.iterdir())[:10]
    raise BagReadError(f'{path}: expected metadata.yaml and a .mcap or .db3 storage file, '
                       f'got {found}')


def _load_storage(path) -> _Storage:
    path = Path(path)
    storage, files, reindexed = _storage_files(path)
    conns: dict[int, Connection] = {}
    messages: list = []
    damage = None
    # Several files (a split bag) are read one after the other; ids are per file, so
    # they are renumbered by (topic, type).
    key_to_id: dict[tuple[str, str], int] = {}
    for f in files:
        local_msgs: list = []
        local_conns: dict[int, Connection] = {}
        if storage == 'mcap':
            schemas: dict = {}
            d = _scan_mcap(f, schemas, local_conns, local_msgs)
        else:
            d = _read_sqlite(f, local_conns, local_msgs)
        remap = {}
        for cid, c in local_conns.items():
            key = (c.topic, c.msgtype)
            if key not in key_to_id:
                key_to_id[key] = len(key_to_id) + 1
                conns[key_to_id[key]] = c
            remap[cid] = key_to_id[key]
        messages.extend((remap[cid], t, data) for cid, t, data in local_msgs
                        if cid in remap)
        if d:
            damage = f'{f.name}: {d}'
            break
    if len(files) > 1:
        messages.sort(key=lambda m: m[1])
    return _Storage(path, storage, files, conns, messages, damage, reindexed)


def _decoders(conns: dict[int, Connection]) -> dict[int, tuple[Typestore, str]]:
    """A typestore per connection: ours when it knows the type, else the bag's own.

    Why ours first: messages then are instances of ``typestore().types[...]``, the same
    classes :func:`make` builds, so callers can mix them. A bag type that ours lacks, or
    whose hash differs, is decoded with the definition stored in the bag.
    """
    ours = typestore()
    result = {}
    for cid, c in conns.items():
        known = c.msgtype in ours.fielddefs or ensure_type(c.msgtype)
        if known and (not c.digest or ours.hash_rihs01(c.msgtype) == c.digest
                      or not c.msgdef):
            result[cid] = (ours, c.msgtype)
            continue
        if not c.msgdef or c.msgdef_encoding not in ('ros2msg', ''):
            raise BagReadError(f'{c.topic}: type {c.msgtype} is unknown here and the bag '
                               f'holds no ros2msg definition for it (got '
                               f'{c.msgdef_encoding or "none"})')
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(c.msgdef, c.msgtype))
        result[cid] = (store, c.msgtype)
    return result


def _select(st: _Storage, topics) -> set[int]:
    if topics is None:
        return set(st.connections)
    wanted = set(topics)
    present = {c.topic for c in st.connections.values()}
    missing = wanted - present
    if missing:
        raise BagReadError(f'{st.path}: expected topic(s) {sorted(missing)}, the bag has '
                           f'{sorted(present)}')
    return {cid for cid, c in st.connections.items() if c.topic in wanted}


def _checked(path, recover: bool) -> _Storage:
    st = _load_storage(path)
    if st.damage:
        n = len(st.messages)
        if not recover or not st.connections:
            raise BagReadError(f'{st.path}: damaged bag: {st.damage}; {n} complete '
                               f'messages before the damage are recoverable'
                               + ('' if recover else ' (read with recover=True)'),
                               recovered=n)
        warnings.warn(BagRecoveredWarning(
            f'{st.path}: damaged bag: {st.damage}; recovered the {n} complete messages '
            f'before the damage'), stacklevel=3)
    return st


def read_bag(path, topics=None, *, recover: bool = True,
             raw: bool = False) -> Iterator[tuple[str, str, int, Any]]:
    """Iterate over the messages of a bag in time order.

    Parameters
    ----------
    path : str or Path
        Bag directory (or a bare .mcap / .db3 file).
    topics : iterable of str, optional
        Only these topics (all must be in the bag).
    recover : bool
        On a damaged bag (truncated, killed writer, corrupt chunk), yield the complete
        messages before the damage and warn (:class:`BagRecoveredWarning`); with False
        raise :class:`BagReadError` instead.
    raw : bool
        Yield the CDR bytes instead of decoded messages.

    Yields
    ------
    tuple
        ``(topic, msgtype, t_ns, msg)``; ``t_ns`` is the bag (log/receive) time.

    Raises
    ------
    BagReadError
        Not a bag, or damaged and ``recover`` is False, or nothing recoverable.
    """
    st = _checked(path, recover)
    ids = _select(st, topics)
    decoders = {} if raw else _decoders({i: st.connections[i] for i in ids})
    for cid, t_ns, data in st.messages:
        if cid not in ids:
            continue
        c = st.connections[cid]
        if raw:
            yield c.topic, c.msgtype, t_ns, data
            continue
        store, msgtype = decoders[cid]
        try:
            msg = store.deserialize_cdr(data, msgtype)
        except Exception as exc:  # noqa: BLE001 - rosbags' SerdeError and struct errors
            raise BagReadError(f'{st.path}: message on {c.topic} at t={t_ns} ns does not '
                               f'decode as {msgtype}: {exc}') from None
        yield c.topic, c.msgtype, t_ns, msg


def load_topics(path, topics=None, *, recover: bool = True) -> dict[str, list[tuple[int, Any]]]:
    """All messages of a bag grouped by topic: ``{topic: [(t_ns, msg), ...]}``.

    Every topic of the bag (or of ``topics``) is a key, also when it has no message.
    """
    st = _checked(path, recover)
    ids = _select(st, topics)
    result: dict[str, list] = {st.connections[i].topic: [] for i in ids}
    decoders = _decoders({i: st.connections[i] for i in ids})
    for cid, t_ns, data in st.messages:
        if cid in ids:
            store, msgtype = decoders[cid]
            result[st.connections[cid].topic].append(
                (t_ns, store.deserialize_cdr(data, msgtype)))
    return result


def bag_info(path) -> dict[str, Any]:
    """Summary of a bag, read from its storage (never fails on a damaged bag).

    Returns
    -------
    dict
        ``path``, ``storage``, ``files``, ``message_count``, ``start_ns``, ``end_ns``,
        ``duration_s``, ``topics`` {topic: {``type``, ``count``, ``qos`` (list of
        rosbags Qos)}}, ``damage`` (None or what is wrong), ``reindexed`` (True when
        ``metadata.yaml`` was missing or unusable).
    """
    st = _load_storage(path)
    topics = {c.topic: {'type': c.msgtype, 'count': 0, 'qos': c.qos}
              for c in st.connections.values()}
    for cid, _t, _d in st.messages:
        topics[st.connections[cid].topic]['count'] += 1
    times = [m[1] for m in st.messages]
    start = min(times) if times else 0
    end = max(times) if times else 0
    return {
        'path': str(st.path), 'storage': st.storage, 'files': [str(f) for f in st.files],
        'message_count': len(st.messages), 'start_ns': start, 'end_ns': end,
        'duration_s': (end - start) * 1e-9, 'topics': topics, 'damage': st.damage,
        'reindexed': st.reindexed,
    }
