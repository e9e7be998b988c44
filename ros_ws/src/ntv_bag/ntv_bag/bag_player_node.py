"""Bag player node: publishes a bag on the ROS graph with its original timing.

The CDR bytes of the bag are published as they are (rclpy publishes ``bytes`` raw), so a
replay is bit-identical to the recording. Each topic gets the QoS stored in the bag
(``offered_qos_profiles``; sensor-data for the contract's sensor topics when the bag has
none).

Timing: message i is due at ``T0 + (t_i - t_first) / rate`` on the monotonic clock, an
absolute deadline, so errors never accumulate; the loop sleeps until shortly before the
deadline (``time.sleep`` overshoots by up to a few hundred microseconds) and spins the
rest. ``--clock`` publishes ``rosgraph_msgs/Clock`` on ``/clock`` with the bag time, at
``--clock-rate`` Hz of bag time and at every message, so nodes with ``use_sim_time``
follow the bag.

Usage: ``ros2 run ntv_bag bag_player BAG [--rate R] [--loop] [--clock] [--topics T...]
[--start-offset S]`` or ``ntv replay BAG ...`` (the same code). Exit 0 when done, 2 with a
one-line error on bad input.
"""
import sys
import time
from typing import Any
import warnings

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ntv_bag import node_main, replay_options
from ntv_bag.bag_recorder_node import message_class
from ntv_bag.errors import BagRecoveredWarning
from ntv_bag.qos import default_qos_kind, qos_profile
from ntv_bag.reader import bag_info, read_bag
from ntv_bag.replay_options import ReplayOptions

# Sleep until this long before a deadline, then spin: covers the sleep's overshoot.
_SPIN_S = 0.0015
_CLOCK = '/clock'


def publisher_qos(topic: str, offered: list) -> QoSProfile:
    """The QoS to publish ``topic`` with, from the bag's offered profiles.

    Why the first profile: rosbag2 does the same when all publishers agreed; a mix of
    best-effort and reliable publishers is replayed best effort, which every subscriber
    accepts.
    """
    if not offered:
        offered = [qos_profile(default_qos_kind(topic))]
    first = offered[0]
    best_effort = any(q.reliability.name == 'BEST_EFFORT' for q in offered)
    latched = all(q.durability.name == 'TRANSIENT_LOCAL' for q in offered)
    depth = first.depth if first.history.name == 'KEEP_LAST' and first.depth > 0 else 100
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(depth, 10),
        reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))


def _percentile(values, q):
    if not values:
        return 0.0
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q / 100 * (len(ordered) - 1))))]


def schedule(messages, clock_hz: float | None):
    """Merge messages and /clock ticks into one event list in bag time.

    Parameters
    ----------
    messages : list of (topic, msgtype, t_ns, bytes)
        In time order.
    clock_hz : float or None
        /clock ticks per second of bag time, or None for no /clock.

    Returns
    -------
    list of (t_ns, topic or None, bytes or None)
        ``topic`` None marks a /clock tick at ``t_ns``.
    """
    events = []
    if not messages:
        return events
    t_first, t_last = messages[0][2], messages[-1][2]
    if clock_hz:
        step = int(1e9 / clock_hz)
        ticks = list(range(t_first, t_last + 1, step))
        i = 0
        for topic, _type, t, data in messages:
            while i < len(ticks) and ticks[i] < t:
                events.append((ticks[i], None, None))
                i += 1
            events.append((t, None, None))  # the clock reads t when the message goes out
            events.append((t, topic, data))
            while i < len(ticks) and ticks[i] == t:
                i += 1
    else:
        events = [(t, topic, data) for topic, _type, t, data in messages]
    return events


class BagPlayer(Node):
    """Publishers for a bag's topics (and /clock); :meth:`play` does the timing.
    ``names``: the names each bag topic is published under (remapped)."""

    def __init__(self, connections: dict, clock: bool, names: dict[str, list[str]]):
        super().__init__('ntv_bag_player')
        self.pubs = {}
        for topic, (msgtype, offered) in connections.items():
            self.pubs[topic] = [self.create_publisher(message_class(msgtype), name,
                                                      publisher_qos(name, offered))
                                for name in names[topic]]
        self.clock_pub = None
        if clock:
            from rosgraph_msgs.msg import Clock  # only needed with --clock
            self._clock_cls = Clock
            self.clock_pub = self.create_publisher(
                Clock, _CLOCK, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def wait_for_subscribers(self, count: int, topics: tuple[str, ...],
                             timeout_s: float) -> list[str]:
        """Wait until every publisher has ``count`` matched subscriptions and each of
        ``topics`` (published names, or /clock) one; return those still short."""
        wanted = [(p, count) for pubs in self.pubs.values() for p in pubs]
        by_name = {p.topic_name: p for pubs in self.pubs.values() for p in pubs}
        if self.clock_pub is not None:
            by_name[_CLOCK] = self.clock_pub
        wanted += [(by_name[t], 1) for t in topics]
        deadline = time.monotonic() + timeout_s
        while True:
            short = [p.topic_name for p, n in wanted if p.get_subscription_count() < n]
            if not short or time.monotonic() >= deadline:
                return sorted(set(short))
            time.sleep(0.02)

    def publish_clock(self, t_ns: int) -> None:
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.clock_pub.publish(msg)

    def play(self, events, rate: float, loop: bool, stop: list) -> dict:
        """Publish ``events`` at their deadlines; return counts and lateness statistics."""
        counts = dict.fromkeys(self.pubs, 0)
        clock_count = 0
        lateness = []
        if not events:
            return {'messages': counts, 'clock_ticks': 0, 'loops': 0}
        t_first, t_last = events[0][0], events[-1][0]
        # Between loops one mean message period passes, so the last and the first
        # message of the next pass are not sent at the same instant.
        gap_ns = (t_last - t_first) // max(1, len(events) - 1)
        base = time.monotonic()
        loops = 0
        while not stop:
            for t_ns, topic, data in events:
                deadline = base + (t_ns - t_first) * 1e-9 / rate
                remaining = deadline - time.monotonic()
                if remaining > _SPIN_S:
                    time.sleep(remaining - _SPIN_S)
                while time.monotonic() < deadline:
                    pass
                if stop:
                    break
                lateness.append(time.monotonic() - deadline)
                if topic is None:
                    self.publish_clock(t_ns)
                    clock_count += 1
                else:
                    for pub in self.pubs[topic]:
                        pub.publish(data)
                    counts[topic] += 1
            loops += 1
            if not loop:
                break
            base += (t_last - t_first + gap_ns) * 1e-9 / rate
        late_ms = [x * 1e3 for x in lateness]
        return {'messages': counts, 'clock_ticks': clock_count, 'loops': loops,
                'lateness_ms': {'p50': _percentile(late_ms, 50),
                                'p99': _percentile(late_ms, 99),
                                'max': max(late_ms) if late_ms else 0.0}}


def replay(options: ReplayOptions, ros_args: list[str] | None = None) -> dict[str, Any]:
    """Play the bag; return the report (messages published per topic, lateness, ...).

    Raises
    ------
    ValueError
        Bad input: not a bag, an offset past its end, unknown topic (one-line message).
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always', BagRecoveredWarning)
        messages = list(read_bag(options.bag, options.topics, raw=True))
        info = bag_info(options.bag)
    for w in caught:
        print(f'ntv replay: warning: {w.message}', file=sys.stderr)
    if messages:
        start_ns = messages[0][2] + int(options.start_offset_s * 1e9)
        if start_ns > messages[-1][2]:
            raise ValueError(f'--start-offset {options.start_offset_s} s: expected less than '
                             f'the bag duration {info["duration_s"]:.3f} s')
        messages = [m for m in messages if m[2] >= start_ns]
    wanted = set(options.topics) if options.topics else set(info['topics'])
    connections = {t: (v['type'], v['qos']) for t, v in info['topics'].items() if t in wanted}
    events = schedule(messages, options.clock_rate_hz if options.clock else None)
    names = {t: options.published(t) for t in connections}
    published = {n for ns in names.values() for n in ns} | ({_CLOCK} if options.clock else set())
    unknown = [t for t in options.wait_for if t not in published]
    if unknown:                                    # refused before ROS starts
        raise ValueError(f'--wait-for {unknown[0]}: not a topic this replay publishes '
                         f'({", ".join(sorted(published))})')

    with node_main.rclpy_until_signal(ros_args) as stop:
        node = BagPlayer(connections, options.clock, names)
        try:
            short = node.wait_for_subscribers(options.wait_subscribers, options.wait_for,
                                              options.wait_timeout_s)
            if short:
                print(f'ntv replay: warning: {", ".join(short)} without the subscribers '
                      f'waited for after {options.wait_timeout_s} s; playing anyway',
                      file=sys.stderr)
            if options.delay_s > 0:
                time.sleep(options.delay_s)
            report = node.play(events, options.rate, options.loop, stop)
            # Reliable publishers: give DDS a moment to deliver the last samples before the
            # participant goes away.
            time.sleep(0.2)
        finally:
            node.destroy_node()
    report['bag'] = str(options.bag)
    if options.remap:
        report['remap'] = [f'{src}:={dst}' for src, dst in options.remap]
    return report


def main(argv: list[str] | None = None) -> int:
    """Console script ``bag_player``; ROS arguments (``--ros-args ...``) pass to rclpy."""
    return node_main.report_main(
        'bag_player', 'ntv replay', __doc__.split('\n')[0], replay_options.add_arguments,
        lambda args, ros_args: replay(ReplayOptions.from_args(args), ros_args), argv)


if __name__ == '__main__':
    sys.exit(main())
