"""What a node takes from the graph: physical envelopes, the stamp gate, input health.

Plain Python (no rclpy): the node cores call it with the fields of a message (a message
object or a mapping of its fields) and the node's clock, so unit and property tests drive
exactly what the nodes run.

* :data:`ENVELOPES`: for each contract topic a node reads, the physical bound of every
  number it uses, declared once here with its unit and where it comes from. A value
  outside (or not finite) is rejected and counted, never raised (:func:`out_of_envelope`
  for one message in a node, :func:`envelope_reasons` for a recording read offline by
  ``ntv_ingest``: both reject the same samples for the same reason).
* :class:`StampGate`, one per input stream: a stamp far ahead of or behind the stream's
  own relation to the node's clock is rejected without becoming the reference; a stream
  whose clock really moved (a restarted source) is re-anchored after ``CONFIRM``
  consistent samples, and the caller then forgets that stream's state.
* :class:`InputHealth`: the level a node reports on ``/diagnostics``, judged from the
  node's own (steady) clock, so a dead publisher is seen although no message says so.

Levels (every node, ``/diagnostics``):

=======  ================================================================================
OK       every input seen within ``stale_warn_s``; at most ``max_reject_fraction`` of the
         messages since the last report rejected
WARN     an input not seen for more than ``stale_warn_s`` (named in the message), or more
         than ``max_reject_fraction`` rejected since the last report, or the node's own
         reason (the controller's safe hold, a singular estimate, ...)
ERROR    an input not seen for more than ``stale_error_s`` (named), or the node's own
         reason (the simulator left what its model represents)
=======  ================================================================================

Before its first message an input is judged from the node's start. The thresholds are
the parameters of :class:`InputParams`, the same in every node.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, MutableMapping
from dataclasses import dataclass
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_bag.params import check_ranges, param
from ntv_bag.stamps import NS_PER_S

OK, WARN, ERROR = 0, 1, 2            # diagnostic_msgs/DiagnosticStatus levels
LEVEL_NAMES = ('OK', 'WARN', 'ERROR')


@dataclass(frozen=True)
class InputParams:
    """How a node judges its inputs: one ROS parameter each, in every node."""

    stamp_tolerance_s: float = param(
        1.0, "s, a stamp this far from its stream's relation to the node clock is rejected",
        0.01, 3600.0)
    stale_warn_s: float = param(0.5, 's without a message on an input before WARN',
                                0.05, 600.0, runtime=True)
    stale_error_s: float = param(2.0, 's without a message on an input before ERROR',
                                 0.05, 600.0, runtime=True)
    max_reject_fraction: float = param(
        0.1, 'share of rejected messages between two reports above which WARN', 0.0, 1.0,
        runtime=True)

    def __post_init__(self) -> None:
        check_ranges(self, ValueError)
        if self.stale_warn_s > self.stale_error_s:
            raise ValueError(f'stale_warn_s must be <= stale_error_s, got '
                             f'{self.stale_warn_s} > {self.stale_error_s}')


@dataclass(frozen=True)
class Limit:
    """The physical range of one quantity of a message."""

    lo: float
    hi: float
    unit: str
    why: str                          # provenance of the bound
    reason: str = 'out_of_envelope'   # the rejection counter's name

    def holds(self, value: float) -> bool:
        return self.lo <= value <= self.hi          # False for NaN


_IMU = {
    'orientation_norm': Limit(
        0.5, 1.5, '1', 'a unit quaternion up to rounding; far from 1 it is no rotation',
        'bad_quaternion'),
    'angular_velocity_norm': Limit(
        0.0, 20.0, 'rad/s', 'assumed: 4x the 3DM-GX1 range (+/-300 deg/s = 5.2 rad/s, '
        'ntv_sim data/sensors.yaml); a vehicle tumbling in a crash turns at a few rad/s',
        'absurd_rate'),
    'linear_acceleration_norm': Limit(
        0.0, 150.0, 'm/s^2', 'assumed: 15 g, 3x the 3DM-GX1 range (+/-5 g); a road '
        'vehicle outside a crash stays under 2 g', 'absurd_accel'),
}
_ACCEL = Limit(-150.0, 150.0, 'm/s^2', 'as the IMU specific force it is estimated from',
               'absurd_accel')

ENVELOPES: dict[str, dict[str, Limit]] = {
    '/ntv/imu/chassis': _IMU,
    '/ntv/imu/body': _IMU,
    '/ntv/tilt/potentiometer': {'position': Limit(
        -1.0, 1.0, 'rad', 'assumed: the tilt limiters stop at 0.35 rad (ipm.yaml '
        'tilt_limit_rad); 1 rad leaves room for a miscalibrated potentiometer', 'absurd')},
    '/ntv/steering': {'position': Limit(
        -1.0, 1.0, 'rad', 'assumed: 57 deg, beyond the steering lock of a road vehicle '
        '(about 45 deg); keeps tan(delta) below 1.6', 'absurd')},
    '/ntv/odom': {'speed': Limit(
        -70.0, 70.0, 'm/s', 'assumed: 250 km/h, beyond any narrow tilting vehicle (the IPM '
        'rolls over on the slalom far below it)', 'absurd_speed'),
        'orientation_norm': _IMU['orientation_norm']},      # the pose, read offline
    '/ntv/ground_forces': {'acceleration_y': _ACCEL, 'acceleration_z': _ACCEL},
    '/ntv/tilt/command': {'torque': Limit(
        -3000.0, 3000.0, 'N m', "3x the tilt motor's limit (ntv_sim.ipm_sim.TiltMotor, "
        '1000 N m): beyond, it is not a command', 'absurd')},
}


def envelope_reasons(topic: str, quantities: Mapping[str, Any]) -> list[str]:
    """Per sample, why it is rejected on ``topic`` ('' to keep it): ``non_finite`` when a
    quantity is no finite number, else the reason of the first limit (in the order
    :data:`ENVELOPES` declares them) not held. ``quantities``: name -> one value (a
    message online) or one value per sample (a recording offline, ``ntv_ingest``)."""
    limits = ENVELOPES[topic]
    cols = {name: _floats(v) for name, v in quantities.items()}
    n = max((c.size for c in cols.values()), default=0)
    reasons = [''] * n
    with np.errstate(invalid='ignore'):
        finite = np.ones(n, bool)
        for c in cols.values():
            finite &= np.isfinite(c)
        tests = [('non_finite', ~finite)] + [
            (lim.reason, ~((cols[name] >= lim.lo) & (cols[name] <= lim.hi)))
            for name, lim in limits.items() if name in cols]
    for reason, bad in tests:
        for i in np.flatnonzero(bad):
            reasons[i] = reasons[i] or reason
    return reasons


def out_of_envelope(topic: str, values: Mapping[str, Any]) -> str | None:
    """Why the quantities ``values`` of one message on ``topic`` are rejected, or None
    (:func:`envelope_reasons` of one sample)."""
    return envelope_reasons(topic, values)[0] or None


def _floats(value: Any) -> npt.NDArray[np.float64]:
    """A value or a sequence as a float array; what is no number becomes NaN."""
    try:
        return np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        return np.array([math.nan])


def norms(rows: Any) -> npt.NDArray[np.float64]:
    """The Euclidean norm of each row (no overflow for a huge finite row); NaN for a row
    with a value that is not finite."""
    r = np.asarray(rows, dtype=float)
    r = r.reshape(-1, r.shape[-1] if r.ndim else 1)
    n = np.abs(r[:, 0])
    for k in range(1, r.shape[1]):
        n = np.hypot(n, r[:, k])
    return np.where(np.isfinite(r).all(axis=1), n, math.nan)


def imu_quantities(rows: Any) -> dict[str, npt.NDArray[np.float64]]:
    """The enveloped quantities of (N, 10) IMU rows [qx, qy, qz, qw, wx, wy, wz, fx, fy,
    fz]: the norms of orientation, angular velocity and specific force."""
    r = np.asarray(rows, dtype=float).reshape(-1, 10)
    return {'orientation_norm': norms(r[:, :4]), 'angular_velocity_norm': norms(r[:, 4:7]),
            'linear_acceleration_norm': norms(r[:, 7:10])}


_MAPPING_BY_TYPE: dict[type, bool] = {}


def is_mapping(value: Any) -> bool:
    """``isinstance(value, Mapping)``, remembered per type: the ABC check costs ~0.3 us,
    and a node asks it for every field of every message."""
    kind = type(value)
    known = _MAPPING_BY_TYPE.get(kind)
    if known is None:
        known = _MAPPING_BY_TYPE[kind] = isinstance(value, Mapping)
    return known


def get_field(msg: Any, path: str) -> Any:
    """A field of a message object or of a mapping of its fields: ``'twist.twist.linear.x'``."""
    for name in path.split('.'):
        msg = msg[name] if is_mapping(msg) else getattr(msg, name)
    return msg


def stamp_of(msg: Any) -> int | None:
    """The header stamp in ns, or None when it is no valid ``builtin_interfaces/Time``
    (a negative ``sec``, ``nanosec`` outside [0, 1e9), not integers)."""
    try:
        stamp = get_field(msg, 'header.stamp')
        sec = get_field(stamp, 'sec')
        nanosec = get_field(stamp, 'nanosec')
    except (KeyError, AttributeError, TypeError):
        return None
    if isinstance(sec, bool) or isinstance(nanosec, bool):
        return None
    if not (isinstance(sec, int) and isinstance(nanosec, int)):
        return None
    if sec < 0 or not 0 <= nanosec < NS_PER_S:
        return None
    return sec * NS_PER_S + nanosec


@dataclass(frozen=True)
class Admission:
    """What :meth:`StampGate.admit` decided about one stamp."""

    accepted: bool
    reason: str | None = None        # why it was rejected
    reset: bool = False              # accepted as the stream's new reference: forget its state


_ACCEPT = Admission(True)


class StampGate:
    """Stamps of one stream against the node's clock (ns).

    The reference is the offset stamp - clock of the stream's newest accepted sample; it
    follows every accepted sample, so a drifting or faster clock (a replay at ``--rate``,
    a sender's clock 0.5 % fast) is tracked. A stamp whose offset is ahead of the
    reference by more than ``tolerance_s`` is rejected (``stamp_ahead``) and leaves the
    reference as it was; so is one behind it that is no newer than the stream's newest
    (``stamp_behind``). A newer stamp behind the reference is taken: the stream was
    silent or slowed for longer than the tolerance (a paused simulator, a lockstep wait
    for a lost message), which a stamp can show only after the node's clock went on. A
    stamp no newer than the newest, within the tolerance, is let through (the caller
    judges the order). ``CONFIRM`` departures in a row that agree with each
    other (increasing stamps, offsets within the tolerance) mean the source's clock moved
    -- a restarted simulator, a first sample that was the bad one -- and become the new
    reference (:attr:`Admission.reset`).
    """

    CONFIRM = 10            # 0.1 s of a 100 Hz stream, 0.2 s of the 50 Hz odometry

    def __init__(self, tolerance_s: float) -> None:
        if not (math.isfinite(tolerance_s) and tolerance_s > 0):
            raise ValueError(f'stamp tolerance must be > 0 s, got {tolerance_s}')
        self.tol_ns = int(round(tolerance_s * NS_PER_S))
        self._offset: int | None = None
        self._newest = 0
        self._run: list[tuple[int, int]] = []     # departures in a row: (stamp, offset)

    def admit(self, stamp_ns: int, now_ns: int) -> Admission:
        offset = stamp_ns - now_ns
        if self._offset is None:
            self._anchor(stamp_ns, offset)
            return _ACCEPT
        ahead = offset - self._offset > self.tol_ns
        behind = self._offset - offset > self.tol_ns
        if not ahead and stamp_ns > self._newest:
            self._anchor(stamp_ns, offset)
            return _ACCEPT
        if self._run:
            last_stamp, last_offset = self._run[-1]
            if stamp_ns <= last_stamp or abs(offset - last_offset) > self.tol_ns:
                self._run.clear()
        self._run.append((stamp_ns, offset))
        if len(self._run) >= self.CONFIRM:
            self._anchor(stamp_ns, offset)
            return Admission(True, reset=True)
        if ahead:
            return Admission(False, 'stamp_ahead')
        if behind:
            return Admission(False, 'stamp_behind')
        return _ACCEPT

    def _anchor(self, stamp_ns: int, offset: int) -> None:
        self._offset = offset
        self._newest = stamp_ns
        self._run.clear()


def admit_message(gate: StampGate, stream: str, msg: Any, now_ns: int,
                  rejected: MutableMapping[str, int]) -> tuple[int | None, bool, str | None]:
    """A node's stamp check of one message: its stamp (None if it has no valid one);
    whether ``gate`` took it as the stream's new reference (the caller then forgets what
    it kept of the stream); and why the gate refused it (None: accepted). A refusal is
    counted in ``rejected`` (``<stream>_stamp_invalid``, ``<stream>_<gate's reason>``)."""
    stamp = stamp_of(msg)
    if stamp is None:
        rejected[f'{stream}_stamp_invalid'] += 1
        return None, False, 'stamp_invalid'
    verdict = gate.admit(stamp, now_ns)
    if not verdict.accepted:
        rejected[f'{stream}_{verdict.reason}'] += 1
        return stamp, False, str(verdict.reason)
    return stamp, verdict.reset, None


@dataclass(frozen=True)
class Health:
    """One report: level, a one-line message, the inputs that are stale."""

    level: int
    message: str
    stale: tuple[str, ...] = ()


class InputHealth:
    """The level of a node from its inputs' arrival times on its own steady clock (s)
    and its accept/reject counts (see the module docstring for the levels)."""

    def __init__(self, topics: Iterable[str], params: InputParams, start_s: float) -> None:
        self.params = params           # replaced when ros2 param set changes a threshold
        self.last_seen = dict.fromkeys(topics, start_s)
        self.seen: set[str] = set()
        self._counts = (0, 0)          # received, rejected at the previous report

    def received(self, topic: str, now_s: float) -> None:
        """A message on ``topic`` arrived (accepted or not)."""
        self.last_seen[topic] = now_s
        self.seen.add(topic)

    def silent_for(self, now_s: float) -> dict[str, float]:
        """Seconds since each input was last seen (since the start before its first)."""
        return {t: now_s - s for t, s in self.last_seen.items()}

    def stale(self, now_s: float, after_s: float) -> tuple[str, ...]:
        """The inputs not seen for more than ``after_s``."""
        return tuple(t for t, d in self.silent_for(now_s).items() if d > after_s)

    def report(self, now_s: float, received: int, rejected: int) -> Health:
        """The level now; ``received``, ``rejected``: the node's message totals so far
        (the rejected share is taken over the messages since the previous report)."""
        n = received - self._counts[0]
        n_rej = rejected - self._counts[1]
        self._counts = (received, rejected)
        p = self.params
        errors = self.stale(now_s, p.stale_error_s)
        warns = self.stale(now_s, p.stale_warn_s)

        def named(topics: tuple[str, ...]) -> str:
            return ', '.join(f'{t} {"never received" if t not in self.seen else "silent"} '
                             f'{now_s - self.last_seen[t]:.1f} s' for t in topics)
        if errors:
            rest = tuple(t for t in warns if t not in errors)
            return Health(ERROR, f'no input: {named(errors)}'
                          + (f'; stale input: {named(rest)}' if rest else ''), warns)
        if warns:
            return Health(WARN, f'stale input: {named(warns)}', warns)
        if n > 0 and n_rej / n > p.max_reject_fraction:
            return Health(WARN, f'rejected {n_rej} of the last {n} messages '
                                f'(more than {p.max_reject_fraction:.0%})')
        return Health(OK, 'inputs fresh')
