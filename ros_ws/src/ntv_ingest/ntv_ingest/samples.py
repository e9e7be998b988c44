"""Messages -> arrays, with the bad samples rejected and counted as the online node does.

A sample is rejected, with one reason (the first that applies), when
- ``joint_missing``: a JointState without the joint (or without its position);
- ``non_finite``: a value used is NaN or Inf;
- a quantity is outside its topic's physical envelope, the one the nodes apply
  (:data:`ntv_bag.input_guard.ENVELOPES`, :func:`~ntv_bag.input_guard.envelope_reasons`):
  ``bad_quaternion`` (an orientation's norm outside [0.5, 1.5], an all-zero quaternion
  too: REP 145's "no orientation"), ``absurd_rate``, ``absurd_accel`` (IMU),
  ``absurd`` (potentiometer, steering), ``absurd_speed`` (odometry);
- ``duplicate_stamp``, ``stamp_out_of_order``: in arrival order, the samples kept are the
  longest run of strictly increasing stamps (so one stamp far in the future costs one
  sample, not every sample until time catches up); each other sample is a duplicate
  when a kept sample has its stamp, else out of order.

Offline and online reject the same samples by value. Where the two differ: the node
sees one sample at a time and judges a stamp against its own clock (a stamp far from it
is rejected, :class:`ntv_bag.input_guard.StampGate`; one not newer than the stream's
last is dropped), and it reads a JointState's ``tilt_joint``, else its first joint
(here: ``--tilt-joint``, else ``tilt_joint``, else the only joint).

Stamps are integer nanoseconds: the header stamp when the topic sets them (any nonzero
header stamp), else the bag's log time.
"""
from __future__ import annotations

from bisect import bisect_left
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_bag.input_guard import envelope_reasons, imu_quantities, norms
from ntv_bag.stamps import header_ns
from ntv_ingest import topics
from ntv_ingest.errors import TopicError

Array = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Message = tuple[int, Any]               # (log time ns, message), as load_topics gives

# Column layout of each kind of stream.
IMU_COLUMNS = ('qx', 'qy', 'qz', 'qw', 'wx', 'wy', 'wz', 'fx', 'fy', 'fz')
ODOM_COLUMNS = ('x', 'y', 'qx', 'qy', 'qz', 'qw', 'speed', 'yaw_rate')


@dataclass(frozen=True)
class Samples:
    """The kept samples of one contract topic, in increasing stamp order."""

    topic: str                       # contract topic
    source: str                      # bag topic it was read from
    count: int                       # messages on the bag topic
    stamp_ns: IntArray               # (M,) kept samples
    values: Array                    # (M, columns)
    rejected: dict[str, int]         # reason -> samples
    stamp_source: str                # 'header' or 'log_time'
    stamp_minus_log_time_ns: float | None   # median over the messages (header stamps only)


def _imu_rows(msgs: list[Message]) -> Array:
    return np.array([[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w,
                      m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z,
                      m.linear_acceleration.x, m.linear_acceleration.y,
                      m.linear_acceleration.z] for _, m in msgs], dtype=float).reshape(-1, 10)


def _odom_rows(msgs: list[Message]) -> Array:
    return np.array([[m.pose.pose.position.x, m.pose.pose.position.y,
                      m.pose.pose.orientation.x, m.pose.pose.orientation.y,
                      m.pose.pose.orientation.z, m.pose.pose.orientation.w,
                      m.twist.twist.linear.x, m.twist.twist.angular.z]
                     for _, m in msgs], dtype=float).reshape(-1, 8)


def first_of(*reasons: list[str]) -> list[str]:
    """Per sample the first non-empty reason of the lists (each one per sample)."""
    return [next((r for r in rs if r), '') for rs in zip(*reasons)]


def check_odom(rows: Array) -> list[str]:
    """Reason to reject each odometry row (``ODOM_COLUMNS``): a value not finite, the
    speed or the pose's orientation outside the envelope."""
    finite = [''] * rows.shape[0]
    for i in np.flatnonzero(~np.isfinite(rows).all(axis=1)):
        finite[i] = 'non_finite'
    return first_of(finite, envelope_reasons(topics.ODOM, {
        'speed': rows[:, 6], 'orientation_norm': norms(rows[:, 2:6])}))


def choose_joint(topic: str, source: str, msgs: list[Message], asked: str | None) -> str | None:
    """The joint name a JointState topic is read by (None: the messages name no joint
    and hold one position each, which is then the reading)."""
    names = sorted({n for _, m in msgs for n in m.name})
    if asked is not None:
        if asked not in names:
            raise TopicError(f'{source} (read as {topic}): no joint {asked!r} in its messages '
                             f'(joints: {", ".join(names) or "none"})')
        return asked
    default = topics.DEFAULT_JOINTS[topic]
    if default in names or len(names) == 1:
        return default if default in names else names[0]
    if not names:
        return None
    option = '--tilt-joint' if topic == topics.POT else '--steering-joint'
    raise TopicError(f'{source} (read as {topic}) holds joints {", ".join(names)}: name the '
                     f'one to read with {option} NAME')


def joint_rows(msgs: list[Message], joint: str | None, topic: str
               ) -> tuple[Array, list[str]]:
    """(N, 1) positions of ``joint`` and the reason to reject each."""
    x = np.full(len(msgs), np.nan)
    missing = np.zeros(len(msgs), bool)
    for i, (_, m) in enumerate(msgs):
        names = list(m.name)
        k = names.index(joint) if joint in names else (0 if joint is None and not names else -1)
        if 0 <= k < len(m.position):
            x[i] = float(m.position[k])
        else:
            missing[i] = True
    return x[:, None], first_of(['joint_missing' if b else '' for b in missing],
                                envelope_reasons(topic, {'position': x}))


def increasing(stamps: IntArray) -> npt.NDArray[np.bool_]:
    """The longest strictly increasing subsequence of ``stamps`` (patience sorting)."""
    n = stamps.size
    keep = np.zeros(n, bool)
    if n == 0 or np.all(np.diff(stamps) > 0):
        keep[:] = True
        return keep
    tail_val: list[int] = []
    tail_idx: list[int] = []
    prev = np.full(n, -1)
    for i, s in enumerate(stamps.tolist()):
        j = bisect_left(tail_val, s)
        if j == len(tail_val):
            tail_val.append(s)
            tail_idx.append(i)
        else:
            tail_val[j], tail_idx[j] = s, i
        prev[i] = tail_idx[j - 1] if j else -1
    i = tail_idx[-1]
    while i >= 0:
        keep[i] = True
        i = prev[i]
    return keep


def read_samples(topic: str, source: str, msgs: list[Message],
                 joint: str | None = None) -> Samples:
    """The messages of one topic (arrival order) -> its kept samples and rejections."""
    log = np.array([t for t, _ in msgs], dtype=np.int64)
    head = np.array([header_ns(m) for _, m in msgs], dtype=np.int64)
    use_header = bool(np.any(head != 0))
    stamps = head if use_header else log
    rows: Array
    if topic in topics.IMU_NAMES:
        rows = _imu_rows(msgs)
        reasons = envelope_reasons(topic, imu_quantities(rows))
    elif topic == topics.ODOM:
        rows = _odom_rows(msgs)
        reasons = check_odom(rows)
    else:
        rows, reasons = joint_rows(msgs, joint, topic)
    ok = np.array([not r for r in reasons], bool)
    valid = np.flatnonzero(ok)
    order_ok = increasing(stamps[valid])
    kept_stamps = set(stamps[valid[order_ok]].tolist())
    for i in valid[~order_ok]:
        reasons[i] = 'duplicate_stamp' if int(stamps[i]) in kept_stamps else 'stamp_out_of_order'
    keep = valid[order_ok]
    offset = float(np.median(head - log)) if use_header and msgs else None
    return Samples(topic, source, len(msgs), stamps[keep], rows[keep],
                   dict(Counter(r for r in reasons if r)),
                   'header' if use_header else 'log_time', offset)
