"""``metadata.yaml`` of a bag (rosbag2 version 9), from a writer's state or from what the
storage files hold (:mod:`ntv_bag.repair`, as ``ros2 bag reindex``)."""
from __future__ import annotations

from io import StringIO
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9
from ruamel.yaml import YAML

from ntv_bag.recovery import Connection, StorageContent


def topic_entry(topic: str, msgtype: str, qos: list[Qos], digest: str,
                count: int) -> dict[str, Any]:
    """A topic in ``metadata.yaml``, as rosbags' Writer.close() writes it."""
    return {'topic_metadata': {
        'name': topic, 'type': msgtype, 'serialization_format': 'cdr',
        'offered_qos_profiles': dump_qos_v9(qos), 'type_description_hash': digest},
        'message_count': count}


def dump_metadata(path: Path, storage: str, names: list[str], topics: list[dict[str, Any]],
                  start_ns: int, duration_ns: int) -> None:
    """Write ``metadata.yaml`` (rosbag2 version 9) into the bag directory ``path``.

    Why ours, and before the end: rosbags writes ``metadata.yaml`` only on close and
    the mcap library knows nothing of it, but a reader must tell the storage plugin
    and file name of a bag whose recorder was killed (the data themselves are
    recovered from the file); :mod:`ntv_bag.repair` rebuilds it from the storage.
    """
    total = sum(t['message_count'] for t in topics)
    info = {
        'version': 9,
        'storage_identifier': storage,
        'relative_file_paths': names,
        'duration': {'nanoseconds': duration_ns},
        'starting_time': {'nanoseconds_since_epoch': start_ns},
        'message_count': total,
        'topics_with_message_count': topics,
        'compression_format': '',
        'compression_mode': '',
        'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start_ns},
                   'duration': {'nanoseconds': duration_ns},
                   'message_count': total if len(names) == 1 else 0} for name in names],
        'custom_data': None,
        'ros_distro': 'rosbags',
    }
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    out = StringIO()
    yaml.dump({'rosbag2_bagfile_information': info}, out)
    tmp = path / 'metadata.yaml.tmp'
    tmp.write_text(out.getvalue(), encoding='utf-8')
    tmp.replace(path / 'metadata.yaml')


def write_metadata(path: Path, storage: str, files: list[Path],
                   content: list[StorageContent]) -> dict[str, int]:
    """``metadata.yaml`` of a bag from what its storage files hold (``content``, as
    :mod:`ntv_bag.recovery` reads them); returns the messages per topic."""
    entries: dict[str, tuple[Connection, int]] = {}
    times = []
    for c in content:
        for cid, conn in c.connections.items():
            n = sum(1 for m in c.messages if m[0] == cid)
            prev = entries.get(conn.topic)
            entries[conn.topic] = (conn, n + (prev[1] if prev else 0))
        times += [m[1] for m in c.messages]
    topics = [topic_entry(t, conn.msgtype, conn.qos, conn.digest, n)
              for t, (conn, n) in entries.items()]
    counts = {t: n for t, (_, n) in entries.items()}
    start = min(times) if times else 0
    dump_metadata(path, storage, [f.name for f in files], topics, start,
                   (max(times) - start) if times else 0)
    return counts
