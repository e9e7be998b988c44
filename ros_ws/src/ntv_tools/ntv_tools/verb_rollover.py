"""``ntv rollover``: quasi-static rollover thresholds of seed 000 (A8)-(A10) (CONTRACT.md)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        'rollover', help='quasi-static rollover thresholds a_l/g, seed 000 Appendix A',
        description='Lateral acceleration (in g) at which the inner side wheel lifts: '
                    'whole-car tilt (A8), half-car tilt (A9), nontilting (A10), at a lean '
                    'theta_d (default: the tilt limiter angle of the vehicle data).')
    p.add_argument('--model', default='ipm', choices=('ipm',))
    p.add_argument('--theta-d', type=float, default=None,
                   help='lean angle, rad (default: tilt_limit_rad of the vehicle file)')
    p.add_argument('--vehicle', default=None, metavar='FILE',
                   help="vehicle file (default: the paper's tables)")
    p.add_argument('--json', default=None, help='write the JSON here')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ntv_control import rollover
    from ntv_sim import vehicle
    model = vehicle.load(args.vehicle).model
    theta = model.tilt_limit_rad if args.theta_d is None else model.check_tilt(args.theta_d)
    geo = rollover.geometry_from_model(args.vehicle)
    out = rollover.thresholds(theta, geo)
    summary = {**out, 'theta_d_rad': theta, 'model': args.model,
               'ordering_a11_holds': bool(out['whole_car_tilt'] > out['half_car_tilt']
                                          > out['nontilting']),
               'geometry_m': {k: getattr(geo, k) for k in ('h_b', 'h_c', 'h_w', 'h_cw', 't')},
               'masses_kg': {'m_b': geo.m_b, 'm_c': geo.m_c}}
    text = json.dumps(summary, indent=2)
    if args.json:
        Path(args.json).write_text(text + '\n')
    print(f'rollover at theta_d {theta:g} rad (a_l/g): whole-car tilt '
          f'{out["whole_car_tilt"]:.3f}, half-car tilt {out["half_car_tilt"]:.3f}, '
          f'nontilting {out["nontilting"]:.3f}')
    return 0
