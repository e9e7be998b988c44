r"""``ntv sweep``: many simulations over a grid (or a Latin hypercube), one metric each.

The grid file (YAML), one of two forms, each with optional ``fixed`` settings:

    grid:                          # every combination of the listed values
      speed_mps: [4.0, 6.0, 8.0]
      tilt: [none, driver, controller]
      seed: [0, 1]
      vehicle.bodies.m_b2.mass_kg: [130.0, 141.0]     # a vehicle-file value (base: ipm)
      effect.driver_lean.offset_m: [0.0, 0.02]        # an effect parameter (CONTRACT.md)
    fixed: {duration_s: 8.0}

    latin_hypercube: {points: 200, seed: 0}
    ranges: {speed_mps: [4.0, 9.0], vehicle.tires.W2.stiffness_npm: [9.0e4, 1.3e5]}
    choices: {tilt: [none, driver]}                   # categorical: one stratum per value

An axis is ``speed_mps``, ``tilt``, ``seed``, ``duration_s``, ``vehicle.<path>`` (a key of
the vehicle file; an entry of a named list by its name: ``vehicle.tires.W2.stiffness_npm``)
or ``effect.<name>.<param>``. A point is one task (:func:`run_point`): it writes its vehicle
and effects files in its own temp dir, simulates, measures, and returns its metric; its
seed is the point's ``seed`` (default 0), so a point's result does not depend on where
or with what it runs.

Metrics (:data:`METRICS`):

- ``max_roll_rad``: max |roll| per body {body: rad};
- ``lift_off_s``: the first time a tire's normal force is zero (null: none lifts);
- ``rollover_margin``: max over the run of |a_l| / g over the quasi-static threshold at
  the tilt of that sample (:mod:`.rollover`, half-car tilt (A9): the IPM's tilt joint leans
  the body over the chassis that carries the side wheels; assumed form for the IPM); 1 is
  the threshold;
- ``force_rms_error_n``: RMS over tires and axes (normal, lateral) of the Kalman ground
  force estimate against the truth (``ntv forces``), N;
- ``tilt_tracking_rms_rad``: RMS of the tilt loop's limited target minus theta_d
  (``tilt: controller``; null for the other tilt modes, which have no tilt loop).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import Executor, as_completed
import csv
import hashlib
import itertools
import json
import math
from pathlib import Path
import tempfile
from typing import Any

import numpy as np
import yaml

METRICS = ('max_roll_rad', 'lift_off_s', 'rollover_margin', 'force_rms_error_n',
           'tilt_tracking_rms_rad')
RUN_KEYS = ('speed_mps', 'tilt', 'seed', 'duration_s')
IPM_ONLY = ('rollover_margin', 'force_rms_error_n', 'tilt_tracking_rms_rad')


class SweepError(ValueError):
    """A bad grid file or option (one line, exit 2)."""


# --------------------------------------------------------------------------- the plan

def _axis(name: str) -> None:
    parts = name.split('.')
    if name in RUN_KEYS or (parts[0] == 'vehicle' and len(parts) >= 2) or (
            parts[0] == 'effect' and len(parts) == 3):
        return
    raise SweepError(f'grid: unknown axis {name!r} (expected {", ".join(RUN_KEYS)}, '
                     f'vehicle.<path> or effect.<name>.<param>)')


def load_plan(path: str | Path) -> list[dict[str, Any]]:
    """The points of a grid file, in a fixed order (each a dict axis -> value)."""
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as e:
        raise SweepError(f'--grid {path}: {str(e).splitlines()[0]}') from None
    if not isinstance(doc, dict):
        raise SweepError(f'--grid {path}: expected a mapping')
    fixed = doc.get('fixed') or {}
    if 'grid' in doc:
        axes = doc['grid']
        if not isinstance(axes, dict) or not axes or not all(
                isinstance(v, list) and v for v in axes.values()):
            raise SweepError(f'--grid {path}: grid: expected axis: [values, ...]')
        for a in axes:
            _axis(a)
        points = [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())]
    elif 'latin_hypercube' in doc:
        lh = doc['latin_hypercube'] or {}
        ranges, choices = doc.get('ranges') or {}, doc.get('choices') or {}
        n = int(lh.get('points', 0))
        if n < 1 or not (ranges or choices):
            raise SweepError(f'--grid {path}: latin_hypercube needs points >= 1 and ranges '
                             f'or choices')
        for a in list(ranges) + list(choices):
            _axis(a)
        for a, r in ranges.items():
            if not (isinstance(r, list) and len(r) == 2 and float(r[0]) <= float(r[1])):
                raise SweepError(f'--grid {path}: ranges.{a}: expected [low, high]')
        rng = np.random.default_rng(int(lh.get('seed', 0)))
        cols = {}
        for a in list(ranges) + list(choices):
            u = (rng.permutation(n) + rng.uniform(size=n)) / n     # one sample per stratum
            if a in ranges:
                lo, hi = float(ranges[a][0]), float(ranges[a][1])
                cols[a] = [lo + (hi - lo) * float(x) for x in u]
            else:
                cols[a] = [choices[a][min(int(x * len(choices[a])), len(choices[a]) - 1)]
                           for x in u]
        points = [{a: cols[a][k] for a in cols} for k in range(n)]
    else:
        raise SweepError(f'--grid {path}: expected a grid: or a latin_hypercube: section')
    for a in fixed:
        _axis(a)
    return [{**fixed, **p} for p in points]


def swept_axes(points: list[dict[str, Any]]) -> list[str]:
    """The axes whose value changes over the points, in file order."""
    return [a for a in points[0] if len({json.dumps(p[a]) for p in points}) > 1]


# -------------------------------------------------------------------------- one point

def _vehicle_doc(params: Mapping[str, Any]) -> dict[str, Any] | None:
    from ntv_sim import vehicle
    ref = vehicle.resolve({'base': 'ipm'})
    doc: dict[str, Any] = {'base': 'ipm'}
    for name, value in params.items():
        if not name.startswith('vehicle.'):
            continue
        keys = name.split('.')[1:]
        node, out = ref, doc
        for k, key in enumerate(keys):
            last = k == len(keys) - 1
            if isinstance(node, list):
                entry = next((e for e in node if e.get('name') == key), None)
                if entry is None:
                    raise SweepError(f'{name}: no entry {key!r} in the vehicle file')
                lst = out.setdefault('__list__', [])
                sub = next((e for e in lst if e['name'] == key), None)
                if sub is None:
                    sub = {'name': key}
                    lst.append(sub)
                node, out = entry, sub
                continue
            if not isinstance(node, dict) or key not in node:
                raise SweepError(f'{name}: no key {key!r} in the vehicle file')
            if last:
                out[key] = value
            else:
                node = node[key]
                out = out.setdefault(key, {})
    if len(doc) == 1:
        return None
    return _lists(doc)


def _lists(d: Any) -> Any:
    """Turn the named-entry markers of :func:`_vehicle_doc` into lists."""
    if isinstance(d, dict):
        if set(d) == {'__list__'}:
            return [_lists(e) for e in d['__list__']]
        return {k: _lists(v) for k, v in d.items()}
    return d


def _effects_doc(params: Mapping[str, Any]) -> dict[str, Any] | None:
    effects: dict[str, dict[str, Any]] = {}
    for name, value in params.items():
        if name.startswith('effect.'):
            _, effect, param = name.split('.')
            effects.setdefault(effect, {})[param] = value
    if not effects:
        return None
    return {'effects': [{'name': e, 'params': p} for e, p in effects.items()]}


def _tilt(params: Mapping[str, Any]) -> str:
    return str(params.get('tilt', 'driver'))


def _request(model: str, scenario: str, params: Mapping[str, Any], tmp: Path) -> Any:
    """The run request of a point; its vehicle and effects files written in ``tmp``."""
    from ntv_sim.run import DEFAULT_SPEED, RunRequest
    paths: dict[str, str | None] = {'vehicle_path': None, 'effects_path': None}
    for key, doc in (('vehicle_path', _vehicle_doc(params)),
                     ('effects_path', _effects_doc(params))):
        if doc is not None:
            tmp.mkdir(parents=True, exist_ok=True)
            file = tmp / f'{key}.yaml'
            file.write_text(yaml.safe_dump(doc))
            paths[key] = str(file)
    return RunRequest(model=model, scenario=scenario,
                      speed_mps=float(params.get('speed_mps', DEFAULT_SPEED[model])),
                      tilt=_tilt(params),
                      duration_s=(float(params['duration_s']) if 'duration_s' in params
                                  else None),
                      seed=int(params.get('seed', 0)), noise=True,
                      vehicle_path=paths['vehicle_path'], effects_path=paths['effects_path'])


def run_point(task: tuple[str, str, str, dict[str, Any]]) -> Any:
    """(model, scenario, metric, params) -> the metric of that simulation."""
    model, scenario, metric, params = task
    with tempfile.TemporaryDirectory(prefix='ntv_sweep_') as tmp:
        req = _request(model, scenario, params, Path(tmp))
        motion, imus, tilt, target = _simulate(req)
        return measure(metric, req, motion, imus, tilt, target)


def run_points(tasks: list[tuple[str, str, str, dict[str, Any]]], threads: int = 0
               ) -> list[Any]:
    """:func:`run_point` of each task, the same values: the simulations that can run
    together (:func:`ntv_sim.run.batchable`) go through :func:`ntv_sim.run.simulate_runs`,
    whose batched kernel steps the points of one topology side by side (``threads``: its
    threads, 0 one per core)."""
    from ntv_sim.run import batchable, simulate_runs
    with tempfile.TemporaryDirectory(prefix='ntv_sweep_') as tmp:
        reqs = [_request(m, s, p, Path(tmp) / str(k)) for k, (m, s, _, p) in enumerate(tasks)]
        together = [k for k, r in enumerate(reqs) if batchable(r.model, r.tilt)]
        done = dict(zip(together, simulate_runs([reqs[k] for k in together], threads)))
        out = []
        for k, (task, req) in enumerate(zip(tasks, reqs)):
            if k in done:
                res = done[k]
                out.append(measure(task[2], req, res.motion, res.streams.imus,
                                   res.streams.tilt, None))
            else:
                motion, imus, tilt, target = _simulate(req)
                out.append(measure(task[2], req, motion, imus, tilt, target))
        return out


def _simulate(req: Any) -> tuple[Any, Any, Any, Any]:
    """The motion, the IMU streams and pot reading, and the tilt loop's target (or None)."""
    if req.model != 'ipm' or req.tilt != 'controller':
        from ntv_sim.run import simulate_run
        res = simulate_run(req)
        return res.motion, res.streams.imus, res.streams.tilt, None
    from ntv_control.laws import TiltController
    from ntv_control.offline import MessageFeeder, default_config
    from ntv_control.pi import TiltGains
    from ntv_sim.live import LiveRun
    from ntv_sim.sensors import models as sensors
    feeder = MessageFeeder(TiltController(default_config('steering', req.vehicle_path),
                                          TiltGains()))
    live = LiveRun(req, keep_history=True)
    torque, target = 0.0, []
    while not live.done:
        cmd = feeder.feed_sample(live.step(torque))
        torque = cmd.torque if cmd is not None else 0.0
        target.append(cmd.theta_d_target if cmd is not None else math.nan)
    motion = live.sim.motion()
    imus, tilt, _ = sensors.apply_errors(motion, live.errors, live.spec)
    return motion, imus, tilt, np.asarray(target)


def measure(metric: str, req: Any, motion: Any, imus: Any, tilt: Any, target: Any) -> Any:
    """The value of ``metric`` for one run (see the module docstring)."""
    if metric == 'max_roll_rad':
        return {n: float(np.abs(motion.body_roll[:, i]).max())
                for i, n in enumerate(motion.body_names)}
    if metric == 'lift_off_s':
        off = np.flatnonzero((motion.tire_normal_force <= 0.0).any(axis=1))
        return float(motion.t[off[0]]) if off.size else None
    if metric == 'rollover_margin':
        from ntv_control import rollover
        g = rollover.geometry_from_model(req.vehicle_path)
        grav = float(req.load_vehicle().model.gravity)
        th = np.abs(np.asarray(motion.tilt_angle, float))
        limit = np.array([rollover.half_car_tilt(g, float(x)) for x in th])
        return float(np.max(np.abs(motion.lateral_acceleration) / grav / limit))
    if metric == 'force_rms_error_n':
        from ntv_estimation import pipeline
        by = {i.name: i for i in imus}
        est = pipeline.estimate_bag_arrays(motion.t, by['chassis'], by['body'], tilt,
                                           vehicle=req.load_vehicle())
        cmp = pipeline.compare_truth(est, motion.t, motion.tire_names,
                                     motion.tire_normal_force, motion.tire_lateral_force)
        sq = [e[axis] ** 2 for e in cmp['rms_error_N'].values() for axis in e]
        return float(np.sqrt(np.mean(sq)))
    if metric == 'tilt_tracking_rms_rad':
        if target is None:
            return None
        err = target - np.asarray(motion.tilt_angle, float)[:target.size]
        return float(np.sqrt(np.nanmean(err ** 2)))
    raise SweepError(f'unknown metric {metric!r}: expected one of {", ".join(METRICS)}')


# ------------------------------------------------------------------------- the sweep

def plan_key(model: str, scenario: str, metric: str, points: list[dict[str, Any]]) -> str:
    """What a results file belongs to: a resumed sweep must be the same sweep."""
    text = json.dumps([model, scenario, metric, points], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _done(stream: Path, key: str) -> dict[int, Any]:
    """The points already in the results stream (a torn last line is dropped)."""
    if not stream.exists():
        return {}
    lines = stream.read_text().splitlines()
    try:
        head = json.loads(lines[0]) if lines else {}
    except json.JSONDecodeError:
        head = {}
    if head.get('plan') != key:
        raise SweepError(f'{stream} holds another sweep (plan {head.get("plan")}, this one '
                         f'{key}): give another --out')
    out = {}
    for line in lines[1:]:
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        out[int(r['index'])] = r['metric']
    return out


def check(model: str, scenario: str, metric: str, points: list[dict[str, Any]]) -> None:
    """A sweep's settings, refused before any task starts."""
    from ntv_sim.run import MODELS
    if metric not in METRICS:
        raise SweepError(f'unknown metric {metric!r}: expected one of {", ".join(METRICS)}')
    if model not in MODELS or scenario not in MODELS[model]:
        raise SweepError(f'unknown model/scenario {model}/{scenario}')
    if model != 'ipm' and (metric in IPM_ONLY or any(
            a.startswith(('vehicle.', 'effect.')) for p in points for a in p)):
        raise SweepError(f'{metric} and vehicle/effect axes apply to the ipm model only')


def run_sweep(model: str, scenario: str, metric: str, points: list[dict[str, Any]],
              out_dir: str | Path, pool: Executor | None,
              progress: Callable[[int], object] | None = None) -> list[dict[str, Any]]:
    """Every point's metric, in plan order. Each result is appended to
    ``out_dir/runs.jsonl`` as it comes; points already there (an interrupted sweep) are not
    run again."""
    check(model, scenario, metric, points)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stream = out / 'runs.jsonl'
    key = plan_key(model, scenario, metric, points)
    done = _done(stream, key)
    if progress and done:
        progress(len(done))
    todo = [k for k in range(len(points)) if k not in done]
    # rewritten with the whole lines only: a torn last line must not prefix the next
    stream.write_text(''.join(json.dumps(r) + '\n' for r in [{'plan': key, 'points': len(points)}]
                              + [{'index': k, 'metric': v} for k, v in sorted(done.items())]))
    with stream.open('a') as f:
        for k, value in _results(todo, [(model, scenario, metric, points[k]) for k in todo],
                                 pool):
            done[k] = value
            f.write(json.dumps({'index': k, 'metric': value}) + '\n')
            f.flush()
            if progress:
                progress(1)
    return [{'params': points[k], 'metric': done[k]} for k in range(len(points))]


CHUNK_POINTS = 64            # points per task at most (4 blocks of the batched kernel)


def _chunks(index: list[int], tasks: list[Any], workers: int
            ) -> list[tuple[list[int], list[Any]]]:
    """The points in tasks: those that can run together (:func:`ntv_sim.run.batchable`)
    in chunks of at most CHUNK_POINTS, as many as the workers at least (when
    there are enough), in plan order; every other point a task by itself."""
    from ntv_sim.run import batchable
    batch = [k for k, t in enumerate(tasks) if batchable(t[0], _tilt(t[3]))]
    size = max(1, min(CHUNK_POINTS, -(-len(batch) // max(1, workers))))
    out = [([index[k] for k in batch[i:i + size]], [tasks[k] for k in batch[i:i + size]])
           for i in range(0, len(batch), size)]
    rest = sorted(set(range(len(tasks))) - set(batch))
    return out + [([index[k]], [tasks[k]]) for k in rest]


def _results(index: list[int], tasks: list[Any], pool: Executor | None
             ) -> Iterator[tuple[int, Any]]:
    """(index, metric) as the tasks finish (a chunk's points together, :func:`_chunks`)."""
    from ntv_sim import fanout
    if pool is None:
        for ks, ts in _chunks(index, tasks, 1):
            yield from zip(ks, run_points(ts) if len(ts) > 1 else [run_point(ts[0])])
        return
    # a worker process per core: the batched kernel in one thread in each
    futures = {pool.submit(run_points, ts, 1) if len(ts) > 1 else pool.submit(run_point, ts[0]):
               ks for ks, ts in _chunks(index, tasks, fanout.workers_of(pool))}
    for fut in as_completed(futures):
        ks = futures[fut]
        values = fut.result()
        yield from zip(ks, values if len(ks) > 1 else [values])


# ---------------------------------------------------------------------------- outputs

def _flat(metric: Any) -> dict[str, Any]:
    if isinstance(metric, dict):
        return {f'metric.{k}': v for k, v in metric.items()}
    return {'metric': metric}


def write_csv(runs: list[dict[str, Any]], path: str | Path) -> None:
    rows = [{**r['params'], **_flat(r['metric'])} for r in runs]
    fields = list(dict.fromkeys(k for row in rows for k in row))
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def plot(runs: list[dict[str, Any]], axes: Iterable[str], metric: str,
         path: str | Path) -> None:
    """The metric over one swept axis (one series per body for a per-body metric) or two
    (colour: the metric, for a per-body metric its largest body)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    axes = list(axes)[:2]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))

    def num(v: Any) -> float:
        return math.nan if v is None else float(v)
    if len(axes) == 1:
        x = [r['params'][axes[0]] for r in runs]
        for s in _flat(runs[0]['metric']):
            y = [num(_flat(r['metric'])[s]) for r in runs]
            keep = [k for k, v in enumerate(y) if not math.isnan(v)]
            if keep:
                ax.plot([x[k] for k in keep], [y[k] for k in keep], 'o', label=s)
        if not ax.lines:
            ax.text(0.5, 0.5, f'no run has a {metric}', ha='center', transform=ax.transAxes)
        ax.set_xlabel(axes[0])
        ax.set_ylabel(metric)
        if ax.lines:
            ax.legend()
    else:
        x = [r['params'][axes[0]] for r in runs]
        y = [r['params'][axes[1]] for r in runs]
        c = [max((num(v) for v in _flat(r['metric']).values()), default=math.nan)
             for r in runs]
        keep = [k for k, v in enumerate(c) if not math.isnan(v)]
        if not keep:
            ax.text(0.5, 0.5, f'no run has a {metric}', ha='center', transform=ax.transAxes)
            keep = list(range(len(runs)))
            c = [0.0] * len(runs)
        sc = ax.scatter([x[k] for k in keep], [y[k] for k in keep], c=[c[k] for k in keep],
                        cmap='viridis')
        per_body = isinstance(runs[0]['metric'], dict)
        fig.colorbar(sc, ax=ax, label=f'{metric} (largest body)' if per_body else metric)
        ax.set_xlabel(axes[0])
        ax.set_ylabel(axes[1])
    ax.set_title(f'ntv sweep: {metric} ({len(runs)} runs)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
