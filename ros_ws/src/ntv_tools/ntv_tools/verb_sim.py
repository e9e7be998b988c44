"""``ntv sim``: offline forward simulation into a bag (CONTRACT.md).

A run that leaves what its model represents (:mod:`ntv_sim.validity`: rolled over, or
left the model's validity) ends there; the bag holds the run up to that sample, the JSON
says ``status``, ``status_t_s`` and ``status_reason``, and the exit status is 3 unless
``--allow-rollover``.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

import numpy as np

from ntv_sim import sim_bag
from ntv_sim.run import DEFAULT_SPEED, MODELS, RunRequest, simulate_run


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'sim', help='simulate a seed vehicle through a scenario and write a bag',
        description='Offline forward simulation, as fast as it runs; writes a rosbag2 bag '
                    'with the measured topics and /ntv/sim/truth.')
    p.add_argument('--model', default='ipm', choices=sorted(MODELS))
    p.add_argument('--scenario', default=None,
                   help='ipm: slalom; trike: elk, turn; flue: accelerate, steer, '
                        'accelerate_steer (default: the first)')
    p.add_argument('--speed', type=float, default=None, help='m/s (default per model)')
    p.add_argument('--tilt', default='driver', choices=('none', 'driver', 'controller'),
                   help='ipm tilt at J_r,d (default: driver)')
    p.add_argument('--duration', type=float, default=None, help='s (default per scenario)')
    p.add_argument('--seed', type=int, default=0, help='seed of the sensor errors')
    p.add_argument('--noise', default='on', choices=('on', 'off'))
    p.add_argument('--effects', default=None, help='effects YAML (CONTRACT.md)')
    p.add_argument('--mirror', action='store_true', help='mirror the course (right first)')
    p.add_argument('--vehicle', default=None, metavar='FILE',
                   help="ipm vehicle file (default: the paper's tables, ntv_sim/data/ipm.yaml)")
    p.add_argument('--no-truth', action='store_true', help='leave /ntv/sim/truth out')
    p.add_argument('--storage', default='mcap', choices=('mcap', 'sqlite3'))
    p.add_argument('--out', required=True, help='bag directory to create')
    p.add_argument('--json', default=None, help='write the summary JSON here')
    p.add_argument('--allow-rollover', action='store_true',
                   help='exit 0 also when the run rolls over or leaves the model (the JSON '
                        'says so in status)')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if Path(args.out).exists():
        raise ValueError(f'--out {args.out} exists: give a new bag directory')
    req = RunRequest(model=args.model, scenario=args.scenario or MODELS[args.model][0],
                     speed_mps=DEFAULT_SPEED[args.model] if args.speed is None else args.speed,
                     tilt=args.tilt, duration_s=args.duration, seed=args.seed,
                     noise=args.noise == 'on', effects_path=args.effects, mirror=args.mirror,
                     vehicle_path=args.vehicle)
    if req.model == 'ipm' and req.tilt == 'controller':
        return _closed_loop(args, req)
    result = simulate_run(req)
    counts = sim_bag.write_run(args.out, result, truth=not args.no_truth, storage=args.storage)
    m = result.motion
    summary = {
        'model': req.model, 'scenario': req.scenario, 'speed_mps': req.speed_mps,
        'tilt': req.tilt if req.model == 'ipm' else 'model', 'noise': req.noise,
        'seed': req.seed, 'bag': str(args.out),
        'duration_s': float(m.t[-1] - m.t[0]) if m.t.size > 1 else 0.0,
        'wall_s': result.wall_s,
        'real_time_factor': float((m.t[-1] - m.t[0]) / result.wall_s) if result.wall_s else None,
        'max_constraint_violation': m.max_constraint_violation,
        'max_abs_roll_rad': {n: float(np.abs(m.body_roll[:, i]).max())
                             for i, n in enumerate(m.body_names)},
        'messages': counts, **m.status.as_dict(),
    }
    if 'transitions' in m.extra:
        summary['transitions'] = m.extra['transitions']
    return _report(args, req, summary)


def _closed_loop(args: argparse.Namespace, req: RunRequest) -> int:
    """The IPM with the tilt controller (seed 001 eq. 7 law) in the loop, in one process."""
    import time
    if args.effects or args.vehicle:
        raise ValueError('--tilt controller runs the nominal vehicle: no --effects or --vehicle')
    try:
        from ntv_control.offline import closed_loop_messages
    except ImportError:
        raise ValueError('--tilt controller needs the ntv_control package') from None
    from ntv_sim import topics
    t0 = time.perf_counter()
    messages, live = closed_loop_messages(req)
    wall = time.perf_counter() - t0
    wanted = dict(topics.MEASURED_TOPICS)
    if not args.no_truth:
        wanted[topics.TRUTH_TOPIC[0]] = topics.TRUTH_TOPIC[1]
    counts = sim_bag.write_messages(args.out, wanted, messages, args.storage)
    truth = [f for topic, _, f in messages if topic == topics.TRUTH_TOPIC[0]]
    t = [m[1] for m in messages if m[0] == '/ntv/imu/chassis']
    roll = np.abs(np.array([f['body_roll'] for f in truth])).max(0)
    summary = {
        'model': 'ipm', 'scenario': req.scenario, 'speed_mps': req.speed_mps,
        'tilt': 'controller', 'noise': req.noise, 'seed': req.seed, 'bag': str(args.out),
        'duration_s': float(t[-1] - t[0]), 'wall_s': wall,
        'real_time_factor': float((t[-1] - t[0]) / wall),
        'max_constraint_violation': live.max_constraint_violation,
        'max_abs_roll_rad': {'m_b1': float(roll[0]), 'm_b2': float(roll[1])},
        'messages': counts, **live.status.as_dict(),
    }
    return _report(args, req, summary)


def _report(args: argparse.Namespace, req: RunRequest, summary: dict) -> int:
    text = json.dumps(summary, indent=2)
    if args.json:
        Path(args.json).write_text(text + '\n')
    rolls = ', '.join(f'{k} {v:.4f}' for k, v in summary['max_abs_roll_rad'].items())
    print(f'{req.model} {req.scenario} at {req.speed_mps:g} m/s: {summary["duration_s"]:.2f} s '
          f'simulated in {summary["wall_s"]:.2f} s; max |roll| rad: {rolls}; bag {args.out}')
    if summary['status'] == 'ok':
        return 0
    print(f'ntv sim: {summary["status"]} at t = {summary["status_t_s"]:.2f} s: '
          f'{summary["status_reason"]}', file=sys.stderr)
    return 0 if args.allow_rollover else 3
