r"""The null model of the detection rule: the nominal model *within its stated tolerance*.

The band x phase cell tests (``residuals.cell_tests``) compare the residual with a Monte
Carlo residual of the exact nominal model and sensor chain. A real vehicle (and every blind
truth) differs from the nominal tables within their accuracy and from the data-sheet sensor
model within its tolerance; such a difference is not a gap. Before a localised gap without
a candidate is called ``unexplained``, the residual is re-tested after a regularised
least-squares re-fit of these nuisances (prior sd = the stated tolerance):

- calibration scales of the nominal tables (``candidates.CALIBRATION``: m_b1 mass and
  inertia, suspension and tire stiffness), prior sd ``PRIOR_CAL_SD`` = 3 % (the tables'
  accuracy), shared by all runs (linearised with the calibration Jacobian);
- IMU time-stamp latency: one shared by the runs (the same acquisition chain), prior sd
  ``LATENCY_SD_S``, and a per-run part, prior sd ``LATENCY_JITTER_SD_S`` (both assumed:
  the sensor chain does not state its latency; 1 ms is a USB/serial IMU's order of
  magnitude, the per-run part half of it);
- in-run bias drift of every gyro and accelerometer channel, per run, Legendre degree 1
  and 2 over the run, prior sd ``DRIFT_FRACTION`` x the data sheet's bias stability
  (the sheet's bias stability bounds the run-to-run bias; the in-run part is taken as a
  quarter of it, assumed).

If no cell is beyond the floor after this re-fit, the gap is ``none`` (within tolerance).
The re-fit is used *only* to decide between ``none`` and ``unexplained`` when no
candidate qualifies; it never removes a candidate's evidence.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_sim.sensors import models as sensors

from . import residuals as rs

Array = npt.NDArray[np.float64]
# A nuisance column: its prior sd and its raw (unwhitened) (N, S) change per block index.
Column = tuple[float, dict[int, Array]]
PRIOR_CAL_SD = 0.03          # calibration scales: 3 % prior sd (the tables' accuracy)
LATENCY_SD_S = 1e-3
LATENCY_JITTER_SD_S = 0.5e-3
DRIFT_FRACTION = 0.25
DRIFT_DEGREES = (1, 2)


def columns(blocks: Sequence[rs.Block], cal_raw: Sequence[Sequence[Array]] | None,
            spec: dict[str, Any]) -> list[Column]:
    """Raw (unwhitened) nuisance columns: list of (prior_sd, {block index: (N, S) array});
    ``spec``: the sensor spec whose bias stability bounds the drift."""
    cols: list[Column] = []
    if cal_raw:
        for per_block in cal_raw:
            cols.append((PRIOR_CAL_SD, dict(enumerate(per_block))))
    lag = {k: -np.gradient(b.predicted, 1.0 / b.rate_hz, axis=0) for k, b in enumerate(blocks)}
    cols.append((LATENCY_SD_S, lag))
    for k, b in enumerate(blocks):
        cols.append((LATENCY_JITTER_SD_S, {k: lag[k]}))
        u = np.linspace(-1.0, 1.0, b.n)
        for j, s in enumerate(rs.SIGNALS):
            si = sensors.imu_spec(spec, rs.SIGNAL_IMU[s[-4:]])
            if s.startswith('accel'):
                sd = DRIFT_FRACTION * float(si['accel_bias_mps2'])
            elif s.startswith('gyro'):
                sd = DRIFT_FRACTION * float(si['gyro_bias_radps'])
            else:
                continue
            for deg in DRIFT_DEGREES:
                x = np.zeros((b.n, len(rs.SIGNALS)))
                x[:, j] = np.polynomial.legendre.Legendre.basis(deg)(u)
                cols.append((sd, {k: x}))
    return cols


def refit(blocks: Sequence[rs.Block], cal_raw: Sequence[Sequence[Array]] | None,
          spec: dict[str, Any]) -> tuple[list[Array], dict[str, Any]]:
    """Predictions of the nominal model re-fitted within tolerance, and the nuisances."""
    cols = columns(blocks, cal_raw, spec)
    z = [b.z_residual() for b in blocks]

    def flat(parts: dict[int, Array]) -> Array:
        out = []
        for k, b in enumerate(blocks):
            w = b.whiten(parts[k]) if k in parts else np.zeros_like(z[k])
            out.append(np.concatenate([w.real.ravel(), w.imag.ravel()]))
        return np.concatenate(out)
    a = np.stack([flat(c) for _, c in cols], 1)
    y = np.concatenate([np.concatenate([x.real.ravel(), x.imag.ravel()]) for x in z])
    sd = np.array([s for s, _ in cols])
    # chi^2 = sum |z|^2 (real and imaginary parts): prior penalty c^2 / (2 sd^2) as in
    # candidates.calibration_fit
    g = a.T @ a + np.diag(1.0 / (2 * sd ** 2))
    c = np.linalg.solve(g, a.T @ y)
    preds = []
    for k, b in enumerate(blocks):
        p = b.predicted.copy()
        for ci, (_, parts) in zip(c, cols):
            if k in parts:
                p = p + ci * parts[k]
        preds.append(p)
    info = {'n_nuisance': len(cols), 'max_shift_in_prior_sd': float(np.max(np.abs(c) / sd)),
            'calibration': ([float(x) for x in c[:len(cal_raw)]] if cal_raw else [])}
    return preds, info


def null_cells(blocks: Sequence[rs.Block], refitted: tuple[list[Array], dict[str, Any]]
               ) -> dict[str, Any]:
    """``residuals.cell_tests`` against the nominal model re-fitted within tolerance
    (``refitted``: what :func:`refit` returned)."""
    preds, info = refitted
    out = rs.cell_tests(blocks, predicted=preds)
    out['null_model'] = info
    return out
