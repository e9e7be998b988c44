"""The estimator node's core, without ROS: parameters, input checks, pairing, counting.

``estimator_node`` feeds it from DDS (:meth:`EstimatorCore.on_imu`, :meth:`on_tilt`:
whole messages, or mappings of their fields, with the node's clock) and the offline
closed loop (ntv_control.offline) from the simulator's messages (:meth:`add_imu`,
:meth:`add_tilt`: stamps and values), so both estimate the same samples.

Pairing: the two IMU streams are matched by header stamp; a stamp is estimated as soon
as both IMUs have it, or, when one stream skipped it (its next stamp is already newer),
with that stream's latest earlier sample. theta_d is the latest potentiometer sample at
or before the stamp. One estimate per estimated stamp, carrying that stamp.

Rejected inputs are counted by reason: values outside their physical envelope
(:data:`ntv_bag.input_guard.ENVELOPES`: non-finite, bad quaternion, absurd rate,
acceleration or tilt), an invalid stamp, a stamp far from the stream's relation to the
node's clock (``stamp_ahead``, ``stamp_behind``: :class:`~ntv_bag.input_guard.StampGate`;
it never becomes the reference), stamps that go backwards or repeat (per stream), a
partner stream that is stale (its newest sample older than ``stale_timeout_s`` before the
stamp), and samples that arrive after their stamp was already estimated. When a stream's
clock really moved (the gate re-anchors it: a restarted source) or time went back with
the node's clock (a looped replay), the pairing and the filter start again (``restarts``),
so no single message can stop the estimator; the messages the gates refused in the
moments before, while the move was not yet confirmed or the node's clock not yet moved,
are estimated then (``recovered``), so a restart loses no sample. A
recording read offline (``ntv_ingest.samples``) is checked against the same envelopes.
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_bag.input_guard import (
    ENVELOPES,
    InputParams,
    StampGate,
    admit_message,
    imu_quantities,
    is_mapping,
    out_of_envelope,
)
from ntv_bag.input_guard import get_field as msg_field
from ntv_bag.params import check_ranges, param
from ntv_bag.stamps import seconds_ns
from ntv_estimation.errors import ConfigError
from ntv_estimation.pipeline import EstimatorConfig, OnlineEstimator, OnlineSample
from ntv_sim.vehicle import Vehicle
from ntv_sim.vehicle import load as load_vehicle

Array = npt.NDArray[np.float64]
Ready = list[tuple[int, OnlineSample]]      # (stamp ns, estimate) of the stamps now done


@dataclass(frozen=True)
class NodeParams:
    """The estimator's parameters, one ROS parameter each (validated on construction)."""

    method: str = param('kalman', "estimator: 'kalman' (default) or 'paper' (3 Hz low-pass)")
    geometry: str = param(
        'exact', "lever arms: 'exact' (simulator geometry) or 'paper' (as printed)")
    mass_centre: str = param('exact', "(10)-(11): 'exact' or 'paper' two-mass approximation")
    side_lever: str = param(
        'l_ob', "side-wheel pitch lever in (F7), (F8), (F11): 'l_ob' or 'l_c'")
    frame_id: str = param('base_link', 'frame_id of the published GroundForces')
    vehicle_file: str = param('', "vehicle file (geometry, IMU mounting, potentiometer "
                                  "calibration, IMU rate); empty: the paper's IPM tables")
    cutoff_hz: float = param(
        3.0, 'Hz, low-pass cutoff of the paper method (seed 000: 3 Hz)', 0.1, 20.0)
    a_y_min_mps2: float = param(
        0.5, 'm/s^2, vertical specific force below which all forces are zero', 0.01, 9.0)
    stale_timeout_s: float = param(
        0.2, 's, a partner stream older than this rejects the sample', 0.01, 10.0)

    def __post_init__(self) -> None:
        check_ranges(self, ConfigError)
        if not self.frame_id:
            raise ConfigError('frame_id must not be empty')
        self.estimator_config(self.load_vehicle())    # validates method, geometry, the file

    def load_vehicle(self) -> Vehicle:
        try:
            return load_vehicle(self.vehicle_file or None)
        except ValueError as exc:
            raise ConfigError(f'vehicle_file: {exc}') from None

    def estimator_config(self, vehicle: Vehicle) -> EstimatorConfig:
        """The estimator's configuration; its filters are designed for the IMU rate of
        the vehicle file."""
        return EstimatorConfig(method=self.method, geometry=self.geometry,
                               mass_centre=self.mass_centre, side_lever=self.side_lever,
                               cutoff_hz=self.cutoff_hz, rate_hz=vehicle.rate_hz,
                               a_y_min_mps2=self.a_y_min_mps2)


_IMU_FIELDS = (('orientation', 'xyzw'), ('angular_velocity', 'xyz'),
               ('linear_acceleration', 'xyz'))


def imu_row(msg: Any) -> Array:
    """A sensor_msgs/Imu (the message, or its fields as a mapping) as the estimator's
    (10,) row [qx, qy, qz, qw, wx, wy, wz, fx, fy, fz] (``get_field`` per field, without
    parsing a path each time)."""
    values: list[Any] = []
    mapping = is_mapping(msg)
    for name, axes in _IMU_FIELDS:
        part = msg[name] if mapping else getattr(msg, name)
        if is_mapping(part):
            values += [part[c] for c in axes]
        else:
            values += [getattr(part, c) for c in axes]
    return np.array(values, dtype=float)


def tilt_value(names: list[str], positions: list[float]) -> float | None:
    """theta_d of a potentiometer JointState: the position of ``tilt_joint``, else the
    first (None when there is none)."""
    k = names.index('tilt_joint') if 'tilt_joint' in names else 0
    if k >= len(positions):
        return None
    try:
        return float(positions[k])
    except (TypeError, ValueError):
        return math.nan


_IMU_LIMITS = ENVELOPES['/ntv/imu/chassis']
# (first index, last index + 1, lo^2, hi^2) of each enveloped norm, with a margin of 1e-9
# that covers the rounding of a sum of squares against input_guard.norms' chain of hypot
# (a bound of 0 holds for every finite row: -1)
_IMU_INSIDE = tuple(
    (i, j, (lim.lo * (1 + 1e-9)) ** 2 if lim.lo > 0 else -1.0, (lim.hi * (1 - 1e-9)) ** 2)
    for (i, j), lim in zip(((0, 4), (4, 7), (7, 10)),
                           (_IMU_LIMITS['orientation_norm'],
                            _IMU_LIMITS['angular_velocity_norm'],
                            _IMU_LIMITS['linear_acceleration_norm'])))
_TILT_LIMIT = ENVELOPES['/ntv/tilt/potentiometer']['position']


def imu_reason(row: Array) -> str | None:
    """Reason to reject an IMU row by its envelope (:data:`ENVELOPES`), or None.

    A row well inside every bound is accepted from its sums of squares (~2 us); any
    other goes through :func:`out_of_envelope` (~100 us), so the verdict is its verdict.
    """
    v = row.tolist() if isinstance(row, np.ndarray) and row.shape == (10,) else None
    if v is not None:
        for i, j, lo2, hi2 in _IMU_INSIDE:
            ss = 0.0
            for x in v[i:j]:
                ss += x * x
            if not lo2 < ss < hi2:                # False for NaN and inf
                break
        else:
            return None
    return out_of_envelope('/ntv/imu/chassis', imu_quantities(row))


STREAMS = {'chassis': '/ntv/imu/chassis', 'body': '/ntv/imu/body',
           'tilt': '/ntv/tilt/potentiometer'}
STREAM_ORDER = {name: i for i, name in enumerate(STREAMS)}    # of samples at one stamp


class EstimatorCore:
    """Pairing, validation and counting of the input streams (stamps in ns)."""

    def __init__(self, params: NodeParams, inputs: InputParams | None = None) -> None:
        self.params = params
        self.rejected: Counter[str] = Counter()
        self.status_counts: Counter[int] = Counter()
        self.received = 0
        self.published = 0
        self.restarts = 0
        self.time_jumps: list[str] = []     # one line per jump back (the node logs them)
        self._stale_ns = seconds_ns(params.stale_timeout_s)
        self._tolerance_s = tolerance = (inputs or InputParams()).stamp_tolerance_s
        self._gates = {s: StampGate(tolerance) for s in STREAMS}
        # per stream, the messages its gate refused since it last let one in
        self._held: dict[str, deque[tuple[int, Any, str]]] = {
            s: deque(maxlen=StampGate.CONFIRM) for s in STREAMS}
        self.recovered = 0                  # refused at first, estimated at a restart
        vehicle = params.load_vehicle()
        self.estimator = OnlineEstimator(params.estimator_config(vehicle), vehicle)
        self._start()

    def _start(self) -> None:
        """The pairing and the filter from scratch (at start, and when a clock moved)."""
        self.estimator.reset()
        self._last_stamp = {'chassis': -1, 'body': -1, 'tilt': -1}
        self._hist: dict[str, deque[tuple[int, Array]]] = {
            'chassis': deque(maxlen=64), 'body': deque(maxlen=64)}
        self._tilt: deque[tuple[int, float]] = deque(maxlen=64)
        self._pending: dict[int, dict[str, Array]] = {}
        self._done = -1

    # -- whole messages, with the node's clock (estimator_node) ------------------------
    def on_imu(self, stream: str, msg: Any, now_ns: int) -> Ready:
        """One sensor_msgs/Imu (or a mapping of its fields) of ``stream`` ('chassis',
        'body') received at ``now_ns`` on the node's clock; returns the estimates now
        ready."""
        self.received += 1
        try:
            row = imu_row(msg)
        except (TypeError, ValueError, KeyError, AttributeError, OverflowError):
            row = np.full(10, np.nan)
        if not self._imu_ok(stream, row):
            return []
        return self._admit(stream, msg, now_ns, row)

    def on_tilt(self, msg: Any, now_ns: int) -> Ready:
        """One potentiometer sensor_msgs/JointState (or a mapping of its fields)."""
        self.received += 1
        try:
            names, positions = list(msg_field(msg, 'name')), list(msg_field(msg, 'position'))
        except (TypeError, KeyError, AttributeError):
            names, positions = [], []
        v = self._tilt_ok(names, positions)
        if v is None:
            return []
        return self._admit('tilt', msg, now_ns, v)

    def _admit(self, stream: str, msg: Any, now_ns: int, value: Array | float) -> Ready:
        """The estimates ready after the message (its values checked) passes its stream's
        gate and the pairing; a restart when the gate re-anchors or time jumped back."""
        stamp, reset, refused = admit_message(self._gates[stream], stream, msg, now_ns,
                                              self.rejected)
        if stamp is None:
            return []
        if refused:
            self._held[stream].append((stamp, value, refused))
            return []
        jumped = self._last_stamp[stream] - stamp > seconds_ns(self._tolerance_s)
        if reset or jumped:
            if jumped and not reset:
                # The node's clock went back with the stamps (the gate let it in): a
                # looped replay with --clock, a restarted simulator on sim time. Without
                # this every sample would be "not increasing" until the stamps pass the
                # old ones (as robot_localization resets its filter on a jump back of ROS
                # time).
                self.time_jumps.append(
                    f'time jumped back {(self._last_stamp[stream] - stamp) * 1e-9:.3f} s '
                    f'on {STREAMS[stream]} (to {stamp * 1e-9:.3f} s): estimator state reset')
            self.restarts += 1
            self._gates = {s: StampGate(self._tolerance_s) for s in STREAMS}
            self._gates[stream].admit(stamp, now_ns)
            return self._restart(stream, stamp, value)
        return self._replay_held([stream], stamp) + self._add(stream, stamp, value)

    def _restart(self, stream: str, stamp: int, value: Array | float) -> Ready:
        """Start the pairing and the filter again at ``stamp`` of ``stream``, first with the
        messages of every stream that the gates refused in the last ``tolerance`` before
        it. They are the new clock's first samples: its /clock tick came after them (a
        loaded node takes messages before the tick that moved its clock), or the gate
        waited for ``StampGate.CONFIRM`` of them before it believed the move; without them
        each restart lost up to 10 samples of every stream."""
        self._start()
        return self._replay_held(list(STREAMS), stamp) + self._add(stream, stamp, value)

    def _replay_held(self, streams: list[str], stamp: int) -> Ready:
        """Estimate, in stamp order, the refused messages of ``streams`` from the last
        tolerance before ``stamp`` that are newer than their stream's last sample (at a
        restart; when the node's clock caught up with a source that had jumped ahead);
        forget the rest."""
        if not any(self._held[name] for name in streams):
            return []                  # the common case: nothing was refused
        window = seconds_ns(self._tolerance_s)
        held = sorted(((s, name, v, reason) for name in streams
                       for s, v, reason in self._held[name] if stamp - window <= s < stamp),
                      key=lambda e: (e[0], STREAM_ORDER[e[1]]))
        ready: Ready = []
        for s, name, v, reason in held:
            if s > self._last_stamp[name]:
                self.rejected.subtract([f'{name}_{reason}'])
                self.recovered += 1
                ready += self._add(name, s, v)
        for name in streams:
            self._held[name].clear()
        if held:
            self.rejected = +self.rejected                 # without the zero counts
        return ready

    def _add(self, stream: str, stamp: int, value: Array | float) -> Ready:
        if stream == 'tilt':
            return self._add_tilt(stamp, float(value))
        assert isinstance(value, np.ndarray)
        return self._add_imu(stream, stamp, value)

    # -- stamps and values (the offline loop; the node after the checks above) --------
    def _imu_ok(self, stream: str, row: Array) -> bool:
        reason = imu_reason(row)
        if reason is not None:
            self.rejected[f'{stream}_{reason}'] += 1
        return reason is None

    def _tilt_ok(self, names: list[str], positions: list[float]) -> float | None:
        """theta_d of the sample if it is within its envelope, else None (counted)."""
        v = tilt_value(names, positions)
        if v is None:
            self.rejected['tilt_empty'] += 1
            return None
        if math.isfinite(v) and _TILT_LIMIT.holds(v):
            return v
        reason = out_of_envelope('/ntv/tilt/potentiometer', {'position': v})
        if reason is not None:
            self.rejected[f'tilt_{reason}'] += 1
            return None
        return v

    def _stamp_ok(self, stream: str, stamp: int) -> bool:
        if stamp <= self._last_stamp[stream]:
            self.rejected[f'{stream}_stamp_not_increasing'] += 1
            return False
        return True

    def add_tilt(self, stamp: int, names: list[str], positions: list[float]) -> Ready:
        """Store one potentiometer sample; returns the estimates now ready (IMU samples
        that were waiting for the theta_d of their own stamp)."""
        v = self._tilt_ok(names, positions)
        return [] if v is None else self._add_tilt(stamp, v)

    def _add_tilt(self, stamp: int, v: float) -> Ready:
        """add_tilt of a sample whose value was checked."""
        if not self._stamp_ok('tilt', stamp):
            return []
        self._last_stamp['tilt'] = stamp
        self._tilt.append((stamp, v))
        return self._flush()

    def add_imu(self, stream: str, stamp: int, row: Array) -> Ready:
        """Store one IMU sample; returns the estimates now ready."""
        if not self._imu_ok(stream, row):
            return []
        return self._add_imu(stream, stamp, row)

    def _add_imu(self, stream: str, stamp: int, row: Array) -> Ready:
        """add_imu of a row that was checked."""
        if not self._stamp_ok(stream, stamp):
            return []
        self._last_stamp[stream] = stamp
        if stamp <= self._done:
            self.rejected[f'{stream}_late'] += 1
            return []
        self._hist[stream].append((stamp, row))
        self._pending.setdefault(stamp, {})[stream] = row
        return self._flush()

    def _latest_before(self, stream: str, stamp: int) -> tuple[int, Array] | None:
        best = None
        for s, r in self._hist[stream]:
            if s <= stamp:
                best = (s, r)
        return best

    def _flush(self) -> Ready:
        out = []
        for stamp in sorted(self._pending):
            have = self._pending[stamp]
            if len(have) < 2:
                other = 'body' if 'chassis' in have else 'chassis'
                if self._last_stamp[other] < stamp:
                    # the partner may still bring this stamp: wait, until this stream is
                    # stale_timeout_s ahead of it (then the partner is stale, or dead)
                    mine = 'chassis' if other == 'body' else 'body'
                    if self._last_stamp[mine] - stamp <= self._stale_ns:
                        break
                held = self._latest_before(other, stamp)
                if held is None or stamp - held[0] > self._stale_ns:
                    del self._pending[stamp]
                    self._done = max(self._done, stamp)
                    self.rejected[f'stale_{other}'] += 1
                    continue
                have = dict(have)
                have[other] = held[1]
            if self._last_stamp['tilt'] < stamp:
                # pair by stamp: theta_d of this very sample may still be on its way; wait
                # for it until the IMUs are stale_timeout_s ahead (then use the latest)
                newest = max(self._last_stamp['chassis'], self._last_stamp['body'])
                if newest - stamp <= self._stale_ns:
                    break
            del self._pending[stamp]
            self._done = max(self._done, stamp)
            tilt = None
            for s, v in reversed(self._tilt):           # stamps increase: the latest
                if s <= stamp:                           # at or before the stamp
                    tilt = (s, v)
                    break
            if tilt is None and self._tilt:
                tilt = self._tilt[0]
            if tilt is None or abs(stamp - tilt[0]) > self._stale_ns:
                self.rejected['stale_tilt'] += 1
                continue
            sample = self.estimator.step(stamp * 1e-9, have['chassis'], have['body'], tilt[1])
            out.append((stamp, sample))
        return out
