"""Recordings -> :class:`~ntv_sim.replay.MeasuredRun`: what the diagnosis sees of a real run.

A "real" bag holds the five measured topics (CONTRACT.md): both IMUs, potentiometer,
steering, odometry. It is read, checked and conditioned by the ingestion layer
(:func:`ntv_ingest.check.read_for`: one uniform grid from 0 s, bad samples out, the
diagnosis's needs checked); the run carries the vehicle file it is diagnosed with.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ntv_ingest import check
from ntv_ingest.options import IngestOptions
from ntv_ingest.recording import Recording
from ntv_sim import replay, vehicle
from ntv_sim.vehicle import Vehicle


@dataclass(frozen=True)
class RunInfo:
    """What the diagnosis reports about a run besides its data."""

    name: str
    path: str
    speed_mps: float
    tilt: str              # 'driver' (tilted) or 'none'
    mirrored: bool         # the run turned right first
    duration_s: float


def info(name: str, path: str, run: replay.MeasuredRun) -> RunInfo:
    # the first turn (half the largest yaw rate) is to the right: the paper's slalom mirrored
    r = run.yaw_rate
    first = np.argmax(np.abs(r) > 0.5 * np.abs(r).max())
    return RunInfo(name, path, run.speed_mps, 'driver' if run.tilted else 'none',
                   bool(r[first] < 0), float(run.streams.t[-1]))


def from_recording(rec: Recording, v: Vehicle | None = None
                   ) -> tuple[replay.MeasuredRun, RunInfo]:
    """A conditioned recording of the vehicle ``v`` -> the run and what the report says."""
    name = rec.path.name or str(rec.path)
    run = replay.from_streams(name, rec.streams, v)
    return run, info(name, str(rec.path), run)


def load_run(path: str | Path, options: IngestOptions | None = None, v: Vehicle | None = None
             ) -> tuple[replay.MeasuredRun, RunInfo]:
    """A bag -> the run (through the ingestion layer, as ``ntv gap diagnose`` reads it).
    The vehicle: ``v``, else the options' vehicle file, else the paper's (a run is never
    diagnosed against the paper's mountings when the options name another file)."""
    if v is None and options is not None and options.vehicle is not None:
        v = vehicle.load(options.vehicle)
    return from_recording(check.read_for('gap', path, options), v)
