"""The paper's 3 Hz pipeline and the Kalman estimator side by side on the slalom.

``python -m ntv_estimation.side_by_side`` prints, per speed and method, the RMS error
(N) and the lag (ms, + = late) of each tire's normal force against the simulator's truth
(driver tilt, 20 s, t >= 1 s), noise-free and with the sensor noise of data/ipm.yaml.
"""
from __future__ import annotations

import numpy as np

from ntv_estimation import pipeline
from ntv_sim import ipm_sim, vehicle
from ntv_sim.sensors.models import measure

SPEEDS = (4.7, 5.5, 6.9, 8.0)


def table(noise: bool, seed: int = 7) -> list[tuple[float, str, dict]]:
    model = vehicle.load().model
    rows = []
    for v in SPEEDS:
        motion = ipm_sim.simulate(model, ipm_sim.RunConfig(v, 'driver'))
        s = measure(motion, noise=noise, rng=np.random.default_rng(seed))
        for method in pipeline.METHODS:
            est = pipeline.estimate_bag_arrays(s.t, s.imus[0], s.imus[1], s.tilt, method)
            rows.append((v, method, pipeline.compare_truth(
                est, motion.t, motion.tire_names, motion.tire_normal_force,
                motion.tire_lateral_force)))
    return rows


def main() -> None:
    for noise in (False, True):
        print(f'\n{"with sensor noise (seed 7)" if noise else "noise-free"}: normal force, '
              f'RMS error N / lag ms')
        print('| speed m/s | method | W1 (front+rear) | W2 (right) | W3 (left) |')
        print('|---|---|---|---|---|')
        for v, method, r in table(noise):
            cells = [f'{r["rms_error_N"][w]["normal"]:.1f} / '
                     f'{1e3 * r["lag_s"][w]["normal"]:+.0f}' for w in ('W1', 'W2', 'W3')]
            print(f'| {v} | {method} | ' + ' | '.join(cells) + ' |')


if __name__ == '__main__':
    main()
