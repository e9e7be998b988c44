"""Compile every numba kernel once and leave it in numba's on-disk cache (``cache=True``).

``tools/build_ws.sh`` runs ``python -m ntv_sim.warm`` after each build: colcon installs a
copy of the sources, which numba's cache does not recognise, so without this the first
``ntv sim`` after ``make setup`` compiles for about a minute (81 s measured on a loaded
machine, against 8.6 s once cached; notes/speed.md), and the generated kernels of
:mod:`ntv_sim.model.schur_code` (the IPM's driven and free-tilt topologies) take about
30 s each more, the batched kernel (:mod:`ntv_sim.model.batch_code`, what ``run_batch``
uses for the driven one: tilt none and driver) ~25 s. Each call below is the shortest
run that reaches a kernel with the argument types the verbs give it.
"""
from __future__ import annotations

import time

import numpy as np

from ntv_sim import effects, ipm_sim, vehicle
from ntv_sim.model import batch, flue, trike
from ntv_sim.run import RunRequest, simulate_run


def warm() -> float:
    """Reach every kernel (module docstring); returns the seconds it took."""
    t0 = time.perf_counter()
    simulate_run(RunRequest(model='ipm', duration_s=0.05))           # integrate, project
    model = vehicle.load().model
    sim = ipm_sim.make_simulator(model, ipm_sim.RunConfig(8.0, 'controller', duration_s=0.05))
    sim.advance(0.0)                                                  # free tilt, tilt stop
    plugin = ipm_sim.make_simulator(model, ipm_sim.RunConfig(8.0, 'driver', duration_s=0.05),
                                    plugins=(lambda t, q, qd: np.zeros_like(q),))
    plugin.advance()                                                  # accelerations
    ipm_sim.run_batch([ipm_sim.make_simulator(model, ipm_sim.RunConfig(8.0, 'driver',
                                                                       duration_s=0.05))
                       for _ in range(batch.MIN_VARIANTS)])         # the batched kernel
    effects.iso8608_profile(64e-6, 0, 1.5)(np.linspace(0.0, 1.0, 8), 'W2')
    ipm_sim.simulate(model, ipm_sim.RunConfig(8.0, 'driver', duration_s=0.05), dynamics=[
        (effects.LIBRARY['tire_lateral_compliance'], {'relaxation_length_m': 0.4})])
    trike.simulate(trike.load_params(), 'elk', 10.0, duration_s=0.05)
    flue.simulate(flue.load_params(), 'steer', 5.0, duration_s=0.05)
    return time.perf_counter() - t0


if __name__ == '__main__':  # pragma: no cover
    print(f'numba kernels compiled and cached in {warm():.1f} s')
