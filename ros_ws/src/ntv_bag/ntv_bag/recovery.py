"""Reading one storage file as far as it is intact: every bag is read this way.

A recorder killed with SIGKILL leaves an MCAP file that ends without its summary and
footer, or an sqlite3 database with a hot journal; a copied file may be cut short or have
a flipped byte. Each reader here returns what comes before the first damage and says
what the damage is, so the caller can decide (:func:`ntv_bag.reader.read_bag` warns or
raises).

MCAP: the data section is read as a stream with the mcap library's
``StreamReader(validate_crcs=True)``, never through the summary (which a killed writer
never wrote): it yields a chunk's records only after the chunk's CRC holds, and raises
at the first damage. Within a chunk messages come in log-time order; chunks come in file
order (time order for bags written by this package and by rosbag2).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
import shutil
import sqlite3
import tempfile
from typing import NamedTuple

from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.records import Channel, DataEnd, Footer, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import parse_qos

from ntv_bag.errors import BagReadError

STORAGES = ('mcap', 'sqlite3')
MCAP_MAGIC = b'\x89MCAP0\r\n'
SQLITE_MAGIC = b'SQLite format 3\x00'


@dataclass
class Connection:
    """One topic of a bag as read from its storage file."""

    topic: str
    msgtype: str
    msgdef: str = ''
    msgdef_encoding: str = ''
    digest: str = ''
    qos: list[Qos] = field(default_factory=list)


class StorageContent(NamedTuple):
    """What one storage file holds up to its first damage."""

    connections: dict[int, Connection]
    messages: list[tuple[int, int, bytes]]  # (connection id, t_ns, CDR bytes)
    damage: str | None  # None when the file is intact, else what is wrong and where


def _qos(text: str) -> list[Qos]:
    try:
        return parse_qos(text)
    except Exception:  # a bad QoS string must not lose the data
        return []


def _connection(channel: Channel, schema: Schema | None) -> Connection:
    qos = _qos(channel.metadata.get('offered_qos_profiles', ''))
    if schema is None:
        return Connection(channel.topic, '', qos=qos)
    return Connection(channel.topic, schema.name, schema.data.decode('utf-8'),
                      schema.encoding, '', qos)


def _mcap_damage(exc: Exception, pos: int, size: int) -> str:
    """What the stream reader's exception says about the file, in our words."""
    if isinstance(exc, CRCValidationError):
        return (f'chunk CRC mismatch (stored {exc.expected:#010x}, computed '
                f'{exc.actual:#010x}) in the record ending at byte {pos}')
    if isinstance(exc, EndOfFile) or pos >= size:
        return (f'file ends at byte {size} inside a record or before the data-end record '
                f'(writer killed or file truncated)')
    if isinstance(exc, RecordLengthLimitExceeded):
        return f'{exc} (file truncated or a length damaged)'
    return f'damaged record before byte {pos}: {type(exc).__name__}: {exc}'


def read_mcap(path: Path) -> StorageContent:
    """Read an MCAP file's data section up to its end or its first damage."""
    data = path.read_bytes()
    if not data.startswith(MCAP_MAGIC):
        raise BagReadError(f'{path}: expected an MCAP file (magic {MCAP_MAGIC!r}), got '
                           f'{data[:8]!r}')
    # In memory, as one stream: a damaged length field then reads to the end of the
    # buffer, where a file would have the reader allocate what the field claims.
    stream = BytesIO(data)
    records = StreamReader(stream, validate_crcs=True).records
    schemas: dict[int, Schema] = {}
    connections: dict[int, Connection] = {}
    # The stream reader yields a chunk's records only once it has read the whole chunk,
    # so the stream's position (the end of the chunk) groups the messages by chunk.
    found: list[tuple[int, int, int, bytes]] = []  # (position, channel id, t_ns, data)
    damage = None
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except Exception as exc:
            # Everything the stream reader raises is damage: its McapError and
            # CRCValidationError, struct and Unicode errors on a cut or garbled record,
            # and the decompressors' own errors (zstandard.ZstdError, lz4's
            # RuntimeError), which derive from Exception only.
            damage = _mcap_damage(exc, stream.tell(), len(data))
            break
        if isinstance(record, (DataEnd, Footer)):
            break  # the summary after it repeats what was read
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            connections[record.id] = _connection(record, schemas.get(record.schema_id))
        elif isinstance(record, Message):
            found.append((stream.tell(), record.channel_id, record.log_time, record.data))
    found.sort(key=lambda m: (m[0], m[2]))  # stable: ties keep the written order
    return StorageContent(connections, [(cid, t, d) for _, cid, t, d in found], damage)


def read_sqlite(path: Path) -> StorageContent:
    """Read a rosbag2 sqlite3 database up to its end or a damaged messages table.

    Why our own (the mcap library reads no sqlite3): rosbags' reader needs metadata.yaml
    and opens the database immutable, ignoring the hot journal a killed writer leaves,
    while pages of the unfinished transaction may already be in the file; rolling the
    journal back (on a copy) gives the last committed state.
    """
    head = path.read_bytes()[:16]
    if head != SQLITE_MAGIC:
        raise BagReadError(f'{path}: expected an SQLite rosbag2 database, got {head!r}')
    connections: dict[int, Connection] = {}
    messages: list[tuple[int, int, bytes]] = []
    damage = None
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
                connections[r['id']] = Connection(
                    r['name'], r['type'], text, enc,
                    r['type_description_hash'] if 'type_description_hash' in keys else '',
                    _qos(r['offered_qos_profiles']))
            try:
                for r in db.execute('SELECT topic_id, timestamp, data FROM messages '
                                    'ORDER BY timestamp, id'):
                    messages.append((r[0], r[1], bytes(r[2])))
            except sqlite3.DatabaseError as exc:
                damage = f'messages table damaged after {len(messages)} rows ({exc})'
        finally:
            db.close()
    except sqlite3.DatabaseError as exc:
        raise BagReadError(f'{path}: expected an SQLite rosbag2 database, got: {exc}') from None
    finally:
        if tmpdir:
            shutil.rmtree(tmpdir, ignore_errors=True)
    return StorageContent(connections, messages, damage)
