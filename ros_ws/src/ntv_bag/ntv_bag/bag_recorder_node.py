"""Bag recorder node: records topics of the ROS graph into a rosbag2 bag (thin over the writer).

Subscriptions are raw (``raw=True``): the CDR bytes go to the bag as they came, never
deserialized, so nothing is lost or altered in a round trip. Each message is stored at
its receive time on the node clock, as rosbag2 does (with ``use_sim_time`` that is sim
time); the measurement time of sensor messages stays in their ``header.stamp``.

Types come from the graph (``get_topic_names_and_types``), re-read every
``discovery_period_s`` so publishers that start late are caught. QoS matches what is
offered: best effort if any publisher is best effort (always for the contract's sensor
topics), reliable otherwise; transient local only if every publisher is. The offered
profiles are stored in the bag so a replay restores them.

Crash safety: the MCAP chunks are small and closed, the file flushed and
``metadata.yaml`` refreshed every ``flush_every_s`` (0.5 s), so after a SIGKILL the bag
opens with everything but the last half second (and ``ntv bag repair`` makes it complete
for every reader). SIGINT and SIGTERM finish the bag cleanly: pending messages are taken,
the summary written, the counts checked. A write error (a full disk, a file-size limit)
stops the recording: the bag is made complete in place with what reached the disk
(:func:`ntv_bag.repair.repair`), the report (``--json``) says ``error`` and what the bag
holds, and the exit status is 3.

Usage: ``ros2 run ntv_bag bag_recorder --out BAG [--topics T ...] [--storage S]`` or
``ntv record --out BAG ...`` (the same code).
"""
from collections import defaultdict
import importlib
import sys
import time
from typing import Any

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos

from ntv_bag import node_main, record_options
from ntv_bag.qos import (
    CONTRACT_TOPICS,
    SENSOR_TOPICS,
    default_qos_kind,
    qos_profile,
    to_bag_qos,
)
from ntv_bag.record_options import RecordOptions
from ntv_bag.writer import BagWriter

# Local history of the recorder's subscriptions: only this process's queue (DDS matching
# does not look at it), deep enough that a slow moment of the executor drops nothing.
_SUB_DEPTH = 1000
_DRAIN_S = 2.0


def message_class(msgtype: str):
    """The rclpy message class of ``pkg/msg/Name`` (e.g. ``sensor_msgs.msg.Imu``)."""
    pkg, kind, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ImportError, AttributeError):
        raise ValueError(f'message type {msgtype}: expected an importable {pkg}.{kind}.'
                         f'{name} (is its package built and sourced?)') from None


class BagRecorder(Node):
    """Subscribes to topics as their publishers appear and writes every message to a bag.

    Parameters
    ----------
    bag : BagWriter
        Open writer.
    topics : list of str or None
        Topics to record; None records the contract's topics (qos.CONTRACT_TOPICS).
    discovery_period_s : float
        How often the graph is searched for topics not yet subscribed.
    """

    def __init__(self, bag: BagWriter, topics=None, discovery_period_s: float = 0.5):
        super().__init__('ntv_bag_recorder')
        self.bag = bag
        self.wanted = list(topics) if topics else list(CONTRACT_TOPICS)
        self.received: dict[str, int] = defaultdict(int)
        self.written: dict[str, int] = defaultdict(int)
        self.write_error: OSError | None = None     # the first write that failed (spin_once)
        self._subs = {}
        self.create_timer(discovery_period_s, self.discover)
        # Refresh the on-disk state also while no message comes (metadata.yaml, chunk).
        self.create_timer(bag.flush_every_s or 0.5, bag.flush)
        self._subscribe_contract_topics()
        self.discover()

    def _subscribe_contract_topics(self) -> None:
        """Subscribe at once to the wanted topics whose type the contract fixes.

        Why: waiting for a publisher to show up in discovery loses the first messages of a
        run that starts right away (the first second of a sim_node run); with the
        contract's QoS (sensor data best effort, the rest reliable) the subscription
        matches the contract's publishers as soon as they appear.
        """
        for topic in self.wanted:
            msgtype = CONTRACT_TOPICS.get(topic)
            if msgtype is None or topic in self._subs:
                continue
            sensor = topic in SENSOR_TOPICS
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=_SUB_DEPTH,
                             reliability=(ReliabilityPolicy.BEST_EFFORT if sensor
                                          else ReliabilityPolicy.RELIABLE),
                             durability=DurabilityPolicy.VOLATILE)
            self.bag.add_topic(topic, msgtype, qos=default_qos_kind(topic))
            self._subs[topic] = self.create_subscription(
                message_class(msgtype), topic,
                lambda data, t=topic: self._on_message(t, data), qos, raw=True)

    def _subscription_qos(self, topic: str) -> tuple[QoSProfile, list[Qos]]:
        infos = self.get_publishers_info_by_topic(topic)
        offered = [to_bag_qos(i.qos_profile) for i in infos]
        best_effort = (topic in SENSOR_TOPICS or any(
            i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos))
        latched = bool(infos) and all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=_SUB_DEPTH,
            reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                         else ReliabilityPolicy.RELIABLE),
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                        else DurabilityPolicy.VOLATILE))
        if not offered:
            offered = [qos_profile(default_qos_kind(topic))]
        return qos, offered

    def discover(self) -> None:
        """Subscribe to every wanted topic that now has a publisher and a known type."""
        for topic, types in self.get_topic_names_and_types():
            if topic not in self.wanted or topic in self._subs or not types:
                continue
            expected = CONTRACT_TOPICS.get(topic)
            msgtype = expected if expected in types else types[0]
            if len(types) > 1:
                self.get_logger().warning(f'{topic} has several types {types}; recording '
                                          f'{msgtype}')
            try:
                cls = message_class(msgtype)
                qos, offered = self._subscription_qos(topic)
                self.bag.add_topic(topic, msgtype, qos=offered)
            except ValueError as exc:  # unknown type: record the rest, say so once
                self.get_logger().error(f'not recording {topic}: {exc}')
                self._subs[topic] = None
                continue
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic: self._on_message(t, data), qos, raw=True)
            self.get_logger().info(f'recording {topic} ({msgtype}, '
                                   f'{qos.reliability.name.lower()})')

    def _on_message(self, topic: str, data: bytes) -> None:
        self.received[topic] += 1
        self.bag.write_raw(topic, self.get_clock().now().nanoseconds, data)
        self.written[topic] += 1


def spin_once(executor: SingleThreadedExecutor, node: BagRecorder, timeout_s: float) -> None:
    """One callback; an OSError from any of them (a message written, the periodic flush,
    a topic added at discovery) is the recording's write error: the callbacks write the
    bag and nothing else, and a full disk or a file-size limit that fails one write fails
    the next. The loops of :func:`record` stop at the first."""
    try:
        executor.spin_once(timeout_sec=timeout_s)
    except OSError as exc:
        if node.write_error is None:
            node.write_error = exc


def record(options: RecordOptions, ros_args: list[str] | None = None) -> dict[str, Any]:
    """Record until SIGINT/SIGTERM; return the report (messages written per topic, ...).

    Raises
    ------
    ValueError
        Bad input (e.g. ``--out`` exists), or the bag does not hold what was received.
    """
    if options.out.exists():
        raise ValueError(f'--out {options.out}: expected a path that does not exist, it does')
    with node_main.rclpy_until_signal(ros_args) as stop:
        bag = BagWriter(options.out, options.storage, chunk_bytes=64 * 1024,
                        flush_every_s=options.flush_period_s).open()
        node = BagRecorder(bag, options.topics)
        try:
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            print(f'ntv record: recording to {options.out} ({options.storage})',
                  file=sys.stderr, flush=True)
            while not stop and node.write_error is None:
                spin_once(executor, node, 0.05)
            # Drain: what DDS delivered before the signal is still in the reader queues;
            # until 0.3 s pass without a message, at most _DRAIN_S (publishers that go on
            # publishing never fall quiet)
            quiet_until = time.monotonic() + 0.3
            drain_end = time.monotonic() + _DRAIN_S
            last = sum(node.received.values())
            while node.write_error is None and time.monotonic() < min(quiet_until, drain_end):
                spin_once(executor, node, 0.02)
                now = sum(node.received.values())
                if now != last:
                    last, quiet_until = now, time.monotonic() + 0.3
            if node.write_error is not None:
                fixed = bag.close_after_error()
                return {'bag': str(options.out), 'storage': options.storage,
                        'error': f'writing the bag failed: {node.write_error}; the bag was '
                                 f'made complete with what reached the disk',
                        'messages': fixed['messages'], 'received': dict(node.received),
                        'repair': fixed, 'subscribed': sorted(
                            t for t, s in node._subs.items() if s is not None)}
            received = dict(node.received)
            written = bag.close(expected=received)
            return {'bag': str(options.out), 'storage': options.storage, 'messages': written,
                    'received': received, 'subscribed': sorted(
                        t for t, s in node._subs.items() if s is not None)}
        finally:
            node.destroy_node()


def main(argv: list[str] | None = None) -> int:
    """Console script ``bag_recorder``; ROS arguments (``--ros-args ...``) pass to rclpy."""
    return node_main.report_main(
        'bag_recorder', 'ntv record', __doc__.split('\n')[0], record_options.add_arguments,
        lambda args, ros_args: record(RecordOptions.from_args(args), ros_args), argv)


if __name__ == '__main__':
    sys.exit(main())
