"""The tracking table of notes/control.md: tilt controller vs driver's tilt vs no tilt.

``python -m ntv_control.tracking_table [--speeds 4.7 5.5 6.9 8.0] [--json PATH]``

For each speed on the slalom (seed 0, sensor noise on for the controller's sensors):
- controller: the offline closed loop (:func:`.offline.run_closed_loop`, steering law,
  the lockstep timing that the DDS loop reproduces exactly);
- driver / none: the open-loop simulator runs (``ipm_sim.simulate``).
theta_d error against theta* = -asin(v^2 tan(delta) / (g l)) (seed 001 eq. 7) from the
*true* steering and speed of the course, clipped at the loop's angle limit (0.33 rad), the
same reference for all three; for the controller also against its own rate-limited
target. Torque at J_r,d on m_b1: the controller's is minus the motor torque, driver's and
none's the constraint torque (like with like). Prints a Markdown table.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from ntv_control import offline
from ntv_control.laws import steering_tilt
from ntv_control.pi import TiltGains

SPEEDS = (4.7, 5.5, 6.9, 8.0)


def _err(theta: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    e = theta - ref
    return float(np.sqrt(np.mean(e ** 2))), float(np.abs(e).max())


def _tau(tau: np.ndarray) -> tuple[float, float]:
    return float(np.abs(tau).max()), float(np.sqrt(np.mean(tau ** 2)))


def row(speed_mps: float) -> dict[str, Any]:
    """Metrics of the three tilt modes at one speed."""
    from ntv_sim import ipm_sim, vehicle
    m = vehicle.load().model
    cfg = offline.default_config('steering')
    limit = TiltGains().angle_limit_rad
    duration = float(m.data['course']['duration_s'])
    runs = {tilt: ipm_sim.simulate(m, ipm_sim.RunConfig(speed_mps, tilt, duration_s=duration))
            for tilt in ('driver', 'none')}
    ref_motion = runs['none']
    star = np.clip([steering_tilt(v, d, cfg.wheelbase_m, cfg.gravity_mps2)
                    for v, d in zip(ref_motion.speed, ref_motion.steering)], -limit, limit)
    loop = offline.run_closed_loop(speed_mps, law='steering', seed=0, noise=True)
    star_loop = np.interp(loop.t, ref_motion.t, star)
    out: dict[str, Any] = {'speed_mps': speed_mps}
    rms, peak = _err(loop.theta_d, star_loop)
    rms_t, peak_t = _err(loop.theta_d, loop.target)
    pk, rt = _tau(loop.tilt_torque)
    out['controller'] = {'rms_err_theta_star_rad': rms, 'peak_err_theta_star_rad': peak,
                         'rms_err_target_rad': rms_t, 'peak_err_target_rad': peak_t,
                         'peak_jrd_nm': pk, 'rms_jrd_nm': rt,
                         'peak_abs_theta_d_rad': float(np.abs(loop.theta_d).max())}
    for tilt, mo in runs.items():
        rms, peak = _err(mo.tilt_angle, star)
        pk, rt = _tau(mo.tilt_torque)
        out[tilt] = {'rms_err_theta_star_rad': rms, 'peak_err_theta_star_rad': peak,
                     'peak_jrd_nm': pk, 'rms_jrd_nm': rt,
                     'peak_abs_theta_d_rad': float(np.abs(mo.tilt_angle).max())}
    return out


def _three(row: dict[str, Any], key: str, fmt: str) -> str:
    """``key`` of the controller, driver and none runs, as 'a / b / c'."""
    return ' / '.join(format(row[mode][key], fmt) for mode in ('controller', 'driver', 'none'))


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = ['| v m/s | RMS err theta* rad ctrl / driver / none | peak err theta* rad '
             'ctrl / driver / none | RMS / peak err target (ctrl) rad | peak J_r,d N m '
             'ctrl / driver / none | RMS J_r,d N m ctrl / driver / none |',
             '|---|---|---|---|---|---|']
    for r in rows:
        c = r['controller']
        lines.append(f"| {r['speed_mps']:g} | {_three(r, 'rms_err_theta_star_rad', '.3f')} | "
                     f"{_three(r, 'peak_err_theta_star_rad', '.3f')} | "
                     f"{c['rms_err_target_rad']:.3f} / {c['peak_err_target_rad']:.3f} | "
                     f"{_three(r, 'peak_jrd_nm', '.0f')} | {_three(r, 'rms_jrd_nm', '.0f')} |")
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m ntv_control.tracking_table',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--speeds', type=float, nargs='+', default=list(SPEEDS))
    ap.add_argument('--json', help='also write the numbers to this JSON file')
    a = ap.parse_args(argv)
    if any(not (0 < v < 30) for v in a.speeds):
        print('tracking_table: error: speeds must be in (0, 30) m/s', file=sys.stderr)
        return 2
    rows = [row(v) for v in a.speeds]
    print(markdown(rows))
    if a.json:
        with open(a.json, 'w') as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
