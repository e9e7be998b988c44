"""``ntv check``: can ``forces``, ``compare``, ``gap diagnose`` use a recording, and if
not, the one reason; the findings (:class:`CheckResult`) apart from their rendering.
The verbs read through :func:`read_for`, so they refuse a recording for the reason
``ntv check`` gives.

What each verb needs (``NEEDS``), read off the consumers:
- ``forces`` (ntv_tools/verb_forces.py, ntv_estimation.pipeline): both IMUs and the
  potentiometer (the estimator takes no odometry); at least 1 s (the 3 Hz low-pass
  settles in about 10 time constants, 0.5 s); each of those sensors at 12 Hz or more, so
  that the sensor's Nyquist frequency is at least twice the 3 Hz cutoff of the paper's
  low-pass (its transition band must lie in what the sensor measured).
- ``compare`` (ntv_gap/compare.py): the same and the odometry (its mean speed drives the
  roll model); at least 2 s.
- ``gap`` (ntv_gap/runs.py): all five measured topics; at least 4 s (2 s left after
  residuals.TRIM_S, 1 s, is cut at each end: its spectra need 200 samples); every
  gridded sensor at 32 Hz or more (four times the 8 Hz zero-phase low-pass on the
  potentiometer, replay.INPUT_CUTOFF_HZ, and the top of the 2-8 Hz band the diagnosis
  reads); a mean odometry speed above 0.5 m/s (the diagnosis replays a moving run).

Beside the verdicts, the sensors' white-noise levels estimated from the recording
(:mod:`ntv_ingest.noise`, the floor of ``gap diagnose``) next to the data sheet's.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ntv_ingest import noise, topics
from ntv_ingest.errors import IngestError, UnusableError
from ntv_ingest.options import IngestOptions
from ntv_ingest.recording import (
    BagTopics,
    Recording,
    TopicReport,
    condition,
    missing_reason,
    open_bag,
    read_recording,
    stream_problem,
    topic_report,
)
from ntv_sim.vehicle import load as load_vehicle

VERBS = ('forces', 'compare', 'gap')


@dataclass(frozen=True)
class Needs:
    topics: tuple[str, ...]
    min_duration_s: float
    min_rate_hz: float            # of each gridded topic needed
    rate_for: str                 # what the rate is needed for (the reason's words)
    min_speed_mps: float | None   # mean odometry speed


NEEDS = {
    'forces': Needs((topics.CHASSIS, topics.BODY, topics.POT), 1.0, 12.0,
                    'the 3 Hz low-pass', None),
    'compare': Needs((topics.CHASSIS, topics.BODY, topics.POT, topics.ODOM), 2.0, 12.0,
                     'the 3 Hz low-pass', None),
    'gap': Needs(topics.MEASURED, 4.0, 32.0, 'the 8 Hz input filter and the 2-8 Hz band',
                 0.5),
}


@dataclass(frozen=True)
class CheckResult:
    path: Path
    usable: dict[str, bool]
    reasons: dict[str, str]               # verb -> the one reason, for each unusable verb
    topics: dict[str, TopicReport]        # contract topic -> what was found
    other_topics: dict[str, str]          # bag topics not read -> type
    recording: Recording | None           # None when nothing could be conditioned
    failure: str | None                   # why not, then
    noise: noise.NoiseEstimate | None     # the sensors' levels, beside the data sheet's

    @property
    def ok(self) -> bool:
        return all(self.usable.values())

    def to_json(self) -> dict[str, Any]:
        """CONTRACT.md's keys (usable, reasons, topics, imu_clock_offset_s) and more."""
        rec = self.recording
        offset = rec.report.imu_clock_offset if rec else None
        return {
            'bag': str(self.path), 'usable': dict(self.usable), 'reasons': dict(self.reasons),
            'topics': {t: r.to_json() for t, r in self.topics.items()},
            'imu_clock_offset_s': offset.offset_s if offset else None,
            'imu_clock_offset': offset.to_json() if offset else None,
            'duration_s': rec.report.duration_s if rec else None,
            'grid_rate_hz': rec.report.grid_rate_hz if rec else None,
            't0_ns': rec.t0_ns if rec else None,
            'missing_topics': dict(rec.report.missing) if rec else {},
            'other_topics': dict(self.other_topics),
            'conditioned': rec.report.lines() if rec else [],
            'failure': self.failure,
            'noise': self.noise.to_json() if self.noise else None,
        }


def recording_reason(verb: str, rec: Recording) -> str | None:
    """Why ``verb`` cannot use a conditioned recording that has its topics (too short,
    a rate too low, not moving), or None."""
    need = NEEDS[verb]
    duration = rec.report.duration_s
    if duration < need.min_duration_s:
        return (f'too short: {duration:.2f} s of data on every sensor, {verb} needs at least '
                f'{need.min_duration_s:g} s')
    for t in need.topics:
        r = rec.report.topics[t]
        if t in topics.GRIDDED and r.rate_hz is not None and r.rate_hz < need.min_rate_hz:
            return (f'{r.source}: {r.rate_hz:.1f} Hz is too low for {need.rate_for} '
                    f'(needs at least {need.min_rate_hz:g} Hz)')
    if need.min_speed_mps is not None:
        speed = float(np.mean(rec.streams.odom_speed))
        if not speed > need.min_speed_mps:
            return (f'mean odometry speed {speed:.2f} m/s: the diagnosis needs a moving run '
                    f'(> {need.min_speed_mps:g} m/s)')
    return None


def _reason(verb: str, bag: BagTopics, rec: Recording | None, failure: str | None,
            max_bridge_s: float) -> str | None:
    need = NEEDS[verb]
    for t in need.topics:
        if t not in bag.streams:
            return missing_reason(bag, t)
    for t in need.topics:
        problem = stream_problem(bag.streams[t], bag.ref_ns, max_bridge_s)
        if problem:
            return problem
    if rec is None:
        return failure
    return recording_reason(verb, rec)


def read_for(verb: str, path: str | Path, options: IngestOptions | None = None) -> Recording:
    """The recording at ``path`` as ``verb`` reads it: its topics required, and refused
    (:class:`UnusableError`) for the reason ``ntv check`` would give."""
    rec = read_recording(path, options, require=NEEDS[verb].topics)
    why = recording_reason(verb, rec)
    if why:
        raise UnusableError(f'{path}: {why}')
    return rec


def check(path: str | Path, options: IngestOptions | None = None) -> CheckResult:
    """Read and condition a recording as the verbs would, and say which can use it."""
    options = options or IngestOptions()
    bag = open_bag(path, options)
    rec: Recording | None
    try:
        rec, failure = condition(bag, options, require=()), None
    except IngestError as exc:
        rec, failure = None, str(exc)
    reports = (rec.report.topics if rec else
               {t: topic_report(s, 0.0, 'left out') for t, s in bag.streams.items()})
    reasons = {}
    for verb in VERBS:
        why = _reason(verb, bag, rec, failure, options.max_bridge_s)
        if why:
            reasons[verb] = why
    # the prior: the vehicle file's sensors (default the paper's data sheet)
    levels = (noise.estimate([rec.streams], load_vehicle(options.vehicle).sensors)
              if rec is not None and rec.streams.imus and rec.streams.t.size > 1 else None)
    return CheckResult(bag.path, {v: v not in reasons for v in VERBS}, reasons, reports,
                       {t: bag.bag_types[t] for t in bag.other_topics()}, rec, failure, levels)


def _ms(x: float | None) -> str:
    return '-' if x is None else f'{x * 1e3:.3f}'


def format_text(res: CheckResult) -> str:
    """The human-readable report of :func:`check`."""
    rec = res.recording
    lines = [f'{res.path}: ' + (f'{rec.report.duration_s:.2f} s on the '
                                f'{rec.report.grid_rate_hz:g} Hz grid from stamp '
                                f'{rec.t0_ns} ns' if rec else f'not readable ({res.failure})')]
    head = ('topic', 'source', 'count', 'rate Hz', 'jitter p50/p99 ms', 'gaps',
            'rejected', 'stamp-log ms')
    rows = [head]
    for t, r in res.topics.items():
        rej = ', '.join(f'{k} {v}' for k, v in sorted(r.rejected.items())) or '0'
        gaps = (f'{len(r.gaps)} ({sum(g.length_s for g in r.gaps):.3f} s)' if r.gaps else '0')
        rows.append((t, r.source if r.source != t else '=', str(r.count),
                     '-' if r.rate_hz is None else f'{r.rate_hz:.3f}',
                     f'{_ms(r.jitter_p50_s)}/{_ms(r.jitter_p99_s)}', gaps, rej,
                     _ms(r.stamp_minus_log_time_s)))
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines += ['  ' + '  '.join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    if rec:
        lines += [f'  {t}: missing ({why})' for t, why in rec.report.missing.items()]
    lines += [f'  not read: {t} ({ty})' for t, ty in res.other_topics.items()]
    o = rec.report.imu_clock_offset if rec else None
    if o is not None and o.offset_s is not None:
        state = 'corrected' if o.corrected else o.note
        lines.append(f'IMU clock offset (body minus chassis): {o.offset_s * 1e3:+.3f} ms '
                     f'+- {_ms(o.stderr_s)} ms, peak correlation {o.peak_correlation:.3f}; '
                     f'{state}')
    elif o is not None:
        lines.append(f'IMU clock offset: not estimated ({o.note})')
    if res.noise is not None:
        lines.append('noise, estimated / data sheet (per sqrt(Hz); orientation, joints and '
                     'odometry per sample):')
        for name, c in res.noise.channels.items():
            dens = name.split('.')[-1].startswith(('accel', 'gyro'))
            est, sheet = (c.density, c.prior_density) if dens else (c.sd, c.prior_sd)
            unit = f'{c.unit}/sqrt(Hz)' if dens else c.unit
            lines.append(f'  {name:20s} {est:.3g} / {sheet:.3g} {unit} (x{c.ratio:.2f}, '
                         f'{c.method})')
    for verb in VERBS:
        lines.append(f'{verb:8s} ' + ('usable' if res.usable[verb]
                                      else f'NOT usable: {res.reasons[verb]}'))
    return '\n'.join(lines)
