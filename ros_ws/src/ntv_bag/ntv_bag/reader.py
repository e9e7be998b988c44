"""Reading bags: rosbag2 directories (MCAP or sqlite3 storage) or bare storage files.

Plain Python (no ROS client library): the player and the offline tools read through it. The storage
files are read by :mod:`ntv_bag.recovery`, as far as they are intact; here the files of a
bag are found (from ``metadata.yaml``, or from the directory when it is missing or
unusable), merged, and decoded with the project's typestore.

Reading, the API the offline tools use::

    from ntv_bag import reader
    for topic, msgtype, t_ns, msg in reader.read_bag('run_bag'):
        ...
    topics = reader.load_topics('run_bag', topics=['/ntv/imu/chassis'])
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
import hashlib
from pathlib import Path
from typing import Any
import warnings

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from ntv_bag.errors import BagReadError, BagRecoveredWarning
from ntv_bag.recovery import MCAP_MAGIC, SQLITE_MAGIC, STORAGES, Connection, read_mcap, read_sqlite
from ntv_bag.typestore import ensure_type, typestore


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


def storage_files(path: Path) -> tuple[str, list[Path], bool]:
    """Storage plugin, files and whether metadata.yaml was missing (reindexed).

    Why not rosbags' Reader for metadata.yaml: it raises on a missing or unusable file,
    where the bag of a killed recorder must be reindexed from its storage files.
    """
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
        except Exception:  # a bad metadata.yaml: reindex from the files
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


def _load_storage(path: str | Path) -> _Storage:
    path = Path(path)
    storage, files, reindexed = storage_files(path)
    conns: dict[int, Connection] = {}
    messages: list[tuple[int, int, bytes]] = []
    damage = None
    # Several files (a split bag) are read one after the other; ids are per file, so
    # they are renumbered by (topic, type).
    key_to_id: dict[tuple[str, str], int] = {}
    for f in files:
        content = read_mcap(f) if storage == 'mcap' else read_sqlite(f)
        remap = {}
        for cid, c in content.connections.items():
            key = (c.topic, c.msgtype)
            if key not in key_to_id:
                key_to_id[key] = len(key_to_id) + 1
                conns[key_to_id[key]] = c
            remap[cid] = key_to_id[key]
        messages.extend((remap[cid], t, data) for cid, t, data in content.messages
                        if cid in remap)
        if content.damage:
            damage = f'{f.name}: {content.damage}'
            break
    if len(files) > 1:
        messages.sort(key=lambda m: m[1])
    return _Storage(path, storage, files, conns, messages, damage, reindexed)


def _decoders(conns: dict[int, Connection]) -> dict[int, tuple[Typestore, str]]:
    """A typestore per connection: ours when it knows the type, else the bag's own.

    Why ours first: messages then are instances of ``typestore().types[...]``, the same
    classes :func:`ntv_bag.typestore.make` builds, so callers can mix them. A bag type
    that ours lacks, or whose hash differs, is decoded with the definition stored in the
    bag.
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


def _select(st: _Storage, topics: Iterable[str] | None) -> set[int]:
    if topics is None:
        return set(st.connections)
    wanted = set(topics)
    present = {c.topic for c in st.connections.values()}
    missing = wanted - present
    if missing:
        raise BagReadError(f'{st.path}: expected topic(s) {sorted(missing)}, the bag has '
                           f'{sorted(present)}')
    return {cid for cid, c in st.connections.items() if c.topic in wanted}


def _checked(path: str | Path, recover: bool) -> _Storage:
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


def read_bag(path: str | Path, topics: Iterable[str] | None = None, *, recover: bool = True,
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
        except Exception as exc:  # rosbags' SerdeError and struct errors
            raise BagReadError(f'{st.path}: message on {c.topic} at t={t_ns} ns does not '
                               f'decode as {msgtype}: {exc}') from None
        yield c.topic, c.msgtype, t_ns, msg


def load_topics(path: str | Path, topics: Iterable[str] | None = None, *,
                recover: bool = True) -> dict[str, list[tuple[int, Any]]]:
    """All messages of a bag grouped by topic: ``{topic: [(t_ns, msg), ...]}``.

    Every topic of the bag (or of ``topics``) is a key, also when it has no message.
    """
    st = _checked(path, recover)
    ids = _select(st, topics)
    result: dict[str, list[tuple[int, Any]]] = {st.connections[i].topic: [] for i in ids}
    decoders = _decoders({i: st.connections[i] for i in ids})
    for cid, t_ns, data in st.messages:
        if cid in ids:
            store, msgtype = decoders[cid]
            result[st.connections[cid].topic].append(
                (t_ns, store.deserialize_cdr(data, msgtype)))
    return result


def bag_info(path: str | Path) -> dict[str, Any]:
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
    topics: dict[str, dict[str, Any]] = {
        c.topic: {'type': c.msgtype, 'count': 0, 'qos': c.qos} for c in st.connections.values()}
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


@dataclass(frozen=True)
class BagIdentity:
    """What makes two bag paths the same recording."""

    files: frozenset[Path]          # the storage files, resolved (links, ``..``, ``/``)
    digests: frozenset[str]         # sha256 of each storage file's content


def bag_identity(path: str | Path) -> BagIdentity:
    """The storage files of a bag (a directory, or a bare .mcap / .db3) and their content."""
    _, files, _ = storage_files(Path(path))
    resolved = frozenset(f.resolve() for f in files)
    digests = set()
    for f in resolved:
        h = hashlib.sha256()
        with f.open('rb') as stream:
            for block in iter(lambda: stream.read(1 << 20), b''):
                h.update(block)
        digests.add(h.hexdigest())
    return BagIdentity(resolved, frozenset(digests))


def same_recording(a: BagIdentity, b: BagIdentity) -> str | None:
    """Why two bags are the same recording (one storage file under two names, or a
    copy of it), or None."""
    shared = a.files & b.files
    if shared:
        return f'both read the storage file {sorted(shared)[0]}'
    if a.digests & b.digests:
        return 'their storage files have the same content (a copy)'
    return None
