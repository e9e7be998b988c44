"""A recording read, checked and conditioned once: ``read_recording(path, options)``.

The path of every stream (``samples`` -> ``timing`` -> ``resample``):

1. the bag topic that is each contract topic (``--remap``/``--map``), type-checked;
2. stamps in integer ns (header stamps when the topic sets them, else log time); bad
   samples rejected and counted per topic and reason (:mod:`ntv_ingest.samples`);
3. the sensor clock fitted to the stamps (:mod:`ntv_ingest.timing`): rate (median
   interval, refined by the fit), jitter, holes; holes up to ``max_bridge_s`` (0.1 s)
   are bridged, a longer one is a :class:`DropoutError` naming topic and time;
4. the constant clock offset of the body IMU behind the chassis IMU estimated and,
   where identifiable, corrected (:mod:`ntv_ingest.clock_offset`);
5. time made relative: ``t0_ns`` (integer ns, the bag's clock) is the first instant
   every gridded stream (both IMUs, potentiometer, steering) has data; the streams are
   resampled onto one uniform grid from there at ``grid_rate_hz`` (default 100 Hz, 10
   model steps of 1 ms) (:mod:`ntv_ingest.resample`). Odometry and truth keep their own
   (de-jittered, relative) times, as :class:`SensorStreams` holds them.

``require`` names the contract topics the caller cannot do without: a missing or broken
one raises; any other topic that is missing or broken is left out (an IMU), zeros
(potentiometer, steering) or empty (odometry), and said so in the report.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_bag.reader import bag_info, load_topics
from ntv_bag.stamps import header_ns
from ntv_ingest import clock_offset, resample, topics
from ntv_ingest.errors import DropoutError, TooShortError, TopicError
from ntv_ingest.options import IngestOptions
from ntv_ingest.samples import Message, Samples, choose_joint, read_samples
from ntv_ingest.timing import SampleClock, fit_clock
from ntv_sim.sensors.models import ImuStream, SensorStreams, rpy_quaternion

Array = npt.NDArray[np.float64]
MIN_KEPT = 10                 # fewer kept samples than this: the stream is unusable


@dataclass(frozen=True)
class Stream:
    samples: Samples
    clock: SampleClock | None     # None when fewer than MIN_KEPT samples were kept


@dataclass(frozen=True)
class BagTopics:
    """The contract topics of a bag, read and checked, before any time is relative."""

    path: Path
    streams: dict[str, Stream]            # contract topics the bag has
    sources: dict[str, str]               # contract topic -> bag topic looked for
    bag_types: dict[str, str]             # every bag topic -> its type
    truth: list[Message] | None
    ref_ns: int                           # the stamp that clock times are relative to

    def other_topics(self) -> list[str]:
        """The bag's topics that no contract topic is read from."""
        used = set(self.sources.values())
        return [t for t in self.bag_types if t not in used]


@dataclass(frozen=True)
class Gap:
    t_s: float                # first missing sample, s from t0
    length_s: float           # missing samples x period
    samples: int


@dataclass(frozen=True)
class TopicReport:
    """What was found and done on one topic."""

    topic: str
    source: str
    count: int
    kept: int
    rejected: dict[str, int]
    rate_hz: float | None
    jitter_p50_s: float | None
    jitter_p99_s: float | None
    stamp_source: str
    stamp_minus_log_time_s: float | None
    gaps: tuple[Gap, ...]
    resampling: str

    @property
    def bridged(self) -> int:
        return sum(g.samples for g in self.gaps)

    def to_json(self) -> dict[str, Any]:
        return {
            'count': self.count, 'rate_hz': self.rate_hz, 'jitter_p50_s': self.jitter_p50_s,
            'jitter_p99_s': self.jitter_p99_s,
            'gaps': [{'t_s': g.t_s, 'length_s': g.length_s, 'samples': g.samples}
                     for g in self.gaps],
            'non_finite': self.rejected.get('non_finite', 0),
            'stamp_minus_log_time_s': self.stamp_minus_log_time_s,
            'source': self.source, 'kept': self.kept, 'rejected': dict(self.rejected),
            'stamp_source': self.stamp_source, 'resampling': self.resampling}


@dataclass(frozen=True)
class ConditioningReport:
    grid_rate_hz: float
    duration_s: float
    topics: dict[str, TopicReport]
    imu_clock_offset: clock_offset.ClockOffset
    missing: dict[str, str]               # contract topic -> why it is absent
    dropped: dict[str, str]               # contract topic -> why it was left out

    def lines(self) -> list[str]:
        """One line per thing conditioned (for a verb's stderr)."""
        out = []
        for r in self.topics.values():
            done = []
            if r.source != r.topic:
                done.append(f'read from {r.source}')
            if r.rejected:
                done.append(f'rejected {_counts(r.rejected)}')
            if r.gaps:
                done.append(f'bridged {len(r.gaps)} hole(s), {r.bridged} sample(s)')
            if r.resampling not in ('none', 'on the grid'):
                done.append(r.resampling)
            if done:
                out.append(f'{r.topic}: ' + '; '.join(done))
        o = self.imu_clock_offset
        if o.corrected and o.offset_s is not None:
            out.append(f'body IMU clock offset {o.offset_s * 1e3:+.2f} ms corrected')
        out += [f'{t}: left out ({why})' for t, why in {**self.missing, **self.dropped}.items()]
        return out


@dataclass(frozen=True)
class Recording:
    """A recording conditioned for the estimator, the verification and the diagnosis."""

    path: Path
    t0_ns: int                            # stamp of streams.t[0], the bag's clock
    streams: SensorStreams
    truth: dict[str, Any] | None          # /ntv/sim/truth when the bag has it
    report: ConditioningReport = field(repr=False)


def _stamp_text(ns: int) -> str:
    sec, nsec = divmod(ns, 1_000_000_000)
    return f'{sec}.{nsec:09d}'


def _counts(c: dict[str, int]) -> str:
    return ', '.join(f'{k} {v}' for k, v in sorted(c.items()))


def open_bag(path: str | Path, options: IngestOptions | None = None) -> BagTopics:
    """Read the contract topics of a bag (remapped, type-checked, bad samples rejected,
    clocks fitted)."""
    options = options or IngestOptions()
    p = Path(path)
    bag_types = {t: str(v['type']) for t, v in bag_info(p)['topics'].items()}
    sources = {t: options.source(t) for t in topics.TYPES}
    for topic, src in sources.items():
        if src in bag_types and bag_types[src] != topics.TYPES[topic]:
            raise TopicError(f'{p}: {src} (read as {topic}) is {bag_types[src]}, expected '
                             f'{topics.TYPES[topic]}')
    present = sorted({src for src in sources.values() if src in bag_types})
    msgs = load_topics(p, topics=present) if present else {}
    samples: dict[str, Samples] = {}
    for topic in topics.MEASURED:
        src = sources[topic]
        if src not in msgs:
            continue
        joint = (choose_joint(topic, src, msgs[src], options.joint(topic))
                 if topic in topics.DEFAULT_JOINTS else None)
        samples[topic] = read_samples(topic, src, msgs[src], joint)
    firsts = [int(s.stamp_ns[0]) for s in samples.values() if s.stamp_ns.size]
    ref = min(firsts) if firsts else 0
    streams = {t: Stream(s, fit_clock((s.stamp_ns - ref).astype(float))
                         if s.stamp_ns.size >= MIN_KEPT else None)
               for t, s in samples.items()}
    return BagTopics(p, streams, sources, bag_types, msgs.get(sources[topics.TRUTH]), ref)


def missing_reason(bag: BagTopics, topic: str) -> str:
    """Why a contract topic is absent, with the bag's candidates when there are any."""
    src = bag.sources[topic]
    said = f'no {src} (read as {topic})' if src != topic else f'no {topic}'
    same = [t for t, ty in bag.bag_types.items()
            if ty == topics.TYPES[topic] and t not in bag.sources.values()]
    if same:
        said += (f'; the bag has {topics.TYPES[topic]} on {", ".join(same)} '
                 f'(read one with --remap FROM:={topic})')
    return said


def stream_problem(stream: Stream, ref_ns: int, max_bridge_s: float) -> str | None:
    """Why a present stream cannot be used (too few valid samples, a long dropout); times
    are said from the recording's first stamp ``ref_ns`` and as the stamp itself."""
    s, c = stream.samples, stream.clock
    if c is None:
        why = f'; rejected {_counts(s.rejected)}' if s.rejected else ''
        return f'{s.source}: {s.stamp_ns.size} valid samples of {s.count}{why}'
    for h in c.holes():
        length = h.count * c.period_ns * 1e-9
        if length > max_bridge_s + 0.5 * c.period_ns * 1e-9:
            t_ns = int(round(c.times_ns(np.array([h.index]))[0]))
            return (f'{s.source}: no sample for {length:.3f} s from t = {t_ns * 1e-9:.3f} s '
                    f'(stamp {_stamp_text(ref_ns + t_ns)}; holes up to {max_bridge_s} s '
                    f'are bridged)')
    return None


def topic_report(stream: Stream, t0_rel_ns: float, resampling: str) -> TopicReport:
    s, c = stream.samples, stream.clock
    offset = None if s.stamp_minus_log_time_ns is None else s.stamp_minus_log_time_ns * 1e-9
    if c is None:
        return TopicReport(s.topic, s.source, s.count, s.stamp_ns.size, s.rejected, None,
                           None, None, s.stamp_source, offset, (), resampling)
    gaps = tuple(Gap(float((c.times_ns(np.array([h.index]))[0] - t0_rel_ns) * 1e-9),
                     h.count * c.period_ns * 1e-9, h.count) for h in c.holes())
    return TopicReport(s.topic, s.source, s.count, s.stamp_ns.size, s.rejected, c.rate_hz,
                       c.jitter_s(50), c.jitter_s(99), s.stamp_source, offset, gaps,
                       resampling)


def _grid(clocks: Iterable[SampleClock], period_ns: int) -> Array:
    """Grid times (ns relative to the bag's reference): where every clock has data."""
    spans = [(c.times_ns(c.index[:1])[0], c.times_ns(c.index[-1:])[0]) for c in clocks]
    start = float(np.round(max(a for a, _ in spans)))
    end = min(b for _, b in spans)
    n = int(np.floor((end - start + 0.5) / period_ns)) + 1
    if n < 2:
        raise TooShortError(f'the streams overlap for {max(end - start, 0) * 1e-9:.3f} s, '
                            f'less than two samples of the {1e9 / period_ns:g} Hz grid')
    return start + period_ns * np.arange(n, dtype=float)


def _resampling(c: SampleClock, grid: Array, grid_rate_hz: float) -> str:
    if resample.on_grid_from(c, grid) is not None:
        return 'on the grid'
    how = 'anti-aliased and decimated' if c.rate_hz > grid_rate_hz else 'interpolated'
    return f'{how} from {c.rate_hz:.7g} Hz'


def _imu(name: str, clock: SampleClock, values: Array, grid: Array, rate: float) -> ImuStream:
    y = resample.to_grid(clock, values, grid, rate, quaternion=slice(0, 4))
    return ImuStream(name, y[:, :4], y[:, 4:7], y[:, 7:10])


def _truth(msgs: list[Message], t0_ns: int) -> dict[str, Any]:
    m0 = msgs[0][1]
    lists = ('tire_normal_force', 'tire_lateral_force', 'body_roll')
    out: dict[str, Any] = {
        't': np.array([(header_ns(m) or t) - t0_ns for t, m in msgs], float) * 1e-9,
        'tire_names': list(m0.tire_names), 'body_names': list(m0.body_names)}
    out.update({k: np.array([list(getattr(m, k)) for _, m in msgs], float) for k in lists})
    out.update({k: np.array([getattr(m, k) for _, m in msgs], float)
                for k in ('theta_d', 'tilt_torque')})
    out['j2_reaction'] = np.array([[m.j2_reaction.y, m.j2_reaction.z] for _, m in msgs])
    return out


def _usable_clocks(bag: BagTopics, require: tuple[str, ...], max_bridge_s: float
                   ) -> tuple[dict[str, SampleClock], dict[str, str]]:
    """The clocks of the streams that can be used, and why each other one cannot; raises
    for a ``require``-d topic."""
    for topic in require:
        if topic not in bag.streams:
            raise TopicError(f'{bag.path}: {missing_reason(bag, topic)}')
    problems = {t: stream_problem(s, bag.ref_ns, max_bridge_s) for t, s in bag.streams.items()}
    for topic in require:
        why = problems[topic]
        if why:
            error = TopicError if bag.streams[topic].clock is None else DropoutError
            raise error(f'{bag.path}: {why}')
    clocks = {t: s.clock for t, s in bag.streams.items()
              if s.clock is not None and not problems[t]}
    return clocks, {t: why for t, why in problems.items() if why}


def _imu_offset(bag: BagTopics, clocks: dict[str, SampleClock], gridded: list[str],
                options: IngestOptions) -> clock_offset.ClockOffset:
    """The body IMU's clock offset, from both IMUs on a provisional grid."""
    if topics.CHASSIS not in clocks or topics.BODY not in clocks:
        return clock_offset.NOT_ESTIMATED
    rate = options.grid_rate_hz
    grid = _grid([clocks[t] for t in gridded], options.grid_period_ns)
    common = [clock_offset.common_signals(i.orientation, i.angular_velocity,
                                          i.linear_acceleration)
              for i in (_imu(n, clocks[t], bag.streams[t].samples.values, grid, rate)
                        for t, n in topics.IMU_NAMES.items())]
    return clock_offset.estimate(common[0], common[1], rate)


def _odometry(clock: SampleClock | None, values: Array, t0_rel: float
              ) -> tuple[Array, Array, Array, Array, Array]:
    """Odometry at its own de-jittered times (rounded to the stamps' 1 ns grain):
    t (s from t0), position (M, 2), yaw (unwrapped), speed, yaw rate."""
    if clock is None:
        return np.zeros(0), np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0)
    t = (np.round(clock.times_ns()) - t0_rel) * 1e-9
    yaw = np.unwrap(rpy_quaternion(values[:, 2:6])[:, 2])
    return t, values[:, :2], yaw, values[:, 6], values[:, 7]


def condition(bag: BagTopics, options: IngestOptions | None = None,
              require: Iterable[str] = topics.MEASURED) -> Recording:
    """The streams of ``bag`` on the uniform grid (see the module docstring)."""
    options = options or IngestOptions()
    clocks, dropped = _usable_clocks(bag, tuple(require), options.max_bridge_s)
    gridded = [t for t in topics.GRIDDED if t in clocks]
    if not gridded:
        raise TopicError(f'{bag.path}: no usable IMU or joint stream '
                         f'({", ".join(topics.GRIDDED)})')
    offset = _imu_offset(bag, clocks, gridded, options)
    if offset.corrected and offset.offset_s is not None:
        clocks[topics.BODY] = clocks[topics.BODY].shifted(offset.offset_s * 1e9)
    rate, period = options.grid_rate_hz, options.grid_period_ns
    grid = _grid([clocks[t] for t in gridded], period)
    t0_rel = float(grid[0])
    t0_ns = bag.ref_ns + int(round(t0_rel))
    values = {t: s.samples.values for t, s in bag.streams.items()}
    on_grid = {t: resample.to_grid(clocks[t], values[t], grid, rate)[:, 0]
               for t in (topics.POT, topics.STEERING) if t in clocks}
    odom_t, pos, yaw, speed, yaw_rate = _odometry(clocks.get(topics.ODOM),
                                                  values.get(topics.ODOM, np.zeros(0)), t0_rel)
    streams = SensorStreams(
        t=((np.arange(grid.size, dtype=np.int64) * period) * 1e-9).astype(np.float64),
        imus=tuple(_imu(n, clocks[t], values[t], grid, rate)
                   for t, n in topics.IMU_NAMES.items() if t in clocks),
        tilt=on_grid.get(topics.POT, np.zeros(grid.size)),
        steering=on_grid.get(topics.STEERING, np.zeros(grid.size)),
        odom_t=odom_t, odom_position=pos, odom_yaw=yaw, odom_speed=speed,
        odom_yaw_rate=yaw_rate)
    reports = {t: topic_report(Stream(s.samples, clocks.get(t, s.clock)), t0_rel,
                               _resampling(clocks[t], grid, rate) if t in gridded
                               else 'none' if t in clocks else 'left out')
               for t, s in bag.streams.items()}
    report = ConditioningReport(
        rate, float(streams.t[-1]), reports, offset,
        {t: missing_reason(bag, t) for t in topics.MEASURED if t not in bag.streams}, dropped)
    truth = _truth(bag.truth, t0_ns) if bag.truth else None
    return Recording(bag.path, t0_ns, streams, truth, report)


def read_recording(path: str | Path, options: IngestOptions | None = None,
                   require: Iterable[str] = topics.MEASURED) -> Recording:
    """Read, check and condition a recording (the one entry point of this layer).

    Raises :class:`~ntv_ingest.errors.IngestError` (a ValueError) with one line naming
    the topic when a ``require``-d topic is missing, has too few valid samples or a
    dropout longer than ``options.max_bridge_s``, or when the streams do not overlap.
    """
    return condition(open_bag(path, options), options, require)

