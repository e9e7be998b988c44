"""``ntv equilibrium``: static equilibrium of the IPM roll-plane model (seed 000 Table II)."""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from ntv_sim import vehicle
from ntv_sim.model import ipm

TABLE_II_MODEL_COM = (0.0, 0.5488)     # seed 000 Table II, "the model"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'equilibrium', help='static equilibrium of a vehicle model',
        description='Static equilibrium of the IPM roll-plane model at a fixed theta_d: '
                    'mass centre (compare Table II), tire and suspension forces, the torque '
                    'that holds J_r,d.')
    p.add_argument('--model', default='ipm', choices=('ipm',))
    p.add_argument('--theta-d', type=float, default=0.0, help='tilt at J_r,d, rad (+ right)')
    p.add_argument('--road-height', type=float, default=0.0,
                   help='flat road level in the paper frame, m (the tables do not print it)')
    p.add_argument('--vehicle', default=None, metavar='FILE',
                   help="vehicle file (default: the paper's tables)")
    p.add_argument('--json', default=None, help='write the result JSON here')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    model = vehicle.load(args.vehicle).model
    if not math.isfinite(args.road_height):
        raise ValueError(f'--road-height must be finite, got {args.road_height}')
    e = ipm.equilibrium(model, model.check_tilt(args.theta_d), args.road_height)
    gaps = ipm.joint_gaps(model)
    out = {
        'model': args.model, 'theta_d_rad': args.theta_d, 'road_height_m': args.road_height,
        'com': [float(e.com[0]), float(e.com[1])],
        'table_ii_model_com': list(TABLE_II_MODEL_COM),
        'com_minus_table_ii_m': [float(e.com[0] - TABLE_II_MODEL_COM[0]),
                                 float(e.com[1] - TABLE_II_MODEL_COM[1])],
        'tire_normal_N': e.tire_normal_n,
        'suspension_force_N': e.suspension_force_n,
        'driving_torque_Nm': e.driving_torque_nm,
        'max_constraint_violation': e.max_constraint_violation,
        'max_force_residual_N': e.max_force_residual,
        'degrees_of_freedom': ipm.degrees_of_freedom(model),
        'initial_joint_gaps_m': gaps,
        'total_mass_kg': model.total_mass,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + '\n')
    print(f'mass centre [x, y] = [{e.com[0]:.4f}, {e.com[1]:.4f}] m '
          f'(Table II model: [0, 0.5488]; difference {1e3 * (e.com[1] - 0.5488):+.1f} mm)')
    print('tire normal forces N: ' + ', '.join(f'{k} {v:.1f}' for k, v in e.tire_normal_n.items()))
    print('suspension forces N (compression +): '
          + ', '.join(f'{k} {v:.1f}' for k, v in e.suspension_force_n.items()))
    print(f'torque at J_r,d on m_b1: {e.driving_torque_nm:.3g} N m; '
          f'constraint residual {e.max_constraint_violation:.1e}; '
          f'degrees of freedom {out["degrees_of_freedom"]}; '
          f'largest joint gap at t = 0: {max(gaps.values()):.1e} m')
    return 0
