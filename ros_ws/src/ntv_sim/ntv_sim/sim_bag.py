"""Write a simulated run as a rosbag2 bag with the contract's topics (``ntv sim --out``)."""
from __future__ import annotations

from pathlib import Path

from ntv_bag.qos import default_qos_kind
from ntv_bag.typestore import make, typestore
from ntv_bag.writer import BagWriter
from ntv_sim import topics
from ntv_sim.run import RunResult


def write_run(path: str | Path, result: RunResult, truth: bool = True,
              storage: str = 'mcap') -> dict[str, int]:
    """Write every message of ``result``; returns the count per topic (checked on close)."""
    wanted = topics.measured_topics(result.streams)
    if truth:
        wanted[topics.TRUTH_TOPIC[0]] = topics.TRUTH_TOPIC[1]
    c = result.covariance

    def with_covariance(messages):
        for topic, t, fields in messages:
            if topic.startswith('/ntv/imu/'):
                fields['orientation_covariance'] = topics._diag(c.get('orientation', 0.0))
                fields['angular_velocity_covariance'] = topics._diag(c.get('gyro', 0.0))
                fields['linear_acceleration_covariance'] = topics._diag(c.get('accel', 0.0))
            yield topic, t, fields
    return write_messages(path, wanted, with_covariance(
        topics.all_messages(result.motion, result.streams, truth)), storage)


def write_messages(path: str | Path, wanted: dict[str, str], messages, storage: str = 'mcap'
                   ) -> dict[str, int]:
    """Write (topic, t, fields) messages of the topics in ``wanted`` (topic -> type)."""
    store = typestore()
    with BagWriter(path, storage, compress=True) as bag:
        for topic, msgtype in wanted.items():
            bag.add_topic(topic, msgtype, qos=default_qos_kind(topic))
        for topic, t, fields in messages:
            if topic in wanted:
                bag.write(topic, int(round(t * 1e9)), make(wanted[topic], store, **fields))
    return dict(bag.counts)
