"""Writing bags: rosbag2 directories with MCAP (the Jazzy default) or sqlite3 storage.

Plain Python (no ROS client library): the simulator writes bags with it offline, the recorder node
writes through it.

Layout (CONTRACT.md, "Bags"): a rosbag2 directory with ``metadata.yaml`` and one storage
file, ``<name>.mcap`` (default) or ``<name>.db3``. Every connection carries the full
message definition of its type (``ros2msg`` text with its dependencies), so any rosbag2
or MCAP reader decodes the custom ``ntv_msgs`` types without our workspace, and the
``offered_qos_profiles`` of the topic, as rosbag2 stores them, so a replay restores
each topic's QoS.

rosbags' Writer keeps the rosbag2 layer (connections with their definitions and type
hashes, the sqlite3 storage, ``metadata.yaml`` on close); the MCAP file itself is written
by the mcap library's Writer (:class:`McapStorage`), whose chunks carry a CRC and whose
``flush()`` makes the file durable as it grows.

Crash safety: when asked (the recorder does), the pending chunk is closed and the file
flushed every few hundred milliseconds, and ``metadata.yaml`` is refreshed with them; a
recorder killed with SIGKILL leaves a file that ends without its summary and footer, from
which :func:`ntv_bag.reader.read_bag` recovers every complete chunk.

Writing, the API the simulator uses::

    from ntv_bag.typestore import make
    from ntv_bag.writer import BagWriter
    with BagWriter('out_bag') as bag:            # storage='mcap' by default
        bag.add_topic('/ntv/imu/chassis', 'sensor_msgs/msg/Imu', qos='sensor')
        msg = make('sensor_msgs/msg/Imu', header={'stamp': {'sec': 1}})
        bag.write('/ntv/imu/chassis', t_ns, msg)
"""
from __future__ import annotations

from pathlib import Path
import sqlite3
import time
from types import TracebackType
from typing import Any, cast

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import Connection as RosbagsConnection
from rosbags.interfaces import ConnectionExtRosbag2, MessageDefinitionFormat, Qos
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from ntv_bag import repair
from ntv_bag.errors import BagStorageError, BagWriteError
from ntv_bag.metadata import dump_metadata, topic_entry
from ntv_bag.qos import qos_profile
from ntv_bag.reader import bag_info
from ntv_bag.recovery import STORAGES
from ntv_bag.typestore import ensure_type, typestore

DEFAULT_CHUNK_BYTES = 1 << 20  # as rosbags: few chunks for offline (sim) bags


class McapStorage:
    """The MCAP file of a bag, written by the mcap library: a rosbags storage plugin.

    Why: rosbags' own MCAP writer writes chunk CRC 0 ("not computed"), so a flipped byte
    inside a chunk would decode as a wrong message, and has no flush; with the CRC every
    reader (rosbags, mcap, ours) rejects the damaged chunk instead. rosbags' Writer calls
    the methods below (its storage-plugin interface) and keeps the rosbag2 layer.

    Parameters
    ----------
    path : Path
        The bag directory; the file is ``<path>/<name>.mcap``.
    compression : CompressionMode
        ``STORAGE``: zstd-compressed chunks (rosbag2's storage compression); else none.
    chunk_bytes : int
        Close a chunk once it holds more than this many bytes.
    """

    def __init__(self, path: Path, compression: CompressionMode,
                 chunk_bytes: int = DEFAULT_CHUNK_BYTES) -> None:
        self.path = path / f'{path.name}.mcap'
        self.bio = self.path.open('xb')
        self._mcap = McapWriter(
            self.bio, chunk_size=chunk_bytes, enable_crcs=True,
            compression=(CompressionType.ZSTD if compression == CompressionMode.STORAGE
                         else CompressionType.NONE))
        self._mcap.start(profile='ros2')
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}  # rosbags connection id -> MCAP channel id

    def add_msgtype(self, connection: RosbagsConnection) -> None:
        """Store the message definition of the connection's type (an MCAP schema)."""
        encoding = ('ros2msg' if connection.msgdef.format == MessageDefinitionFormat.MSG
                    else 'ros2idl')
        self._schemas[connection.msgtype] = self._mcap.register_schema(
            connection.msgtype, encoding, connection.msgdef.data.encode('utf-8'))

    def add_connection(self, connection: RosbagsConnection, offered_qos_profiles: str) -> None:
        """Add the topic (an MCAP channel) with its serialized offered QoS profiles."""
        ext = cast(ConnectionExtRosbag2, connection.ext)
        self._channels[connection.id] = self._mcap.register_channel(
            connection.topic, ext.serialization_format, self._schemas[connection.msgtype],
            {'offered_qos_profiles': offered_qos_profiles})

    def write(self, connection: RosbagsConnection, timestamp: int,
              data: bytes | memoryview) -> None:
        """Add a message at log (and publish) time ``timestamp``, ns."""
        self._mcap.add_message(self._channels[connection.id], timestamp, bytes(data), timestamp)

    def flush(self) -> None:
        """Close the pending chunk and hand everything written to the OS."""
        self._mcap.flush()

    def close(self, version: int, metadata: str) -> None:
        """Finish the file: last chunk, rosbag2's metadata record, summary and footer."""
        del version  # part of rosbags' interface; the metadata text carries it
        self._mcap.flush()  # the last chunk before the metadata record, as rosbag2 does
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': metadata})
        self._mcap.finish()
        self.bio.close()

    def abort(self) -> None:
        """Close the file as it is (rosbags calls this after an error)."""
        self.bio.close()


def _mcap_plugin(chunk_bytes: int) -> type[McapStorage]:
    """:class:`McapStorage` with this chunk size, as a class: rosbags makes its storage
    as ``plugin(path, compression)``."""

    class Sized(McapStorage):
        def __init__(self, path: Path, compression: CompressionMode) -> None:
            super().__init__(path, compression, chunk_bytes)

    return Sized


class BagWriter:
    """Write a rosbag2 bag (MCAP or sqlite3); a context manager.

    Parameters
    ----------
    path : str or Path
        Bag directory to create (must not exist).
    storage : {'mcap', 'sqlite3'}
        Storage plugin; MCAP is the Jazzy default.
    chunk_bytes : int
        MCAP: close a chunk once it holds more than this many bytes.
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

    def __init__(self, path: str | Path, storage: str = 'mcap', *,
                 chunk_bytes: int = DEFAULT_CHUNK_BYTES, flush_every_s: float | None = None,
                 compress: bool = False) -> None:
        if storage not in STORAGES:
            raise BagWriteError(f'unknown storage {storage!r}: expected one of {STORAGES}')
        self.path = Path(path)
        self.storage = storage
        self.chunk_bytes = int(chunk_bytes)
        self.flush_every_s = flush_every_s
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        try:
            self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        except Exception as exc:  # rosbags' WriterError: the path exists
            raise BagWriteError(str(exc)) from None
        # rosbags opens the storage as STORAGE_PLUGINS[plugin](path, compression): the
        # MCAP file is ours, with this bag's chunk size.
        self._writer.STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS,
                                        StoragePlugin.MCAP: _mcap_plugin(self.chunk_bytes)}
        if compress and storage == 'mcap':
            # zstd chunk compression inside the MCAP file (rosbag2's "storage" mode): the
            # bag stays a plain rosbag2 directory that every MCAP reader opens.
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._conns: dict[str, RosbagsConnection] = {}
        self._types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self._last_flush = time.monotonic()
        self._open = False
        self._closed = False

    # -- lifecycle ---------------------------------------------------------------------
    def open(self) -> BagWriter:
        """Create the directory and storage file, and a first ``metadata.yaml``."""
        try:
            self._writer.open()
        except Exception as exc:
            raise BagWriteError(f'cannot create bag {self.path}: {exc}') from None
        self._open = True
        self._write_metadata()
        return self

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
            return
        # Keep what was written: a bag that ends early is worth more than none.
        try:
            self.close(check=False)
        except Exception:  # the original exception matters more
            pass

    # -- topics and messages -----------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str,
                  qos: str | Qos | list[Qos] = 'default') -> None:
        """Register a topic (a rosbag2 connection) with its type and offered QoS.

        Parameters
        ----------
        topic : str
        msgtype : str
            ``pkg/msg/Name``; must be known to the typestore (see
            :func:`ntv_bag.typestore.ensure_type`).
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

    def write(self, topic: str, t_ns: int, msg: Any) -> None:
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
        try:
            self._writer.write(conn, int(t_ns), data)
        except sqlite3.Error as exc:
            raise BagStorageError(f'{self.path}: {exc}') from exc
        self.counts[topic] += 1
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
        if isinstance(storage, McapStorage):
            storage.flush()
        elif isinstance(storage, Sqlite3Writer):
            try:
                storage.conn.commit()
            except sqlite3.Error as exc:
                raise BagStorageError(f'{self.path}: {exc}') from exc
        self._write_metadata()
        self._last_flush = time.monotonic()

    def close_after_error(self) -> dict[str, Any]:
        """After a write error (a full disk, a file-size limit): the storage closed as it
        is, then made complete in place by :func:`ntv_bag.repair.repair` (everything up to
        its last intact chunk); returns the repair's report (``messages``: what the bag
        holds)."""
        self._closed = True
        storage = self._writer.storage
        try:
            if isinstance(storage, McapStorage):
                storage.bio.close()
            elif isinstance(storage, Sqlite3Writer):
                storage.conn.rollback()
                storage.conn.close()
        except (OSError, sqlite3.Error):   # the buffer that failed fails again: let it go
            pass
        return repair.repair(self.path)

    def close(self, expected: dict[str, int] | None = None, check: bool = True
              ) -> dict[str, int]:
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
        """``metadata.yaml`` as rosbags' Writer.close() would write it, with the counts
        so far (:func:`ntv_bag.metadata.dump_metadata`)."""
        w = self._writer
        name = w.storage.path.name if w.storage else f'{self.path.name}.mcap'
        total = sum(self.counts.values())
        topics = [topic_entry(t, c.msgtype,
                               cast(ConnectionExtRosbag2, c.ext).offered_qos_profiles,
                               c.digest, self.counts[t]) for t, c in self._conns.items()]
        dump_metadata(self.path, self.storage, [name], topics,
                       w.min_timestamp if total else 0,
                       max(0, w.max_timestamp - w.min_timestamp) if total else 0)
