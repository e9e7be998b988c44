"""Making a damaged bag complete again, in place (``ntv bag repair``; the recorder after a
write error).

A recorder killed with SIGKILL, or cut by a full disk, leaves an MCAP file without its
summary and footer (the project's reader and the mcap stream reader read it; the plain
rosbags ``Reader`` refuses it: "File end magic is invalid"), or an sqlite3 database with a
hot journal, and a ``metadata.yaml`` that may be stale. As ``ros2 bag reindex`` rebuilds
``metadata.yaml`` from the storage, :func:`repair` also rebuilds the storage's own end:

* MCAP: every record up to the end of the last intact chunk and its message indexes is
  kept as it is; the rest (a cut record, a chunk whose CRC fails, and everything after
  it: what :mod:`ntv_bag.recovery` cannot read either) is cut off, and the data-end
  record, the summary (schemas, channels, statistics, chunk indexes, summary offsets) and
  the footer are written after it. No copy is made, so it works on a full disk: when even
  the summary does not fit, the last chunk is given up and the summary tried again.
* sqlite3: the hot journal is rolled back in the database itself (the last committed
  transaction).

Then ``metadata.yaml`` is written from what the storage holds.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass, field
import errno
from io import BytesIO
from pathlib import Path
import sqlite3
import struct
from typing import Any
import zlib

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader, get_chunk_data_stream
from mcap.writer import MCAP0_MAGIC

from ntv_bag.errors import BagReadError, BagWriteError
from ntv_bag.metadata import write_metadata
from ntv_bag.reader import storage_files
from ntv_bag.recovery import MCAP_MAGIC, read_mcap, read_sqlite


@dataclass
class _Group:
    """A chunk and the message indexes after it (or a record outside chunks)."""

    end: int                                    # file offset after the group
    index: ChunkIndex | None = None
    counts: Counter[int] = field(default_factory=Counter)
    times: tuple[int, int] | None = None        # (first, last) log time
    # the chunk's messages per channel: (log time, offset in the uncompressed records)
    entries: dict[int, list[tuple[int, int]]] = field(default_factory=dict)

    def reindex(self) -> bytes:
        """The chunk's message index records, rebuilt from its content; the group now
        ends after them (a killed writer may have cut them)."""
        assert self.index is not None
        chunk_end = self.index.chunk_start_offset + self.index.chunk_length
        out = RecordBuilder()
        self.index.message_index_offsets = {}
        for channel_id in sorted(self.entries):
            self.index.message_index_offsets[channel_id] = chunk_end + out.count
            MessageIndex(channel_id=channel_id, records=self.entries[channel_id]).write(out)
        self.index.message_index_length = out.count
        self.end = chunk_end + out.count
        return out.end()


@dataclass(frozen=True)
class Repair:
    """What :func:`repair` did to one storage file."""

    file: str
    was_complete: bool
    damage: str | None          # what was wrong (None: only the end was missing)
    bytes_dropped: int          # cut off the damaged end
    chunks_dropped: int         # intact chunks given up for lack of space


def _scan(data: bytes) -> tuple[list[_Group], dict[int, Schema], dict[int, Channel],
                                 list[MetadataIndex], bool, str | None]:
    """The intact groups of an MCAP file, its schemas and channels, whether it was
    complete (a valid summary and footer after the data end), and the damage."""
    stream = BytesIO(data)
    records = StreamReader(stream, emit_chunks=True).records
    groups: list[_Group] = []
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    meta: list[MetadataIndex] = []
    summary = False                 # past the data end: only the footer matters
    while True:
        start = stream.tell()
        try:
            record = next(records)
            inner = _chunk_records(record) if isinstance(record, Chunk) else []
        except StopIteration:
            return groups, schemas, channels, meta, False, 'no footer'
        except Exception as exc:  # every failure of a stream read is damage (recovery.py)
            end_of_file = stream.tell() >= len(data)
            return groups, schemas, channels, meta, False, (
                None if end_of_file else f'{type(exc).__name__} at byte {start}: {exc}')
        end = stream.tell()
        if isinstance(record, Footer):
            return groups, schemas, channels, meta, _intact_end(data, start, record), None
        if summary or isinstance(record, DataEnd):
            # the summary after it repeats what was read; complete if the footer holds
            summary = True
            continue
        if isinstance(record, Header):
            groups.append(_Group(end))
        elif isinstance(record, Chunk):
            g = _Group(end, ChunkIndex(
                message_start_time=record.message_start_time,
                message_end_time=record.message_end_time, chunk_start_offset=start,
                chunk_length=end - start, message_index_offsets={}, message_index_length=0,
                compression=record.compression, compressed_size=len(record.data),
                uncompressed_size=record.uncompressed_size))
            for offset, r in inner:
                _take(r, g, schemas, channels)
                if isinstance(r, Message):
                    g.entries.setdefault(r.channel_id, []).append((r.log_time, offset))
            groups.append(g)
        elif isinstance(record, MessageIndex) and groups and groups[-1].index is not None:
            g = groups[-1]
            g.index.message_index_offsets[record.channel_id] = start   # type: ignore[union-attr]
            g.index.message_index_length = end - (g.index.chunk_start_offset  # type: ignore
                                                  + g.index.chunk_length)     # type: ignore
            g.end = end
        elif isinstance(record, Metadata):
            meta.append(MetadataIndex(offset=start, length=end - start, name=record.name))
            groups.append(_Group(end))
        else:
            g = _Group(end)
            _take(record, g, schemas, channels)
            groups.append(g)


def _intact_end(data: bytes, footer_at: int, footer: Footer) -> bool:
    """The footer at ``footer_at`` ends the file with the magic, and the summary it
    points to has the CRC it states (0: not computed)."""
    end = footer_at + 1 + 8 + 20
    if data[end:] != MCAP0_MAGIC:
        return False
    if footer.summary_crc == 0:
        return True
    start = footer.summary_start or footer_at
    crc = zlib.crc32(data[start:footer_at])
    crc = zlib.crc32(data[footer_at:footer_at + 1 + 8 + 16], crc)
    return crc == footer.summary_crc


def _chunk_records(chunk: Chunk) -> list[tuple[int, Any]]:
    """The schema, channel and message records of a chunk with their offsets in its
    uncompressed data (what a message index points to); raises if its CRC fails."""
    stream, length = get_chunk_data_stream(chunk, validate_crc=True)
    out: list[tuple[int, Any]] = []
    while stream.count < length:
        offset = stream.count
        opcode, size = stream.read1(), stream.read8()
        if opcode == Opcode.MESSAGE:
            out.append((offset, Message.read(stream, size)))
        elif opcode == Opcode.SCHEMA:
            out.append((offset, Schema.read(stream)))
        elif opcode == Opcode.CHANNEL:
            out.append((offset, Channel.read(stream)))
        else:
            stream.read(size)
    return out


def _take(record: Any, g: _Group, schemas: dict[int, Schema],
          channels: dict[int, Channel]) -> None:
    if isinstance(record, Schema):
        schemas[record.id] = record
    elif isinstance(record, Channel):
        channels[record.id] = record
    elif isinstance(record, Message):
        g.counts[record.channel_id] += 1
        t = record.log_time
        g.times = (t, t) if g.times is None else (min(g.times[0], t), max(g.times[1], t))


def _tail(groups: list[_Group], schemas: dict[int, Schema], channels: dict[int, Channel],
          meta: list[MetadataIndex]) -> bytes:
    """Data end, summary, footer and magic for a file that ends after ``groups``."""
    summary_start = groups[-1].end + 9 + 4          # after the DataEnd record
    out = RecordBuilder()
    DataEnd(0).write(out)                           # 0: data section CRC not computed
    summary = RecordBuilder()
    offsets = []

    def group(opcode: int, items: list[Any]) -> None:
        begin = summary.count
        for item in items:
            item.write(summary)
        offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                     group_length=summary.count - begin))
    counts: Counter[int] = Counter()
    times = [g.times for g in groups if g.times is not None]
    for g in groups:
        counts.update(g.counts)
    chunks = [g.index for g in groups if g.index is not None]
    group(Opcode.SCHEMA, list(schemas.values()))
    group(Opcode.CHANNEL, list(channels.values()))
    group(Opcode.STATISTICS, [Statistics(
        message_count=sum(counts.values()), schema_count=len(schemas),
        channel_count=len(channels), attachment_count=0, metadata_count=len(meta),
        chunk_count=len(chunks),
        message_start_time=min(t[0] for t in times) if times else 0,
        message_end_time=max(t[1] for t in times) if times else 0,
        channel_message_counts=dict(counts))])
    group(Opcode.CHUNK_INDEX, chunks)
    group(Opcode.METADATA_INDEX, meta)
    offset_start = summary_start + summary.count
    for o in offsets:
        o.write(summary)
    body = summary.end()
    crc = zlib.crc32(body)
    crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                 offset_start), crc)
    Footer(summary_start=summary_start, summary_offset_start=offset_start,
           summary_crc=crc).write(out)
    head = out.end()
    return head[:13] + body + head[13:] + MCAP0_MAGIC


def finish_mcap(path: Path) -> Repair:
    """Make one MCAP storage file complete in place (see the module docstring)."""
    data = path.read_bytes()
    if not data.startswith(MCAP_MAGIC):
        raise BagReadError(f'{path}: expected an MCAP file (magic {MCAP_MAGIC!r}), got '
                           f'{data[:8]!r}')
    groups, schemas, channels, meta, complete, damage = _scan(data)
    if complete:
        return Repair(path.name, True, None, 0, 0)
    if not groups:
        raise BagReadError(f'{path}: no intact MCAP header: nothing to repair')
    keep = groups[-1].end
    dropped = 0
    # unbuffered: a write the disk refused must not stay in a buffer that closing the
    # file writes again (EFBIG from the close, after the loop had found room)
    with path.open('r+b', buffering=0) as f:
        while True:
            try:
                last = groups[-1]
                start = (last.index.chunk_start_offset + last.index.chunk_length
                         if last.index is not None else last.end)
                indexes = last.reindex() if last.index is not None else b''
                f.truncate(start)
                f.seek(start)
                tail = indexes + _tail(groups, schemas, channels, meta)
                written = f.write(tail)
                if written != len(tail):     # a file-size limit cuts a write short first
                    raise OSError(errno.EFBIG, f'{written} of {len(tail)} bytes written')
                break
            except OSError as exc:
                if len(groups) <= 1:
                    raise BagWriteError(f'{path}: no room for the summary even without any '
                                        f'chunk: {exc}') from None
                groups.pop()                       # no room: give the last group up
                dropped += 1
    return Repair(path.name, False, damage, len(data) - keep, dropped)


def finish_sqlite(path: Path) -> Repair:
    """Roll an sqlite3 database back to its last committed transaction, in place."""
    journal = path.with_name(path.name + '-journal')
    hot = journal.exists() or path.with_name(path.name + '-wal').exists()
    try:
        db = sqlite3.connect(str(path))
        try:
            db.execute('SELECT count(*) FROM messages').fetchone()   # rolls a hot journal back
        finally:
            db.close()
    except sqlite3.DatabaseError as exc:
        raise BagReadError(f'{path}: expected an SQLite rosbag2 database, got: {exc}') from None
    return Repair(path.name, not hot, None if not hot else 'hot journal rolled back', 0, 0)


def repair(path: str | Path) -> dict[str, Any]:
    """Make the bag at ``path`` (a rosbag2 directory) complete: its storage files
    finished in place, ``metadata.yaml`` written from them; returns the report."""
    bag = Path(path)
    if not bag.is_dir():
        raise BagReadError(f'{bag}: expected a rosbag2 bag directory, got '
                           f'{"a file" if bag.exists() else "no such path"}')
    storage, files, reindexed = storage_files(bag)
    done = [finish_mcap(f) if storage == 'mcap' else finish_sqlite(f) for f in files]
    content = [read_mcap(f) if storage == 'mcap' else read_sqlite(f) for f in files]
    report: dict[str, Any] = {
        'bag': str(bag), 'storage': storage, 'metadata_was_missing': reindexed,
        'complete_before': all(r.was_complete for r in done) and not reindexed,
        'files': [asdict(r) for r in done]}
    try:
        report['messages'] = write_metadata(bag, storage, files, content)
        report['metadata_rebuilt'] = True
    except OSError as exc:           # no room even for metadata.yaml: the storage is whole
        report['metadata_rebuilt'] = False
        report['metadata_error'] = str(exc)
        report['messages'] = {c.connections[cid].topic: n for c in content
                              for cid, n in Counter(m[0] for m in c.messages).items()}
    return report
